"""Decision-level Gymnasium view for RL fine-tuning over Algorithm 1's candidates.

Registered as ``"maner_agents/RearrangeManer-v0"`` on ``import maner_agents``::

    import gymnasium, maner_agents
    env = gymnasium.make("maner_agents/RearrangeManer-v0", n_agents=2, n_objects=8)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample(
        mask=tuple(env.action_masks().reshape(2, -1).astype("int8"))))

One agent controls every robot. Each macro-step MANER's Algorithm 1 runs once on the
observations (:class:`~maner_agents.maner.candidates.CandidateGenerator`: perception, object
selection, region proposal, σ's choice, from the pretrained networks); the action chooses, per
robot, one of its candidates or a wait. **Candidate 0 is Algorithm 1's own choice**: the
all-zeros action sends exactly what ``ManerPolicy.act`` returned, so with the same seed an
all-zeros policy gives the same episode (and metrics) as ``maner bench --policies maner``.

Action space
    ``MultiDiscrete([C + 1] * M)``, ``C = 1 + K k`` candidate slots per robot (``K =
    objects_per_robot``, ``k`` MANER's regions per object, 3): entry ``r`` is robot ``r``'s
    candidate index; ``C`` means *wait*. An empty slot (masked) also waits;
    ``info["empty_choices"]`` counts such choices.

Action masks
    :meth:`RearrangeManerEnv.action_masks`: flat bool ``(M (C + 1),)`` in sb3-contrib
    ``MaskablePPO``'s format (the slots holding a candidate, and wait). ``gymnasium.make``
    returns the env inside :class:`maner_env.central.ActionMasksForwarded` (the outermost
    wrapper), so
    ``gymnasium.make(...).action_masks()`` works; ``env.get_wrapper_attr("action_masks")()``
    works through any other wrapper too.

Observation space
    ``Dict({"features": Box(-inf, inf, (M C F,), float32), "current": Box(0, 255, (o, o, 3),
    uint8), "target": same, "poses": Box(-inf, inf, (3 M,), float32)})``: the per-candidate
    features of :data:`maner_agents.maner.candidates.FEATURES` (``F = 22``: network scores,
    driving distances incl. σ's ranking cost, fills-a-target flag, ...; empty slots are zeros),
    flattened from ``(M, C, F)`` (:attr:`RearrangeManerEnv.feature_shape`), the current and
    target images area-resampled to ``obs_size``, and every robot's odometry pose ``(x, y,
    theta)`` one robot after the other. Flat vectors keep SB3's checker and ``MultiInputPolicy``
    free of image heuristics. After the last step of an episode the features are zeros.

Reward
    A Python float: the change in matched targets minus ``distance_weight`` per metre driven by
    all robots (0.01, as in ``maner_env/RearrangeCentral-v0``) minus ``time_weight`` per second
    of macro-step duration (0 by default).

Episode end
    ``terminated`` when every target is matched, ``truncated`` after ``max_cycles`` steps; the
    final ``info`` holds the parallel env's episode metrics (``placed``, ``success``,
    ``distance_m``, ``completion_time_s``, ...).

Arguments
    ``objects_per_robot`` (int >= 1, default 2), ``obs_size`` (int in [16, 512], default 64),
    ``weights`` (folder of MANER's checkpoints, default the shipped ones), ``maner`` (dict of
    :class:`~maner_agents.maner.policy_config.ManerPolicyConfig` fields), ``distance_weight``,
    ``time_weight`` (floats >= 0), ``policy`` (a ready ``ManerPolicy`` instead of ``weights``/
    ``maner``) and every :class:`~maner_env.config.EnvConfig` keyword. The config is
    :meth:`RearrangeManerEnv.view_config`, which the benchmark adapter reads back from a model.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import gymnasium
import numpy as np
from gymnasium import spaces

from maner_agents.maner.candidates import FEATURES, CandidateGenerator, candidate_features

__all__ = ["DECISION_ENV_ID", "RearrangeManerEnv", "check_view_args", "decision_masks",
           "decision_observation", "resize_image"]

#: Registered id of the decision-level view.
DECISION_ENV_ID = "maner_agents/RearrangeManer-v0"


def check_view_args(objects_per_robot: Any, obs_size: Any, distance_weight: Any,
                    time_weight: Any) -> None:
    """Validate the view's own keywords (``ValueError`` naming the keyword and its range)."""
    if isinstance(objects_per_robot, bool) or not isinstance(
            objects_per_robot, (int, np.integer)) or not 1 <= objects_per_robot <= 16:
        raise ValueError(f"objects_per_robot must be an int in [1, 16], got {objects_per_robot!r}")
    if isinstance(obs_size, bool) or not isinstance(obs_size, (int, np.integer)) or not (
            16 <= obs_size <= 512):
        raise ValueError(f"obs_size must be an int in [16, 512], got {obs_size!r}")
    for name, v in (("distance_weight", distance_weight), ("time_weight", time_weight)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite float >= 0, got {v!r}")


def resize_image(image: np.ndarray, size: int) -> np.ndarray:
    """Area-resample a ``(S, S, 3)`` uint8 image to ``(size, size, 3)``."""
    if image.shape[0] == size:
        return np.ascontiguousarray(image)
    return cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)


