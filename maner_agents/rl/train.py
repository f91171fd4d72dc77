"""Training helpers shared by the SB3 examples and ``benchmarks/rl.py``.

* :func:`make_central_vec_env`: ``make_vec_env`` over ``gymnasium.make(CENTRAL_ID, ...)``
  (``DummyVecEnv`` or ``SubprocVecEnv``), each env wrapped in SB3's ``Monitor``;
  :func:`make_decision_vec_env` the same over the decision-level view (``DECISION_ID``,
  :mod:`maner_agents.rl.decision_env`);
* :func:`build_model`: ``PPO`` / ``MaskablePPO`` from scratch or MANER-initialised MaskablePPO;
* :class:`TqdmCallback` (a progress bar without ``rich``, which SB3's own bar needs) and
  :class:`EpisodeLogCallback` (per-episode return / success / placed, for learning curves);
* :func:`configure_logger`: SB3's logger to ``stdout`` + ``csv`` (+ ``tensorboard`` when the
  ``tensorboard`` package is installed).
"""

from __future__ import annotations

import importlib.util
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger, configure
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

__all__ = [
    "ALGOS",
    "CENTRAL_ID",
    "DECISION_ID",
    "EpisodeLogCallback",
    "TqdmCallback",
    "build_model",
    "configure_logger",
    "make_central_env",
    "make_central_vec_env",
    "make_decision_env",
    "make_decision_vec_env",
]

#: Registered id of the centralized env.
CENTRAL_ID = "maner_env/RearrangeCentral-v0"
#: Registered id of the decision-level view (registered on ``import maner_agents``).
DECISION_ID = "maner_agents/RearrangeManer-v0"
#: Algorithms :func:`build_model` builds.
ALGOS: tuple[str, ...] = ("ppo", "maskable_ppo", "maner_ppo")


def make_central_vec_env(n_envs: int = 1, seed: int = 0, subproc: bool = False,
                         **env_kwargs: Any) -> VecEnv:
    """Vectorised central env through ``gymnasium.make`` (``env_kwargs`` = env keywords).

    Raises
    ------
    ValueError
        If ``n_envs < 1``.
    """
    return _vec_env(make_central_env, n_envs, seed, subproc, env_kwargs)


def _vec_env(make_one: Any, n_envs: int, seed: int, subproc: bool,
             env_kwargs: dict[str, Any]) -> VecEnv:
    """``n_envs`` copies of ``make_one(**env_kwargs)`` in a (Subproc|Dummy)VecEnv."""
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
    vec_cls = SubprocVecEnv if subproc else DummyVecEnv
    return make_vec_env(partial(make_one, **env_kwargs), n_envs=n_envs, seed=seed,
                        vec_env_cls=vec_cls)


def make_central_env(**env_kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make(CENTRAL_ID, **env_kwargs)``, importing :mod:`maner_env` first (so that
    it also works in fresh ``SubprocVecEnv`` worker processes)."""
    import maner_env  # noqa: F401  (registers CENTRAL_ID)

    return gymnasium.make(CENTRAL_ID, **env_kwargs)


def make_decision_env(**env_kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make(DECISION_ID, **env_kwargs)``, importing :mod:`maner_agents` first (so
    that it also works in fresh ``SubprocVecEnv`` worker processes)."""
    import maner_agents  # noqa: F401  (registers DECISION_ID)

    return gymnasium.make(DECISION_ID, **env_kwargs)


def make_decision_vec_env(n_envs: int = 1, seed: int = 0, subproc: bool = False,
                          **env_kwargs: Any) -> VecEnv:
    """Vectorised decision-level view (``env_kwargs``: the view's and the env's keywords).

    Raises
    ------
    ValueError
        If ``n_envs < 1``.
    """
    return _vec_env(make_decision_env, n_envs, seed, subproc, env_kwargs)


def configure_logger(log_dir: str | Path, stdout: bool = True) -> Logger:
    """SB3 logger writing ``progress.csv`` (and tensorboard events if available) to ``log_dir``."""
    formats = (["stdout"] if stdout else []) + ["csv"]
    if importlib.util.find_spec("tensorboard") is not None:
        formats.append("tensorboard")
    return configure(str(log_dir), formats)


def build_model(algo: str, env: VecEnv, seed: int = 0, n_steps: int = 128, batch_size: int = 64,
                n_epochs: int = 4, learning_rate: float = 3e-4, weights: str | None = None,
                random_init: bool = False, verbose: int = 0, **ppo_kwargs: Any) -> Any:
    """Build ``PPO`` (``"ppo"``), ``MaskablePPO`` (``"maskable_ppo"``) or MANER-initialised
    MaskablePPO (``"maner_ppo"``; pretrained weights from ``weights`` unless ``random_init``).

    Raises
    ------
    ValueError
        Unknown ``algo``.
    CheckpointNotFoundError
        ``"maner_ppo"`` without ``random_init`` when the pretrained weights are missing.
    """
    common = dict(n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs,
                  learning_rate=learning_rate, seed=seed, verbose=verbose, device="cpu",
                  **ppo_kwargs)
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO("MultiInputPolicy", env, **common)
    if algo == "maskable_ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO("MultiInputPolicy", env, **common)
    if algo == "maner_ppo":
        from sb3_contrib import MaskablePPO

        from .maner_sb3 import ManerActorCriticPolicy, maner_policy_kwargs

        pk = maner_policy_kwargs(weights=weights, random_init=random_init, init_seed=seed)
        return MaskablePPO(ManerActorCriticPolicy, env, policy_kwargs=pk, **common)
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


class TqdmCallback(BaseCallback):
    """A tqdm progress bar over ``total_timesteps`` (SB3's own needs ``rich``)."""

    def __init__(self, total: int, desc: str = "train") -> None:
        super().__init__()
        self.total = int(total)
        self.desc = desc
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, desc=self.desc, unit="step")

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class EpisodeLogCallback(BaseCallback):
    """Record each finished episode: ``timesteps``, ``return``, ``length``, ``success``,
    ``placed``, ``distance_m``, ``completion_time_s`` (from the env's episode-end info and SB3's
    ``Monitor``; the last two are NaN where the info lacks them)."""

    def __init__(self) -> None:
        super().__init__()
        self.episodes: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if not done or "episode" not in info:
                continue
            self.episodes.append({"timesteps": float(self.num_timesteps),
                                  "return": float(info["episode"]["r"]),
                                  "length": float(info["episode"]["l"]),
                                  "success": float(bool(info.get("success", False))),
                                  "placed": float(info.get("placed", 0)),
                                  "distance_m": float(info.get("distance_m", float("nan"))),
                                  "completion_time_s": float(
                                      info.get("completion_time_s", float("nan")))})
            self.logger.record_mean("rollout/success_rate_ep", self.episodes[-1]["success"])
        return True
