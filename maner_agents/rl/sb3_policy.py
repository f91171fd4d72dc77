"""Benchmark adapter for stable-baselines3 models: ``maner bench --policies sb3:PATH.zip``.

:class:`SB3Policy` loads a model trained on ``maner_env/RearrangeCentral-v0`` (``PPO`` or
``sb3_contrib.MaskablePPO``, including :class:`~maner_agents.rl.maner_sb3.ManerActorCriticPolicy`
models) with SB3's own ``load`` and drives the PettingZoo env with it:

1. the per-robot observations become the central observation (current/target images
   area-resampled to the model's ``obs_size``, poses stacked, ``robot_uv`` and
   ``pixels_per_meter`` through the reset ``infos`` camera), exactly as
   :class:`~maner_env.central.RearrangeCentralEnv` builds it;
2. masks (for MaskablePPO) are computed *without* the privileged scene, from classical
   perception (:func:`maner_agents.perception.perceive`) of the full-resolution image turned
   into the shared perceived world model (:func:`maner_agents.world.perceived_scene`, static map
   of ``Z_T``, robots at their odometry poses): picks on patches holding a perceived object,
   places on patches whose centre the env's place rule accepts on that scene
   (:class:`maner_env.rules.PlaceRule`, every floor object counting, as in the central env's
   own masks); wait always;
3. the deterministic MultiDiscrete action maps back to per-robot pixel actions: the pick point
   is the perceived object centroid in the pick patch nearest the patch centre (the patch centre
   if none), the place point the place patch's centre; index ``P`` in either entry = wait.

Models of the decision-level view (``maner_agents/RearrangeManer-v0``, policies of
:mod:`maner_agents.rl.decision_policy`) are recognised from the zip's plain JSON and driven by
:class:`~maner_agents.rl.decision_adapter.DecisionSB3Policy` instead (``SB3Policy(path)`` returns
one): Algorithm 1's candidates, the model's choice among them.

Security: an SB3 ``.zip`` contains pickled Python objects that SB3 unpickles when loading, which
can run arbitrary code. Only benchmark ``sb3:`` models from trusted sources. This module adds
no unpickling of its own (:func:`read_model_meta` reads only the zip's plain JSON).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from maner_agents.policy import BasePolicy
from maner_env.robot import DEFAULT_ROBOT

from .model_zip import read_model_meta

__all__ = ["ALGOS", "SB3Policy", "load_model", "read_model_meta"]

#: Algorithms the adapter can load.
ALGOS: tuple[str, ...] = ("auto", "ppo", "maskable_ppo")


def load_model(path: str | Path, algo: str = "auto", device: str = "cpu") -> tuple[Any, bool]:
    """Load an SB3 model; returns ``(model, maskable)``.

    ``algo="auto"`` picks MaskablePPO for policies from ``sb3_contrib`` maskable modules or
    :mod:`maner_agents.rl.maner_sb3`, PPO otherwise.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    meta = read_model_meta(path)
    module = meta["policy_module"]
    if algo == "auto":
        algo = "maskable_ppo" if ("maskable" in module or "maner_sb3" in module) else "ppo"
    if "maner_sb3" in module:
        from .maner_sb3 import load_maner_ppo

        return load_maner_ppo(path, device=device), True
    if algo == "maskable_ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO.load(path, device=device), True
    from stable_baselines3 import PPO

    return PPO.load(path, device=device), False


