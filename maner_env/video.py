"""Videos of executed episodes: frames sampled from the physics, written as GIF or MP4.

:class:`EpisodeRecorder` attaches to a :class:`~maner_env.parallel.RearrangeParallelEnv` (or
any wrapper of it) and collects side-by-side frames ``Z_t | Z_T`` while the robots move: every
``interval`` seconds of *simulated* time during each macro-step (carried objects are hidden
from the floor while they ride on their robot), plus one frame after every step in which no
robot moved. :func:`write_video` writes frames with imageio (``.gif`` natively, ``.mp4`` through
the ``imageio-ffmpeg`` extra).

Example
-------
>>> import maner_env
>>> from maner_env.video import EpisodeRecorder
>>> env = maner_env.parallel_env(image_size=160, n_objects=4)
>>> recorder = EpisodeRecorder(env, interval=0.5)
>>> obs, infos = env.reset(seed=0)
>>> recorder.capture()                    # the initial frame
>>> # ... env.step(actions) as usual ...
>>> recorder.save("episode.gif", fps=8)   # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

VIDEO_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
"""File types :func:`write_video` can write."""


class EpisodeRecorder:
    """Collects frames of an env's executed trajectories (see the module docstring).

    Parameters
    ----------
    env : RearrangeParallelEnv or a wrapper of it
        The env to record (``env.unwrapped`` must be the parallel env).
    interval : float
        Simulated seconds between frames during a macro-step (> 0).
    max_frames : int
        Stop collecting after this many frames (memory guard; > 0).
    """

    def __init__(self, env: Any, interval: float = 0.5, max_frames: int = 10_000) -> None:
        if not (isinstance(interval, (int, float)) and np.isfinite(interval) and interval > 0):
            raise ValueError(f"interval must be a finite float > 0 seconds, got {interval!r}")
        if isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 1:
            raise ValueError(f"max_frames must be an int >= 1, got {max_frames!r}")
        base = getattr(env, "unwrapped", env)
        if not hasattr(base, "frame_callback"):
            raise ValueError(f"env must be (a wrapper of) RearrangeParallelEnv, got "
                             f"{type(base).__name__}")
        self.env = base
        self.max_frames = max_frames
        self.frames: list[np.ndarray] = []
        """Collected ``(S, 2S + 4, 3)`` uint8 frames."""
        self.times: list[float] = []
        """Simulated episode time (s) of each frame."""
        base.frame_interval = float(interval)
        base.frame_callback = self._add

    def _add(self, frame: np.ndarray, t: float) -> None:
        if len(self.frames) >= self.max_frames:
            return
        if self.times and t == self.times[-1] and np.array_equal(frame, self.frames[-1]):
            return  # the end of one step and the start of the next show the same scene
        self.frames.append(np.ascontiguousarray(frame))
        self.times.append(float(t))

    def capture(self) -> None:
        """Add a frame of the env's current scene now (e.g. right after ``reset``)."""
        base = self.env
        if base.scene is None or base.renderer is None:
            raise RuntimeError("call env.reset() before capture()")
        self._add(base.renderer.side_by_side(base.scene), float(base._time))

    def clear(self) -> None:
        """Drop the collected frames."""
        self.frames.clear()
        self.times.clear()

    def detach(self) -> None:
        """Stop recording (removes the env's frame callback)."""
        if self.env.frame_callback == self._add:
            self.env.frame_callback = None

    def save(self, path: str | Path, fps: float = 8.0) -> Path:
        """Write the collected frames to ``path`` (see :func:`write_video`)."""
        return write_video(self.frames, path, fps=fps)


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 8.0) -> Path:
    """Write RGB frames as an animated GIF (``.gif``) or an H.264 MP4 (``.mp4``).

    Parameters
    ----------
    frames : sequence of np.ndarray
        Equal-shape ``(H, W, 3)`` uint8 frames (at least one).
    path : str or Path
        Output file; the suffix picks the format (:data:`VIDEO_SUFFIXES`). Parent folders are
        created.
    fps : float
        Frames per second (> 0).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        On an unknown suffix, no frames, frames of different shapes/dtypes, or a bad ``fps``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"path must end in one of {VIDEO_SUFFIXES}, got {str(path)!r}")
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    if len(frames) == 0:
        raise ValueError("frames must hold at least one frame")
    first = np.asarray(frames[0])
    if first.dtype != np.uint8 or first.ndim != 3 or first.shape[2] != 3:
        raise ValueError(f"frames must be (H, W, 3) uint8, got {first.dtype} {first.shape}")
    for k, f in enumerate(frames):
        if np.shape(f) != first.shape or np.asarray(f).dtype != np.uint8:
            raise ValueError(f"frame {k} has shape {np.shape(f)}, expected {first.shape} uint8")
    import imageio.v2 as imageio  # lazy: only needed when writing

    path.parent.mkdir(parents=True, exist_ok=True)
    stack = [np.asarray(f) for f in frames]
    if suffix == ".gif":
        imageio.mimsave(path, stack, format="GIF", duration=1000.0 / fps, loop=0)
    else:
        h, w = first.shape[:2]
        if h % 2 or w % 2:  # yuv420p needs even sides
            stack = [np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") for f in stack]
        writer = imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    pixelformat="yuv420p", macro_block_size=1)
        try:
            for f in stack:
                writer.append_data(f)
        finally:
            writer.close()
    return path
