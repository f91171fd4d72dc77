"""``maner render``: write an episode video with MANER's heatmap overlays beside the scene.

Each frame is ``Z_t | Z_T | panel``, labelled "current", "target" and "decision": the env's
side-by-side view (sampled from the physics every ``--interval`` simulated seconds,
:attr:`RearrangeParallelEnv.frame_callback`) and, for policies that keep a
:attr:`last_decision` (MANER and its variants), the 2 x 2 heatmap panel of the decision being
executed (:func:`maner_agents.maner.visualize.decision_panel`); other policies get a blank
panel. Consecutive identical frames are dropped; videos are written by
:func:`maner_env.video.write_video` (``.gif``, or ``.mp4`` with imageio-ffmpeg). The command
prints the episode's outcome (placed / targets, success, DT, CT) and the number of frames in
the written file.

``--agents``, ``--objects`` and ``--env KEY=VALUE ...`` take the same forms as in
``maner bench`` (several pairs after one ``--env``, or ``--env`` repeated).

Example::

    maner render --policy maner --seed 3 --out episode.gif --agents 2 --objects 8
    maner render --policy maner-oracle --out oracle.mp4 --max-steps 10 --env task=sort arena_size=6
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RenderedEpisode", "configure", "parse_env_options", "render_episode",
           "run_rendered_episode", "video_frame_count"]


def parse_env_options(items: list[str] | None) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> env keywords, parsed as ``maner bench --env`` parses them
    (:func:`maner_agents.bench.suites.parse_env_overrides`); lists become tuples.

    Raises
    ------
    ValueError
        If an item has no ``=`` or its key is not an identifier.
    """
    from maner_agents.bench.suites import parse_env_overrides

    return {k: tuple(v) if isinstance(v, list) else v
            for k, v in parse_env_overrides(items or []).items()}


@dataclass(frozen=True)
class RenderedEpisode:
    """Frames and outcome of :func:`run_rendered_episode`.

    Attributes
    ----------
    frames : list of np.ndarray
        Equal-shape uint8 frames, consecutive duplicates dropped.
    outcome : dict
        The env's episode metrics at the end (``placed``, ``n_targets``, ``success``,
        ``distance_m``, ``completion_time_s``, ...) and ``steps``, the macro-steps run.
    """

    frames: list[np.ndarray]
    outcome: dict[str, Any]

    def summary(self) -> str:
        """``"placed 7/8, unsolved, DT 41.2 m, CT 130.0 s, 12 steps"``."""
        o = self.outcome
        ok = "success" if o.get("success") else "unsolved"
        return (f"placed {o.get('placed')}/{o.get('n_targets')}, {ok}, "
                f"DT {float(o.get('distance_m', float('nan'))):.1f} m, "
                f"CT {float(o.get('completion_time_s', float('nan'))):.1f} s, "
                f"{o.get('steps')} steps")


def video_frame_count(path: str | Path) -> int:
    """Frames stored in a written ``.gif`` (Pillow) or ``.mp4`` (imageio) file."""
    path = Path(path)
    if path.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(path) as im:
            return int(getattr(im, "n_frames", 1))
    import imageio.v2 as imageio

    reader = imageio.get_reader(path)
    try:
        return int(reader.count_frames())
    finally:
        reader.close()


def render_episode(policy: Any, env: Any, seed: int, max_steps: int | None = None,
                   interval: float = 1.0, panel: bool = True) -> list[np.ndarray]:
    """Run one episode and return its frames (``Z_t | Z_T [| heatmap panel]``); the frames of
    :func:`run_rendered_episode`."""
    return run_rendered_episode(policy, env, seed, max_steps, interval, panel).frames


