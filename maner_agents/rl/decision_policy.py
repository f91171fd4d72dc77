"""SB3 policies for the decision-level view that start at MANER (``PPO`` and ``MaskablePPO``).

:class:`DecisionPolicy` (``stable_baselines3.PPO``) and :class:`MaskableDecisionPolicy`
(``sb3_contrib.MaskablePPO``) score every candidate of ``maner_agents/RearrangeManer-v0``
(:mod:`maner_agents.rl.decision_env`) with one small network shared by all candidates and
robots:

* logit of candidate ``c`` of robot ``r`` = ``scorer(features[r, c]) + maner_logit *
  features[r, c, "maner"]``; the wait slot's logit is a learned ``wait_logit``; empty slots get
  ``-1e8`` (so plain PPO, which has no masks, never samples them either);
* the ``scorer`` is an MLP over the candidate's features (MANER's own network scores Q_pick and
  Q_place, the driving distances and σ's ranking cost, fills-a-target, ...); its last layer
  starts at **zero**, so at initialisation every alternative scores 0 and **candidate 0
  (Algorithm 1's choice) leads by** ``maner_logit`` (default 5; the wait slot starts at
  ``wait_logit`` = -2): the deterministic policy is exactly MANER, and a sampled action keeps
  Algorithm 1's choice for a robot with probability ``e^5 / (e^5 + n + e^-2)`` for ``n``
  other candidates (0.96 for 6);
* the critic is separate: a small CNN over the current/target images plus the flattened
  features and poses, then an MLP (``value_hidden``).

Both classes keep SB3's own machinery (the features extractor, ``mlp_extractor`` with
``latent_dim_pi = M (C + 1)`` holding the logits, an identity ``action_net``, SB3's
MultiCategorical distributions and masking), so ``save``/``load``, ``predict`` and the algorithms
work unchanged. The view's keywords (``view_config``) ride along in ``policy_kwargs`` as plain
JSON, so ``maner bench --policies sb3:PATH.zip`` rebuilds the same candidates
(:mod:`maner_agents.rl.sb3_policy`).

Use :func:`build_decision_model` to make a model on a (vectorised) decision env.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from maner_agents.maner.candidates import FEATURES

__all__ = ["DecisionExtractor", "DecisionHeads", "DecisionPolicy", "MaskableDecisionPolicy",
           "build_decision_model", "decision_policy_kwargs"]

_NEG = -1e8
_VALID = FEATURES.index("valid")
_MANER = FEATURES.index("maner")


def _view_shape(observation_space: spaces.Dict, action_space: spaces.Space) -> tuple[int, int]:
    """``(M, C)`` of a decision view's spaces (``ValueError`` otherwise)."""
    if not isinstance(action_space, spaces.MultiDiscrete) or len(
            set(action_space.nvec.tolist())) != 1:
        raise ValueError("action_space must be the decision view's MultiDiscrete([C + 1] * M)")
    needed = {"features", "current", "target", "poses"}
    if not isinstance(observation_space, spaces.Dict) or not needed <= set(observation_space):
        raise ValueError(f"observation_space must be a Dict with keys {sorted(needed)} "
                         f"(maner_agents/RearrangeManer-v0)")
    m = len(action_space.nvec)
    c = int(action_space.nvec[0]) - 1
    if observation_space["features"].shape != (m * c * len(FEATURES),):
        raise ValueError(f"features must be flat (M C F,) = ({m * c * len(FEATURES)},), got "
                         f"{observation_space['features'].shape}")
    return m, c


