"""``run_benchmark``: the whole job behind ``maner bench`` as one function call.

>>> from maner_agents.bench import get_suite, run_benchmark
>>> summary = run_benchmark(get_suite("quick"), "results/quick")        # doctest: +SKIP

Steps: store/check ``DIR/run.json``; repair a torn tail of ``DIR/episodes.jsonl``; skip the
``(policy, config, seed)`` episodes already recorded; run the rest on the chosen backend,
appending each record as it finishes; then recompute ``summary.json``, the tables and the plots
from ``episodes.jsonl`` (so a resumed run reports on everything, old and new).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maner_agents.bench.backends import run_tasks
from maner_agents.bench.results import ResultsDir, episode_key
from maner_agents.bench.runner import RunSpec
from maner_agents.bench.suites import Suite
from maner_agents.bench.summary import summarize

__all__ = ["BenchReport", "report", "run_benchmark"]


@dataclass(frozen=True)
class BenchReport:
    """What :func:`run_benchmark` did.

    Attributes
    ----------
    out_dir : Path
        The results directory.
    n_planned, n_skipped, n_run : int
        Episodes of the spec, already recorded (skipped) and run now.
    summary : dict
        The content of ``summary.json``.
    files : tuple of Path
        Everything written (summary, tables, plots).
    """

    out_dir: Path
    n_planned: int
    n_skipped: int
    n_run: int
    summary: dict[str, Any]
    files: tuple[Path, ...]


def run_benchmark(suite: Suite | RunSpec, out_dir: str | os.PathLike[str], *,
                  backend: str = "local", workers: int | None = None,
                  ray_address: str | None = None, extend: bool = False, progress: bool = True,
                  plots: bool = True, retry_errors: bool = False,
                  on_record: Callable[[dict[str, Any]], None] | None = None,
                  html: bool = False, gifs: bool = True) -> BenchReport:
    """Run (or resume) a benchmark and write its results into ``out_dir``.

    Parameters
    ----------
    suite : Suite or RunSpec
        What to run (a :class:`Suite` has its policy tokens resolved with the registry).
    out_dir : path
        Results directory (see :mod:`maner_agents.bench.results`).
    backend : {"local", "ray"}
        Execution backend (:mod:`maner_agents.bench.backends`).
    workers : int, optional
        Parallel episodes (default: number of cores).
    ray_address : str, optional
        Existing Ray cluster to use.
    extend : bool
        Accept a changed run specification in an existing ``out_dir``.
    progress : bool
        tqdm progress bar.
    plots : bool
        Write the PNG figures.
    retry_errors : bool
        Re-run recorded episodes whose ``failure_reason`` is an error (policy/env/init/reset
        errors; not time limits or max_cycles). The new record replaces the old one.
    on_record : callable, optional
        Called with each new record after it is saved.
    html : bool
        Also write the self-contained ``report.html`` (:mod:`maner_agents.bench.html`).
    gifs : bool
        Put one replayed episode GIF per policy into ``report.html``.

    Returns
    -------
    BenchReport

    Raises
    ------
    maner_agents.bench.results.SpecMismatchError
        ``out_dir`` holds a different run and ``extend`` is False.
    """
    spec = suite if isinstance(suite, RunSpec) else RunSpec.from_suite(suite)
    results = ResultsDir(out_dir)
    results.check_spec(spec.to_dict(), extend=extend)
    results.repair()
    records = results.load_records()
    done = {episode_key(r) for r in records
            if not (retry_errors and _is_error(r.get("failure_reason")))}
    tasks = spec.tasks()
    todo = [t for t in tasks if t.key not in done]

    def save(record: dict[str, Any]) -> None:
        results.append(record)
        if on_record is not None:
            on_record(record)

    # Paired policies share their certified scenes: each is certified once per run (the
    # on-disk cache of maner_env.certify, in the results directory unless set already).
    cache_var = "MANER_CERTIFY_CACHE"
    set_cache = cache_var not in os.environ
    if set_cache:
        os.environ[cache_var] = str(Path(results.path) / "certified-scenes")
    try:
        n_run = run_tasks(todo, save, backend=backend, workers=workers,
                          ray_address=ray_address, progress=progress, desc=spec.suite.name,
                          done_before=len(tasks) - len(todo))
    finally:
        if set_cache:
            os.environ.pop(cache_var, None)
    summary, files = report(results, spec, plots=plots, html=html, gifs=gifs)
    planned = {t.key for t in tasks}
    return BenchReport(results.path, len(tasks), len(planned & done), n_run, summary, files)


#: failure_reason classes that --retry-errors re-runs.
ERROR_REASONS = frozenset({"policy_error", "env_error", "policy_init_error", "reset_error"})


def _is_error(reason: Any) -> bool:
    return bool(reason) and str(reason).split(":", 1)[0] in ERROR_REASONS


def report(results: ResultsDir | str | os.PathLike[str], spec: RunSpec | None = None,
           plots: bool = True, html: bool = False,
           gifs: bool = True) -> tuple[dict[str, Any], tuple[Path, ...]]:
    """Recompute ``summary.json``, tables and plots of a results directory from its records.

    Without ``spec``, the policy order, reference and tables come from ``DIR/run.json`` when it
    exists (else sorted names, the default reference and Tables I-III). ``html`` also writes
    ``report.html`` (with one replayed episode GIF per policy unless ``gifs`` is False).
    """
    if not isinstance(results, ResultsDir):
        results = ResultsDir(results)
    records = results.load_records()
    stored = results.load_spec() or {}
    suite_d = stored.get("suite", {})
    if spec is not None:
        policies = spec.policy_names
        reference = spec.reference
        which = list(spec.suite.tables) or ["I", "II", "III"]
    else:
        policies = _stored_order(stored) or None
        reference = suite_d.get("reference")
        which = suite_d.get("tables") or ["I", "II", "III"]
    summary = summarize(records, reference=reference, policies=policies)
    results.write_summary(summary)
    from maner_agents.bench.tables import write_tables

    files = [results.summary_path]
    files += write_tables(results.path, records, summary["policies"], summary, which)
    if plots:
        from maner_agents.bench.plots import write_plots

        files += write_plots(results.path, records, summary["policies"])
    if html:
        from maner_agents.bench.html import write_html_report

        files.append(write_html_report(results.path, records, summary["policies"], summary,
                                       which, spec.to_dict() if spec is not None else stored,
                                       gifs=gifs))
    return summary, tuple(files)


def _stored_order(stored: dict[str, Any]) -> list[str]:
    """Policy labels of ``run.json`` in the suite's order (its ``policies`` map may be sorted):
    a label comes where its token (``label`` or ``label=...``) stands in ``suite.policies``."""
    labels = list(stored.get("policies", {}))
    tokens = [str(t) for t in stored.get("suite", {}).get("policies", [])]

    def position(label: str) -> int:
        for i, token in enumerate(tokens):
            if token == label or token.split("=", 1)[0] == label or token.startswith(
                    f"{label}["):
                return i
        return len(tokens)

    return sorted(labels, key=position)


def missing_episodes(results: ResultsDir, spec: RunSpec) -> list[tuple[str, str, int]]:
    """Keys of the spec's episodes not yet recorded in ``results``."""
    done = {episode_key(r) for r in results.load_records()}
    return [t.key for t in spec.tasks() if t.key not in done]
