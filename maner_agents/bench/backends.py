"""Execution backends: run :class:`~maner_agents.bench.runner.EpisodeTask` lists, stream records.

``local`` (default)
    ``workers == 1``: episodes run one after another in this process. ``workers > 1``: a
    :class:`concurrent.futures.ProcessPoolExecutor` with the ``forkserver`` start method
    (``spawn`` where unavailable; never ``fork``, which is unsafe with threads and torch), each
    worker pinned to one BLAS/OpenMP/torch thread. ``max_tasks_per_child`` is left unlimited so
    imports (torch, weights caches) are paid once per worker.
``ray``
    One Ray task per episode (``num_cpus=1``) on a local Ray instance started for the run or
    on the cluster at ``ray_address``. Needs the optional extra ``pip install 'maner-gym[ray]'``;
    every node must have the package importable. Results are identical to ``local`` for the
    same seeds because each episode builds its own env and policy from the seed.

Records are handed to ``on_record`` in the parent process as episodes finish (the caller appends
them to ``episodes.jsonl`` immediately), so an interrupted run keeps everything finished so far.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from maner_agents.bench.runner import SINGLE_THREAD_ENV, EpisodeTask, run_episode, single_thread_env

__all__ = ["BACKENDS", "BackendError", "default_workers", "outcome_label", "run_tasks"]

BACKENDS: tuple[str, ...] = ("local", "ray")

OnRecord = Callable[[dict[str, Any]], None]


class BackendError(RuntimeError):
    """A backend cannot run (missing optional dependency, dead workers, ...)."""


#: failure_reason classes of an episode that ran to its end without solving the task.
UNSOLVED_REASONS = frozenset({"max_cycles", "time_limit", "terminated", "incomplete",
                              "stalled"})


def outcome_label(record: dict[str, Any]) -> str:
    """``"solved"``, ``"unsolved (max_cycles)"`` (or another end of a normal episode) or
    ``"error (policy_error)"``: how the progress bar and the report name an episode's end."""
    if record.get("success"):
        return "solved"
    reason = str(record.get("failure_reason") or "incomplete").split(":", 1)[0]
    return f"unsolved ({reason})" if reason in UNSOLVED_REASONS else f"error ({reason})"


def default_workers() -> int:
    """Number of CPU cores available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def run_tasks(tasks: Sequence[EpisodeTask], on_record: OnRecord, *, backend: str = "local",
              workers: int | None = None, ray_address: str | None = None,
              progress: bool = True, desc: str = "episodes", done_before: int = 0) -> int:
    """Run ``tasks`` and call ``on_record(record)`` in this process as each finishes.

    Parameters
    ----------
    tasks : sequence of EpisodeTask
        Episodes to run.
    on_record : callable
        Receives each finished episode record.
    backend : {"local", "ray"}
        Execution backend.
    workers : int, optional
        Parallel episodes (default :func:`default_workers`; Ray: CPUs of the local instance).
    ray_address : str, optional
        Address of an existing Ray cluster (``"auto"``, ``"ray://host:10001"``...).
    progress : bool
        Show a tqdm progress bar on stderr.
    desc : str
        Progress bar label.
    done_before : int
        Episodes of the run already recorded (the bar counts from there up to
        ``done_before + len(tasks)``).

    Returns
    -------
    int
        Number of records delivered.

    Raises
    ------
    ValueError
        Unknown backend or ``workers < 1``.
    BackendError
        Ray requested but not installed, or worker processes died (finished episodes are
        already delivered; re-running resumes the rest).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if workers is None:
        workers = default_workers()
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if not tasks:
        return 0
    from tqdm.auto import tqdm

    bar = tqdm(total=done_before + len(tasks), initial=done_before, desc=desc, unit="ep",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    outcomes: Counter[str] = Counter()

    def deliver(record: dict[str, Any]) -> None:
        on_record(record)
        bar.update(1)
        outcomes[outcome_label(record)] += 1
        bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())),
                            refresh=False)

    try:
        if backend == "ray":
            return _run_ray(tasks, deliver, workers, ray_address)
        if workers == 1:
            for task in tasks:
                deliver(run_episode(task))
            return len(tasks)
        return _run_pool(tasks, deliver, workers)
    finally:
        bar.close()


def _mp_context() -> multiprocessing.context.BaseContext:
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def _run_pool(tasks: Sequence[EpisodeTask], deliver: OnRecord, workers: int) -> int:
    done = 0
    ctx = _mp_context()
    crashed: list[EpisodeTask] = []
    # Children inherit os.environ when they start (lazily, on submit): pin native thread pools
    # for the pool's lifetime so numpy/torch load single-threaded there.
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                               initializer=single_thread_env)
    try:
        pending: dict[Future[dict[str, Any]], EpisodeTask] = {
            pool.submit(run_episode, t): t for t in tasks}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                task = pending.pop(fut)
                try:
                    record = fut.result()
                except BrokenProcessPool:
                    crashed.append(task)
                    continue
                deliver(record)
                done += 1
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if crashed:
        raise BackendError(
            f"a worker process died (e.g. killed or crashed in native code); {len(crashed)} "
            f"episode(s) were not recorded (first: policy {crashed[0].policy.name!r}, seed "
            f"{crashed[0].seed}). Finished episodes are saved: re-run the same command to resume."
        )
    return done


def _ray_pythonpath() -> str:
    """PYTHONPATH for Ray workers so that an uninstalled checkout is importable too."""
    root = str(Path(__file__).resolve().parents[2])
    parts = [root, *[p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]]
    return os.pathsep.join(dict.fromkeys(parts))


def _run_ray(tasks: Sequence[EpisodeTask], deliver: OnRecord, workers: int,
             address: str | None) -> int:
    try:
        import ray
    except ImportError as exc:
        raise BackendError(
            "--backend ray needs Ray: install the optional extra with "
            "pip install 'maner-gym[ray]'"
        ) from exc
    started = False
    if not ray.is_initialized():
        env_vars = {**SINGLE_THREAD_ENV, "PYTHONPATH": _ray_pythonpath()}
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "runtime_env": {"env_vars": env_vars}}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except Exception as exc:
            raise BackendError(f"could not start or connect to Ray "
                               f"(address={address!r}): {type(exc).__name__}: {exc}") from exc
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_episode)
        refs = {remote.remote(t): t for t in tasks}
        done = 0
        lost: list[EpisodeTask] = []
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                task = refs.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception:  # worker died (run_episode itself never raises)
                    lost.append(task)
                    continue
                deliver(record)
                done += 1
        if lost:
            raise BackendError(
                f"{len(lost)} Ray task(s) died without a result (first: policy "
                f"{lost[0].policy.name!r}, seed {lost[0].seed}); finished episodes are saved: "
                f"re-run the same command to resume."
            )
        return done
    finally:
        if started:
            ray.shutdown()
