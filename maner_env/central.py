"""Centralized single-agent Gymnasium view of the rearrangement env (for stable-baselines3).

One "agent" controls all ``M`` robots at once; underneath runs
:class:`~maner_env.parallel.RearrangeParallelEnv` with the same config and semantics.

Action space
    ``MultiDiscrete([P + 1] * 2M)`` with ``P = patches**2``: per robot ``i`` the entries
    ``[2i, 2i + 1]`` = (pick patch, place patch) on a ``patches x patches`` grid over the image
    (patch ``k`` = row ``k // patches``, column ``k % patches``, ``S / patches`` pixels wide);
    index ``P`` in either entry means *wait*. The pick patch selects the floor object whose
    centre lies in that patch (the one nearest the patch centre); the place point is the patch
    centre. A pick patch without an object makes the robot wait (``"no_object"``).

Action masks
    :meth:`RearrangeCentralEnv.action_masks` returns sb3-contrib ``MaskablePPO``'s format: a flat
    bool vector over the concatenated MultiDiscrete choices (length ``2M (P + 1)``): picks only
    on patches holding a floor object, places only on patches whose centre the env's place rule
    accepts (:class:`maner_env.rules.PlaceRule`: the object disc overlaps no obstacle, no border
    and no floor object, and the centre is not under a robot; the carried object is not known
    yet, so every floor object counts), wait always allowed.
    ``gymnasium.make`` returns the env inside :class:`ActionMasksForwarded` (its outermost
    wrapper, registered as an ``additional_wrappers`` entry), so
    ``gymnasium.make("maner_env/RearrangeCentral-v0").action_masks()`` works; through any other
    wrapper (e.g. SB3's ``Monitor``) use ``env.get_wrapper_attr("action_masks")()``.

Observation space
    ``Dict({"current": Box(0, 255, (o, o, 3), uint8), "target": same,
    "poses": Box(-inf, inf, (M, 3), float32), "robot_uv": Box(-inf, inf, (M, 2), float32),
    "pixels_per_meter": Box(0, inf, (1,), float32)})``: the current and target images
    area-resampled to ``obs_size`` (channels last), every robot's odometry pose, the odometry
    positions in observation-image pixels ``(u, v)`` and the observation image's scale, both
    through the camera handed to policies (the reset ``infos["camera"]``, so a policy can build
    pixel-space inputs, e.g. MANER's robot discs, without the privileged scene).

Reward
    A Python float: the change in matched targets minus ``0.01`` per metre driven by all robots
    (the parallel env's per-robot rewards share the matching term; here it counts once).

Episode end
    ``terminated`` when every target is matched, ``truncated`` after ``max_cycles`` steps; the
    final ``info`` holds the episode metrics (``placed``, ``success``, ``distance_m``, ...).

Arguments
    ``patches`` (int in [2, 64], default 24), ``obs_size`` (int in [16, 1024], default 96) and
    every :class:`~maner_env.config.EnvConfig` keyword.
"""

from __future__ import annotations

from typing import Any

import cv2
import gymnasium
import numpy as np
from gymnasium import spaces

from maner_env.config import EnvConfig
from maner_env.parallel import DISTANCE_PENALTY, RearrangeParallelEnv
from maner_env.rules import PlaceRule

#: ``additional_wrappers`` entry of the registered views: :class:`ActionMasksForwarded`.
ACTION_MASKS_WRAPPER = "maner_env.central:ActionMasksForwarded"


