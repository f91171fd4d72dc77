"""Per-robot macro-actions: the action space, helpers to build actions, strict parsing.

A robot's action is either **wait** or **pick-place**: a pick point and a place point in image
pixel coordinates ``(u, v)`` = (column, row), continuous, in ``[0, S]`` for an ``S x S`` image
(pixel ``(c, r)`` covers ``[c, c + 1) x [r, r + 1)``; see :mod:`maner_env.camera`).

Accepted forms (:func:`parse_action`):

* the action space's own dict ``{"mode": 0 | 1, "pick": (2,), "place": (2,)}``
  (``mode`` 0 = wait, 1 = pick-place; with ``mode`` 0 the points are ignored but must still be
  well-formed);
* a plain length-4 sequence/array ``(pick_u, pick_v, place_u, place_v)`` = pick-place;
* ``None`` or :func:`wait_action` ``()`` = wait.

Anything else (wrong type or shape; booleans, complex numbers, strings or integers too large for
a float; NaN/inf; points outside ``[0, S]``; an unknown mode) raises a ``ValueError`` that names
the agent and what was wrong.

Outcomes and move accounting
    The env reports each robot's macro-step outcome as ``infos[agent]["action_status"]``
    (:data:`maner_env.parallel.ACTION_STATUSES`). Besides :data:`STATUS_WAIT`, a status is either
    one of :data:`FAILED_STATUSES` (a pick-place attempt that moved nothing: no object picked, or
    no placement) or one of :data:`PLACED_STATUSES` (the object was picked and put down).
    :func:`move_outcome` turns a status and whether the moved object satisfied a target before
    and after the step into the move counters of :data:`MOVE_KINDS` that the env accumulates per
    robot (see "Move accounting" in :mod:`maner_env.parallel`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

MODE_WAIT = 0
"""``mode`` value of a wait action."""
MODE_PICK_PLACE = 1
"""``mode`` value of a pick-place action."""

STATUS_WAIT = "wait"
"""Action status of a robot that waited (not a pick-place attempt)."""

FAILED_STATUSES: tuple[str, ...] = (
    "no_object", "object_taken", "place_blocked", "plan_failed", "pick_missed",
)
"""Action statuses of a pick-place attempt that moved nothing (no pick, or no placement)."""

PLACED_STATUSES: tuple[str, ...] = ("placed", "placed_nearby")
"""Action statuses of a pick-place whose object was picked and put down."""

MOVE_KINDS: tuple[str, ...] = ("to_target", "elsewhere", "failed", "off_target", "retarget")
"""Move counters of a robot (``infos[agent]["moves_<kind>"]`` at episode end):
``to_target``, ``elsewhere`` and ``failed`` partition the pick-place attempts;
``off_target`` is the part of ``elsewhere`` that took an object off a target it satisfied,
``retarget`` the part of ``to_target`` whose object already satisfied a target before."""


@dataclass(frozen=True)
class MacroAction:
    """A validated pick-place action of one robot (waits are represented by ``None``).

    Attributes
    ----------
    pick : tuple[float, float]
        Pick point ``(u, v)`` in pixels.
    place : tuple[float, float]
        Place point ``(u, v)`` in pixels.
    """

    pick: tuple[float, float]
    place: tuple[float, float]


def make_action_space(image_size: int) -> spaces.Dict:
    """The per-robot action space for ``image_size x image_size`` images.

    Returns
    -------
    gymnasium.spaces.Dict
        ``{"mode": Discrete(2), "pick": Box(0, S, (2,), float32),
        "place": Box(0, S, (2,), float32)}``.
    """
    s = float(image_size)
    return spaces.Dict(
        {
            "mode": spaces.Discrete(2),
            "pick": spaces.Box(0.0, s, (2,), np.float32),
            "place": spaces.Box(0.0, s, (2,), np.float32),
        }
    )


def wait_action() -> dict[str, Any]:
    """A fresh wait action in the action-space dict form (``mode`` 0, points at the origin)."""
    return {"mode": MODE_WAIT, "pick": np.zeros(2, np.float32), "place": np.zeros(2, np.float32)}


def pick_place_action(pick_uv: Any, place_uv: Any) -> dict[str, Any]:
    """A pick-place action in the action-space dict form.

    Parameters
    ----------
    pick_uv, place_uv : array_like
        ``(u, v)`` pixel coordinates of the pick and the place point.
    """
    return {
        "mode": MODE_PICK_PLACE,
        "pick": np.asarray(pick_uv, dtype=np.float32).reshape(2),
        "place": np.asarray(place_uv, dtype=np.float32).reshape(2),
    }


def _real_array(agent: str, what: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array, accepting only real numbers (ints and floats).

    Booleans, complex numbers, strings, bytes, objects (e.g. ints too large for int64) and
    ragged nestings raise ``ValueError``; numpy would silently convert most of them.
    """
    if isinstance(value, (str, bytes)):
        raise ValueError(f"action for {agent!r}: {what} must be real numbers, got {value!r}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"action for {agent!r}: {what} must be real numbers, "
                         f"got {type(value).__name__}") from exc
    if raw.dtype.kind not in "iuf" or _holds_bool(value):
        raise ValueError(
            f"action for {agent!r}: {what} must be real numbers (int or float), got an array "
            f"of dtype {raw.dtype} ({_short(value)})"
        )
    return raw.astype(np.float64)


