"""Run benchmark episodes: one episode = (policy, env configuration, seed) -> one record.

:func:`run_episode` is the unit of work every backend executes (in-process, in a process pool
or as a Ray task). It never raises for a failing policy or env: the failure is recorded in the
episode's ``failure_reason`` so that one bad episode never loses the others.

Timing
------
``inference_time_s`` is the process CPU time (``time.process_time``) spent inside
``policy.reset`` and ``policy.act`` over the episode (policy construction, e.g. loading weights,
is ``policy_init_s`` and not counted), with BLAS/OpenMP and torch limited to one thread (the paper's
"1 CPU"); ``inference_wall_s`` is the wall time of the same calls. ``env_step_wall_s`` is the
wall time spent in ``env.step`` (the env's multi-robot planner σ and the physics), reported
separately. The only wall-clock limit is ``time_limit_s`` (paper: 120 s) on the cumulative
wall time of ``policy.act``: a call that would exceed it is interrupted (``SIGALRM`` where
available, otherwise the limit is checked after each call) and the episode ends with
``failure_reason = "time_limit"``. With ``time_limit_clock="cpu"`` the cap applies to the
process CPU time of ``policy.act`` instead (``SIGPROF``), which is what the paper's "1 CPU"
budget means and is robust to a shared, loaded machine; a wall-clock safety net of
:data:`CPU_CLOCK_WALL_FACTOR` times the limit still stops a policy that blocks.

Certified episodes (``certified=True`` env configs)
---------------------------------------------------
The record carries ``certified`` (the scene came with a witness), ``witness_dt_m`` (the
witness's distance, an upper reference for DT), ``dt_lower_bound_tour`` (the tour bound of
:mod:`maner_agents.bench.lower_bound`, beside the carry-only ``dt_lower_bound``) and
``repeated_states`` (macro-steps that ended in an object/robot arrangement seen before, to
1 cm / 10 cm). An unsolved certified episode is solvable by construction, so it gets a
``failure_cause``: ``"dead_end"`` (some misplaced object can no longer be carried to a target
of its colour by any robot: :func:`maner_env.certify.dead_end_objects` on the final scene;
``stranded_objects`` lists those that placed objects alone wall off,
:func:`maner_env.stranding.stranded_goals`, the rest need a misplaced object cleared first),
else ``"stalled"`` (the policy's ``failure_reason`` starts with ``"stalled"``: it sent every
robot ``wait`` at the end, as the classical baselines report), else ``"livelock"`` (repeated
states), else ``"plan_failures"`` (σ failed some robot-steps),
else ``"other"``. The summary counts them per policy (``failure_causes``).

Move accounting
---------------
The env's move accounting (team totals ``moves_to_target``, ``moves_elsewhere``,
``moves_failed``, ``moves_off_target``, ``moves_retarget``, ``action_status_counts`` and
``moves_by_robot``) goes into the record by :func:`maner_agents.bench.moves.read_moves`.

Failure reasons
---------------
``None`` (success), ``"time_limit"``, ``"max_cycles"`` (the env truncated the episode),
``"terminated"`` (the env ended it without success), ``"policy_error: <exception>"``,
``"invalid_action: <why>"`` (the joint action fails :func:`maner_env.actions.parse_action`;
checked before ``env.step``), ``"env_error: ..."`` (``env.step`` raised on a valid action),
``"policy_init_error: ..."``, ``"reset_error: ..."``. A policy may explain an unsolved end
itself through a ``failure_reason`` attribute (string or ``None``), which then replaces
``max_cycles`` / ``terminated``: the classical baselines report ``"stalled: ..."`` when every
robot waited on an unsolved scene.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from maner_agents.bench.moves import MOVE_FIELDS, read_moves
from maner_agents.bench.results import plain_values
from maner_agents.bench.suites import Suite, config_key
from maner_agents.registry import PolicySpec

__all__ = ["MOVE_FIELDS", "TIMING_FIELDS", "EpisodeTask", "RunSpec", "run_episode",
           "single_thread_env"]

#: Record fields that measure time (they differ between runs of the same episode; every other
#: field is deterministic given the episode's policy, config and seed).
TIMING_FIELDS: tuple[str, ...] = (
    "inference_time_s", "inference_wall_s", "env_step_wall_s", "policy_init_s", "reset_s",
    "lower_bound_s", "wall_s",
)

#: Clocks the per-episode inference time limit can use.
TIME_LIMIT_CLOCKS: tuple[str, ...] = ("wall", "cpu")

#: With ``time_limit_clock="cpu"``, the wall-clock safety net is this many times the limit.
CPU_CLOCK_WALL_FACTOR = 10.0

#: Hard cap on macro-steps per episode in case an env never ends (env truncation comes first).
MAX_STEPS_GUARD = 100_000

#: Environment variables that pin native thread pools to one thread (set in worker processes
#: before numpy/torch are imported).
SINGLE_THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


def single_thread_env() -> None:
    """Set :data:`SINGLE_THREAD_ENV` in ``os.environ`` (worker initialiser)."""
    os.environ.update(SINGLE_THREAD_ENV)


def package_version() -> str:
    """Installed version of the package (``maner_agents.__version__``)."""
    from maner_agents import __version__

    return __version__


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run (picklable; sent to workers).

    Attributes
    ----------
    policy : PolicySpec
        How to build the policy (its ``name`` labels the record).
    config : dict
        Env keyword arguments for :func:`maner_env.parallel_env` (JSON-safe values).
    seed : int
        Episode seed (env reset seed and policy seed).
    episode_index : int
        Index of the episode within its configuration.
    time_limit_s : float
        Cap on the cumulative time of ``policy.act``.
    lower_bound : bool
        Compute the oracle DT lower bound from the initial scene.
    config_key : str
        Canonical key of ``config`` (computed when empty).
    time_limit_clock : {"wall", "cpu"}
        Which clock ``time_limit_s`` applies to.
    """

    policy: PolicySpec
    config: Mapping[str, Any]
    seed: int
    episode_index: int = 0
    time_limit_s: float = 120.0
    lower_bound: bool = True
    config_key: str = field(default="")
    time_limit_clock: str = "wall"

    def __post_init__(self) -> None:
        if self.time_limit_clock not in TIME_LIMIT_CLOCKS:
            raise ValueError(f"time_limit_clock must be one of {TIME_LIMIT_CLOCKS}, "
                             f"got {self.time_limit_clock!r}")
        if not self.config_key:
            object.__setattr__(self, "config_key", config_key(self.config))

    @property
    def key(self) -> tuple[str, str, int]:
        """``(policy, config_key, seed)``, the identity of the episode's record."""
        return (self.policy.name, self.config_key, int(self.seed))