class ActionMasksForwarded(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Outermost wrapper that ``gymnasium.make`` adds to the registered views: forwards
    :meth:`action_masks` from the wrapped env (gymnasium >= 1.0 wrappers forward no methods)."""

    def __init__(self, env: gymnasium.Env) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.Wrapper.__init__(self, env)

    def action_masks(self) -> np.ndarray:
        """The wrapped env's masks (``self.env.get_wrapper_attr("action_masks")()``)."""
        return self.env.get_wrapper_attr("action_masks")()


def masks_wrapper_spec() -> Any:
    """The ``gymnasium.envs.registration.WrapperSpec`` of :class:`ActionMasksForwarded`."""
    from gymnasium.envs.registration import WrapperSpec

    return WrapperSpec("ActionMasksForwarded", ACTION_MASKS_WRAPPER, {})


class RearrangeCentralEnv(gymnasium.Env):
    """Single-agent view over the joint action of all robots (see the module docstring).

    Parameters
    ----------
    patches : int
        Patch grid side (``patches x patches`` pick/place cells).
    obs_size : int
        Side of the downsampled observation images.
    config : EnvConfig, optional
        A ready config (instead of keywords).
    **kwargs
        :class:`~maner_env.config.EnvConfig` keywords.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, patches: int = 24, obs_size: int = 96, config: EnvConfig | None = None,
                 **kwargs: Any) -> None:
        if isinstance(patches, bool) or not isinstance(patches, (int, np.integer)) or not (
            2 <= patches <= 64
        ):
            raise ValueError(f"patches must be an int in [2, 64], got {patches!r}")
        if isinstance(obs_size, bool) or not isinstance(obs_size, (int, np.integer)) or not (
            16 <= obs_size <= 1024
        ):
            raise ValueError(f"obs_size must be an int in [16, 1024], got {obs_size!r}")
        self.env = RearrangeParallelEnv(config=config, **kwargs)
        cfg = self.env.config
        self.config = cfg
        self.render_mode = cfg.render_mode
        self.patches = int(patches)
        self.obs_size = int(obs_size)
        self.n_patches = self.patches**2
        m = cfg.n_agents
        self.action_space = spaces.MultiDiscrete(np.full(2 * m, self.n_patches + 1, np.int64))
        o = self.obs_size
        self.observation_space = spaces.Dict(
            {
                "current": spaces.Box(0, 255, (o, o, 3), np.uint8),
                "target": spaces.Box(0, 255, (o, o, 3), np.uint8),
                "poses": spaces.Box(-np.inf, np.inf, (m, 3), np.float32),
                "robot_uv": spaces.Box(-np.inf, np.inf, (m, 2), np.float32),
                "pixels_per_meter": spaces.Box(0.0, np.inf, (1,), np.float32),
            }
        )
        p = cfg.image_size / self.patches
        idx = np.arange(self.n_patches)
        self._patch_uv = np.column_stack([(idx % self.patches + 0.5) * p,
                                          (idx // self.patches + 0.5) * p])
        self._static_free: np.ndarray | None = None
        self._target_small: np.ndarray | None = None

    @property
    def unwrapped_parallel(self) -> RearrangeParallelEnv:
        """The underlying parallel env (``.scene`` there is the privileged ground truth)."""
        return self.env

    @property
    def scene(self):
        """Privileged ground truth of the underlying env (for oracles and tests only)."""
        return self.env.scene

    # ------------------------------------------------------------------ helpers
    def _resize(self, image: np.ndarray) -> np.ndarray:
        if image.shape[0] == self.obs_size:
            return np.ascontiguousarray(image)
        return cv2.resize(image, (self.obs_size, self.obs_size), interpolation=cv2.INTER_AREA)

    def _obs(self, par_obs: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents = self.env.possible_agents
        first = par_obs[agents[0]]
        if self._target_small is None:
            self._target_small = self._resize(first["target"])
        poses = np.stack([par_obs[a]["pose"] for a in agents]).astype(np.float32)
        cam = self.env.estimated_camera
        assert cam is not None
        scale = self.obs_size / cam.image_size
        uv = cam.world_to_pixel(poses[:, :2].astype(np.float64)) * scale
        return {"current": self._resize(first["current"]), "target": self._target_small.copy(),
                "poses": poses, "robot_uv": uv.astype(np.float32),
                "pixels_per_meter": np.array([cam.pixels_per_meter * scale], np.float32)}

    def _patch_of(self, uv: np.ndarray) -> np.ndarray:
        p = self.config.image_size / self.patches
        cr = np.clip(np.floor(np.asarray(uv) / p).astype(np.int64), 0, self.patches - 1)
        return cr[..., 1] * self.patches + cr[..., 0]

    def _object_uv(self) -> np.ndarray:
        env = self.env
        assert env.scene is not None and env.camera is not None
        return env.camera.world_to_pixel(env.scene.object_positions).reshape(-1, 2)

    def _free_places(self) -> np.ndarray:
        """``(P,)`` bool: patch centres where a place would be accepted right now."""
        env = self.env
        scene, camera = env.scene, env.camera
        assert scene is not None and camera is not None
        rule = PlaceRule(scene)  # the env's place rule (maner_env.rules), margin 0
        if self._static_free is None:  # the static part is fixed for the episode
            self._patch_xy = camera.pixel_to_world(self._patch_uv)
            self._static_free = rule.static(self._patch_xy)
        return self._static_free & rule.objects(self._patch_xy) & rule.robots(self._patch_xy)

    def action_masks(self) -> np.ndarray:
        """Flat bool mask over the concatenated MultiDiscrete choices (MaskablePPO format)."""
        if self.env.scene is None:
            raise RuntimeError("call reset() before action_masks()")
        pick = np.zeros(self.n_patches + 1, dtype=bool)
        if self.env.scene.n_objects:
            pick[np.unique(self._patch_of(self._object_uv()))] = True
        pick[-1] = True
        place = np.append(self._free_places(), True)
        one = np.concatenate([pick, place])
        return np.tile(one, self.config.n_agents)

    def to_parallel_actions(self, action: Any) -> dict[str, Any]:
        """Convert a MultiDiscrete action to the parallel env's per-robot actions.

        Raises
        ------
        ValueError
            If ``action`` is not ``2M`` integers in ``[0, P]``.
        """
        arr = np.asarray(action)
        m = self.config.n_agents
        if arr.shape != (2 * m,) or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(
                f"action must be {2 * m} integers (pick, place patch per robot), got "
                f"{arr.dtype} array of shape {arr.shape}"
            )
        if arr.min() < 0 or arr.max() > self.n_patches:
            raise ValueError(f"action entries must be in [0, {self.n_patches}] "
                             f"({self.n_patches} = wait), got {arr.tolist()}")
        obj_uv = self._object_uv()
        obj_patch = self._patch_of(obj_uv) if len(obj_uv) else np.zeros(0, np.int64)
        out: dict[str, Any] = {}
        for i, agent in enumerate(self.env.possible_agents):
            pick, place = int(arr[2 * i]), int(arr[2 * i + 1])
            if pick == self.n_patches or place == self.n_patches:
                out[agent] = None
                continue
            centre = self._patch_uv[pick]
            inside = np.flatnonzero(obj_patch == pick)
            if inside.size:
                best = inside[np.argmin(np.linalg.norm(obj_uv[inside] - centre, axis=1))]
                pick_uv = obj_uv[best]
            else:
                pick_uv = centre
            out[agent] = np.concatenate([pick_uv, self._patch_uv[place]])
        return out

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Start an episode (``options`` as for the parallel env)."""
        super().reset(seed=seed)
        par_obs, par_infos = self.env.reset(seed=seed, options=options)
        self._static_free = None
        self._target_small = None
        first = par_infos[self.env.possible_agents[0]]
        info = {"camera": first["camera"], "robot": first["robot"]}
        return self._obs(par_obs), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """One macro-step of all robots."""
        if self.env.scene is None or not self.env.agents:
            raise RuntimeError("call reset() before step() (the episode is over or not started)")
        actions = self.to_parallel_actions(action)
        before = self.env.placed
        par_obs, _, terms, truncs, infos = self.env.step(actions)
        agents = self.env.possible_agents
        distance = sum(infos[a]["step_distance_m"] for a in agents)
        reward = float(self.env.placed - before) - DISTANCE_PENALTY * float(distance)
        terminated = bool(terms[agents[0]])
        truncated = bool(truncs[agents[0]])
        info: dict[str, Any] = {"action_status": tuple(infos[a]["action_status"] for a in agents)}
        if terminated or truncated:
            info.update(self.env.episode_metrics())
        return self._obs(par_obs), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The parallel env's rendering (``rgb_array``: side-by-side current | target)."""
        return self.env.render()

    def close(self) -> None:
        """Release resources."""
        self.env.close()