def _holds_bool(value: Any) -> bool:
    """Whether a (nested) list/tuple holds a bool (numpy turns ``[True, 1]`` into ints)."""
    if isinstance(value, (bool, np.bool_)):
        return True
    return isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _point(agent: str, name: str, value: Any, image_size: int) -> tuple[float, float]:
    arr = _real_array(agent, name, value)
    if arr.shape != (2,):
        raise ValueError(f"action for {agent!r}: {name} must have shape (2,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action for {agent!r}: {name} must be finite, got {arr.tolist()}")
    if np.any(arr < 0) or np.any(arr > image_size):
        raise ValueError(
            f"action for {agent!r}: {name} must lie in [0, {image_size}] pixels, "
            f"got {arr.tolist()}"
        )
    return float(arr[0]), float(arr[1])


def parse_action(agent: str, action: Any, image_size: int) -> MacroAction | None:
    """Validate one robot's action and return it as a :class:`MacroAction` (``None`` = wait).

    Parameters
    ----------
    agent : str
        Agent name (for error messages).
    action : dict, array_like or None
        See the module docstring for the accepted forms.
    image_size : int
        Image side ``S`` in pixels.

    Raises
    ------
    ValueError
        If the action is malformed, non-finite or out of range.
    """
    if action is None:
        return None
    if isinstance(action, Mapping):
        keys = set(action)
        if keys != {"mode", "pick", "place"}:
            raise ValueError(
                f"action for {agent!r}: a dict action needs exactly the keys "
                f"['mode', 'pick', 'place'], got {sorted(map(str, keys))}"
            )
        mode = action["mode"]
        try:
            mode_arr = np.asarray(mode)
        except (TypeError, ValueError):
            mode_arr = np.asarray(None)
        if mode_arr.shape != () or not np.issubdtype(mode_arr.dtype, np.integer) or (
            isinstance(mode, bool)
        ) or int(mode_arr) not in (MODE_WAIT, MODE_PICK_PLACE):
            raise ValueError(
                f"action for {agent!r}: mode must be the int 0 (wait) or 1 (pick-place), "
                f"got {mode!r}"
            )
        pick = _point(agent, "pick", action["pick"], image_size)
        place = _point(agent, "place", action["place"], image_size)
        if int(mode_arr) == MODE_WAIT:
            return None
        return MacroAction(pick, place)
    if isinstance(action, (str, bytes)):
        raise ValueError(f"action for {agent!r}: expected a dict, a length-4 array or None, "
                         f"got {action!r}")
    arr = _real_array(agent, "an array action (pick_u, pick_v, place_u, place_v)", action)
    if arr.shape != (4,):
        raise ValueError(
            f"action for {agent!r}: an array action must have shape (4,) "
            f"(pick_u, pick_v, place_u, place_v), got shape {arr.shape}"
        )
    return MacroAction(_point(agent, "pick", arr[:2], image_size),
                       _point(agent, "place", arr[2:], image_size))


def move_outcome(status: str, matched_before: bool, matched_after: bool) -> tuple[str, ...]:
    """The :data:`MOVE_KINDS` counters one robot's macro-step adds to.

    Parameters
    ----------
    status : str
        The robot's action status this step.
    matched_before, matched_after : bool
        Whether the robot's object satisfied a target (the env's one-to-one matching,
        :func:`maner_env.matching.match_targets`) at the start and at the end of the step;
        ignored unless ``status`` is one of :data:`PLACED_STATUSES`.

    Returns
    -------
    tuple of str
        ``()`` for a wait; ``("failed",)`` for :data:`FAILED_STATUSES`; for a placement
        ``("to_target",)`` when the object ends matched (``("to_target", "retarget")`` when it
        was matched before the step too), else ``("elsewhere",)`` (``("elsewhere",
        "off_target")`` when it was matched before the step).

    Raises
    ------
    ValueError
        For a status that is none of the above.
    """
    if status == STATUS_WAIT:
        return ()
    if status in FAILED_STATUSES:
        return ("failed",)
    if status in PLACED_STATUSES:
        if matched_after:
            return ("to_target", "retarget") if matched_before else ("to_target",)
        return ("elsewhere", "off_target") if matched_before else ("elsewhere",)
    raise ValueError(f"unknown action status {status!r}; expected {STATUS_WAIT!r}, one of "
                     f"{list(FAILED_STATUSES)} or one of {list(PLACED_STATUSES)}")