@dataclass(frozen=True)
class RunSpec:
    """A suite with its policy tokens resolved to :class:`PolicySpec` objects.

    Attributes
    ----------
    suite : Suite
        What to run.
    policies : tuple of PolicySpec
        One per ``suite.policies`` entry, in the same order (labels must be unique).
    lower_bound : bool
        Record the oracle DT lower bound per episode.
    """

    suite: Suite
    policies: tuple[PolicySpec, ...]
    lower_bound: bool = True

    def __post_init__(self) -> None:
        names = [p.name for p in self.policies]
        if len(set(names)) != len(names):
            raise ValueError(f"policy labels must be unique, got {names}; use LABEL=... tokens")

    @classmethod
    def from_suite(cls, suite: Suite, lower_bound: bool = True) -> RunSpec:
        """Resolve every policy token of ``suite`` with :func:`maner_agents.registry.resolve`."""
        from maner_agents.registry import resolve

        return cls(suite, tuple(resolve(t) for t in suite.policies), lower_bound)

    @property
    def policy_names(self) -> list[str]:
        """Result labels in suite order."""
        return [p.name for p in self.policies]

    @property
    def reference(self) -> str:
        """Reference policy label for paired ratios."""
        ref = self.suite.reference
        if ref is not None:
            return ref
        names = self.policy_names
        return "maner" if "maner" in names else names[0]

    def tasks(self) -> list[EpisodeTask]:
        """All episodes, config-major then seed then policy (so paired episodes finish close)."""
        out: list[EpisodeTask] = []
        for config in self.suite.configs():
            ck = config_key(config)
            for i, seed in enumerate(self.suite.seeds(config)):
                for spec in self.policies:
                    out.append(EpisodeTask(spec, config, seed, i, self.suite.time_limit_s,
                                           self.lower_bound, ck,
                                           self.suite.time_limit_clock))
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe run specification (``run.json``)."""
        suite = self.suite.to_dict()
        suite["reference"] = self.reference
        return {
            "suite": suite,
            "policies": {p.name: {"entry_point": p.entry_point, "kwargs": p.kwargs_dict}
                         for p in self.policies},
            "configs": self.suite.configs(),
            "lower_bound": self.lower_bound,
            "version": package_version(),
        }


class _TimeLimitExceeded(BaseException):
    """Raised inside ``policy.act`` by the alarm (a BaseException so ``except Exception``
    in policy code does not swallow it)."""


@contextlib.contextmanager
def _alarm(wall_s: float, cpu_s: float | None = None) -> Iterator[None]:
    """Interrupt the block with :class:`_TimeLimitExceeded` after ``wall_s`` seconds of wall
    time (``SIGALRM``) or ``cpu_s`` seconds of process CPU time (``SIGPROF``). Main thread on
    POSIX only; elsewhere a no-op and the caller checks the elapsed time after the block."""
    usable = hasattr(signal, "setitimer") and (
        threading.current_thread() is threading.main_thread())
    if not usable:
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise _TimeLimitExceeded

    timers = [(signal.SIGALRM, signal.ITIMER_REAL, wall_s)]
    if cpu_s is not None:
        timers.append((signal.SIGPROF, signal.ITIMER_PROF, cpu_s))
    timers = [t for t in timers if math.isfinite(t[2])]
    previous = [(sig, signal.signal(sig, handler)) for sig, _, _ in timers]
    for _, which, seconds in timers:
        signal.setitimer(which, max(seconds, 1e-3))
    try:
        yield
    finally:
        for _, which, _ in timers:
            signal.setitimer(which, 0.0)
        for sig, handler_before in previous:
            signal.signal(sig, handler_before)


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Limit BLAS/OpenMP pools (threadpoolctl) and torch (if imported) to one thread."""
    torch = sys.modules.get("torch")
    old_torch = torch.get_num_threads() if torch is not None else None
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn
        limiter: Any = contextlib.nullcontext()
    else:
        limiter = threadpool_limits(limits=1)
    with limiter:
        if torch is not None:
            torch.set_num_threads(1)
        try:
            yield
        finally:
            if torch is not None and old_torch is not None:
                torch.set_num_threads(old_torch)