class SB3Policy(BasePolicy):
    """Drive the PettingZoo env with a saved SB3 model of the central env (module docstring).

    Parameters
    ----------
    path : str
        The model ``.zip`` (trusted source only: SB3 unpickles its contents).
    algo : {"auto", "ppo", "maskable_ppo"}
        Algorithm class used to load it.
    deterministic : bool
        Argmax actions (default, reproducible) or sampled ones (drawn from torch's global RNG,
        which this adapter does not seed).
    use_masks : bool
        Pass perception-based masks to MaskablePPO models.
    device : str
        Torch device.

    Raises
    ------
    ValueError
        Bad ``algo`` or a file that is not an SB3 zip; a model whose spaces are not the central
        env's (detected at the first :meth:`act`, naming the mismatch).
    """

    name = "sb3"

    def __new__(cls, path: str | None = None, *args: Any, **kwargs: Any) -> Any:
        """A model of the decision view (``maner_agents/RearrangeManer-v0``) is handed to
        :class:`~maner_agents.rl.decision_adapter.DecisionSB3Policy` (same arguments), so one
        ``sb3:PATH.zip`` token benchmarks both kinds of model."""
        if cls is SB3Policy and path is not None:
            from .decision_adapter import DecisionSB3Policy, is_decision_model

            if is_decision_model(path):
                return DecisionSB3Policy(path, *args, **kwargs)
        return super().__new__(cls)

    def __init__(self, path: str, algo: str = "auto", deterministic: bool = True,
                 use_masks: bool = True, device: str = "cpu") -> None:
        super().__init__()
        self.path = str(path)
        self.model, self.maskable = load_model(path, algo, device)
        self.deterministic = bool(deterministic)
        self.use_masks = bool(use_masks)
        space = self.model.observation_space
        nvec = np.asarray(self.model.action_space.nvec)
        self.n_robots = len(nvec) // 2
        self.n_patches = int(nvec[0]) - 1
        self.patches = math.isqrt(self.n_patches)
        if self.patches**2 != self.n_patches or len(nvec) % 2:
            raise ValueError(f"{path}: action space {self.model.action_space} is not the central "
                             f"env's MultiDiscrete([P + 1] * 2M)")
        shape = space["current"].shape
        self.obs_size = int(shape[0] if shape[-1] == 3 else shape[1])
        self._camera: Any = None
        self._target_small: np.ndarray | None = None
        self._agents: list[str] = []

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Keep the camera from the reset infos (all agents share it)."""
        super().reset(infos, seed)
        self._agents = sorted(infos, key=lambda a: int(infos[a].get("agent_index", 0))
                              if isinstance(infos[a], dict) else 0)
        if len(self._agents) != self.n_robots:
            raise ValueError(f"model {self.path} controls {self.n_robots} robots, the env has "
                             f"{len(self._agents)}")
        first = infos[self._agents[0]]
        self._camera = first["camera"]
        self._robot = first.get("robot", DEFAULT_ROBOT)
        self._cell = float((first.get("config") or {}).get("cell_size", 0.05))
        self._target_small = None
        self._occupancy: np.ndarray | None = None

    # ------------------------------------------------------------------ conversion
    def _resize(self, image: np.ndarray) -> np.ndarray:
        if image.shape[0] == self.obs_size:
            return np.ascontiguousarray(image)
        return cv2.resize(image, (self.obs_size, self.obs_size), interpolation=cv2.INTER_AREA)

    def central_observation(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """The central env's observation built from the per-robot observations."""
        first = observations[self._agents[0]]
        if self._target_small is None:
            self._target_small = self._resize(first["target"])
        poses = np.stack([np.asarray(observations[a]["pose"]) for a in self._agents])
        poses = poses.astype(np.float32)
        cam = self._camera
        scale = self.obs_size / cam.image_size
        uv = cam.world_to_pixel(poses[:, :2].astype(np.float64)) * scale
        return {"current": self._resize(first["current"]), "target": self._target_small.copy(),
                "poses": poses, "robot_uv": uv.astype(np.float32),
                "pixels_per_meter": np.array([cam.pixels_per_meter * scale], np.float32)}

    def _patch_centres(self) -> np.ndarray:
        s = self._camera.image_size / self.patches
        k = np.arange(self.n_patches)
        return np.column_stack([(k % self.patches + 0.5) * s, (k // self.patches + 0.5) * s])

    def _patch_of(self, uv: np.ndarray) -> np.ndarray:
        s = self._camera.image_size / self.patches
        cr = np.clip(np.floor(uv / s).astype(np.int64), 0, self.patches - 1)
        return cr[..., 1] * self.patches + cr[..., 0]

    def _perceive(self, image: np.ndarray) -> Any:
        from maner_agents.perception import perceive

        return perceive(image, self._camera, n_robots=self.n_robots, robot=self._robot)

    def _masks(self, est: Any, poses: np.ndarray, target_image: np.ndarray) -> np.ndarray:
        """Perception-based MaskablePPO mask (flat, ``2M (P + 1)``)."""
        from maner_agents.world import perceived_scene, static_occupancy
        from maner_env.rules import PlaceRule

        cam = self._camera
        pick = np.zeros(self.n_patches + 1, dtype=bool)
        if len(est.object_pixels):
            pick[np.unique(self._patch_of(est.object_pixels))] = True
        pick[-1] = True
        if self._occupancy is None:  # the static map of Z_T, fixed for the episode
            from maner_agents.perception import perceive_target

            target = perceive_target(target_image, cam, robot=self._robot)
            self._occupancy = static_occupancy(target.obstacle_mask, cam, self._cell)
        scene = perceived_scene(est, None, cam, self._robot, self._cell,
                                robot_positions=poses[:, :2], occupancy=self._occupancy)
        free = PlaceRule(scene).ok(cam.pixel_to_world(self._patch_centres()))
        place = np.append(free, True)
        return np.tile(np.concatenate([pick, place]), self.n_robots)

    def to_pixel_actions(self, action: np.ndarray, est: Any) -> dict[str, Any]:
        """MultiDiscrete joint action -> per-robot ``(pick_u, pick_v, place_u, place_v)``/None."""
        act = np.asarray(action, dtype=np.int64).reshape(-1)
        centres = self._patch_centres()
        obj_uv = np.asarray(est.object_pixels, dtype=np.float64).reshape(-1, 2)
        obj_patch = self._patch_of(obj_uv) if len(obj_uv) else np.zeros(0, np.int64)
        out: dict[str, Any] = {}
        for i, agent in enumerate(self._agents):
            pick, place = int(act[2 * i]), int(act[2 * i + 1])
            if pick >= self.n_patches or place >= self.n_patches:
                out[agent] = None
                continue
            inside = np.flatnonzero(obj_patch == pick)
            if inside.size:
                j = inside[np.argmin(np.linalg.norm(obj_uv[inside] - centres[pick], axis=1))]
                pick_uv = obj_uv[j]
            else:
                pick_uv = centres[pick]
            out[agent] = np.concatenate([pick_uv, centres[place]]).astype(np.float32)
        return out

    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """One joint action from the model (deterministic by default)."""
        if self._camera is None:
            raise RuntimeError("call reset(infos) before act()")
        obs = self.central_observation(observations)
        est = self._perceive(np.asarray(observations[self._agents[0]]["current"]))
        kwargs: dict[str, Any] = {}
        if self.maskable and self.use_masks:
            kwargs["action_masks"] = self._masks(
                est, obs["poses"], np.asarray(observations[self._agents[0]]["target"]))
        action, _ = self.model.predict(obs, deterministic=self.deterministic, **kwargs)
        return self.to_pixel_actions(action, est)
