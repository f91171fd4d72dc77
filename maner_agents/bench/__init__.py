"""The benchmark harness behind ``maner bench`` (paper section V: SR, DT, CT, IT).

Modules
-------
:mod:`~maner_agents.bench.suites`
    :class:`Suite` definitions (``quick``, ``table1-2``, ``table3``, ``ablation``) and seeds.
:mod:`~maner_agents.bench.runner`
    :func:`run_episode`: one (policy, config, seed) episode -> one record.
:mod:`~maner_agents.bench.backends`
    Local process pool and Ray execution, streaming records back.
:mod:`~maner_agents.bench.results`
    ``episodes.jsonl`` / ``summary.json`` / ``run.json`` with atomic writes and resume.
:mod:`~maner_agents.bench.summary`
    The metric definitions, confidence intervals and paired figures.
:mod:`~maner_agents.bench.tables`, :mod:`~maner_agents.bench.plots`
    Paper-style tables (Markdown/CSV) and figures.
:mod:`~maner_agents.bench.lower_bound`
    Oracle lower bound on DT per episode.
:mod:`~maner_agents.bench.api`
    :func:`run_benchmark`, the whole job as one call.
"""

from __future__ import annotations

from maner_agents.bench.api import BenchReport, report, run_benchmark
from maner_agents.bench.results import ResultsDir, SpecMismatchError
from maner_agents.bench.runner import EpisodeTask, RunSpec, run_episode
from maner_agents.bench.suites import SUITES, Suite, episode_seed, get_suite, list_suites
from maner_agents.bench.summary import summarize, summarize_file

__all__ = [
    "SUITES",
    "BenchReport",
    "EpisodeTask",
    "ResultsDir",
    "RunSpec",
    "SpecMismatchError",
    "Suite",
    "episode_seed",
    "get_suite",
    "list_suites",
    "report",
    "run_benchmark",
    "run_episode",
    "summarize",
    "summarize_file",
]
