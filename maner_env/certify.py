"""Certified-solvable scenes: every generated episode comes with a witness that solves it.

With ``certified=True`` (:class:`~maner_env.config.EnvConfig`) the env's reset draws scenes as
usual (:func:`maner_env.generator.generate_scene`) and keeps the first one for which a
privileged search, run **in a copy of the env itself**, finds a sequence of macro-actions that
places every object within ``max_cycles`` macro-steps. That sequence is the scene's
:class:`Witness` (``env.unwrapped.scene.witness``, privileged like the rest of the scene).

How the witness is checked
--------------------------
The copy is a :class:`~maner_env.parallel.RearrangeParallelEnv` with the same config, started
from the candidate scene, whose random streams (planner seeds, physics noise) are copies of
the real env's streams right after the scene draw (it renders no observations: the search
reads the true scene, and the image stream feeds only images). Every macro-step of the search
is a real ``env.step`` of that copy: σ plans, pymunk executes, the env's matching counts. A step
that makes no progress is undone (the copy is restored from a deep copy taken before it,
random streams included) and the search tries another joint action. The committed steps are
therefore one uninterrupted run of the env from the candidate scene, and the scene is
certified when that run ends with ``placed == n_targets``. Because the real env starts from
the same scene with the same random streams, replaying the witness's actions in it (policy
``witness``, :mod:`maner_agents.witness`) reproduces that run exactly: 100 % solved.
``certify_scene(..., verify=True)`` replays the witness once more in a fresh copy before
accepting it (:func:`replay_witness`; the tests check on many seeds that the replay equals
the search's run bit for bit, so it is off by default).

The search (privileged, greedy, cheap before it is expensive)
------------------------------------------------------------
Every candidate is first checked statically: each object and target must have an env reach
region (free cells between ``radius + object_radius`` and ``reach``) in the robots' component
of the static map (the generator's own check omits the inner distance). Then, each macro-step,
on the true scene of the copy and σ's planning grid at the bare robot radius
(:func:`maner_env.rules.planning_grid`; reachability as the env plans it: a robot's own object
leaves the grid when it walls the place off):

1. **Dead ends and their walls**: an open target or misplaced object that no robot can use
   (:meth:`_View.dead_ends`) gets a minimal *wall set*, the floor objects whose removal
   reconnects it (taken off nearest first, then put back when not needed). A robot that can
   pick one of them carries it to a parking spot first (open floor, away from targets and
   objects, in the main free component when possible).
2. **Direct moves**: misplaced objects to open targets of their colour whose spot is free
   (the env's place rule, :func:`maner_env.rules.place_points_ok`), for robots that can carry
   them there; Hungarian assignment on ``|robot - object| + |object - target|``.
3. **Clearing moves** for the robots left (a misplaced object on an open target goes to a
   parking spot); robots standing on an open target step aside.
4. **Prediction before σ**: the plan is applied to a copy of the scene (objects at their place
   points, robots next to them) and its dead ends counted on the grid: moves that would wall
   something off are dropped (the largest subset that adds no dead end is kept) before the
   plan costs a physics step.
5. The joint action is stepped and kept when the potential ``(-dead ends, -objects in their
   wall sets, targets placed, -blocked open targets, -walled-in robots)`` improves. Otherwise
   it is undone and single-robot variants (the other robots stepping aside: each picks a
   nearby object far from the active points and puts it back) and random relocations are
   tried, up to :data:`TRIALS_PER_STEP` per step; as a last resort the greedy plan without the
   prediction's pruning. A few neutral steps (something moved, no gain) are accepted in a row;
   after :data:`MAX_STALE_STEPS` committed steps without a new best potential, or
   ``max_cycles`` steps, the candidate is given up.

Scenes the search cannot solve are redrawn (at most :data:`MAX_CERTIFY_ATTEMPTS` draws); the
share of redrawn scenes and the IV-A statistics before and after are reported by
``benchmarks/scenes.py``. The witness is an *upper reference* (its distance and time are
recorded), not an optimal plan.

Cache (a paired benchmark certifies each scene once)
----------------------------------------------------
A certified scene is a deterministic function of the config, the reset's random streams and
the env code, so :func:`certify_scene` caches it under the sha256 of those (config without
``render_mode``; every stream's state; the sources of :mod:`maner_env` and the numpy/scipy/
pymunk versions). In process: the last :data:`MEMORY_CACHE_SIZE` scenes. On disk, when the
environment variable ``MANER_CERTIFY_CACHE`` names a directory (``maner bench`` uses the run's
``certified-scenes/`` unless it is set; ``off`` disables it): one JSON file per scene (no
pickle), written atomically, read only if it is at most :data:`MAX_CACHE_FILE_BYTES`, carries
the right key and format and its sha256 checksum matches. The file does not supply the scene:
the scene is regenerated from the stored state of the scene stream and must reproduce the
stored digest; only the witness comes from the file, checked field by field
(:meth:`Witness.from_dict`: robots, objects and pixels in range, at most ``max_cycles``
steps). A file that fails any check is ignored and overwritten by a fresh certification.
Parallel workers serialise on a per-scene lock file (POSIX ``flock``), so the first one
certifies and the others read its result. A hit leaves the scene stream exactly where the
certification leaves it, so the episode is the same with or without the cache.

Failure diagnosis
-----------------
:func:`dead_end_objects` says which misplaced objects (or their open targets) no robot can
reach on the current planning grid: the harness uses it to tell a dead end (an object made
unreachable) from a livelock or plan failures when a certified episode is not solved.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import os
import tempfile
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from maner_env.matching import match_targets
from maner_env.rules import (
    OBJECT_FOOTPRINT_PAD,
    object_clearance,
    place_points_ok,
    planning_grid,
    under_robot_distance,
)
from maner_env.scene import Scene

if TYPE_CHECKING:
    from maner_env.parallel import RearrangeParallelEnv

__all__ = [
    "CACHE_ENV",
    "MAX_CERTIFY_ATTEMPTS",
    "TRIALS_PER_STEP",
    "CertificationError",
    "Witness",
    "WitnessMove",
    "certify_scene",
    "dead_end_objects",
    "replay_witness",
    "search_witness",
]

#: Scene draws per reset before a certified reset gives up (``RuntimeError``).
MAX_CERTIFY_ATTEMPTS: int = 20

#: Joint actions tried (stepped in the copy) per committed macro-step of the search.
TRIALS_PER_STEP: int = 8

#: Consecutive committed steps without potential gain the search accepts.
MAX_NEUTRAL_STEPS: int = 4

#: Committed steps without a new best potential before the search gives a scene up.
MAX_STALE_STEPS: int = 10

#: A parking spot keeps this distance (m) from every target and from the other objects.
PARK_CLEARANCE: float = 0.25

#: Objects (nearest first) taken off the grid at most to find the wall of one dead end.
WALL_SEARCH: int = 8

#: Extra distance (m) beyond two object radii within which an object blocks a target spot.
BLOCK_SLACK: float = 0.01


class CertificationError(RuntimeError):
    """No certifiable scene in :data:`MAX_CERTIFY_ATTEMPTS` draws."""


@dataclass(frozen=True)
class WitnessMove:
    """One robot's pick-place of a witness step.

    Attributes
    ----------
    robot : int
        Robot index.
    obj : int
        Index of the object picked (into ``Scene.object_positions``).
    pick_xy, place_xy : tuple of float
        World points (m) the action was computed from.
    pick_uv, place_uv : tuple of float
        The exact pixel action stepped (float32 values, the env's true camera).
    """

    robot: int
    obj: int
    pick_xy: tuple[float, float]
    place_xy: tuple[float, float]
    pick_uv: tuple[float, float]
    place_uv: tuple[float, float]


@dataclass(frozen=True)
class Witness:
    """A checked solution of a certified scene (privileged: part of the ground truth).

    Attributes
    ----------
    steps : tuple of tuple of WitnessMove
        Macro-steps in order; robots without a move wait in that step.
    image_size : int
        Image side the pixel actions are for (the env's ``image_size``).
    n_agents : int
        Robots of the scene.
    distance_m : float
        Distance all robots drove in the checking replay (an upper reference for DT).
    completion_time_s : float
        Simulated completion time of the replay.
    scenes_drawn : int
        Scenes drawn until this one was certified (1 = the first draw).
    trials : int
        Macro-steps the search stepped in the copy (committed and undone).
    """

    steps: tuple[tuple[WitnessMove, ...], ...]
    image_size: int
    n_agents: int
    distance_m: float
    completion_time_s: float
    scenes_drawn: int = 1
    trials: int = 0

    def __len__(self) -> int:
        return len(self.steps)

    def actions(self, index: int, agents: list[str] | None = None) -> dict[str, Any]:
        """The joint action of step ``index`` in the env's action format.

        Parameters
        ----------
        index : int
            Step index in ``[0, len(self))``.
        agents : list of str, optional
            Agent names in robot order (default ``robot_0 ... robot_{M-1}``).

        Returns
        -------
        dict
            ``{agent: action}`` with a pick-place action for each robot that moves and a
            wait action for the others.
        """
        from maner_env.actions import pick_place_action, wait_action

        if not (0 <= int(index) < len(self.steps)):
            raise ValueError(f"witness step index must be in [0, {len(self.steps)}), got {index}")
        names = agents if agents is not None else [f"robot_{i}" for i in range(self.n_agents)]
        if len(names) != self.n_agents:
            raise ValueError(f"agents must name {self.n_agents} robots, got {len(names)}")
        out: dict[str, Any] = {a: wait_action() for a in names}
        for mv in self.steps[int(index)]:
            out[names[mv.robot]] = pick_place_action(mv.pick_uv, mv.place_uv)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe form."""
        return {
            "image_size": self.image_size, "n_agents": self.n_agents,
            "distance_m": self.distance_m, "completion_time_s": self.completion_time_s,
            "scenes_drawn": self.scenes_drawn, "trials": self.trials,
            "steps": [[{"robot": m.robot, "obj": m.obj, "pick_xy": list(m.pick_xy),
                        "place_xy": list(m.place_xy), "pick_uv": list(m.pick_uv),
                        "place_uv": list(m.place_uv)} for m in step] for step in self.steps],
        }

    @classmethod
    def from_dict(cls, data: Any, n_agents: int, n_objects: int, image_size: int,
                  max_steps: int) -> Witness:
        """Rebuild a witness from :meth:`to_dict`, checking every field.

        Parameters
        ----------
        data : dict
            The JSON form.
        n_agents, n_objects, image_size, max_steps : int
            What the witness must fit (the env's config).

        Returns
        -------
        Witness

        Raises
        ------
        ValueError
            A field is missing, of the wrong type or out of range.
        """
        def num(x: Any, lo: float, hi: float, what: str) -> float:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not (
                    math.isfinite(float(x)) and lo <= float(x) <= hi):
                raise ValueError(f"witness {what} must be a number in [{lo}, {hi}], got {x!r}")
            return float(x)

        def idx(x: Any, hi: int, what: str) -> int:
            if isinstance(x, bool) or not isinstance(x, int) or not (0 <= x < hi):
                raise ValueError(f"witness {what} must be an int in [0, {hi}), got {x!r}")
            return int(x)

        def pair(x: Any, lo: float, hi: float, what: str) -> tuple[float, float]:
            if not isinstance(x, list) or len(x) != 2:
                raise ValueError(f"witness {what} must be a list of 2 numbers, got {x!r}")
            return (num(x[0], lo, hi, what), num(x[1], lo, hi, what))

        if not isinstance(data, dict):
            raise ValueError("witness must be a dict")
        if data.get("image_size") != image_size or data.get("n_agents") != n_agents:
            raise ValueError("witness image_size / n_agents do not match the env")
        raw = data.get("steps")
        if not isinstance(raw, list) or not (1 <= len(raw) <= max_steps):
            raise ValueError(f"witness steps must be a list of 1..{max_steps} steps")
        steps = []
        for step in raw:
            if not isinstance(step, list) or len(step) > n_agents:
                raise ValueError("witness step must be a list of at most n_agents moves")
            moves = []
            for mv in step:
                if not isinstance(mv, dict):
                    raise ValueError("witness move must be a dict")
                moves.append(WitnessMove(
                    idx(mv.get("robot"), n_agents, "robot"), idx(mv.get("obj"), n_objects, "obj"),
                    pair(mv.get("pick_xy"), -1e3, 1e3, "pick_xy"),
                    pair(mv.get("place_xy"), -1e3, 1e3, "place_xy"),
                    pair(mv.get("pick_uv"), 0.0, float(image_size), "pick_uv"),
                    pair(mv.get("place_uv"), 0.0, float(image_size), "place_uv")))
            if len({m.robot for m in moves}) != len(moves):
                raise ValueError("witness step moves a robot twice")
            steps.append(tuple(moves))
        drawn = data.get("scenes_drawn")
        trials = data.get("trials")
        return cls(tuple(steps), image_size, n_agents,
                   num(data.get("distance_m"), 0.0, 1e9, "distance_m"),
                   num(data.get("completion_time_s"), 0.0, 1e12, "completion_time_s"),
                   idx(drawn, MAX_CERTIFY_ATTEMPTS + 1, "scenes_drawn") if drawn else 1,
                   idx(trials, 10**9, "trials") if trials is not None else 0)


# ------------------------------------------------------------------------------ cache
#: Environment variable naming a directory for the on-disk cache of certified scenes
#: (``off``/empty: in-process cache only). ``maner bench`` sets it to the run's
#: ``certified-scenes/`` folder unless it is set already.
CACHE_ENV: str = "MANER_CERTIFY_CACHE"

#: Certified scenes kept in memory per process (least recently used dropped first).
MEMORY_CACHE_SIZE: int = 64

#: Largest cache file read (bytes); a larger one is ignored.
MAX_CACHE_FILE_BYTES: int = 8 * 1024 * 1024

_CACHE_FORMAT = 1
_memory: OrderedDict[str, tuple[Scene, dict[str, Any]]] = OrderedDict()
_code: str | None = None


def _code_digest() -> str:
    """sha256 of this package's sources and of the numeric/physics library versions (a
    cached witness is valid only for the env code that checked it)."""
    global _code
    if _code is None:
        import pymunk
        import scipy

        h = hashlib.sha256()
        root = Path(__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        h.update(f"numpy {np.__version__} scipy {scipy.__version__} pymunk "
                 f"{pymunk.version}".encode())
        _code = h.hexdigest()
    return _code


def _cache_key(env: RearrangeParallelEnv, rng: np.random.Generator) -> str:
    """sha256 of the config (without ``render_mode``), the state of every random stream of
    the reset (the scene stream ``rng`` included) and :func:`_code_digest`."""
    cfg = {k: v for k, v in env.config.to_dict().items() if k != "render_mode"}
    streams = {k: g.bit_generator.state for k, g in sorted(env._rngs.items())}
    streams["search"] = rng.bit_generator.state
    blob = json.dumps({"config": cfg, "streams": streams, "code": _code_digest()},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def _scene_digest(scene: Scene) -> str:
    """sha256 of a scene's arrays and scalars (what a regenerated scene must reproduce)."""
    h = hashlib.sha256()
    for arr in (scene.robot_poses, scene.object_positions, scene.object_colors,
                scene.target_positions, scene.target_colors, scene.occupancy):
        a = np.ascontiguousarray(arr)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    h.update(repr((float(scene.arena_size), float(scene.cell_size), int(scene.floor_gray),
                   str(scene.task), len(scene.obstacles))).encode())
    return h.hexdigest()


def _cache_dir() -> Path | None:
    raw = os.environ.get(CACHE_ENV, "").strip()
    if not raw or raw.lower() in ("off", "0", "none", "false"):
        return None
    return Path(raw).expanduser()


@contextlib.contextmanager
def _cache_lock(key: str) -> Any:
    """An exclusive lock on ``{key}.lock`` in the cache directory (POSIX ``flock``), so that
    parallel workers certify a scene once; a no-op without a cache directory or ``fcntl``."""
    folder = _cache_dir()
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        fcntl = None  # type: ignore[assignment]
    if folder is None or fcntl is None:
        yield
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / f"{key}.lock", "a+b")  # noqa: SIM115 - held across the yield
    except OSError:
        yield
        return
    try:
        with contextlib.suppress(OSError):
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        fh.close()


def _cache_put(key: str, scene: Scene, draw_state: dict[str, Any],
               after_state: dict[str, Any]) -> None:
    """Remember a certified scene: in memory, and as ``{key}.json`` in the cache directory
    (written to a temporary file, then renamed: readers never see half a file)."""
    entry = {"format": _CACHE_FORMAT, "key": key, "draw_state": draw_state,
             "after_state": after_state, "scene_sha256": _scene_digest(scene),
             "witness": scene.witness.to_dict()}
    _memory[key] = (scene.copy(), copy.deepcopy(entry))
    _memory.move_to_end(key)
    while len(_memory) > MEMORY_CACHE_SIZE:
        _memory.popitem(last=False)
    folder = _cache_dir()
    if folder is None:
        return
    body = json.dumps(entry, sort_keys=True)
    text = json.dumps({"sha256": hashlib.sha256(body.encode()).hexdigest(), "entry": entry},
                      sort_keys=True)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{key}.", suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, folder / f"{key}.json")
    except OSError:  # a cache that cannot be written is no cache, not an error
        with contextlib.suppress(OSError, UnboundLocalError):
            os.unlink(tmp)


def _read_entry(key: str) -> dict[str, Any] | None:
    """The validated on-disk entry of ``key`` (JSON only, size-capped, checksummed, the
    right key and format), or None."""
    folder = _cache_dir()
    if folder is None:
        return None
    path = folder / f"{key}.json"
    try:
        if not path.is_file() or path.stat().st_size > MAX_CACHE_FILE_BYTES:
            return None
        doc = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("entry"), dict):
        return None
    entry = doc["entry"]
    body = json.dumps(entry, sort_keys=True)
    if doc.get("sha256") != hashlib.sha256(body.encode()).hexdigest():
        return None
    if entry.get("format") != _CACHE_FORMAT or entry.get("key") != key:
        return None
    return entry


def _set_state(rng: np.random.Generator, state: Any) -> bool:
    try:
        if not isinstance(state, dict) or state.get("bit_generator") != type(
                rng.bit_generator).__name__:
            return False
        rng.bit_generator.state = copy.deepcopy(state)
        return True
    except (TypeError, ValueError, KeyError, OverflowError):
        return False


def _cache_get(key: str, env: RearrangeParallelEnv, draw: Any, rng: np.random.Generator
               ) -> Scene | None:
    """The cached certified scene of ``key`` with ``rng`` left as certification leaves it,
    or None (``rng`` untouched).

    In memory: the scene itself. On disk: the scene is *regenerated* by ``draw()`` from the
    stored state of the scene stream and must reproduce the stored digest; only the witness
    (checked field by field, :meth:`Witness.from_dict`) comes from the file. A file that
    fails any check is ignored (and overwritten by the fresh certification)."""
    hit = _memory.get(key)
    if hit is not None:
        scene, entry = hit
        _memory.move_to_end(key)
        rng.bit_generator.state = copy.deepcopy(entry["after_state"])
        return scene.copy()
    entry = _read_entry(key)
    if entry is None:
        return None
    cfg = env.config
    before = copy.deepcopy(rng.bit_generator.state)
    try:
        witness = Witness.from_dict(entry.get("witness"), cfg.n_agents, cfg.n_objects,
                                    cfg.image_size, cfg.max_cycles)
        if not _set_state(rng, entry.get("draw_state")):
            raise ValueError("bad draw_state")
        scene = draw()
        if _scene_digest(scene) != entry.get("scene_sha256"):
            raise ValueError("the regenerated scene differs")
        if not _set_state(rng, entry.get("after_state")):
            raise ValueError("bad after_state")
    except (ValueError, TypeError, KeyError):
        rng.bit_generator.state = before
        return None
    out = scene.copy()
    out.witness = witness
    _memory[key] = (out.copy(), copy.deepcopy(entry))
    while len(_memory) > MEMORY_CACHE_SIZE:
        _memory.popitem(last=False)
    return out


# ------------------------------------------------------------------------------ the copy
def _copy_env(env: RearrangeParallelEnv, scene: Scene) -> RearrangeParallelEnv:
    """A render-free copy of ``env`` started from ``scene`` with ``env``'s random streams."""
    cfg = replace(env.config, certified=False, render_mode=None)
    clone = type(env)(config=cfg)  # the env's own class: no import of maner_env.parallel
    clone.reset(seed=0, options={"scene": scene})
    clone._rngs = {k: copy.deepcopy(g) for k, g in env._rngs.items()}
    # The search reads the true scene, never images: the copy renders no observations (the
    # image stream feeds only the images, so the dynamics stay those of the env).
    clone._observations = dict  # type: ignore[method-assign]
    return clone


def _snapshot(env: RearrangeParallelEnv) -> RearrangeParallelEnv:
    scene = env.scene
    assert scene is not None
    memo = {id(scene._grid): scene._grid, id(scene.obstacles): scene.obstacles,
            id(scene.occupancy): scene.occupancy}
    if env.renderer is not None:
        memo[id(env.renderer)] = env.renderer
    return copy.deepcopy(env, memo)


def _done(infos: dict[str, Any]) -> bool:
    return any(bool(i.get("success")) for i in infos.values())


# ------------------------------------------------------------------------------ geometry
class _View:
    """The search's picture of one state: matching, planning grid, who reaches what."""

    def __init__(self, scene: Scene, tol: float) -> None:
        spec = scene.robot
        scene = scene.copy()  # the env steps its scene on; a view keeps this state
        self.scene = scene
        self.tol = float(tol)
        self.obj = np.asarray(scene.object_positions, dtype=np.float64)
        self.tgt = np.asarray(scene.target_positions, dtype=np.float64)
        self.robots = np.asarray(scene.robot_poses, dtype=np.float64)[:, :2]
        match = match_targets(scene, tolerance=tol)
        self.placed = int(match.placed)
        self.misplaced = np.flatnonzero(match.object_target < 0)
        self.open = np.flatnonzero(match.target_object < 0)
        self.grid, self.radii = planning_grid(scene.occupancy, scene.cell_size, spec, self.obj,
                                              None, self.robots)
        self.rad = float(spec.radius)
        self.comps = self.grid.components(self.rad)
        block = object_clearance(spec, BLOCK_SLACK)
        d = np.linalg.norm(self.tgt[self.open, None, :] - self.obj[None, :, :], axis=-1)
        self.target_blockers = [np.flatnonzero(row < block) for row in d]
        # Open targets under a robot (the place rule refuses them while it stands there).
        under = under_robot_distance(spec)
        d_rob = np.linalg.norm(self.tgt[self.open, None, :] - self.robots[None], axis=-1)
        self.under_robot = [np.flatnonzero(row < under) for row in d_rob]
        self.robot_labels = [self._labels_near(p) for p in self.robots]
        # The main component: the largest free component of this state inside the robots'
        # static component (a static room no robot can ever enter does not count).
        static = scene.static_grid()
        s_comps = static.components(self.rad)
        s_cells = static.point_to_cell(np.clip(self.robots, 0.0,
                                               np.array(static.extent) - 1e-9))
        s_labels = list({int(s_comps[r, c]) for r, c in s_cells} - {0})
        home = np.isin(s_comps, s_labels) if s_labels else np.ones_like(s_comps, dtype=bool)
        counts = np.bincount(self.comps[home].ravel(), minlength=int(self.comps.max()) + 1)
        counts[0] = 0
        self.main = int(np.argmax(counts)) if counts.max(initial=0) > 0 else 0
        self.isolated = [r for r, lab in enumerate(self.robot_labels) if self.main not in lab]
        self._dead: tuple[list[int], list[int]] | None = None
        self._walls: list[int] | None = None
        self._t_labels: dict[int, set[int]] = {}
        self._o_labels: dict[int, set[int]] = {}
        self._wall_sets: list[tuple[str, int, tuple[int, ...]]] | None = None
        self._drops: dict[frozenset[int], tuple[Any, np.ndarray]] = {}
        self._moves: tuple[list[tuple[int, int, int, float]], np.ndarray] | None = None
        self._adj: dict[int, set[int]] = {}
        self.raw: dict[int, tuple[int, np.ndarray]] = {}
        self.greedy_safe: dict[int, tuple[int, np.ndarray]] = {}

    def _labels_near(self, xy: np.ndarray) -> set[int]:
        return self._near_labels(self.comps, xy)

    def point_labels(self, xy: np.ndarray) -> set[int]:
        spec = self.scene.robot
        region = self.grid.reach_region(xy, spec.reach, self.rad,
                                        spec.radius + spec.object_radius)
        return set(np.unique(self.comps[region]).tolist()) - {0}

    def free_spot(self, pts: np.ndarray, obj: int) -> np.ndarray:
        """The env's place rule (without other claims) for carrying ``obj`` to ``pts``
        (:func:`maner_env.rules.place_points_ok`)."""
        return place_points_ok(self.scene, np.asarray(pts, dtype=np.float64).reshape(-1, 2),
                               obj=obj)

    def target_labels(self, t: int) -> set[int]:
        """Components of the place region of open target ``t`` (cached)."""
        if t not in self._t_labels:
            self._t_labels[t] = self.point_labels(self.tgt[t])
        return self._t_labels[t]

    def object_labels(self, o: int) -> set[int]:
        """Components of the pick region of object ``o`` (cached)."""
        if o not in self._o_labels:
            self._o_labels[o] = self.point_labels(self.obj[o])
        return self._o_labels[o]

    @property
    def _free_radius(self) -> float:
        """Distance from an object's centre within which its footprint blocks cells for a
        robot centre (footprint radius + robot radius + one cell diagonal)."""
        spec = self.scene.robot
        cs = self.grid.cell_size
        return float(spec.object_radius + OBJECT_FOOTPRINT_PAD * cs + spec.radius
                     + cs * np.sqrt(2.0))

    def _adjacent(self, o: int) -> set[int]:
        """Components with a cell within :attr:`_free_radius` + one cell of object ``o``
        (cached): those that taking ``o`` off the floor may join."""
        if o not in self._adj:
            cs = self.grid.cell_size
            h, w = self.grid.shape
            k = int(np.ceil((self._free_radius + cs) / cs))
            r0 = min(max(int(self.obj[o, 1] // cs), 0), h - 1)
            c0 = min(max(int(self.obj[o, 0] // cs), 0), w - 1)
            win = self.comps[max(r0 - k, 0):r0 + k + 1, max(c0 - k, 0):c0 + k + 1]
            self._adj[o] = set(np.unique(win[win > 0]).tolist())
        return self._adj[o]

    def _without(self, o: int) -> tuple[Any, np.ndarray]:
        """σ's grid with object ``o`` off the floor and its components (cached): the env
        drops a robot's own object from the map when it walls the place off (it leaves the
        floor at the pick)."""
        return self._grid_without(frozenset((int(o),)))

    def carries_to(self, r: int, o: int, xy: np.ndarray, labels: set[int] | None = None
                   ) -> bool:
        """Whether robot ``r`` can pick object ``o`` and reach a place region at ``xy``:
        the pick region meets the robot's component, and the place region meets it on the
        grid of this state or, as the env allows, on the grid without ``o`` (``labels``: the
        place region's components on this state's grid, if known)."""
        rl = self.robot_labels[r]
        if not (rl & self.object_labels(o)):
            return False
        if labels is None:
            labels = self.point_labels(xy)
        if rl & labels:
            return True
        # Taking ``o`` off the floor frees only cells near it: it can join the robot's
        # component to the place region only if both come close to ``o`` (a cheap test
        # before the grid without ``o`` is built).
        adj = self._adjacent(o)
        spec = self.scene.robot
        near = float(np.linalg.norm(np.asarray(xy) - self.obj[o])) <= (
            spec.reach + self._free_radius + self.grid.cell_size)
        if not (rl & adj) or not (near or labels & adj):
            return False
        grid, comps = self._without(o)
        region = grid.reach_region(xy, spec.reach, self.rad, spec.radius + spec.object_radius)
        place = set(np.unique(comps[region]).tolist()) - {0}
        cs = grid.cell_size
        h, w = grid.shape
        r0 = min(max(int(self.robots[r, 1] // cs), 0), h - 1)
        c0 = min(max(int(self.robots[r, 0] // cs), 0), w - 1)
        win = comps[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
        return bool(place & (set(np.unique(win[win > 0]).tolist())))

    def usable(self, r: int, o: int, t: int) -> bool:
        """Whether robot ``r`` can carry object ``o`` to open target ``t`` (reachability
        only: :meth:`carries_to`)."""
        return self.carries_to(r, o, self.tgt[t], self.target_labels(t))

    def dead_ends(self) -> tuple[list[int], list[int]]:
        """(misplaced objects, open targets) that no robot can use now (cached): an object
        that no robot can carry (:meth:`usable`) to any open target of its colour, a target
        to which no robot can carry any misplaced object of its colour."""
        if self._dead is None:
            col_o = np.asarray(self.scene.object_colors)
            col_t = np.asarray(self.scene.target_colors)
            live_o: set[int] = set()
            live_t: set[int] = set()
            m = len(self.robots)
            for o in self.misplaced:
                o = int(o)
                for t in self.open:
                    t = int(t)
                    if col_t[t] != col_o[o] or (o in live_o and t in live_t):
                        continue
                    if any(self.usable(r, o, t) for r in range(m)):
                        live_o.add(o)
                        live_t.add(t)
            self._dead = (sorted(set(self.misplaced.tolist()) - live_o),
                          sorted(set(self.open.tolist()) - live_t))
        return self._dead

    def walls(self) -> list[int]:
        """Objects that may wall off a dead end (cached): floor objects that touch both the
        pocket of an unreachable object/target (its reach region's free components, or the
        statically free cells of its reach annulus) and a robot's component, nearest first."""
        if self._walls is None:
            from scipy.ndimage import distance_transform_edt

            dead_o, dead_t = self.dead_ends()
            self._walls = []
            if dead_o or dead_t or self.isolated:
                spec = self.scene.robot
                cs = self.grid.cell_size
                robot_mask = np.isin(self.comps, list(set().union(*self.robot_labels)
                                                      | {self.main}))
                d_main = distance_transform_edt(~robot_mask) * cs
                static = self.scene.static_grid()
                score: dict[int, float] = {}
                touch = self.rad + spec.object_radius + 2.0 * cs
                cells = self.grid.point_to_cell(np.clip(self.obj, 0.0,
                                                        np.array(self.grid.extent) - 1e-9))
                pockets: list[Any] = [self.obj[o] for o in dead_o] + [self.tgt[t] for t in dead_t]
                pockets += [self.robot_labels[r] for r in self.isolated]
                for p in pockets:
                    if isinstance(p, set):  # a walled-in robot: its own component
                        if not p:  # no free component of its own: no pocket to open
                            continue
                        labels = p
                        d_ref = distance_transform_edt(self.comps != self.main) * cs
                    else:
                        region = self.grid.reach_region(p, spec.reach, self.rad,
                                                        spec.radius + spec.object_radius)
                        labels = set(np.unique(self.comps[region]).tolist()) - {0}
                        d_ref = d_main
                    if labels:
                        pocket = np.isin(self.comps, list(labels))
                    else:
                        pocket = static.reach_region(p, spec.reach, self.rad,
                                                     spec.radius + spec.object_radius)
                    if not pocket.any():
                        continue
                    d_pocket = distance_transform_edt(~pocket) * cs
                    for j, (r, c) in enumerate(cells):
                        a, b = float(d_pocket[r, c]), float(d_ref[r, c])
                        if a <= touch and b <= touch and j not in dead_o:
                            score[j] = min(score.get(j, np.inf), a + b)
                self._walls = sorted(score, key=score.__getitem__)
        return self._walls

    def _near_labels(self, comps: np.ndarray, xy: np.ndarray) -> set[int]:
        """Component labels (> 0) of ``comps`` in the 3x3 cell window around ``xy``."""
        cs = self.grid.cell_size
        h, w = self.grid.shape
        r0 = min(max(int(xy[1] // cs), 0), h - 1)
        c0 = min(max(int(xy[0] // cs), 0), w - 1)
        win = comps[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
        return set(np.unique(win[win > 0]).tolist())

    def _grid_without(self, drop: frozenset[int]) -> tuple[Any, np.ndarray]:
        """σ's grid with the objects ``drop`` off the floor, and its components (cached)."""
        if drop not in self._drops:
            keep = np.ones(len(self.obj), dtype=bool)
            keep[list(drop)] = False
            grid, _ = planning_grid(self.scene.occupancy, self.scene.cell_size,
                                    self.scene.robot, self.obj[keep], None, self.robots)
            self._drops[drop] = (grid, grid.components(self.rad))
        return self._drops[drop]

    def _opens(self, kind: str, item: int, drop: frozenset[int]) -> bool:
        """Whether dead item ``(kind, item)`` ("t": open target, "o": object) is connected to
        a robot on the grid without ``drop``."""
        grid, comps = self._grid_without(drop)
        spec = self.scene.robot
        xy = self.tgt[item] if kind == "t" else self.obj[item]
        region = grid.reach_region(xy, spec.reach, self.rad, spec.radius + spec.object_radius)
        labels = set(np.unique(comps[region]).tolist()) - {0}
        return any(labels & self._near_labels(comps, p) for p in self.robots)

    def wall_sets(self) -> list[tuple[str, int, tuple[int, ...]]]:
        """For every dead end, the floor objects whose removal reconnects it (cached).

        Items: each dead open target, each dead object whose own pick region no robot
        reaches (an object dead only through its targets is covered by them). For one item,
        objects are taken off the grid nearest first until the item connects (:meth:`_opens`),
        then every object not needed is put back (a
        minimal, not minimum, set). Only the :data:`WALL_SEARCH` nearest objects are tried;
        ``(kind, item, objects)``; an item they do not reconnect gets no entry.
        """
        if self._wall_sets is None:
            self._wall_sets = []
            dead_o, dead_t = self.dead_ends()
            items = [("t", int(t), self.tgt[t]) for t in dead_t]
            items += [("o", int(o), self.obj[o]) for o in dead_o
                      if not any(self.object_labels(int(o)) & rl for rl in self.robot_labels)]
            for kind, item, xy in items:
                dist = np.linalg.norm(self.obj - xy, axis=1)
                order = [int(j) for j in np.argsort(dist)[:WALL_SEARCH]
                         if not (kind == "o" and int(j) == item)]
                drop: list[int] = []
                for j in order:
                    drop.append(j)
                    if self._opens(kind, item, frozenset(drop)):
                        break
                else:
                    continue
                for j in list(reversed(drop[:-1])):
                    trial = frozenset(drop) - {j}
                    if self._opens(kind, item, trial):
                        drop.remove(j)
                self._wall_sets.append((kind, item, tuple(drop)))
        return self._wall_sets

    def openers(self) -> list[int]:
        """Objects of :meth:`wall_sets` that a robot can pick now, smallest sets first."""
        out: list[int] = []
        for _, _, walls in sorted(self.wall_sets(), key=lambda e: len(e[2])):
            for j in walls:
                if j not in out and any(self.object_labels(j) & rl for rl in self.robot_labels):
                    out.append(j)
        return out

    def moves_and_spots(self, rng: np.random.Generator
                        ) -> tuple[list[tuple[int, int, int, float]], np.ndarray]:
        """:func:`_direct_moves` and :func:`_parking_spots` of this state (computed once)."""
        if self._moves is None:
            self._moves = (_direct_moves(self), _parking_spots(self, rng))
        return self._moves

    def potential(self) -> tuple[int, int, int, int, int]:
        """(- dead ends, - objects in their wall sets, targets placed, - open targets with a
        blocker or under a robot, - walled-in robots): larger is better. A walled-in robot
        only breaks ties: while every object and target stays usable by some robot, the
        others can finish."""
        dead_o, dead_t = self.dead_ends()
        walls = sum(len(w) for _, _, w in self.wall_sets()) if dead_o or dead_t else 0
        return (-(len(dead_o) + len(dead_t)), -walls, self.placed,
                -sum(1 for b, u in zip(self.target_blockers, self.under_robot, strict=True)
                     if len(b) or len(u)), -len(self.isolated))


def dead_end_objects(scene: Scene, tolerance: float) -> list[int]:
    """Misplaced objects that no robot can carry to any open target of their colour now.

    On σ's planning grid of the current state (static map, floor objects, robots' planning
    radii; :func:`maner_env.rules.planning_grid`) an object is a dead end when, for every
    robot, its pick region or every same-coloured open target's place region lies outside the
    robot's free component at the bare robot radius. Only the object itself leaves the grid
    when it is picked, so an object behind a misplaced object in a doorway counts as a dead end
    until the doorway is cleared: a certified scene can start with dead ends (3 x 16, seed
    1336625824: 9 of 16 objects), and a non-empty list at the end of an unsolved episode
    means an object is out of reach there, by a wall of placed objects
    (:func:`maner_env.stranding.stranded_goals`, which only clearing placed objects undoes) or
    of floor objects the policy did not clear.

    Parameters
    ----------
    scene : Scene
        Current ground truth.
    tolerance : float
        The env's ``success_tol`` (metres).

    Returns
    -------
    list of int
        Indices of the dead-end objects (sorted).
    """
    return _View(scene, tolerance).dead_ends()[0]


def _statically_possible(scene: Scene) -> bool:
    """Every object and target has an env reach region (cells between ``radius +
    object_radius`` and ``reach`` from it) in the robots' free component of the static map.

    The generator checks reach without the inner distance, so a point whose only nearby free
    cells lie closer than ``radius + object_radius`` passes it yet can never be picked or
    placed by the env's rule: such a scene is rejected before any search.
    """
    spec = scene.robot
    grid = scene.static_grid()
    rad = float(spec.radius)
    comps = grid.components(rad)
    robots = np.asarray(scene.robot_poses)[:, :2]
    cells = grid.point_to_cell(np.clip(robots, 0.0, np.array(grid.extent) - 1e-9))
    labels = set(int(comps[r, c]) for r, c in cells) - {0}
    if not labels:
        return False
    inner = spec.radius + spec.object_radius
    for p in np.concatenate([scene.object_positions, scene.target_positions]):
        region = grid.reach_region(p, spec.reach, rad, inner)
        if not (set(np.unique(comps[region]).tolist()) & labels):
            return False
    return True


# ------------------------------------------------------------------------------ moves
def _parking_spots(view: _View, rng: np.random.Generator, k: int = 400) -> np.ndarray:
    """Candidate parking spots, best first: free cells away from every target, object and
    robot, preferring open floor (static clearance that leaves a robot room around the
    object, so a parked object does not narrow a passage) in the main free component."""
    scene = view.scene
    spec = scene.robot
    static = scene.static_grid()
    free = static.free_mask(float(spec.object_radius) + 0.02)
    rows, cols = np.nonzero(free)
    if not len(rows):
        return np.zeros((0, 2))
    pick = rng.choice(len(rows), size=min(k, len(rows)), replace=False)
    rows, cols = rows[pick], cols[pick]
    pts = np.stack([static.cell_centers_x[cols], static.cell_centers_y[rows]], axis=1)
    keep = np.linalg.norm(pts[:, None] - view.tgt[None], axis=-1).min(axis=1) >= PARK_CLEARANCE
    d_obj = np.linalg.norm(pts[:, None] - view.obj[None], axis=-1).min(axis=1)
    d_rob = np.linalg.norm(pts[:, None] - view.robots[None], axis=-1).min(axis=1)
    keep &= (d_obj >= PARK_CLEARANCE) & (d_rob >= PARK_CLEARANCE)
    room = 2.0 * (spec.radius + 0.02) + spec.object_radius
    open_floor = static.clearance()[rows, cols] >= room
    apart = d_obj >= room + spec.object_radius
    vcells = view.grid.point_to_cell(np.clip(pts, 0.0, np.array(view.grid.extent) - 1e-9))
    in_main = view.comps[vcells[:, 0], vcells[:, 1]] == view.main
    tier = (2 * (~(open_floor & apart))).astype(int) + (~in_main).astype(int)
    order = np.lexsort((rng.random(len(pts)), tier))
    order = order[keep[order]]
    return pts[order]


def _direct_moves(view: _View) -> list[tuple[int, int, int, float]]:
    """(robot, object, target, cost) triples with free spots and connected reach regions."""
    scene = view.scene
    col_o = np.asarray(scene.object_colors)
    col_t = np.asarray(scene.target_colors)
    free_t = [int(t) for t, b in zip(view.open, view.target_blockers, strict=True)
              if not len(b) or all(int(x) in view.misplaced for x in b)]
    out = []
    free = np.asarray(free_t, dtype=np.int64)
    for o in view.misplaced:
        o = int(o)
        same = free[col_t[free] == col_o[o]] if free.size else free
        if not same.size:
            continue
        ok = view.free_spot(view.tgt[same], o)  # the place rule, vectorised over targets
        for t in same[ok]:
            t = int(t)
            for r in range(len(view.robots)):
                if view.usable(r, o, t):
                    cost = float(np.linalg.norm(view.robots[r] - view.obj[o])
                                 + np.linalg.norm(view.obj[o] - view.tgt[t]))
                    out.append((r, o, t, cost))
    return out


def _assign(view: _View, moves: list[tuple[int, int, int, float]],
            rng: np.random.Generator, noise: float) -> dict[int, tuple[int, np.ndarray]]:
    """Robots -> (object, place point): Hungarian on the direct moves, distinct objects and
    targets, place points apart."""
    if not moves:
        return {}
    pairs = sorted({(o, t) for _, o, t, _ in moves})
    index = {p: j for j, p in enumerate(pairs)}
    m = len(view.robots)
    big = 1e9
    cost = np.full((m, len(pairs)), big)
    for r, o, t, c in moves:
        cost[r, index[(o, t)]] = c + noise * float(rng.uniform(0.0, 1.0))
    rows, cols = linear_sum_assignment(cost)
    out: dict[int, tuple[int, np.ndarray]] = {}
    used_o: set[int] = set()
    used_t: set[int] = set()
    for r, j in zip(rows, cols, strict=True):
        if cost[r, j] >= big:
            continue
        o, t = pairs[j]
        if o in used_o or t in used_t:
            continue
        used_o.add(o)
        used_t.add(t)
        out[int(r)] = (o, view.tgt[t].copy())
    return out


def _clearing(view: _View, busy: set[int], robot: int, spots: np.ndarray,
              rng: np.random.Generator, random_pick: bool, useful_only: bool = False
              ) -> tuple[int, np.ndarray] | None:
    """A relocation for ``robot``: a blocker (or any reachable misplaced object when
    ``random_pick``) to a reachable parking spot."""
    labels = view.robot_labels[robot]
    if not labels or not len(spots):
        return None
    walls = [j for j in view.walls() if j not in busy]
    if walls and not random_pick:
        cand = walls
    else:
        blockers = sorted({int(x) for b in view.target_blockers for x in b
                           if int(x) in set(view.misplaced.tolist())} - busy)
        pool = [int(o) for o in view.misplaced if int(o) not in busy]
        if not random_pick and not blockers and useful_only:
            return None
        cand = pool if random_pick or not blockers else blockers
        if random_pick:
            cand = [int(o) for o in rng.permutation(cand)]
        else:
            cand = sorted(cand, key=lambda o: float(np.linalg.norm(view.obj[o]
                                                                   - view.robots[robot])))
    for o in cand[:6]:
        spot = _spot_for(view, robot, o, spots, rng, random_pick)
        if spot is not None:
            return o, spot
    return None


def _spot_for(view: _View, robot: int, o: int, spots: np.ndarray, rng: np.random.Generator,
              random_pick: bool = False) -> np.ndarray | None:
    """A parking spot to which ``robot`` can carry object ``o`` (the env's place rule and
    reach), or None: the best tier first, nearest to the object within it (or at random)."""
    if not len(spots) or not (view.object_labels(o) & view.robot_labels[robot]):
        return None
    sp = spots[view.free_spot(spots, o)]
    if not len(sp):
        return None
    if random_pick:
        order = rng.permutation(len(sp))[:12]
    else:  # spots come sorted by tier
        sp = sp[:max(12, len(sp) // 4)]
        order = np.argsort(np.linalg.norm(sp - view.obj[o], axis=1))[:12]
    for j in order:
        if view.carries_to(robot, o, sp[j]):
            return sp[j].copy()
    return None


def _opening(view: _View, spots: np.ndarray, rng: np.random.Generator
             ) -> tuple[int, tuple[int, np.ndarray]] | None:
    """``(robot, (object, spot))``: the nearest robot that can carry the best opener
    (:meth:`_View.openers`) to a parking spot, or None."""
    for j in view.openers():
        robots = sorted(range(len(view.robots)),
                        key=lambda r: float(np.linalg.norm(view.robots[r] - view.obj[j])))
        for r in robots:
            spot = _spot_for(view, r, j, spots, rng)
            if spot is not None:
                return r, (j, spot)
    return None


def _claims_ok(plan: dict[int, tuple[int, np.ndarray]], ro: float
              ) -> dict[int, tuple[int, np.ndarray]]:
    """Drop moves whose place points come closer than two object radii to an earlier one."""
    out: dict[int, tuple[int, np.ndarray]] = {}
    for r in sorted(plan):
        o, p = plan[r]
        if all(np.linalg.norm(p - q) >= 2 * ro for _, q in out.values()):
            out[r] = (o, p)
    return out


def _step_aside(view: _View, plan: dict[int, tuple[int, np.ndarray]], robot: int,
                avoid: list[np.ndarray] | None = None) -> tuple[int, np.ndarray] | None:
    """A move that only takes ``robot`` out of the way: pick the reachable object farthest
    from the points the other moves use (and ``avoid``) and put it back where it lies."""
    labels = view.robot_labels[robot]
    if not labels:
        return None
    busy = {o for o, _ in plan.values()}
    points = [view.obj[o] for o in busy] + [p for _, p in plan.values()] + list(avoid or [])
    if not points:
        return None
    pts = np.asarray(points)
    cand = [j for j in range(len(view.obj)) if j not in busy]
    if not cand:
        return None
    far = np.linalg.norm(view.obj[cand][:, None] - pts[None], axis=-1).min(axis=1)
    own = np.linalg.norm(view.obj[cand] - view.robots[robot], axis=1)
    clear = 2.0 * view.scene.robot.reach + view.scene.robot.radius
    order = np.argsort(np.where(far >= clear, own, np.inf))
    for k in order[:8]:
        if far[k] < clear:
            break
        j = cand[int(k)]
        if view.object_labels(j) & labels and view.free_spot(view.obj[j], j)[0]:
            return j, view.obj[j].copy()
    return None


def _with_asides(view: _View, plan: dict[int, tuple[int, np.ndarray]]
                 ) -> dict[int, tuple[int, np.ndarray]]:
    """``plan`` plus a step-aside for every robot without a move (waiting robots wall off)."""
    out = dict(plan)
    for r in range(len(view.robots)):
        if r not in out:
            mv = _step_aside(view, out, r)
            if mv is not None:
                out[r] = mv
    return out


def _candidates(view: _View, rng: np.random.Generator, trial: int
                ) -> dict[int, tuple[int, np.ndarray]]:
    """The joint action of trial ``trial`` (0: greedy; then variants and relocations)."""
    moves, spots = view.moves_and_spots(rng)
    m = len(view.robots)
    ro = float(view.scene.robot.object_radius)
    if trial == 0:
        # A move that reopens a dead end first, then the direct moves, then clearing moves.
        plan = {}
        opening = _opening(view, spots, rng)
        if opening is not None:
            r0, (j, _) = opening
            plan[r0] = opening[1]
            moves = [mv for mv in moves if mv[0] != r0 and mv[1] != j]
        plan.update(_assign(view, moves, rng, 1e-3))
        busy = {o for o, _ in plan.values()}
        for r in range(m):
            if r in plan:
                continue
            mv = _clearing(view, busy, r, spots, rng, random_pick=False, useful_only=True)
            if mv is not None:
                plan[r] = mv
                busy.add(mv[0])
        for k, under in enumerate(view.under_robot):  # robots standing on open targets leave
            for r in under:
                if int(r) not in plan:
                    mv = _step_aside(view, plan, int(r), [view.tgt[view.open[k]]])
                    if mv is not None:
                        plan[int(r)] = mv
        view.raw = _claims_ok(plan, ro)
        view.greedy_safe = _safe_plan(view, view.raw)
        return view.greedy_safe
    # Variants: one robot alone (a direct move if it has one, else a clearing move) or a
    # random relocation, the other robots stepping aside; the robot rotates with the trial.
    r = (trial - 1) % m
    plan = {}
    if trial <= m:
        own = [mv for mv in moves if mv[0] == r]
        if own:
            _, o, t, _ = own[int(rng.integers(len(own)))]
            plan = {r: (o, view.tgt[t].copy())}
        else:
            mv = _clearing(view, set(), r, spots, rng, random_pick=False)
            plan = {r: mv} if mv is not None else {}
    else:
        r = int(rng.integers(m))
        mv = _clearing(view, set(), r, spots, rng, random_pick=True)
        plan = {r: mv} if mv is not None else {}
    if not plan or _dead_count(_predict(view, plan)) > _dead_count(view):
        return {}  # (predicted to wall something off: not worth an env step)
    if trial % 2 == 0 or m == 1:
        return plan
    return _claims_ok(_with_asides(view, plan), ro)


def _predict(view: _View, plan: dict[int, tuple[int, np.ndarray]]) -> _View:
    """The view of the state ``plan`` should lead to, without stepping the env: every moved
    object at its place point, its robot on the free cell of the place point's reach
    region nearest to where it stands (a guess at where σ stops; the others stay)."""
    scene = view.scene.copy()
    pos = scene.object_positions.copy()
    poses = scene.robot_poses.copy()
    for o, p in plan.values():
        pos[o] = p
    scene.object_positions = pos
    spec = scene.robot
    grid, _ = planning_grid(scene.occupancy, scene.cell_size, spec, pos, None, poses[:, :2])
    inner = spec.radius + spec.object_radius
    for r, (_, p) in plan.items():
        cells = np.argwhere(grid.reach_region(p, spec.reach, view.rad, inner))
        if len(cells):
            xy = np.stack([grid.cell_centers_x[cells[:, 1]], grid.cell_centers_y[cells[:, 0]]],
                          axis=1)
            poses[r, :2] = xy[int(np.argmin(np.linalg.norm(xy - poses[r, :2], axis=1)))]
    scene.robot_poses = poses
    return _View(scene, view.tol)


def _dead_count(view: _View) -> int:
    dead_o, dead_t = view.dead_ends()
    return len(dead_o) + len(dead_t)


def _safe_plan(view: _View, plan: dict[int, tuple[int, np.ndarray]]
               ) -> dict[int, tuple[int, np.ndarray]]:
    """``plan`` without the moves that, by :func:`_predict`, leave more dead ends than now:
    the whole plan if its prediction adds none, else the move with the best prediction
    plus, best first, every further move that keeps the prediction of the subset from
    adding one."""
    if len(plan) <= 1:
        return plan
    now = _dead_count(view)
    if _dead_count(_predict(view, plan)) <= now:
        return plan
    alone = {r: _predict(view, {r: mv}) for r, mv in plan.items()}
    order = sorted(alone, key=lambda k: (_dead_count(alone[k]), -alone[k].placed))
    keep = {order[0]: plan[order[0]]}
    for r in order[1:]:  # grow the subset while its prediction adds no dead end
        if _dead_count(alone[r]) > now:
            break
        trial = {**keep, r: plan[r]}
        if _dead_count(_predict(view, trial)) <= now:
            keep = trial
    return keep


def _joint_action(env: RearrangeParallelEnv, plan: dict[int, tuple[int, np.ndarray]]
                  ) -> tuple[dict[str, Any], tuple[WitnessMove, ...]]:
    from maner_env.actions import pick_place_action, wait_action

    scene, camera = env.scene, env.camera
    assert scene is not None and camera is not None
    actions: dict[str, Any] = {a: wait_action() for a in env.possible_agents}
    moves = []
    limit = float(camera.image_size)
    for r in sorted(plan):
        o, place = plan[r]
        pick_xy = np.asarray(scene.object_positions[o], dtype=np.float64)
        act = pick_place_action(np.clip(camera.world_to_pixel(pick_xy), 0, limit),
                                np.clip(camera.world_to_pixel(place), 0, limit))
        actions[env.possible_agents[r]] = act
        moves.append(WitnessMove(
            int(r), int(o), (float(pick_xy[0]), float(pick_xy[1])),
            (float(place[0]), float(place[1])),
            (float(act["pick"][0]), float(act["pick"][1])),
            (float(act["place"][0]), float(act["place"][1]))))
    return actions, tuple(moves)


# ------------------------------------------------------------------------------ search
@dataclass
class _SearchResult:
    steps: list[tuple[WitnessMove, ...]]
    solved: bool
    trials: int
    restored: bool
    distance_m: float
    completion_time_s: float
    reason: str = ""


def search_witness(env: RearrangeParallelEnv, scene: Scene, rng: np.random.Generator,
                   max_steps: int | None = None) -> _SearchResult:
    """Search a solution of ``scene`` by stepping a copy of ``env`` (see the module docstring).

    Parameters
    ----------
    env : RearrangeParallelEnv
        The env whose random streams and config the copy takes (not modified).
    scene : Scene
        The candidate start (not modified).
    rng : np.random.Generator
        The search's own choices (parking spots, tie-breaking, relocations).
    max_steps : int, optional
        Committed macro-steps allowed (default: the config's ``max_cycles``).

    Returns
    -------
    _SearchResult
        ``steps`` (committed witness steps), ``solved``, ``trials`` (env steps taken),
        ``restored`` (whether a step was ever undone), distance and time of the copy.
    """
    cfg = env.config
    tol = float(cfg.success_tol)
    limit = int(cfg.max_cycles if max_steps is None else max_steps)
    cur = _copy_env(env, scene)
    steps: list[tuple[WitnessMove, ...]] = []
    trials = 0
    restored = False
    neutral = 0
    first = _View(cur.scene, tol) if cur.scene is not None else None
    if (first is None or len(first.misplaced) > limit * scene.n_robots
            or not _statically_possible(scene)):
        # (a macro-step moves at most one object per robot)
        return _SearchResult(steps, False, trials, restored, 0.0, 0.0, "static")
    best = first.potential()
    stale = 0
    view = first
    reason = "max_steps"
    while len(steps) < limit and stale <= MAX_STALE_STEPS:
        assert cur.scene is not None
        accepted = False
        fallback: tuple[RearrangeParallelEnv, tuple[WitnessMove, ...], _View] | None = None
        for trial in range(TRIALS_PER_STEP):
            plan = _candidates(view, rng, trial)
            if not plan:
                continue
            snap = _snapshot(cur)
            actions, moves = _joint_action(cur, plan)
            _, _, _, _, infos = cur.step(actions)
            trials += 1
            done = _done(infos)
            assert cur.scene is not None
            if done:
                steps.append(moves)
                return _SearchResult(steps, True, trials, restored,
                                     float(cur._distance.sum()), float(cur._time))
            after = _View(cur.scene, tol)
            if after.potential() > view.potential():
                if after.potential() > best:
                    best, stale = after.potential(), 0
                else:
                    stale += 1
                steps.append(moves)
                accepted = True
                neutral = 0
                view = after
                break
            moved = bool(np.any(np.linalg.norm(after.obj - view.obj, axis=1) > 1e-6)) or bool(
                np.any(np.linalg.norm(after.robots - view.robots, axis=1) > 0.05))
            if moved and fallback is None and neutral < MAX_NEUTRAL_STEPS and trial >= 1:
                fallback = (cur, moves, after)
            else:
                restored = True
            cur = snap
        if accepted:
            continue
        if fallback is None and neutral < MAX_NEUTRAL_STEPS and len(view.raw) > len(
                view.greedy_safe):
            # Last resort: the greedy plan with the moves the prediction dropped (it is a
            # guess; the env decides). Kept as a neutral step if it moves anything.
            snap = _snapshot(cur)
            actions, moves = _joint_action(cur, view.raw)
            _, _, _, _, infos = cur.step(actions)
            trials += 1
            assert cur.scene is not None
            if _done(infos):
                steps.append(moves)
                return _SearchResult(steps, True, trials, restored,
                                     float(cur._distance.sum()), float(cur._time))
            after = _View(cur.scene, tol)
            if bool(np.any(np.linalg.norm(after.obj - view.obj, axis=1) > 1e-6)):
                fallback = (cur, moves, after)
            else:
                restored = True
                cur = snap
        if fallback is None:
            reason = "stuck"  # no trial improved or moved anything
            break
        cur, moves, view = fallback
        steps.append(moves)
        neutral += 1
        stale += 1
        if not cur.agents:
            break
    else:
        reason = "max_steps" if len(steps) >= limit else "stale"
    return _SearchResult(steps, False, trials, restored, float(cur._distance.sum()),
                         float(cur._time), reason)


def replay_witness(env: RearrangeParallelEnv, scene: Scene, witness: Witness
                   ) -> dict[str, Any]:
    """Step ``witness`` in a fresh copy of ``env`` started from ``scene``.

    Returns
    -------
    dict
        The copy's episode metrics after the last step (``placed``, ``n_targets``,
        ``success``, ``distance_m``, ``completion_time_s``, ...).
    """
    cur = _copy_env(env, scene)
    for k in range(len(witness)):
        if not cur.agents:
            break
        cur.step(witness.actions(k, cur.possible_agents))
    return cur.episode_metrics()


def certify_scene(env: RearrangeParallelEnv, draw: Any, rng: np.random.Generator,
                  verify: bool = False) -> Scene:
    """Draw scenes with ``draw()`` until one is certified; return it with its witness.

    Parameters
    ----------
    env : RearrangeParallelEnv
        The env being reset (its config and random streams; not modified).
    draw : callable
        ``draw() -> Scene``: the next candidate (the env's generator on its scene stream).
    rng : np.random.Generator
        The search's generator (drawn from the env's scene stream, so the certified scene is
        a deterministic function of the reset seed).
    verify : bool
        Replay the witness once more in a fresh copy (:func:`replay_witness`) before
        accepting it. Off by default: the committed search trajectory already is a run of
        the env from the candidate scene (an undone step restores a deep copy of the env,
        random streams included), so the replay reproduces it bit for bit; the tests check
        that on many seeds.

    Returns
    -------
    Scene
        The first candidate whose witness replays to ``placed == n_targets``, with
        :attr:`Scene.witness` set.

    Raises
    ------
    CertificationError
        No candidate certified in :data:`MAX_CERTIFY_ATTEMPTS` draws.
    """
    key = _cache_key(env, rng)
    hit = _cache_get(key, env, draw, rng)
    if hit is not None:
        return hit
    with _cache_lock(key):
        hit = _cache_get(key, env, draw, rng)  # another process may have just written it
        if hit is not None:
            return hit
        out = _certify(env, draw, rng, verify, key)
    return out


def _certify(env: RearrangeParallelEnv, draw: Any, rng: np.random.Generator, verify: bool,
             key: str) -> Scene:
    total_trials = 0
    for attempt in range(1, MAX_CERTIFY_ATTEMPTS + 1):
        draw_state = copy.deepcopy(rng.bit_generator.state)
        scene = draw()
        res = search_witness(env, scene, rng)
        total_trials += res.trials
        if not res.solved:
            continue
        witness = Witness(tuple(res.steps), int(env.config.image_size), scene.n_robots,
                          res.distance_m, res.completion_time_s, attempt, total_trials)
        if verify and res.restored:
            metrics = replay_witness(env, scene, witness)
            if not metrics["success"]:
                continue
            witness = replace(witness, distance_m=float(metrics["distance_m"]),
                              completion_time_s=float(metrics["completion_time_s"]))
        out = scene.copy()
        out.witness = witness
        _cache_put(key, out, draw_state, rng.bit_generator.state)
        return out
    cfg = env.config
    raise CertificationError(
        f"certified=True: no scene certified (solved within max_cycles={cfg.max_cycles} "
        f"macro-steps) in {MAX_CERTIFY_ATTEMPTS} draws for "
        f"n_agents={cfg.n_agents}, n_objects={cfg.n_objects}, n_obstacles={cfg.n_obstacles}, "
        f"arena_size={cfg.arena_size}; use certified=False, a larger max_cycles or fewer "
        "objects/obstacles"
    )