def _limit_torch() -> None:
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def _describe(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= 500 else text[:497] + "..."


def _tb_tail(limit: int = 2000) -> str:
    tb = traceback.format_exc()
    return tb[-limit:]


def _first_info(infos: Mapping[str, Any] | None) -> dict[str, Any]:
    if not infos:
        return {}
    for value in infos.values():
        if isinstance(value, Mapping):
            return dict(value)
    return {}


def _env_tolerance(env: Any, config: Mapping[str, Any]) -> float:
    cfg = getattr(getattr(env, "unwrapped", env), "config", None)
    tol = getattr(cfg, "success_tol", None)
    if tol is None:
        from maner_env.config import EnvConfig

        tol = EnvConfig.from_kwargs(**dict(config)).success_tol
    return float(tol)


def _env_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}


def run_episode(task: EpisodeTask) -> dict[str, Any]:
    """Run one episode and return its record (see :mod:`maner_agents.bench.results`).

    Never raises for policy or env failures (they become ``failure_reason``); only
    ``KeyboardInterrupt``/``SystemExit`` propagate.
    """
    t_start = time.perf_counter()
    cfg = dict(task.config)
    record: dict[str, Any] = {
        "policy": task.policy.name,
        "policy_entry_point": task.policy.entry_point,
        "policy_kwargs": task.policy.kwargs_dict,
        "n_agents": cfg.get("n_agents"),
        "n_objects": cfg.get("n_objects"),
        "task": cfg.get("task", "mixed"),
        "seed": int(task.seed),
        "episode_index": int(task.episode_index),
        "config_key": task.config_key,
        "config": cfg,
        "placed": 0,
        "n_targets": cfg.get("n_objects"),
        "success": False,
        "distance_m": None,
        "completion_time_s": None,
        "inference_time_s": 0.0,
        "inference_wall_s": 0.0,
        "env_step_wall_s": 0.0,
        "policy_init_s": None,
        "steps": 0,
        "act_calls": 0,
        "dt_lower_bound": None,
        "dt_lower_bound_tour": None,
        "certified": False,
        "repeated_states": 0,
        "failure_reason": None,
        "version": package_version(),
    }
    env = None
    policy = None
    try:
        with _one_thread():
            env, obs, infos = _reset(task, cfg, record)
            if env is None:
                return _finish(record, t_start)
            policy = _make_policy(task, record)
            if policy is None:
                return _finish(record, t_start)
            _loop(task, env, policy, obs, infos, record)
    finally:
        if policy is not None and hasattr(policy, "close"):
            with contextlib.suppress(Exception):
                policy.close()
        if env is not None:
            with contextlib.suppress(Exception):
                env.close()
    return _finish(record, t_start)