def decision_observation(observations: dict[str, dict[str, np.ndarray]], agents: list[str],
                         cset: Any, feature_shape: tuple[int, int, int], obs_size: int,
                         target_small: np.ndarray) -> dict[str, np.ndarray]:
    """The view's observation (module docstring) from per-robot observations (the parallel
    env's), the candidates (``None``: zero features) and the already resampled target image;
    shared by the env and the benchmark adapter."""
    first = observations[agents[0]]
    feats = (candidate_features(cset, feature_shape[1]) if cset is not None else
             np.zeros(feature_shape, np.float32))
    poses = np.stack([np.asarray(observations[a]["pose"]) for a in agents])
    return {"features": feats.reshape(-1), "current": resize_image(first["current"], obs_size),
            "target": target_small.copy(), "poses": poses.astype(np.float32).reshape(-1)}


def decision_masks(cset: Any, n_robots: int, n_candidates: int) -> np.ndarray:
    """Flat bool ``(M (C + 1),)`` MaskablePPO mask: the slots of ``cset`` holding a candidate
    (none when ``cset`` is None), and wait."""
    mask = np.zeros((n_robots, n_candidates + 1), dtype=bool)
    if cset is not None:
        mask[:, :n_candidates] = cset.masks(n_candidates)
    mask[:, -1] = True
    return mask.reshape(-1)


