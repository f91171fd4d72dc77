"""A MaskablePPO policy whose pick/place logits come from MANER's heatmap networks.

:class:`ManerActorCriticPolicy` plugs into ``sb3_contrib.MaskablePPO`` on
``maner_env/RearrangeCentral-v0`` (action ``MultiDiscrete([P + 1] * 2M)``, index ``P`` = wait):

* **pick** logits of robot ``i``: ``tau * log Q_pick`` over the ``P = 24 x 24`` patches
  (Φ_pick on robot ``i``'s input, :func:`~maner_agents.rl.maner_features.pick_inputs`), plus a
  learned wait logit;
* **place** logits, *conditioned on the sampled picks* (autoregressive, as in MANER where the
  place networks see the picked object): ``tau * log(0.2 Q_feas + 0.8 Q_qual)`` (the paper's
  ``Q_place``) plus a learned wait logit. A robot whose pick is *wait* gets a place distribution
  concentrated on wait (the env ignores its place anyway), so its place term adds nothing to the
  log-probability or entropy;
* masks (``action_masks`` from the env) are applied to both distributions;
* the **value** head is separate: SB3's ``CombinedExtractor`` (NatureCNN on the images, flatten
  of the poses) and a small MLP; the heatmap networks get gradients only from the policy loss.

The networks are initialised from the pretrained MANER checkpoints (``weights=`` folder, default
the shipped :data:`maner_agents.maner.checkpoint.DEFAULT_WEIGHTS_DIR`); a missing checkpoint raises
:class:`~maner_agents.maner.checkpoint.CheckpointNotFoundError` unless ``random_init=True`` (then
the ``net_preset`` architecture is built with seeded random weights). Dropout is disabled so that
rollout and update log-probabilities agree. The network's token grid must equal the env's patch
grid (``NetConfig.grid_size == patches``: the ``cpu`` preset and the env default are both 24).

Use :func:`load_maner_ppo` to reload a saved model: it rebuilds the policy without needing the
pretrained files (the trained weights come from the zip).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import CombinedExtractor
from torch import nn
from torch.distributions import Categorical

from maner_agents.maner.config import NetConfig, preset
from maner_agents.maner.networks import HeatmapNet, build_network, normalize_input
from maner_env.robot import DEFAULT_ROBOT

from .maner_features import central_frame, feas_qual_for_pick, pick_inputs

__all__ = ["PLACE_FEAS_WEIGHT", "ManerActorCriticPolicy", "load_maner_ppo",
           "maner_policy_kwargs"]

#: Weight of Q_feas in the paper's Q_place = 0.2 Q_feas + 0.8 Q_qual.
PLACE_FEAS_WEIGHT: float = 0.2
_EPS = 1e-4
_NEG = -1e8


def _to_hwc_uint8(x: torch.Tensor) -> np.ndarray:
    """``(B, 3, o, o)`` or ``(B, o, o, 3)`` tensor (uint8 or float 0..255) -> uint8 HWC numpy."""
    if x.shape[-1] != 3:
        x = x.permute(0, 2, 3, 1)
    if x.dtype != torch.uint8:
        x = x.round().clamp(0, 255).to(torch.uint8)
    return np.ascontiguousarray(x.cpu().numpy())


class ManerActorCriticPolicy(MaskableActorCriticPolicy):
    """MANER-initialised actor (Φ_pick, Φ_feas, Φ_qual) + separate CNN critic for MaskablePPO.

    Parameters
    ----------
    observation_space, action_space, lr_schedule
        As for every SB3 policy (the central env's spaces).
    weights : str, optional
        Folder of the pretrained ``pick``/``feas``/``qual`` checkpoints (default: the shipped
        weights folder).
    random_init : bool
        Build the ``net_preset`` networks with random weights instead of loading checkpoints.
    net_preset : str
        Architecture for ``random_init`` (``"cpu"`` or ``"paper"``).
    init_seed : int
        Seed of the random initialisation.
    wait_logit : float
        Initial value of the learned wait logits.
    **kwargs
        Passed to :class:`~sb3_contrib.common.maskable.policies.MaskableActorCriticPolicy`.

    Raises
    ------
    ValueError
        If the spaces are not the central env's, or the network grid does not match the patches.
    CheckpointNotFoundError
        If pretrained weights are requested and missing.
    """

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.MultiDiscrete,
                 lr_schedule: Any, weights: str | None = None, random_init: bool = False,
                 net_preset: str = "cpu", init_seed: int = 0, wait_logit: float = -3.0,
                 net_config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        if not isinstance(action_space, spaces.MultiDiscrete) or len(set(
                action_space.nvec.tolist())) != 1 or len(action_space.nvec) % 2:
            raise ValueError("action_space must be the central env's MultiDiscrete([P + 1] * 2M)")
        needed = {"current", "target", "robot_uv", "pixels_per_meter"}
        if not isinstance(observation_space, spaces.Dict) or not needed <= set(observation_space):
            raise ValueError(f"observation_space must be a Dict with keys {sorted(needed)} "
                             f"(maner_env/RearrangeCentral-v0)")
        n_p = int(action_space.nvec[0]) - 1
        self.patches = math.isqrt(n_p)
        if self.patches**2 != n_p:
            raise ValueError(f"action_space choices must be patches**2 + 1, got {n_p + 1}")
        self.n_robots = len(action_space.nvec) // 2
        self.weights = weights
        self.random_init = bool(random_init)
        self.net_preset = net_preset
        self.init_seed = int(init_seed)
        self.wait_logit_init = float(wait_logit)
        self.net_config_dict = dict(net_config) if net_config is not None else None
        kwargs.setdefault("features_extractor_class", CombinedExtractor)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    # ------------------------------------------------------------------ construction
    def _load_nets(self) -> dict[str, HeatmapNet]:
        if self.random_init:
            cfg = (NetConfig.from_dict(self.net_config_dict) if self.net_config_dict is not None
                   else preset(self.net_preset).net)
            return {n: build_network(n, cfg, seed=self.init_seed + k)
                    for k, n in enumerate(("pick", "feas", "qual"))}
        from maner_agents.maner.checkpoint import find_weights, load_checkpoint

        files = find_weights(self.weights)  # raises CheckpointNotFoundError naming the folder
        return {n: load_checkpoint(p, net_name=n)[0] for n, p in files.items()}

    def _build(self, lr_schedule: Any) -> None:
        nets = self._load_nets()
        # One NetConfig for the three (Φ_qual's own input options included: each network
        # uses it through NetConfig.for_net).
        cfg = nets["qual"].config
        if any(net.config != cfg.for_net(name) for name, net in nets.items()):
            raise ValueError("the pick, feas and qual networks must share one NetConfig")
        if self.net_config_dict is not None and not cfg.same_architecture(
                NetConfig.from_dict(self.net_config_dict)):
            raise ValueError(f"net_config {self.net_config_dict} does not match the checkpoints' "
                             f"{cfg}")
        if cfg.grid_size != self.patches:
            raise ValueError(f"network token grid {cfg.grid_size}x{cfg.grid_size} must equal the "
                             f"env's patch grid {self.patches}x{self.patches} (patches=...)")
        self.net_config = cfg
        self.pick_net, self.feas_net, self.qual_net = nets["pick"], nets["feas"], nets["qual"]
        for net in nets.values():
            for m in net.modules():
                if isinstance(m, nn.Dropout):
                    m.p = 0.0
        self.log_tau = nn.Parameter(torch.zeros(2))
        self.wait_logits = nn.Parameter(torch.full((2,), self.wait_logit_init))
        dim = self.features_extractor.features_dim
        self.value_mlp = nn.Sequential(nn.Linear(dim, 64), nn.Tanh(), nn.Linear(64, 1))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),
                                              **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(weights=self.weights, random_init=self.random_init,
                    net_preset=self.net_preset, init_seed=self.init_seed,
                    wait_logit=self.wait_logit_init, net_config=self.net_config.to_dict())
        return data

    # ------------------------------------------------------------------ heatmaps
    def _frames(self, obs: dict[str, torch.Tensor]) -> list[Any]:
        cur = _to_hwc_uint8(obs["current"])
        tgt = _to_hwc_uint8(obs["target"])
        uv = obs["robot_uv"].detach().cpu().numpy().reshape(len(cur), -1, 2)
        ppm = obs["pixels_per_meter"].detach().cpu().numpy().reshape(len(cur))
        return [central_frame(cur[b], tgt[b], uv[b], float(ppm[b]), self.net_config.image_size,
                              self.net_config.patch_size, DEFAULT_ROBOT) for b in range(len(cur))]

    def _run(self, net: HeatmapNet, imgs: np.ndarray | None, maps: np.ndarray) -> torch.Tensor:
        x = normalize_input(imgs, maps, device=self.device)
        return net(x).flatten(1)

    def _masked(self, logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        return logits if mask is None else torch.where(mask, logits, torch.full_like(logits, _NEG))

    def _pick_logits(self, frames: list[Any]) -> torch.Tensor:
        """``(B, M, P + 1)`` unmasked pick logits."""
        inputs = [x for f in frames for x in pick_inputs(f, DEFAULT_ROBOT)]
        q = self._run(self.pick_net, np.stack([x.img for x in inputs]),
                      np.stack([x.map for x in inputs]))
        logits = torch.exp(self.log_tau[0]) * torch.log(q.clamp_min(_EPS))
        wait = self.wait_logits[0].expand(logits.shape[0], 1)
        return torch.cat([logits, wait], dim=1).view(len(frames), self.n_robots, -1)

    def _place_logits(self, frames: list[Any], picks: np.ndarray) -> torch.Tensor:
        """``(B, M, P + 1)`` unmasked place logits given the picks ``(B, M)``."""
        b_n, m_n, n_p = len(frames), self.n_robots, self.patches**2
        out = torch.full((b_n, m_n, n_p + 1), _NEG, device=self.device)
        out[..., n_p] = 0.0
        pairs = [(b, a, fq) for b, f in enumerate(frames)
                 for a, fq in enumerate(feas_qual_for_pick(f, picks[b], self.patches,
                                                           DEFAULT_ROBOT)) if fq is not None]
        if not pairs:
            return out
        q_f = self._run(self.feas_net, None, np.stack([fq[0].map for _, _, fq in pairs]))
        q_q = self._run(self.qual_net, np.stack([fq[1].img for _, _, fq in pairs]),
                        np.stack([fq[1].map for _, _, fq in pairs]))
        q = PLACE_FEAS_WEIGHT * q_f + (1.0 - PLACE_FEAS_WEIGHT) * q_q
        logits = torch.exp(self.log_tau[1]) * torch.log(q.clamp_min(_EPS))
        logits = torch.cat([logits, self.wait_logits[1].expand(len(pairs), 1)], dim=1)
        bi = torch.tensor([p[0] for p in pairs], device=self.device)
        ai = torch.tensor([p[1] for p in pairs], device=self.device)
        out = out.index_put((bi, ai), logits)
        return out

    def _split_masks(self, action_masks: Any, batch: int) -> tuple[Any, Any]:
        if action_masks is None:
            return None, None
        m = torch.as_tensor(np.asarray(action_masks) if not isinstance(action_masks, torch.Tensor)
                            else action_masks, device=self.device).bool()
        m = m.reshape(batch, self.n_robots, 2, self.patches**2 + 1)
        return m[:, :, 0], m[:, :, 1]

    def _act(self, obs: dict[str, torch.Tensor], action_masks: Any, deterministic: bool,
             actions: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        frames = self._frames(obs)
        b_n = len(frames)
        pick_mask, place_mask = self._split_masks(action_masks, b_n)
        pick_dist = Categorical(logits=self._masked(self._pick_logits(frames), pick_mask))
        if actions is not None:
            acts = actions.long().view(b_n, self.n_robots, 2)
            picks = acts[..., 0]
        else:
            picks = pick_dist.probs.argmax(-1) if deterministic else pick_dist.sample()
        place_logits = self._place_logits(frames, picks.cpu().numpy())
        n_p = self.patches**2
        waiting = (picks == n_p).unsqueeze(-1)
        if place_mask is not None:
            place_logits = torch.where(waiting, place_logits, self._masked(place_logits,
                                                                          place_mask))
        place_dist = Categorical(logits=place_logits)
        if actions is not None:
            places = acts[..., 1]
        else:
            places = place_dist.probs.argmax(-1) if deterministic else place_dist.sample()
        log_prob = (pick_dist.log_prob(picks) + place_dist.log_prob(places)).sum(-1)
        entropy = (pick_dist.entropy() + place_dist.entropy()).sum(-1)
        joint = torch.stack([picks, places], dim=-1).view(b_n, 2 * self.n_robots)
        return joint, log_prob, entropy

    # ------------------------------------------------------------------ SB3 interface
    def predict_values(self, obs: Any) -> torch.Tensor:
        """Critic: ``(B, 1)`` values from the separate CNN + MLP head."""
        return self.value_mlp(self.extract_features(obs, self.vf_features_extractor))

    def forward(self, obs: Any, deterministic: bool = False,
                action_masks: np.ndarray | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample (or argmax) a joint action: ``(actions, values, log_prob)``."""
        actions, log_prob, _ = self._act(obs, action_masks, deterministic)
        return actions, self.predict_values(obs), log_prob

    def evaluate_actions(self, obs: Any, actions: torch.Tensor,
                         action_masks: np.ndarray | None = None
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(values, log_prob, entropy)`` of given joint actions (the PPO update)."""
        _, log_prob, entropy = self._act(obs, action_masks, False, actions=actions)
        return self.predict_values(obs), log_prob, entropy

    def _predict(self, observation: Any, deterministic: bool = False,
                 action_masks: np.ndarray | None = None) -> torch.Tensor:
        return self._act(observation, action_masks, deterministic)[0]

    def get_distribution(self, obs: Any, action_masks: np.ndarray | None = None) -> Any:
        """Not available: the joint distribution is autoregressive (place depends on pick)."""
        raise NotImplementedError("ManerActorCriticPolicy's distribution is autoregressive; "
                                  "use forward / evaluate_actions / predict")


def maner_policy_kwargs(weights: str | Path | None = None, random_init: bool = False,
                        net_preset: str = "cpu", init_seed: int = 0,
                        wait_logit: float = -3.0) -> dict[str, Any]:
    """``policy_kwargs`` for ``MaskablePPO(ManerActorCriticPolicy, env, policy_kwargs=...)``.

    Records the networks' ``NetConfig`` (read from the checkpoint headers, no tensors loaded)
    so that :func:`load_maner_ppo` can rebuild the same architecture without the checkpoints.

    Raises
    ------
    CheckpointNotFoundError
        If ``random_init`` is False and the pretrained checkpoints are missing (the message
        names the folder; pass ``random_init=True`` to train from random weights).
    """
    if random_init:
        cfg = preset(net_preset).net
    else:
        from maner_agents.maner.checkpoint import find_weights, read_checkpoint_info

        files = find_weights(weights)
        cfg = read_checkpoint_info(files["qual"]).net_config  # with Φ_qual's input options
    return {"weights": None if weights is None else str(weights), "random_init": bool(random_init),
            "net_preset": net_preset, "init_seed": int(init_seed),
            "wait_logit": float(wait_logit), "net_config": cfg.to_dict()}


def load_maner_ppo(path: str | Path, env: Any = None, device: str = "cpu", **kwargs: Any) -> Any:
    """Reload a ``MaskablePPO`` zip trained with :class:`ManerActorCriticPolicy`.

    The policy is rebuilt with ``random_init=True`` (the trained weights then come from the zip),
    so the pretrained checkpoints need not exist where the model is loaded. SB3 zips hold
    pickled objects: load only models from trusted sources.
    """
    from sb3_contrib import MaskablePPO

    from .model_zip import read_model_meta

    meta = read_model_meta(path)
    pk = dict(meta.get("policy_kwargs") or {})
    pk.update(random_init=True, weights=None)
    return MaskablePPO.load(path, env=env, device=device,
                            custom_objects={"policy_kwargs": pk}, **kwargs)