def _finish(record: dict[str, Any], t_start: float) -> dict[str, Any]:
    record["wall_s"] = time.perf_counter() - t_start
    return record


def _reset(task: EpisodeTask, cfg: dict[str, Any],
           record: dict[str, Any]) -> tuple[Any, Any, Any]:
    t0 = time.perf_counter()
    try:
        import maner_env

        env = maner_env.parallel_env(**_env_kwargs(cfg))
        obs, infos = env.reset(seed=int(task.seed))
        record["reset_s"] = time.perf_counter() - t0
        scene = env.unwrapped.scene
        record["n_targets"] = int(len(scene.target_positions))
        record["scene_task"] = getattr(scene, "task", None)
        env_cfg = getattr(env.unwrapped, "config", None)
        if env_cfg is not None and hasattr(env_cfg, "to_dict"):
            record["env_config"] = env_cfg.to_dict()
    except Exception as exc:
        record["failure_reason"] = f"reset_error: {_describe(exc)}"
        record["error_traceback"] = _tb_tail()
        return None, None, None
    if task.lower_bound:
        t0 = time.perf_counter()
        try:
            from maner_agents.bench.lower_bound import dt_tour_bound

            tour = dt_tour_bound(scene, _env_tolerance(env, cfg))
            record["dt_lower_bound"] = tour.carry
            record["dt_lower_bound_tour"] = tour.value
        except Exception as exc:  # the bound is informative only; never fail the episode
            record["dt_lower_bound_error"] = _describe(exc)
        record["lower_bound_s"] = time.perf_counter() - t0
    record["placed_initial"] = _placed_now(env, cfg)
    witness = getattr(scene, "witness", None)
    if witness is not None:
        record["certified"] = True
        record["witness_dt_m"] = float(witness.distance_m)
        record["witness_steps"] = len(witness)
    return env, obs, infos


def _make_policy(task: EpisodeTask, record: dict[str, Any]) -> Any:
    t0 = time.perf_counter()
    try:
        policy = task.policy.make()
    except Exception as exc:
        record["failure_reason"] = f"policy_init_error: {_describe(exc)}"
        record["error_traceback"] = _tb_tail()
        return None
    finally:
        record["policy_init_s"] = time.perf_counter() - t0
    return policy


def _placed_now(env: Any, cfg: Mapping[str, Any]) -> int | None:
    try:
        from maner_env.matching import placed_count

        return int(placed_count(env.unwrapped.scene, _env_tolerance(env, cfg)))
    except Exception:
        return None