class RearrangeManerEnv(gymnasium.Env):
    """Decision-level view: per robot, one of Algorithm 1's candidates (module docstring).

    Parameters
    ----------
    objects_per_robot : int
        Objects offered per robot (``K``).
    obs_size : int
        Side of the downsampled observation images.
    weights : str, optional
        MANER checkpoint folder (default: the shipped weights).
    maner : dict, optional
        :class:`ManerPolicyConfig` fields (e.g. ``{"k": 3}``).
    distance_weight, time_weight : float
        Reward penalties per metre driven and per second of macro-step.
    policy : ManerPolicy, optional
        A ready policy (then ``weights`` and ``maner`` must be left out).
    **env_kwargs
        :class:`~maner_env.config.EnvConfig` keywords (``n_agents``, ``n_objects``, ...).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, objects_per_robot: int = 2, obs_size: int = 64,
                 weights: str | None = None, maner: dict[str, Any] | None = None,
                 distance_weight: float = 0.01, time_weight: float = 0.0,
                 policy: Any = None, **env_kwargs: Any) -> None:
        import maner_env
        from maner_agents.maner.policy import ManerPolicy

        check_view_args(objects_per_robot, obs_size, distance_weight, time_weight)
        if policy is not None and (weights is not None or maner):
            raise ValueError("pass either policy= or weights=/maner=, not both")
        self.env = maner_env.parallel_env(**env_kwargs)
        cfg = self.env.config
        self.config = cfg
        self.render_mode = cfg.render_mode
        if policy is None:
            policy = ManerPolicy.from_pretrained(weights, **dict(maner or {}))
        self.policy = policy
        self.generator = CandidateGenerator(policy, int(objects_per_robot))
        self.objects_per_robot = int(objects_per_robot)
        self.obs_size = int(obs_size)
        self.weights = None if weights is None else str(weights)
        self.maner_overrides = dict(maner or {})
        self.distance_weight = float(distance_weight)
        self.time_weight = float(time_weight)
        self.n_robots = m = int(cfg.n_agents)
        self.n_candidates = c = self.generator.n_candidates
        self.wait_index = c
        o = self.obs_size
        self.feature_shape = (m, c, len(FEATURES))
        self.action_space = spaces.MultiDiscrete(np.full(m, c + 1, np.int64))
        self.observation_space = spaces.Dict({
            "features": spaces.Box(-np.inf, np.inf, (m * c * len(FEATURES),), np.float32),
            "current": spaces.Box(0, 255, (o, o, 3), np.uint8),
            "target": spaces.Box(0, 255, (o, o, 3), np.uint8),
            "poses": spaces.Box(-np.inf, np.inf, (3 * m,), np.float32),
        })
        self._cset: Any = None
        self._target_small: np.ndarray | None = None

    # ------------------------------------------------------------------ facts
    def view_config(self) -> dict[str, Any]:
        """Plain-JSON keywords of this view (without the env config): what a model trained on
        it needs to rebuild the same candidates (stored in the model's ``policy_kwargs``)."""
        return {"objects_per_robot": self.objects_per_robot, "obs_size": self.obs_size,
                "weights": self.weights, "maner": dict(self.maner_overrides),
                "n_candidates": self.n_candidates}

    @property
    def scene(self) -> Any:
        """Privileged ground truth of the underlying env (for oracles and tests only)."""
        return self.env.scene

    @property
    def candidates(self) -> Any:
        """The current :class:`~maner_agents.maner.candidates.CandidateSet` (None after the
        episode ended)."""
        return self._cset

    # ------------------------------------------------------------------ helpers
    def observation(self, par_obs: dict[str, dict[str, np.ndarray]],
                    cset: Any) -> dict[str, np.ndarray]:
        """The view's observation from the parallel env's observations and the candidates."""
        if self._target_small is None:
            first = par_obs[self.env.possible_agents[0]]
            self._target_small = resize_image(first["target"], self.obs_size)
        return decision_observation(par_obs, self.env.possible_agents, cset, self.feature_shape,
                                    self.obs_size, self._target_small)

    def action_masks(self) -> np.ndarray:
        """Flat bool mask ``(M (C + 1),)``: slots holding a candidate, and wait (MaskablePPO)."""
        if self.env.scene is None:
            raise RuntimeError("call reset() before action_masks()")
        return decision_masks(self._cset, self.n_robots, self.n_candidates)

    def _choice(self, action: Any) -> np.ndarray:
        arr = np.asarray(action)
        m = self.n_robots
        if arr.shape != (m,) or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"action must be {m} integers (a candidate index per robot), got "
                             f"{arr.dtype} array of shape {arr.shape}")
        if arr.min() < 0 or arr.max() > self.wait_index:
            raise ValueError(f"action entries must be in [0, {self.wait_index}] "
                             f"({self.wait_index} = wait), got {arr.tolist()}")
        return arr.astype(np.int64)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Start an episode; MANER is seeded with ``seed`` (as ``maner bench`` seeds it), or
        from the env's generator when ``seed`` is None."""
        super().reset(seed=seed)
        par_obs, par_infos = self.env.reset(seed=seed, options=options)
        policy_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self.generator.reset(par_infos, seed=policy_seed)
        self._target_small = None
        self._cset = self.generator.propose(par_obs)
        first = par_infos[self.env.possible_agents[0]]
        info = {"camera": first["camera"], "robot": first["robot"],
                "n_candidates": tuple(len(c) for c in self._cset.robots)}
        return self.observation(par_obs, self._cset), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """One macro-step: every robot executes its chosen candidate (or waits)."""
        if self.env.scene is None or not self.env.agents or self._cset is None:
            raise RuntimeError("call reset() before step() (the episode is over or not started)")
        choice = self._choice(action)
        cset = self._cset
        empty = sum(int(c < self.wait_index and c >= len(cset.robots[r]))
                    for r, c in enumerate(choice))
        actions = cset.actions(choice)
        self.generator.commit(choice)
        before = self.env.placed
        par_obs, _, terms, truncs, infos = self.env.step(actions)
        agents = self.env.possible_agents
        distance = sum(infos[a]["step_distance_m"] for a in agents)
        duration = max(infos[a].get("step_duration_s", 0.0) for a in agents)
        reward = (float(self.env.placed - before) - self.distance_weight * float(distance)
                  - self.time_weight * float(duration))
        terminated = bool(terms[agents[0]])
        truncated = bool(truncs[agents[0]])
        info: dict[str, Any] = {
            "action_status": tuple(infos[a]["action_status"] for a in agents),
            "choice": tuple(int(c) for c in choice), "empty_choices": empty,
            "maner_choice": bool(np.all(choice == 0)),
        }
        if terminated or truncated:
            info.update(self.env.episode_metrics())
            self._cset = None
        else:
            self._cset = self.generator.propose(par_obs)
            info["n_candidates"] = tuple(len(c) for c in self._cset.robots)
        return self.observation(par_obs, self._cset), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The parallel env's rendering (``rgb_array``: side-by-side current | target)."""
        return self.env.render()

    def close(self) -> None:
        """Release resources."""
        self.env.close()

