"""Benchmark adapter for models trained on the decision view (``maner bench --policies sb3:``).

:class:`DecisionSB3Policy` drives the PettingZoo env with a ``PPO`` / ``MaskablePPO`` model of
``maner_agents/RearrangeManer-v0`` (:mod:`maner_agents.rl.decision_env`). Each ``act``:

1. MANER's Algorithm 1 runs on the observations and proposes its candidates
   (:class:`~maner_agents.maner.candidates.CandidateGenerator`, rebuilt from the model's stored
   ``view_config``: objects per robot, MANER weights and options);
2. the view's observation is built from them exactly as the env builds it
   (:func:`~maner_agents.rl.decision_env.decision_observation`), with the view's masks for
   MaskablePPO models (:func:`~maner_agents.rl.decision_env.decision_masks`);
3. the model's (deterministic by default) choice per robot becomes that candidate's pixel
   action (or a wait).

Nothing privileged is used: the candidates come from perception of the observations. The
inference time the harness measures includes Algorithm 1, the alternatives and the model.

:class:`maner_agents.rl.sb3_policy.SB3Policy` (behind ``sb3:PATH.zip``) hands decision-view
models to this class, so the same token benchmarks both kinds of model. SB3 zips hold pickled
objects: benchmark only models from trusted sources.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.policy import BasePolicy

from .model_zip import read_model_meta

__all__ = ["DecisionSB3Policy", "is_decision_model", "load_decision_model"]

_MODULE = "maner_agents.rl.decision_policy"


def _policy_class_text(path: str | Path) -> str:
    """The zip's JSON description of the policy class (plain JSON, nothing unpickled)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data").decode("utf-8"))
    except (OSError, zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError):
        return ""
    return json.dumps(data.get("policy_class") or {})


def is_decision_model(path: str | Path) -> bool:
    """Whether ``path`` is an SB3 zip whose policy is a decision-view policy (False for
    anything unreadable)."""
    try:
        return read_model_meta(path)["policy_module"] == _MODULE
    except ValueError:
        return False


def load_decision_model(path: str | Path, device: str = "cpu") -> tuple[Any, bool]:
    """Load a decision-view model; returns ``(model, maskable)`` (MaskablePPO for
    :class:`~maner_agents.rl.decision_policy.MaskableDecisionPolicy`, PPO otherwise)."""
    if "MaskableDecisionPolicy" in _policy_class_text(path):
        from sb3_contrib import MaskablePPO

        return MaskablePPO.load(path, device=device), True
    from stable_baselines3 import PPO

    return PPO.load(path, device=device), False


class DecisionSB3Policy(BasePolicy):
    """Drive the PettingZoo env with a decision-view model (module docstring).

    Parameters
    ----------
    path : str
        The model ``.zip`` (trusted source only: SB3 unpickles its contents).
    algo : str
        Accepted for symmetry with :class:`~maner_agents.rl.sb3_policy.SB3Policy`; the class is
        read from the zip (``"auto"``, ``"ppo"`` or ``"maskable_ppo"`` are all accepted).
    deterministic : bool
        Argmax choices (default, reproducible) or sampled ones.
    use_masks : bool
        Pass the view's masks to MaskablePPO models.
    device : str
        Torch device of the model.
    weights : str, optional
        MANER checkpoint folder (default: the one stored with the model, else the shipped one).

    Raises
    ------
    ValueError
        A zip whose spaces are not the decision view's, or whose stored view does not give its
        number of candidates.
    """

    name = "sb3"

    def __init__(self, path: str, algo: str = "auto", deterministic: bool = True,
                 use_masks: bool = True, device: str = "cpu", weights: str | None = None) -> None:
        from maner_agents.maner.candidates import FEATURES, CandidateGenerator
        from maner_agents.maner.policy import ManerPolicy

        from .decision_policy import _view_shape

        super().__init__()
        if algo not in ("auto", "ppo", "maskable_ppo"):
            raise ValueError(f"algo must be one of ('auto', 'ppo', 'maskable_ppo'), got {algo!r}")
        self.path = str(path)
        meta = read_model_meta(path)
        view = dict((meta.get("policy_kwargs") or {}).get("view_config") or {})
        self.model, self.maskable = load_decision_model(path, device)
        self.n_robots, self.n_candidates = _view_shape(self.model.observation_space,
                                                       self.model.action_space)
        shape = self.model.observation_space["current"].shape
        self.obs_size = int(shape[0] if shape[-1] == 3 else shape[1])
        self.feature_shape = (self.n_robots, self.n_candidates, len(FEATURES))
        maner_kw = dict(view.get("maner") or {})
        folder = weights if weights is not None else view.get("weights")
        policy = ManerPolicy.from_pretrained(folder, **maner_kw)
        k = int(policy.config.effective_k)
        per_robot = int(view.get("objects_per_robot", max(1, (self.n_candidates - 1) // k)))
        self.generator = CandidateGenerator(policy, per_robot)
        if self.generator.n_candidates != self.n_candidates:
            raise ValueError(f"{path}: the model has {self.n_candidates} candidate slots per "
                             f"robot, the stored view gives {self.generator.n_candidates} "
                             f"(objects_per_robot={per_robot}, k={k})")
        self.deterministic = bool(deterministic)
        self.use_masks = bool(use_masks)
        self._agents: list[str] = []
        self._target_small: np.ndarray | None = None

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start an episode: MANER is reset (and seeded) as ``maner`` would be."""
        super().reset(infos, seed)
        self._agents = sorted(infos, key=lambda a: int(infos[a].get("agent_index", 0)))
        if len(self._agents) != self.n_robots:
            raise ValueError(f"model {self.path} controls {self.n_robots} robots, the env has "
                             f"{len(self._agents)}")
        self.generator.reset(infos, seed=seed)
        self._target_small = None

    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """Candidates, the model's choice among them, and its pixel actions."""
        from .decision_env import decision_masks, decision_observation, resize_image

        if not self._agents:
            raise RuntimeError("call reset(infos) before act()")
        if self._target_small is None:
            first = observations[self._agents[0]]
            self._target_small = resize_image(np.asarray(first["target"]), self.obs_size)
        cset = self.generator.propose(observations)
        obs = decision_observation(observations, self._agents, cset, self.feature_shape,
                                   self.obs_size, self._target_small)
        kwargs: dict[str, Any] = {}
        if self.maskable and self.use_masks:
            kwargs["action_masks"] = decision_masks(cset, self.n_robots, self.n_candidates)
        action, _ = self.model.predict(obs, deterministic=self.deterministic, **kwargs)
        choice = np.asarray(action, dtype=np.int64).reshape(-1)
        self.generator.commit(choice)
        return cset.actions(choice)