def run_rendered_episode(policy: Any, env: Any, seed: int, max_steps: int | None = None,
                         interval: float = 1.0, panel: bool = True, labels: bool = True,
                         height: int | None = None) -> RenderedEpisode:
    """Run one episode; return its frames (``Z_t | Z_T [| heatmap panel]``) and outcome.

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
        Add the heatmap panel column (a MANER policy's ``config.full_heatmaps`` is switched on
        for it: the panel shows every heatmap; the decisions stay the same).
    labels : bool
        Write "current", "target" (and "decision") on the panels.
    height : int, optional
        Scale frames to this height in pixels (default: the env's image size).

    Returns
    -------
    RenderedEpisode
    """
    import cv2

    from maner_agents.policy import is_privileged

    from .visualize import decision_panel, label_panels

    if not (interval > 0):
        raise ValueError(f"interval must be > 0 seconds, got {interval!r}")
    if height is not None and (int(height) != height or height < 16):
        raise ValueError(f"height must be an int >= 16 pixels, got {height!r}")
    if panel:
        from .policy_config import use_full_heatmaps

        use_full_heatmaps(policy)
    base = env.unwrapped
    frames: list[np.ndarray] = []
    state: dict[str, Any] = {"panel": None}

    def compose(frame: np.ndarray) -> np.ndarray:
        side = frame.shape[0]
        names = ["current", "target"]
        if panel:
            tile = state["panel"]
            if tile is None:
                tile = np.full((side, side, 3), 32, dtype=np.uint8)
            gap = np.full((side, 4, 3), 255, dtype=np.uint8)
            frame = np.concatenate([frame, gap, tile], axis=1)
            names.append("decision")
        if height is not None and height != side:
            width = max(1, int(round(frame.shape[1] * height / side)))
            frame = cv2.resize(frame, (width, int(height)), interpolation=cv2.INTER_AREA)
        if labels:
            frame = label_panels(frame, names)
        return np.ascontiguousarray(frame)

    def on_frame(frame: np.ndarray, t: float) -> None:
        out = compose(frame)
        if not frames or not np.array_equal(out, frames[-1]):
            frames.append(out)

    obs, infos = env.reset(seed=int(seed))
    policy.reset(infos, seed=int(seed))
    privileged = is_privileged(policy)
    base.frame_interval = float(interval)
    base.frame_callback = on_frame
    steps = 0
    try:
        on_frame(base.renderer.side_by_side(base.scene), 0.0)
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
        on_frame(base.renderer.side_by_side(base.scene), 0.0)
    finally:
        base.frame_callback = None
    outcome = dict(base.episode_metrics())
    outcome["steps"] = steps
    return RenderedEpisode(frames, outcome)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``maner render`` arguments (see the module docstring)."""
    parser.add_argument("--policy", default="maner",
                        help="policy token: a registered name or module.path:factory "
                             "(default: maner)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--out", default="episode.gif",
                        help="output video, .gif or .mp4 (default episode.gif)")
    parser.add_argument("--agents", type=int, default=None, metavar="N",
                        help="number of robots (same as --env n_agents=N)")
    parser.add_argument("--objects", type=int, default=None, metavar="N",
                        help="number of objects (same as --env n_objects=N)")
    parser.add_argument("--env", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                        help="env config keywords, as in maner bench: several after one --env "
                             "or --env repeated, e.g. --env task=sort arena_size=6.0")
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
    except ValueError as exc:
        parser.error(str(exc))
    for flag, key in (("--agents", "n_agents"), ("--objects", "n_objects")):
        value = getattr(args, flag[2:])
        if value is None:
            continue
        if key in env_kwargs and env_kwargs[key] != value:
            parser.error(f"{flag} {value} and --env {key}={env_kwargs[key]} disagree; give one")
        env_kwargs[key] = value
    try:
        env = maner_env.parallel_env(**env_kwargs)
    except (ValueError, TypeError) as exc:
        parser.error(f"invalid env configuration {env_kwargs}: {exc}")
    try:
        policy = resolve(args.policy).make()
    except ValueError as exc:  # PolicyError and CheckpointError are ValueErrors
        parser.error(str(exc))
    episode = run_rendered_episode(policy, env, args.seed, args.max_steps, args.interval,
                                   panel=not args.no_panel)
    path = write_video(episode.frames, out, fps=args.fps)
    print(f"{args.policy}, seed {args.seed}: {episode.summary()}")
    print(f"wrote {video_frame_count(path)} frames to {path}")
    return 0