def _check_actions(env: Any, actions: Any) -> str | None:
    """Why ``actions`` is not a valid joint action (``None`` if valid), without stepping.

    Separates policy bugs (``invalid_action``) from env failures (``env_error``): the env raises
    ``ValueError`` for both malformed actions and internal problems.
    """
    if not isinstance(actions, Mapping):
        return f"actions must be a dict agent -> action, got {type(actions).__name__}"
    try:
        from maner_env.actions import parse_action
    except ImportError:  # pragma: no cover - part of this distribution
        return None
    agents = set(getattr(env, "possible_agents", actions))
    size = int(getattr(getattr(env.unwrapped, "config", None), "image_size", 0) or 0)
    for agent, action in actions.items():
        if agent not in agents:
            return f"unknown agent {agent!r}; agents are {sorted(agents)}"
        if size:
            try:
                parse_action(agent, action, size)
            except (ValueError, TypeError) as exc:
                return _describe(exc)
    return None


def _privileged_scene(env: Any) -> Any:
    scene = env.unwrapped.scene
    return scene.copy() if hasattr(scene, "copy") else scene


def _loop(task: EpisodeTask, env: Any, policy: Any, obs: Any, infos: Any,
          record: dict[str, Any]) -> None:
    from maner_agents.policy import is_privileged

    privileged = is_privileged(policy)
    seen: set[bytes] = set()
    cpu = 0.0
    wall = 0.0
    step_wall = 0.0
    steps = 0
    last_infos: Mapping[str, Any] = infos or {}
    terminated = truncated = False
    on_cpu = task.time_limit_clock == "cpu"
    limit = task.time_limit_s

    def alarm() -> contextlib.AbstractContextManager[None]:
        if on_cpu:
            return _alarm(CPU_CLOCK_WALL_FACTOR * limit - wall, limit - cpu)
        return _alarm(limit - wall)

    def over() -> bool:
        return cpu > limit if on_cpu else wall > limit

    try:
        _limit_torch()
        t0c, t0w = time.process_time(), time.perf_counter()
        try:
            with alarm():
                policy.reset(infos, seed=int(task.seed))
                if privileged:
                    policy.set_scene(_privileged_scene(env))
        finally:
            cpu += time.process_time() - t0c
            wall += time.perf_counter() - t0w
        if over():
            raise _TimeLimitExceeded
        while env.agents and steps < MAX_STEPS_GUARD:
            if privileged:
                policy.set_scene(_privileged_scene(env))
            _limit_torch()
            t0c, t0w = time.process_time(), time.perf_counter()
            try:
                with alarm():
                    actions = policy.act(obs)
            finally:
                cpu += time.process_time() - t0c
                wall += time.perf_counter() - t0w
                record["act_calls"] += 1
            if over() or (on_cpu and wall > CPU_CLOCK_WALL_FACTOR * limit):
                raise _TimeLimitExceeded
            problem = _check_actions(env, actions)
            if problem is not None:
                record["failure_reason"] = f"invalid_action: {problem}"
                return
            t0w = time.perf_counter()
            try:
                obs, _rew, terms, truncs, last_infos = env.step(actions)
            except Exception as exc:
                record["failure_reason"] = f"env_error: {_describe(exc)}"
                record["error_traceback"] = _tb_tail()
                return
            finally:
                step_wall += time.perf_counter() - t0w
            steps += 1
            _note_state(env, seen, record)
            terminated = bool(terms) and all(bool(v) for v in terms.values())
            truncated = bool(truncs) and all(bool(v) for v in truncs.values())
            if terminated or truncated:
                break
    except _TimeLimitExceeded:
        record["failure_reason"] = "time_limit"
    except Exception as exc:
        record["failure_reason"] = f"policy_error: {_describe(exc)}"
        record["error_traceback"] = _tb_tail()
    finally:
        record["inference_time_s"] = cpu
        record["inference_wall_s"] = wall
        record["env_step_wall_s"] = step_wall
        record["steps"] = steps
        _read_metrics(env, task, last_infos, record, terminated, truncated)
        read_moves(env, last_infos, record)
        _policy_reason(policy, record)
        _failure_cause(env, task, record)


def _policy_reason(policy: Any, record: dict[str, Any]) -> None:
    """Let the policy name why an unsolved episode ran out (``policy.failure_reason``, e.g.
    ``"stalled: ..."``): it replaces the env's ``max_cycles`` / ``terminated`` / ``incomplete``."""
    if record.get("success") or record.get("failure_reason") not in (
            "max_cycles", "terminated", "incomplete"):
        return
    try:
        why = getattr(policy, "failure_reason", None)
    except Exception:
        return
    if isinstance(why, str) and why:
        record["failure_reason"] = why


