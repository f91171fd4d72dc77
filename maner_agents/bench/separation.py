"""Does a run tell its policies apart? Paired 95 % intervals per pair of policies.

For every pair of policies ``(a, b)`` of a run, pooled over the run's configurations and paired
by episode (the same ``(config_key, seed)`` scene for both):

``sr_diff``
    ``SR(a) - SR(b)`` in percentage points: the mean over the shared episodes of the difference
    of ``placed / n_targets``, percentile-bootstrap 95 % CI over episodes.
``dt_ratio``
    ``mean DT(a) / mean DT(b)`` on the episodes both solved (ratio of means, paired bootstrap
    95 % CI).

A pair is *separated* when either interval excludes "no difference" (0 for ``sr_diff``, 1 for
``dt_ratio``). A run whose pairs are not all separated is only indicative:
:func:`verdict` says so in one line (``tables.md`` and the ``maner bench`` console print it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import combinations
from typing import Any

from maner_agents.bench.summary import (
    N_BOOT,
    bootstrap_mean_ci,
    bootstrap_ratio_ci,
    placed_fraction,
    stat_rng,
)

__all__ = ["Separation", "pairwise_separation", "verdict"]

Separation = dict[str, Any]


def _by_scene(records: Sequence[Mapping[str, Any]], policy: str) -> dict[tuple[str, int], Any]:
    return {(str(r.get("config_key")), int(r["seed"])): r for r in records
            if str(r["policy"]) == policy}


def _excludes(stat: Mapping[str, Any], null: float) -> bool:
    lo, hi = stat.get("ci_low"), stat.get("ci_high")
    return lo is not None and hi is not None and stat.get("n", 0) > 1 and (lo > null or hi < null)


def pairwise_separation(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
                        n_boot: int = N_BOOT) -> list[Separation]:
    """One entry per pair of ``policies`` (in order): paired SR difference and DT ratio.

    Parameters
    ----------
    records : sequence of dict
        De-duplicated episode records (``policy``, ``config_key``, ``seed``, ``placed``,
        ``n_targets``, ``success``, ``distance_m``).
    policies : sequence of str
        Policies to compare (pairs in this order: ``(p0, p1), (p0, p2), (p1, p2), ...``).
    n_boot : int
        Bootstrap resamples.

    Returns
    -------
    list of dict
        ``{"a", "b", "n_episodes", "sr_diff", "dt_ratio", "separated_sr", "separated_dt",
        "separated"}``; ``sr_diff`` is a :func:`~maner_agents.bench.summary.bootstrap_mean_ci`
        dict (percentage points), ``dt_ratio`` a
        :func:`~maner_agents.bench.summary.bootstrap_ratio_ci` dict.
    """
    out: list[Separation] = []
    scenes = {p: _by_scene(records, p) for p in policies}
    for a, b in combinations(policies, 2):
        keys = sorted(set(scenes[a]) & set(scenes[b]))
        diffs = [100.0 * (placed_fraction(scenes[a][k]) - placed_fraction(scenes[b][k]))
                 for k in keys]
        sr = bootstrap_mean_ci(diffs, stat_rng(a, b, "separation", "sr"), n_boot)
        solved = [k for k in keys if scenes[a][k].get("success") and scenes[b][k].get("success")]
        dt = bootstrap_ratio_ci([scenes[a][k].get("distance_m") for k in solved],
                                [scenes[b][k].get("distance_m") for k in solved],
                                stat_rng(a, b, "separation", "dt"), n_boot)
        sep_sr, sep_dt = _excludes(sr, 0.0), _excludes(dt, 1.0)
        out.append({"a": a, "b": b, "n_episodes": len(keys), "sr_diff": sr, "dt_ratio": dt,
                    "separated_sr": sep_sr, "separated_dt": sep_dt,
                    "separated": sep_sr or sep_dt})
    return out


def verdict(separations: Sequence[Separation]) -> str:
    """One line: every pair separated, or which pairs are not (the run is indicative only)."""
    if not separations:
        return "Only one policy: nothing to separate."
    loose = [f"{s['a']} vs {s['b']}" for s in separations if not s["separated"]]
    if not loose:
        return ("Every pair of policies is separated at 95 % confidence on SR or DT "
                "(paired intervals, table 'Can this run tell the policies apart?').")
    return (f"INDICATIVE ONLY: at 95 % confidence this run does not separate "
            f"{'; '.join(loose)} on SR or DT (paired intervals include no difference). "
            f"Run more episodes (e.g. --suite standard) to tell them apart.")
