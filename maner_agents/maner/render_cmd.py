"""``maner render``: write an episode video with MANER's heatmap overlays beside the scene.

Each frame is ``Z_t | Z_T | panel``: the env's side-by-side view (sampled from the physics every
``--interval`` simulated seconds, :attr:`RearrangeParallelEnv.frame_callback`) and, for
policies that keep a :attr:`last_decision` (MANER and its variants), the 2 x 2 heatmap panel of
the decision being executed (:func:`maner_agents.maner.visualize.decision_panel`); other
policies get a blank panel. Videos are written by :func:`maner_env.video.write_video`
(``.gif``, or ``.mp4`` with imageio-ffmpeg).

Example::

    maner render --policy maner --seed 3 --out episode.gif --env n_agents=2 --env n_objects=8
    maner render --policy maner-oracle --out oracle.mp4 --max-steps 10
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["configure", "parse_env_options", "render_episode"]


def _env_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_env_options(items: list[str] | None) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> env keywords (values parsed as JSON when possible).

    Raises
    ------
    ValueError
        If an item has no ``=`` or an empty key.
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--env expects KEY=VALUE, got {item!r}")
        v = _env_value(value.strip())
        out[key.strip()] = tuple(v) if isinstance(v, list) else v
    return out


def render_episode(policy: Any, env: Any, seed: int, max_steps: int | None = None,
                   interval: float = 1.0, panel: bool = True) -> list[np.ndarray]:
    """Run one episode and return its frames (``Z_t | Z_T [| heatmap panel]``).

    Parameters
    ----------
    policy : Policy
        A policy (privileged ones receive ``env.unwrapped.scene``).
    env : RearrangeParallelEnv
        The env (``frame_callback`` is set for the episode and removed after).
    seed : int
        Reset seed (also the policy's).
    max_steps : int, optional
        Stop after this many macro-steps (default: until the episode ends).
    interval : float
        Simulated seconds between frames during execution (> 0).
    panel : bool
        Add the heatmap panel column.

    Returns
    -------
    list of np.ndarray
        Equal-shape uint8 frames.
    """
    from maner_agents.policy import is_privileged

    from .visualize import decision_panel

    if not (interval > 0):
        raise ValueError(f"interval must be > 0 seconds, got {interval!r}")
    base = env.unwrapped
    frames: list[np.ndarray] = []
    state: dict[str, Any] = {"panel": None}

    def compose(frame: np.ndarray) -> np.ndarray:
        if not panel:
            return np.ascontiguousarray(frame)
        side = frame.shape[0]
        tile = state["panel"]
        if tile is None:
            tile = np.full((side, side, 3), 32, dtype=np.uint8)
        gap = np.full((side, 4, 3), 255, dtype=np.uint8)
        return np.ascontiguousarray(np.concatenate([frame, gap, tile], axis=1))

    def on_frame(frame: np.ndarray, t: float) -> None:
        frames.append(compose(frame))

    obs, infos = env.reset(seed=int(seed))
    policy.reset(infos, seed=int(seed))
    privileged = is_privileged(policy)
    base.frame_interval = float(interval)
    base.frame_callback = on_frame
    try:
        frames.append(compose(base.renderer.side_by_side(base.scene)))
        steps = 0
        while env.agents and (max_steps is None or steps < max_steps):
            if privileged:
                policy.set_scene(base.scene.copy())
            actions = policy.act(obs)
            decision = getattr(policy, "last_decision", None)
            if panel and decision is not None:
                first = obs[next(iter(obs))]["current"]
                state["panel"] = decision_panel(decision, np.asarray(first))
            obs, _r, _te, _tr, _info = env.step(actions)
            steps += 1
        frames.append(compose(base.renderer.side_by_side(base.scene)))
    finally:
        base.frame_callback = None
    return frames


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``maner render`` arguments (see the module docstring)."""
    parser.add_argument("--policy", default="maner",
                        help="policy token: a registered name or module.path:factory "
                             "(default: maner)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--out", default="episode.gif",
                        help="output video, .gif or .mp4 (default episode.gif)")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="env keyword (repeatable), e.g. --env n_agents=2")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="stop after this many macro-steps")
    parser.add_argument("--interval", type=float, default=1.0,
                        help="simulated seconds between frames (default 1.0)")
    parser.add_argument("--fps", type=float, default=8.0, help="video frames per second")
    parser.add_argument("--no-panel", action="store_true", help="omit the heatmap panel")
    parser.set_defaults(run=_run, _parser=parser)


def _run(args: argparse.Namespace) -> int:
    import maner_env
    from maner_agents.registry import resolve
    from maner_env.video import VIDEO_SUFFIXES, write_video

    parser: argparse.ArgumentParser = args._parser
    out = Path(args.out)
    if out.suffix.lower() not in VIDEO_SUFFIXES:
        parser.error(f"--out must end in one of {', '.join(VIDEO_SUFFIXES)}, got {args.out!r}")
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1, got {args.max_steps}")
    if not (args.interval > 0) or not (args.fps > 0):
        parser.error("--interval and --fps must be > 0")
    try:
        env_kwargs = parse_env_options(args.env)
        env = maner_env.parallel_env(**env_kwargs)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        policy = resolve(args.policy).make()
    except ValueError as exc:  # PolicyError and CheckpointError are ValueErrors
        parser.error(str(exc))
    frames = render_episode(policy, env, args.seed, args.max_steps, args.interval,
                            panel=not args.no_panel)
    path = write_video(frames, out, fps=args.fps)
    print(f"wrote {len(frames)} frames to {path}")
    return 0