def _note_state(env: Any, seen: set[bytes], record: dict[str, Any]) -> None:
    """Count a macro-step that ends in an arrangement seen before (objects to 1 cm, robots to
    10 cm): the livelock signal of a certified episode."""
    import numpy as np

    scene = getattr(env.unwrapped, "scene", None)
    if scene is None:
        return
    key = (np.round(np.asarray(scene.object_positions) / 0.01).astype(np.int64).tobytes()
           + np.round(np.asarray(scene.robot_poses)[:, :2] / 0.1).astype(np.int64).tobytes())
    if key in seen:
        record["repeated_states"] = int(record.get("repeated_states") or 0) + 1
    seen.add(key)


def _failure_cause(env: Any, task: EpisodeTask, record: dict[str, Any]) -> None:
    """``failure_cause`` of an unsolved certified episode (see the module docstring)."""
    if record.get("success") or not record.get("certified"):
        return
    cause = "other"
    try:
        from maner_env.certify import dead_end_objects
        from maner_env.stranding import stranded_goals

        tol = _env_tolerance(env, task.config)
        dead = dead_end_objects(env.unwrapped.scene, tol)
        record["stranded_objects"] = list(stranded_goals(env.unwrapped.scene, tol).objects)
    except Exception as exc:  # informative only; never fail the episode
        record["failure_cause_error"] = _describe(exc)
        dead = []
    if dead:
        cause = "dead_end"
        record["dead_end_objects"] = dead
    elif str(record.get("failure_reason") or "").startswith("stalled"):
        cause = "stalled"
    elif int(record.get("repeated_states") or 0) > 0:
        cause = "livelock"
    elif int(record.get("plan_failures") or 0) > 0:
        cause = "plan_failures"
    record["failure_cause"] = cause


#: Episode-end info keys copied into the record when the env provides them.
_INFO_FIELDS: tuple[str, ...] = (
    "placed", "n_targets", "success", "distance_m", "completion_time_s", "collisions",
    "plan_failures", "waits",
)


def _read_metrics(env: Any, task: EpisodeTask, last_infos: Mapping[str, Any],
                  record: dict[str, Any], terminated: bool, truncated: bool) -> None:
    info = _first_info(last_infos)
    metrics = dict(info.get("episode", {})) if isinstance(info.get("episode"), Mapping) else {}
    metrics.update({k: info[k] for k in _INFO_FIELDS if k in info})
    if "placed" not in metrics or "distance_m" not in metrics:
        metrics = {**_live_metrics(env, task), **metrics}
    for key in _INFO_FIELDS:
        if key in metrics and metrics[key] is not None:
            value = metrics[key]
            record[key] = (value if isinstance(value, bool | int | float | str)
                           else plain_values(value))
    placed = record.get("placed")
    n_targets = record.get("n_targets")
    ok = placed is not None and n_targets is not None and int(placed) >= int(n_targets)
    reason = record.get("failure_reason")
    record["success"] = bool(ok and reason is None)
    if record["success"]:
        return
    if reason is None:
        if truncated:
            record["failure_reason"] = "max_cycles"
        elif terminated:
            record["failure_reason"] = "terminated"
        else:
            record["failure_reason"] = "incomplete"


def _live_metrics(env: Any, task: EpisodeTask) -> dict[str, Any]:
    """Metrics read from the env when the episode ended early (no episode-end infos)."""
    out: dict[str, Any] = {}
    placed = _placed_now(env, task.config)
    if placed is not None:
        out["placed"] = placed
    base = getattr(env, "unwrapped", env)
    for attr in ("episode_metrics", "metrics"):
        fn = getattr(base, attr, None)
        try:
            value = fn() if callable(fn) else fn
        except Exception:
            continue
        if isinstance(value, Mapping):
            for key in ("distance_m", "completion_time_s"):
                if key in value:
                    out[key] = value[key]
            break
    return out