class DecisionExtractor(BaseFeaturesExtractor):
    """Features: the flat candidate features, then a CNN embedding of current | target, then
    the poses (``features_dim = M C F + embed + 3 M``).

    Parameters
    ----------
    observation_space : spaces.Dict
        The decision view's observation space.
    embed : int
        Size of the image embedding.
    """

    def __init__(self, observation_space: spaces.Dict, embed: int = 64) -> None:
        n_feat = int(observation_space["features"].shape[0])
        n_pose = int(observation_space["poses"].shape[0])
        super().__init__(observation_space, n_feat + embed + n_pose)
        self.n_feat = n_feat
        self.cnn = nn.Sequential(
            nn.Conv2d(6, 16, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(4), nn.Flatten(), nn.Linear(32 * 16, embed), nn.ReLU(),
        )

    @staticmethod
    def _chw(x: torch.Tensor) -> torch.Tensor:
        # SB3 hands image spaces over channels first and scaled to [0, 1] (VecTransposeImage,
        # preprocess_obs); accept channels last too.
        x = x.float()
        if x.shape[1] != 3 and x.shape[-1] == 3:
            x = x.permute(0, 3, 1, 2)
        return x

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """``(B, features_dim)``."""
        img = torch.cat([self._chw(obs["current"]), self._chw(obs["target"])], dim=1)
        return torch.cat([obs["features"].float(), self.cnn(img),
                          obs["poses"].float().flatten(1)], dim=1)


class DecisionHeads(nn.Module):
    """SB3 ``mlp_extractor``: ``latent_pi`` = the ``M (C + 1)`` logits, ``latent_vf`` = a
    hidden vector for SB3's ``value_net`` (see the module docstring).

    Parameters
    ----------
    n_robots, n_candidates : int
        ``M`` and ``C``.
    features_dim : int
        Output size of :class:`DecisionExtractor`.
    hidden : int
        Width of the scorer.
    value_hidden : int
        Width of the critic MLP.
    maner_logit : float
        Initial lead of Algorithm 1's candidate.
    wait_logit : float
        Initial logit of the wait slot (alternatives start at 0).
    """

    def __init__(self, n_robots: int, n_candidates: int, features_dim: int, hidden: int = 64,
                 value_hidden: int = 64, maner_logit: float = 5.0,
                 wait_logit: float = -2.0) -> None:
        super().__init__()
        self.m, self.c, self.f = int(n_robots), int(n_candidates), len(FEATURES)
        self.maner_logit_init = float(maner_logit)
        self.wait_logit_init = float(wait_logit)
        self.latent_dim_pi = self.m * (self.c + 1)
        self.latent_dim_vf = int(value_hidden)
        self.scorer = nn.Sequential(nn.Linear(self.f, hidden), nn.Tanh(),
                                    nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1))
        self.maner_logit = nn.Parameter(torch.tensor(self.maner_logit_init))
        self.wait_logit = nn.Parameter(torch.tensor(self.wait_logit_init))
        self.value = nn.Sequential(nn.Linear(features_dim, value_hidden), nn.Tanh(),
                                   nn.Linear(value_hidden, value_hidden), nn.Tanh())
        self.reset_actor()

    def reset_actor(self) -> None:
        """Start at MANER: zero last scorer layer, ``maner_logit`` and ``wait_logit`` at their
        initial values."""
        with torch.no_grad():
            last = self.scorer[-1]
            last.weight.zero_()
            last.bias.zero_()
            self.maner_logit.fill_(self.maner_logit_init)
            self.wait_logit.fill_(self.wait_logit_init)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        """``(B, M (C + 1))`` logits."""
        b = features.shape[0]
        cand = features[:, : self.m * self.c * self.f].reshape(b, self.m, self.c, self.f)
        score = self.scorer(cand).squeeze(-1) + self.maner_logit * cand[..., _MANER]
        score = torch.where(cand[..., _VALID] > 0.5, score, torch.full_like(score, _NEG))
        wait = self.wait_logit.expand(b, self.m, 1)
        return torch.cat([score, wait], dim=-1).reshape(b, -1)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        """``(B, value_hidden)``."""
        return self.value(features)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(latent_pi, latent_vf)``."""
        return self.forward_actor(features), self.forward_critic(features)


class _DecisionMixin:
    """Shared construction of :class:`DecisionPolicy` and :class:`MaskableDecisionPolicy`."""

    def _decision_init(self, observation_space: spaces.Dict, action_space: spaces.Space,
                       hidden: int, value_hidden: int, maner_logit: float, wait_logit: float,
                       view_config: dict[str, Any] | None, kwargs: dict[str, Any]) -> None:
        self.n_robots, self.n_candidates = _view_shape(observation_space, action_space)
        self.hidden = int(hidden)
        self.value_hidden = int(value_hidden)
        self.maner_logit_init = float(maner_logit)
        self.wait_logit_init = float(wait_logit)
        self.view_config = dict(view_config) if view_config is not None else None
        kwargs.setdefault("features_extractor_class", DecisionExtractor)
        kwargs.setdefault("ortho_init", False)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = DecisionHeads(self.n_robots, self.n_candidates,
                                           self.features_dim, self.hidden, self.value_hidden,
                                           self.maner_logit_init, self.wait_logit_init)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)  # type: ignore[misc]
        self.action_net = nn.Identity()  # the logits are latent_pi itself
        self.mlp_extractor.reset_actor()  # undo any orthogonal re-initialisation
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),
                                              **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data.update(hidden=self.hidden, value_hidden=self.value_hidden,
                    maner_logit=self.maner_logit_init, wait_logit=self.wait_logit_init,
                    view_config=self.view_config)
        return data


class DecisionPolicy(_DecisionMixin, ActorCriticPolicy):
    """PPO policy over the decision view's candidates that starts at MANER (module docstring).

    Parameters
    ----------
    observation_space, action_space, lr_schedule
        As for every SB3 policy (the decision view's spaces).
    hidden, value_hidden : int
        Widths of the scorer and of the critic MLP.
    maner_logit : float
        Initial lead of candidate 0 (Algorithm 1's choice) over the alternatives.
    wait_logit : float
        Initial logit of the explicit wait slot.
    view_config : dict, optional
        The view's :meth:`~maner_agents.rl.decision_env.RearrangeManerEnv.view_config` (stored
        with the model for the benchmark adapter).
    **kwargs
        :class:`~stable_baselines3.common.policies.ActorCriticPolicy` keywords.
    """

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Space,
                 lr_schedule: Any, hidden: int = 64, value_hidden: int = 64,
                 maner_logit: float = 5.0, wait_logit: float = -2.0,
                 view_config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        self._decision_init(observation_space, action_space, hidden, value_hidden, maner_logit,
                            wait_logit, view_config, kwargs)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


class MaskableDecisionPolicy(_DecisionMixin, MaskableActorCriticPolicy):
    """MaskablePPO policy over the decision view's candidates that starts at MANER; the same
    parameters as :class:`DecisionPolicy`."""

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Space,
                 lr_schedule: Any, hidden: int = 64, value_hidden: int = 64,
                 maner_logit: float = 5.0, wait_logit: float = -2.0,
                 view_config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        self._decision_init(observation_space, action_space, hidden, value_hidden, maner_logit,
                            wait_logit, view_config, kwargs)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


def decision_policy_kwargs(env: Any, maner_logit: float = 5.0, hidden: int = 64,
                           value_hidden: int = 64, wait_logit: float = -2.0) -> dict[str, Any]:
    """Plain-JSON ``policy_kwargs`` for a decision policy on ``env`` (a decision env, wrapped or
    vectorised: its ``view_config`` is read through ``get_wrapper_attr`` / ``env_method``)."""
    view = None
    if hasattr(env, "env_method"):  # a VecEnv
        view = env.env_method("view_config", indices=[0])[0]
    elif isinstance(env, gymnasium.Env):
        view = env.get_wrapper_attr("view_config")()
    return {"maner_logit": float(maner_logit), "hidden": int(hidden),
            "value_hidden": int(value_hidden), "wait_logit": float(wait_logit),
            "view_config": view}


def build_decision_model(env: Any, algo: str = "maskable_ppo", seed: int = 0,
                         n_steps: int = 64, batch_size: int = 32, n_epochs: int = 4,
                         learning_rate: float = 3e-4, maner_logit: float = 5.0,
                         verbose: int = 0, **ppo_kwargs: Any) -> Any:
    """``MaskablePPO(MaskableDecisionPolicy, env)`` (``algo="maskable_ppo"``) or
    ``PPO(DecisionPolicy, env)`` (``algo="ppo"``), starting at MANER.

    Raises
    ------
    ValueError
        Unknown ``algo``, or ``env`` is not the decision view.
    """
    pk = decision_policy_kwargs(env, maner_logit=maner_logit)
    common = dict(n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs,
                  learning_rate=learning_rate, seed=seed, verbose=verbose, device="cpu",
                  policy_kwargs=pk, **ppo_kwargs)
    if algo == "maskable_ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO(MaskableDecisionPolicy, env, **common)
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO(DecisionPolicy, env, **common)
    raise ValueError(f"algo must be 'maskable_ppo' or 'ppo', got {algo!r}")
