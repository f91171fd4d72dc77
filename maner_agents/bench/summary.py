"""Summary statistics of a benchmark run (paper section V metrics), from episode records alone.

Definitions (per policy x env configuration, over the recorded episodes):

``sr``
    Placement success rate, the paper's SR: the mean over *all* episodes of
    ``placed / n_targets``, in percent (an episode that fails after placing 6 of 8 objects
    contributes 75 %). 95 % CI: percentile bootstrap over episodes.
``episode_success_rate``
    Percentage of episodes in which every target was matched (``success``). 95 % CI: Wilson
    score interval.
``dt``, ``ct``, ``it``
    Distance travelled (m, summed over robots), completion time (s, simulated) and inference time
    (s of process CPU time inside ``policy.reset`` + ``policy.act``, one thread) — means over
    *successful* episodes only, as in the paper. ``it_wall`` is the same for wall-clock time and
    ``env_step_s`` the wall time spent inside ``env.step`` (which includes the env's
    multi-robot planner σ, the grey area of the paper's Fig. 3). 95 % CI: percentile bootstrap.
``dt_lower_bound``, ``optimality_gap``
    Mean oracle lower bound on DT (:mod:`maner_agents.bench.lower_bound`) and the ratio of
    means ``mean(dt) / mean(dt_lower_bound)`` over successful episodes that have a positive
    bound (bootstrap CI). ``bound_errors`` counts the episodes (all of them, solved or not)
    whose bound could not be computed (``dt_lower_bound_error`` in the record): they are
    missing from ``dt_lower_bound`` and ``optimality_gap``, and the tables show the count.

``moves_to_target``, ``moves_elsewhere``, ``moves_failed``, ``moves_off_target``, ``moves_retarget``
    The env's move accounting per episode (team totals of the record, see
    :mod:`maner_agents.bench.moves`) and ``move_attempts`` (the sum of the first three): means
    over *all* episodes that carry the counts (``n_with_moves``; records written before the
    accounting existed lack them and are left out), bootstrap CI.
``share_to_target``, ``share_elsewhere``, ``share_failed``, ``share_newly_placed``
    Percent of the pick-place attempts that ended on a target / elsewhere / failed / on a
    target their object did not satisfy before (``moves_to_target - moves_retarget``):
    ``100 * sum(count) / sum(move_attempts)`` over those episodes (a ratio of means, bootstrap
    CI resampling episodes); ``None`` without attempts.
``action_statuses``
    Mean number of robot-steps per episode with each action status (``action_status_counts``
    of the records), over the episodes that carry them.

Paired figures (per env configuration): the *jointly solved* episodes are the seeds that every
policy of that configuration solved. On them, each policy's mean DT/CT/IT and its ratio to the
reference policy, ``mean(x_policy) / mean(x_reference)`` (ratio of means, paired bootstrap CI
resampling seeds jointly). Ratios below 1 mean "less than the reference".

Every bootstrap uses ``np.random.default_rng`` seeded from a digest of the statistic's identity,
so :func:`summarize` is a pure function of the records: recomputing a summary from
``episodes.jsonl`` gives exactly ``summary.json``.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from maner_agents.bench.moves import move_attempts
from maner_agents.bench.results import dedupe, read_records

__all__ = [
    "DEFINITIONS",
    "bootstrap_mean_ci",
    "bootstrap_ratio_ci",
    "default_reference",
    "group_stats",
    "move_attempts",
    "move_stats",
    "paired_stats",
    "stat_rng",
    "summarize",
    "summarize_file",
    "wilson_ci",
]

N_BOOT = 2000
LEVEL = 0.95

DEFINITIONS: dict[str, str] = {
    "sr": "mean over all episodes of placed/n_targets, percent (paper SR); bootstrap 95% CI",
    "episode_success_rate": "percent of episodes with every target placed; Wilson 95% CI",
    "dt": "distance travelled by all robots (m), mean over successful episodes",
    "ct": "completion time (simulated s), mean over successful episodes",
    "it": "policy.reset+act process CPU time per episode (s, 1 thread), mean over successful",
    "it_wall": "policy.reset+act wall time per episode (s), mean over successful episodes",
    "env_step_s": "env.step wall time per episode (s; includes the env's planner), successful",
    "dt_lower_bound": "oracle lower bound on DT (m), mean over successful episodes",
    "optimality_gap": "mean(dt)/mean(dt_lower_bound) over successful episodes with a bound > 0",
    "dt_lower_bound_tour": "tour lower bound on DT (carrying legs + drives to the picks, m), mean "
                           "over successful episodes",
    "optimality_gap_tour": "mean(dt)/mean(dt_lower_bound_tour) over successful episodes with a "
                           "tour bound > 0",
    "witness_dt": "DT of the certified scene's witness (m, an upper reference), mean over the "
                  "policy's successful certified episodes",
    "n_certified": "episodes on certified scenes (certified=True: a witness solves each)",
    "failure_causes": "unsolved certified episodes by cause: dead_end, stalled, livelock, "
                      "plan_failures, other",
    "bound_errors": "episodes whose DT lower bound raised (missing from dt_lower_bound/gap)",
    "paired": "on seeds every policy of the config solved: means and ratio of means to the "
              "reference policy, paired bootstrap 95% CI",
    "moves_to_target": "pick-places per episode whose object ends matched to a target of its "
                       "colour (env move accounting, team total), mean over all episodes with "
                       "the counts",
    "moves_elsewhere": "pick-places per episode whose object ends on no target (parking, "
                       "relocation), mean over all episodes with the counts",
    "moves_failed": "pick-place attempts per episode that moved nothing (no pick or no "
                    "placement), mean over all episodes with the counts",
    "moves_off_target": "part of moves_elsewhere that took an object off a target it "
                        "satisfied, mean over all episodes with the counts",
    "moves_retarget": "part of moves_to_target whose object already satisfied a target (moved "
                      "between targets: no progress), mean over all episodes with the counts",
    "move_attempts": "pick-place attempts per episode (to_target + elsewhere + failed), mean",
    "share_to_target": "percent of pick-place attempts that ended on a target: 100 * "
                       "sum(moves_to_target) / sum(move_attempts); bootstrap 95% CI",
    "share_elsewhere": "percent of pick-place attempts that ended elsewhere",
    "share_failed": "percent of pick-place attempts that failed",
    "share_newly_placed": "percent of pick-place attempts that put an object onto a target it "
                          "did not satisfy before: 100 * sum(moves_to_target - moves_retarget) "
                          "/ sum(move_attempts)",
    "action_statuses": "mean robot-steps per episode with each env action status",
    "n_with_moves": "episodes whose record carries the move counts",
}

#: Per-episode move counts summarised by :func:`group_stats` (record fields).
MOVE_COUNTS: tuple[str, ...] = (
    "moves_to_target", "moves_elsewhere", "moves_failed", "moves_off_target", "moves_retarget",
)
#: The counts that partition the pick-place attempts, with the share each one gives.
_SHARES: tuple[tuple[str, str], ...] = (
    ("share_to_target", "moves_to_target"), ("share_elsewhere", "moves_elsewhere"),
    ("share_failed", "moves_failed"),
)

_METRICS: tuple[tuple[str, str], ...] = (
    ("dt", "distance_m"),
    ("ct", "completion_time_s"),
    ("it", "inference_time_s"),
    ("it_wall", "inference_wall_s"),
    ("env_step_s", "env_step_wall_s"),
    ("dt_lower_bound", "dt_lower_bound"),
    ("dt_lower_bound_tour", "dt_lower_bound_tour"),
    ("witness_dt", "witness_dt_m"),
)
_PAIRED: tuple[tuple[str, str], ...] = (
    ("dt", "distance_m"), ("ct", "completion_time_s"), ("it", "inference_time_s"),
)


def stat_rng(*identity: Any) -> np.random.Generator:
    """Generator seeded from a digest of ``identity`` (deterministic bootstrap per statistic)."""
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def _finite(values: Iterable[Any]) -> np.ndarray:
    arr = np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    return arr[np.isfinite(arr)]


def _interval(stat: float, boot: np.ndarray, level: float) -> tuple[float, float]:
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def bootstrap_mean_ci(values: Sequence[float] | np.ndarray, rng: np.random.Generator,
                      n_boot: int = N_BOOT, level: float = LEVEL) -> dict[str, Any]:
    """Mean with a percentile-bootstrap confidence interval.

    Parameters
    ----------
    values : array-like
        Samples (non-finite values and ``None`` are dropped).
    rng : np.random.Generator
        Resampling generator.
    n_boot : int
        Bootstrap resamples (>= 1).
    level : float
        Confidence level in (0, 1).

    Returns
    -------
    dict
        ``mean``, ``ci_low``, ``ci_high``, ``std`` (sample, ddof 1), ``n``; ``None`` entries
        when there are no samples. One sample gives a zero-width interval.
    """
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    if not (0.0 < level < 1.0):
        raise ValueError(f"level must be in (0, 1), got {level}")
    x = np.sort(_finite(values))  # sorted: the interval does not depend on sample order
    n = int(x.size)
    if n == 0:
        return {"mean": None, "ci_low": None, "ci_high": None, "std": None, "n": 0}
    mean = float(x.mean())
    if n == 1:
        return {"mean": mean, "ci_low": mean, "ci_high": mean, "std": 0.0, "n": 1}
    idx = rng.integers(0, n, size=(n_boot, n))
    lo, hi = _interval(mean, x[idx].mean(axis=1), level)
    return {"mean": mean, "ci_low": lo, "ci_high": hi, "std": float(x.std(ddof=1)), "n": n}


def bootstrap_ratio_ci(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray,
                       rng: np.random.Generator, n_boot: int = N_BOOT,
                       level: float = LEVEL) -> dict[str, Any]:
    """Ratio of means ``mean(num) / mean(den)`` of paired samples, paired-bootstrap CI.

    Pairs with a non-finite member are dropped; a ratio with a zero denominator mean is
    ``None``.
    """
    a = np.array([np.nan if v is None else float(v) for v in num], dtype=np.float64)
    b = np.array([np.nan if v is None else float(v) for v in den], dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"num and den must have the same length, got {a.size} and {b.size}")
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    n = int(a.size)
    if n == 0 or b.mean() <= 0:
        return {"ratio": None, "ci_low": None, "ci_high": None, "n": n}
    ratio = float(a.mean() / b.mean())
    if n == 1:
        return {"ratio": ratio, "ci_low": ratio, "ci_high": ratio, "n": 1}
    idx = rng.integers(0, n, size=(n_boot, n))
    den_b = b[idx].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = a[idx].mean(axis=1) / den_b
    boot = boot[np.isfinite(boot)]
    lo, hi = _interval(ratio, boot, level) if boot.size else (ratio, ratio)
    return {"ratio": ratio, "ci_low": lo, "ci_high": hi, "n": n}


def wilson_ci(successes: int, n: int, level: float = LEVEL) -> dict[str, Any]:
    """Proportion (percent) with its Wilson score interval (percent)."""
    if n < 0 or not (0 <= successes <= n):
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return {"mean": None, "ci_low": None, "ci_high": None, "n": 0}
    from scipy.stats import norm

    z = float(norm.ppf(1.0 - (1.0 - level) / 2.0))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return {"mean": 100.0 * p, "ci_low": 100.0 * max(0.0, centre - half),
            "ci_high": 100.0 * min(1.0, centre + half), "n": n}


def placed_fraction(record: Mapping[str, Any]) -> float:
    """``placed / n_targets`` of one record (0 when the episode never started)."""
    n_targets = record.get("n_targets") or record.get("n_objects")
    placed = record.get("placed")
    if not n_targets or placed is None:
        return 0.0
    return float(placed) / float(n_targets)


def group_stats(records: Sequence[Mapping[str, Any]], identity: Any = (),
                n_boot: int = N_BOOT) -> dict[str, Any]:
    """SR, episode success rate and DT/CT/IT/... statistics of a set of episodes.

    ``identity`` seeds the bootstrap (any JSON-able value naming the group), so the same group
    always gets the same intervals.
    """
    records = sorted(records, key=lambda r: (int(r.get("seed", 0)), str(r.get("config_key"))))
    n = len(records)
    solved = [r for r in records if r.get("success")]
    out: dict[str, Any] = {
        "n_episodes": n,
        "n_success": len(solved),
        "sr": bootstrap_mean_ci([100.0 * placed_fraction(r) for r in records],
                                stat_rng(identity, "sr"), n_boot),
        "episode_success_rate": wilson_ci(len(solved), n),
    }
    for name, field in _METRICS:
        out[name] = bootstrap_mean_ci([r.get(field) for r in solved], stat_rng(identity, name),
                                      n_boot)
    with_bound = [r for r in solved if (r.get("dt_lower_bound") or 0) > 0
                  and r.get("distance_m") is not None]
    out["optimality_gap"] = bootstrap_ratio_ci(
        [r["distance_m"] for r in with_bound], [r["dt_lower_bound"] for r in with_bound],
        stat_rng(identity, "gap"), n_boot)
    out["bound_errors"] = sum(1 for r in records if r.get("dt_lower_bound_error"))
    with_tour = [r for r in solved if (r.get("dt_lower_bound_tour") or 0) > 0
                 and r.get("distance_m") is not None]
    out["optimality_gap_tour"] = bootstrap_ratio_ci(
        [r["distance_m"] for r in with_tour], [r["dt_lower_bound_tour"] for r in with_tour],
        stat_rng(identity, "gap_tour"), n_boot)
    out["n_certified"] = sum(1 for r in records if r.get("certified"))
    causes = Counter(str(r.get("failure_cause")) for r in records
                     if r.get("certified") and not r.get("success"))
    out["failure_causes"] = dict(sorted(causes.items()))
    reasons = Counter(_reason_class(r.get("failure_reason")) for r in records
                      if not r.get("success"))
    out["failure_reasons"] = dict(sorted(reasons.items()))
    out.update(move_stats(records, identity, n_boot))
    return out


def move_stats(records: Sequence[Mapping[str, Any]], identity: Any = (),
               n_boot: int = N_BOOT) -> dict[str, Any]:
    """The move-accounting statistics of a group (module docstring): ``n_with_moves``, the
    :data:`MOVE_COUNTS` and ``move_attempts`` means, the shares and ``action_statuses``."""
    with_moves = [r for r in records if move_attempts(r) is not None]
    out: dict[str, Any] = {"n_with_moves": len(with_moves)}
    for key in MOVE_COUNTS:
        out[key] = bootstrap_mean_ci([r.get(key) for r in with_moves],
                                     stat_rng(identity, key), n_boot)
    attempts = [move_attempts(r) for r in with_moves]
    out["move_attempts"] = bootstrap_mean_ci(attempts, stat_rng(identity, "move_attempts"),
                                             n_boot)
    for name, key in _SHARES:
        out[name] = bootstrap_ratio_ci([100.0 * float(r[key]) for r in with_moves], attempts,
                                       stat_rng(identity, name), n_boot)
    # Records from before moves_retarget existed lack it: they are left out of this share.
    new = [(100.0 * (float(r["moves_to_target"]) - float(r["moves_retarget"])), n)
           for r, n in zip(with_moves, attempts, strict=True)
           if isinstance(r.get("moves_retarget"), int | float)]
    out["share_newly_placed"] = bootstrap_ratio_ci(
        [v for v, _ in new], [n for _, n in new], stat_rng(identity, "share_newly_placed"),
        n_boot)
    counted = [r["action_status_counts"] for r in records
               if isinstance(r.get("action_status_counts"), Mapping)]
    statuses = list(dict.fromkeys(str(k) for c in counted for k in c))
    out["action_statuses"] = {
        k: float(np.mean([float(c.get(k) or 0) for c in counted])) for k in statuses}
    return out


def _reason_class(reason: Any) -> str:
    if not reason:
        return "incomplete"
    return str(reason).split(":", 1)[0]


def default_reference(policies: Sequence[str]) -> str | None:
    """``"maner"`` if present, else the first policy (``None`` for no policies)."""
    if "maner" in policies:
        return "maner"
    return policies[0] if policies else None


def paired_stats(records: Sequence[Mapping[str, Any]], reference: str | None,
                 policies: Sequence[str] | None = None, identity: Any = (),
                 n_boot: int = N_BOOT) -> dict[str, Any]:
    """Paired figures of one env configuration on the seeds every policy solved.

    Parameters
    ----------
    records : sequence of dict
        Episodes of one configuration (several policies).
    reference : str or None
        Reference policy for the ratios (no ratios if absent from ``records``).
    policies : sequence of str, optional
        Policies to compare (default: all in ``records``, first-seen order).

    Returns
    -------
    dict
        ``policies``, ``reference``, ``n_joint``, ``joint_seeds`` and ``per_policy``:
        ``{policy: {"dt": mean, "ct": ..., "it": ..., "dt_ratio": {...}, ...}}``.
    """
    if policies is None:
        policies = list(dict.fromkeys(str(r["policy"]) for r in records))
    by_policy: dict[str, dict[int, Mapping[str, Any]]] = {p: {} for p in policies}
    for r in records:
        if r["policy"] in by_policy:
            by_policy[r["policy"]][int(r["seed"])] = r
    solved_sets = [{s for s, r in by_policy[p].items() if r.get("success")} for p in policies]
    joint = sorted(set.intersection(*solved_sets)) if solved_sets else []
    ref = reference if reference in by_policy else None
    per_policy: dict[str, Any] = {}
    for p in policies:
        entry: dict[str, Any] = {}
        for name, field in _PAIRED:
            vals = [by_policy[p][s].get(field) for s in joint]
            finite = _finite(vals)
            entry[name] = float(finite.mean()) if finite.size else None
            if ref is not None:
                ref_vals = [by_policy[ref][s].get(field) for s in joint]
                entry[f"{name}_ratio"] = bootstrap_ratio_ci(
                    vals, ref_vals, stat_rng(identity, p, ref, name), n_boot)
        per_policy[p] = entry
    return {"policies": list(policies), "reference": ref, "n_joint": len(joint),
            "joint_seeds": joint, "per_policy": per_policy}


def _config_label(r: Mapping[str, Any]) -> str:
    return f"{r.get('n_agents')} agents, {r.get('n_objects')} objects"


def summarize(records: Iterable[Mapping[str, Any]], reference: str | None = None,
              policies: Sequence[str] | None = None, n_boot: int = N_BOOT) -> dict[str, Any]:
    """Summary of a run from its episode records (the content of ``summary.json``).

    Parameters
    ----------
    records : iterable of dict
        Episode records (duplicates by ``(policy, config_key, seed)``: last wins).
    reference : str, optional
        Reference policy for paired ratios (default :func:`default_reference`).
    policies : sequence of str, optional
        Policy order of the output (default: sorted names; policies missing from ``records`` are
        dropped, unlisted ones appended in sorted order). With the same ``reference`` and
        ``policies`` the result depends only on the set of records, not on their order.
    n_boot : int
        Bootstrap resamples.

    Returns
    -------
    dict
        ``definitions``, ``policies``, ``reference``, ``n_records``, ``groups`` (one per
        policy x config, sorted by config then policy order) and ``paired`` (one per config).
    """
    recs = dedupe(records)
    seen = sorted({str(r["policy"]) for r in recs})
    policies = [p for p in (policies or ()) if p in seen] + [
        p for p in seen if p not in (policies or ())]
    if reference is None:
        reference = default_reference(policies)
    order = {p: i for i, p in enumerate(policies)}
    configs: dict[str, list[Mapping[str, Any]]] = {}
    for r in recs:
        configs.setdefault(str(r["config_key"]), []).append(r)
    config_order = sorted(configs, key=lambda k: (configs[k][0].get("n_agents", 0),
                                                  configs[k][0].get("n_objects", 0), k))
    groups: list[dict[str, Any]] = []
    paired: list[dict[str, Any]] = []
    for ck in config_order:
        crecs = configs[ck]
        first = crecs[0]
        present = sorted({str(r["policy"]) for r in crecs}, key=lambda p: order[p])
        for p in present:
            prec = [r for r in crecs if r["policy"] == p]
            groups.append({
                "policy": p,
                "config_key": ck,
                "n_agents": first.get("n_agents"),
                "n_objects": first.get("n_objects"),
                "task": first.get("task"),
                **group_stats(prec, identity=(p, ck), n_boot=n_boot),
            })
        paired.append({
            "config_key": ck,
            "n_agents": first.get("n_agents"),
            "n_objects": first.get("n_objects"),
            "label": _config_label(first),
            **paired_stats(crecs, reference, present, identity=("paired", ck), n_boot=n_boot),
        })
    return {
        "definitions": DEFINITIONS,
        "policies": list(policies),
        "reference": reference,
        "n_records": len(recs),
        "n_boot": n_boot,
        "level": LEVEL,
        "groups": groups,
        "paired": paired,
    }


def summarize_file(path: str, reference: str | None = None,
                   policies: Sequence[str] | None = None, n_boot: int = N_BOOT) -> dict[str, Any]:
    """:func:`summarize` of the records in an ``episodes.jsonl`` file (torn tail ignored; a
    record without its key fields raises ``ResultsFileError`` naming the file and line)."""
    records = read_records(path)
    return summarize(records, reference=reference, policies=policies, n_boot=n_boot)
