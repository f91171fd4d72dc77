"""Markdown and CSV tables laid out like the paper's Tables I-IV, plus an all-results table.

Every table is computed from the episode records with the definitions of
:mod:`maner_agents.bench.summary` (SR over all episodes, DT/CT/IT over successful ones, 95 %
CIs), shows each policy's optimality gap ``DT / DT lower bound`` where the table has DT, and
puts the paper's own number in a ``(paper)`` row under the matching policy.

Files written by :func:`write_tables` into the results directory:

``tables.md``
    All tables in Markdown, opened by the separation verdict (``> INDICATIVE ONLY: ...`` when
    the run's paired 95 % intervals do not tell every pair of policies apart on SR or DT).
``results.csv``, ``moves.csv``, ``separation.csv``, ``table1.csv`` ... ``table4.csv``
    The same numbers in long form: one row per (policy, source, n_agents, n_objects, metric)
    with ``value``, ``ci_low``, ``ci_high``, ``n``; ``source`` is ``ours`` or ``paper``.

The moves table (:func:`moves_table`, right after the all-results table) shows the env's move
accounting per policy and configuration: pick-place attempts per episode and how they ended
(to a target, elsewhere, of which off a target, failed), the share that went to a target and
the failed attempts by action status. It is left out when no record carries the counts (results
written before the accounting existed).

Table I averages SR over the agent counts present (the mean of the per-configuration SRs, CI by
a stratified bootstrap); Tables II-IV use one configuration per cell.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.bench import paper
from maner_agents.bench.moves import move_attempts
from maner_agents.bench.summary import (
    N_BOOT,
    default_reference,
    group_stats,
    placed_fraction,
    stat_rng,
)

__all__ = ["Table", "build_tables", "fmt", "moves_table", "separation_table", "write_tables"]

CSV_COLUMNS = ("table", "policy", "source", "n_agents", "n_objects", "metric", "value",
               "ci_low", "ci_high", "n")


def fmt(stat: Mapping[str, Any] | None, digits: int = 1, key: str = "mean") -> str:
    """``"24.6 [22.1, 27.0]"`` from a stat dict (``"–"`` when missing)."""
    if not stat or stat.get(key) is None:
        return "–"
    value = f"{stat[key]:.{digits}f}"
    lo, hi = stat.get("ci_low"), stat.get("ci_high")
    if lo is None or hi is None or stat.get("n", 0) <= 1:
        return value
    return f"{value} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _num(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


@dataclass
class Table:
    """One table: a title, header, Markdown rows and long-form CSV rows."""

    key: str
    title: str
    header: list[str]
    rows: list[list[str]] = field(default_factory=list)
    csv_rows: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        """The table as GitHub Markdown (title, table, notes)."""
        out = [f"### {self.title}", "", "| " + " | ".join(self.header) + " |",
               "|" + "|".join("---" for _ in self.header) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in self.rows]
        if not self.rows:
            out.append("| " + " | ".join(["(no data)"] + [""] * (len(self.header) - 1)) + " |")
        out += [""] + [f"{n}" for n in self.notes]
        return "\n".join(out).rstrip() + "\n"

    def csv(self) -> str:
        """Long-form CSV text."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for row in self.csv_rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in CSV_COLUMNS})
        return buf.getvalue()

    def add_stat(self, policy: str, source: str, n_agents: Any, n_objects: Any, metric: str,
                 stat: Mapping[str, Any] | None = None, value: float | None = None) -> None:
        """Append one long-form CSV row (``stat`` dict or a bare ``value``)."""
        if stat is not None:
            key = "ratio" if "ratio" in stat else "mean"
            value = stat.get(key)
            lo, hi, n = stat.get("ci_low"), stat.get("ci_high"), stat.get("n")
        else:
            lo = hi = n = None
        self.csv_rows.append({"table": self.key, "policy": policy, "source": source,
                              "n_agents": n_agents, "n_objects": n_objects, "metric": metric,
                              "value": value, "ci_low": lo, "ci_high": hi, "n": n})


def index_records(records: Sequence[Mapping[str, Any]]) -> dict[tuple[str, int, int], list]:
    idx: dict[tuple[str, int, int], list] = {}
    for r in records:
        idx.setdefault((str(r["policy"]), int(r["n_agents"]), int(r["n_objects"])), []).append(r)
    return idx


def stratified_sr(groups: Sequence[Sequence[Mapping[str, Any]]], identity: Any,
                   n_boot: int) -> dict[str, Any]:
    """Mean of per-group SR means with a stratified-bootstrap CI (percent)."""
    arrays = [np.array([100.0 * placed_fraction(r) for r in g]) for g in groups if len(g)]
    if not arrays:
        return {"mean": None, "ci_low": None, "ci_high": None, "n": 0}
    rng = stat_rng(identity, "stratified_sr")
    mean = float(np.mean([a.mean() for a in arrays]))
    boots = np.zeros(n_boot)
    for a in arrays:
        boots += a[rng.integers(0, a.size, size=(n_boot, a.size))].mean(axis=1)
    boots /= len(arrays)
    n = int(sum(a.size for a in arrays))
    if n <= 1:
        return {"mean": mean, "ci_low": mean, "ci_high": mean, "n": n}
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return {"mean": mean, "ci_low": float(lo), "ci_high": float(hi), "n": n}


def _label(policy: str) -> str:
    name = paper.PAPER_NAMES.get(policy)
    return f"{policy} ({name})" if name else policy


def _gap(g: Mapping[str, Any]) -> str:
    """The DT / LB cell: the optimality gap, and how many episodes' bounds raised."""
    cell = fmt(g["optimality_gap"], 2, key="ratio")
    n_err = int(g.get("bound_errors") or 0)
    return f"{cell} ({n_err} LB err)" if n_err else cell


def _paired_lookup(summary: Mapping[str, Any] | None) -> dict[tuple[str, int, int], dict]:
    out: dict[tuple[str, int, int], dict] = {}
    for entry in (summary or {}).get("paired", []):
        for p, stats in entry.get("per_policy", {}).items():
            out[(p, int(entry["n_agents"]), int(entry["n_objects"]))] = {
                **stats, "n_joint": entry.get("n_joint"), "reference": entry.get("reference")}
    return out


def results_table(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
                  summary: Mapping[str, Any] | None, n_boot: int = N_BOOT) -> Table:
    """All policies x configurations with every metric, the gap and the paired ratios."""
    ref = (summary or {}).get("reference") or default_reference(list(policies))
    t = Table("results", "All results (per policy and configuration)",
              ["Policy", "Agents", "Objects", "Episodes", "SR %", "Solved %", "DT m", "CT s",
               "IT s (CPU)", "DT / LB", "DT / tour LB", "Witness DT m",
               "Paired n", f"DT ÷ {ref}", f"CT ÷ {ref}",
               f"IT ÷ {ref}", "Failures"])
    idx = index_records(records)
    paired = _paired_lookup(summary)
    configs = sorted({(a, o) for (_, a, o) in idx})
    for a, o in configs:
        for p in policies:
            recs = idx.get((p, a, o))
            if not recs:
                continue
            g = group_stats(recs, identity=(p, "results", a, o), n_boot=n_boot)
            pr = paired.get((p, a, o), {})
            fails = ", ".join(f"{k}×{v}" for k, v in g["failure_reasons"].items()) or "–"
            if g["failure_causes"]:  # certified scenes: why a solvable episode failed
                fails += " (" + ", ".join(f"{k}×{v}" for k, v in g["failure_causes"].items()) + ")"
            t.rows.append([
                _label(p), str(a), str(o), str(g["n_episodes"]), fmt(g["sr"]),
                fmt(g["episode_success_rate"], 0), fmt(g["dt"]), fmt(g["ct"]),
                fmt(g["it"], 2), _gap(g), fmt(g["optimality_gap_tour"], 2, key="ratio"),
                fmt(g["witness_dt"]),
                str(pr.get("n_joint", "–")), fmt(pr.get("dt_ratio"), 2, key="ratio"),
                fmt(pr.get("ct_ratio"), 2, key="ratio"), fmt(pr.get("it_ratio"), 2, key="ratio"),
                fails,
            ])
            for metric in ("sr", "episode_success_rate", "dt", "ct", "it", "it_wall",
                           "env_step_s", "dt_lower_bound", "optimality_gap",
                           "dt_lower_bound_tour", "optimality_gap_tour", "witness_dt"):
                t.add_stat(p, "ours", a, o, metric, g[metric])
            for metric in ("dt_ratio", "ct_ratio", "it_ratio"):
                if metric in pr:
                    t.add_stat(p, "ours", a, o, f"paired_{metric}", pr[metric])
    t.notes.append(
        "SR: mean placed/targets over all episodes; Solved: episodes with every object placed; "
        "DT/CT/IT: means over successful episodes; 95 % CIs in brackets. DT / LB: optimality "
        "gap against the oracle lower bound. Paired ratios: ratio of means on the episodes "
        f"every policy of the configuration solved, relative to {ref}.")
    return t


def has_moves(records: Sequence[Mapping[str, Any]]) -> bool:
    """Whether any record carries the env's move counts."""
    return any(move_attempts(r) is not None for r in records)


def moves_table(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
                n_boot: int = N_BOOT) -> Table:
    """Moves per episode per policy and configuration (the env's move accounting)."""
    from maner_env.actions import FAILED_STATUSES  # the env's partition of the statuses

    t = Table("moves", "Moves per episode (env move accounting: all episodes with the counts, "
              "mean with 95 % CI)",
              ["Policy", "Agents", "Objects", "Episodes", "Attempts", "To target",
               "Retarget", "Elsewhere", "Off target", "Failed", "% to target",
               "% newly placed", "% failed", "Failed by status / episode"])
    idx = index_records(records)
    for a, o in sorted({(a, o) for (_, a, o) in idx}):
        for p in policies:
            recs = idx.get((p, a, o))
            if not recs:
                continue
            g = group_stats(recs, identity=(p, "moves", a, o), n_boot=n_boot)
            if not g["n_with_moves"]:
                continue
            statuses = g["action_statuses"]
            failed = ", ".join(f"{k} {statuses[k]:.1f}" for k in FAILED_STATUSES
                               if statuses.get(k)) or "–"
            t.rows.append([
                _label(p), str(a), str(o), str(g["n_with_moves"]), fmt(g["move_attempts"]),
                fmt(g["moves_to_target"]), fmt(g["moves_retarget"]), fmt(g["moves_elsewhere"]),
                fmt(g["moves_off_target"]), fmt(g["moves_failed"]),
                fmt(g["share_to_target"], key="ratio"),
                fmt(g["share_newly_placed"], key="ratio"), fmt(g["share_failed"], key="ratio"),
                failed,
            ])
            for metric in ("move_attempts", "moves_to_target", "moves_retarget",
                           "moves_elsewhere", "moves_off_target", "moves_failed",
                           "share_to_target", "share_newly_placed", "share_elsewhere",
                           "share_failed"):
                t.add_stat(p, "ours", a, o, metric, g[metric])
            for k, v in statuses.items():
                t.add_stat(p, "ours", a, o, f"status_{k}", value=v)
    t.notes.append(
        "Attempts: robot-steps that were not a wait. To target: the object ends matched to a "
        "target of its colour (within success_tol); Retarget: the part of To target whose "
        "object already satisfied a target (moved between targets: no progress); Elsewhere: "
        "picked and put down but on no target (parking, relocation); Off target: the part of "
        "Elsewhere that took an object off a target it satisfied; Failed: nothing moved (no "
        "pick or no placement). % to target / % newly placed (To target - Retarget) / % "
        "failed: share of all attempts (ratio of sums). Counts are team totals over all "
        "robots, per episode, over solved and unsolved episodes alike.")
    return t


def table_i(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
            n_boot: int = N_BOOT) -> Table:
    """Table I: SR (%) by number of objects, averaged over the agent counts present."""
    idx = index_records(records)
    objects = sorted({o for (_, _, o) in idx})
    agents = sorted({a for (_, a, _) in idx})
    t = Table("table1", "Table I — placement success rate (%) averaged over "
              f"{', '.join(map(str, agents))} agents", ["Algorithm"] + [f"{o} objects"
                                                                       for o in objects])
    for p in policies:
        if not any(k[0] == p for k in idx):
            continue
        row = [_label(p)]
        for o in objects:
            groups = [idx.get((p, a, o), []) for a in agents]
            stat = stratified_sr(groups, (p, "table1", o), n_boot)
            row.append(fmt(stat))
            t.add_stat(p, "ours", "avg", o, "sr", stat)
        t.rows.append(row)
        if p in paper.TABLE_I:
            prow = [f"{paper.PAPER_NAMES[p]} (paper)"]
            for o in objects:
                v = paper.TABLE_I[p].get(o)
                prow.append(_num(v, 2))
                if v is not None:
                    t.add_stat(p, "paper", "2,3", o, "sr", value=v)
            t.rows.append(prow)
    t.notes.append("Paper rows: averaged over 2 and 3 agents, 50 episodes per configuration.")
    return t


def table_ii(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
             n_boot: int = N_BOOT) -> Table:
    """Table II: DT (m) and CT (s) per objects x agents, with the optimality gap."""
    idx = index_records(records)
    objects = sorted({o for (_, _, o) in idx})
    agents = sorted({a for (_, a, _) in idx})
    header = ["Objects", "Algorithm"]
    for a in agents:
        header += [f"{a} agents DT", f"{a} agents CT", f"{a} agents DT/LB"]
    t = Table("table2", "Table II — distance travelled (m) and completion time (s), "
              "successful episodes", header)
    for o in objects:
        for p in policies:
            if not any((p, a, o) in idx for a in agents):
                continue
            row = [str(o), _label(p)]
            for a in agents:
                recs = idx.get((p, a, o), [])
                g = group_stats(recs, identity=(p, "table2", a, o), n_boot=n_boot)
                row += [fmt(g["dt"]), fmt(g["ct"]), _gap(g)]
                t.add_stat(p, "ours", a, o, "dt", g["dt"])
                t.add_stat(p, "ours", a, o, "ct", g["ct"])
                t.add_stat(p, "ours", a, o, "optimality_gap", g["optimality_gap"])
            t.rows.append(row)
            ref = paper.TABLE_II.get(p, {})
            if any((o, a) in ref for a in agents):
                prow = [str(o), f"{paper.PAPER_NAMES[p]} (paper)"]
                for a in agents:
                    v = ref.get((o, a))
                    prow += [_num(v[0]) if v else "–", _num(v[1]) if v else "–", "–"]
                    if v:
                        t.add_stat(p, "paper", a, o, "dt", value=v[0])
                        t.add_stat(p, "paper", a, o, "ct", value=v[1])
                t.rows.append(prow)
    return t


def table_iii(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
              n_boot: int = N_BOOT) -> Table:
    """Table III: one row per (objects, agents) and policy: SR, DT, CT, gap."""
    idx = index_records(records)
    t = Table("table3", "Table III — generalisation to numbers of objects and agents",
              ["Configuration", "Algorithm", "SR %", "DT m", "CT s", "DT / LB"])
    for a, o in sorted({(a, o) for (_, a, o) in idx}, key=lambda k: (k[1], k[0])):
        for p in policies:
            recs = idx.get((p, a, o))
            if not recs:
                continue
            g = group_stats(recs, identity=(p, "table3", a, o), n_boot=n_boot)
            t.rows.append([f"{o} objects, {a} agents", _label(p), fmt(g["sr"]), fmt(g["dt"]),
                           fmt(g["ct"]), _gap(g)])
            for metric in ("sr", "dt", "ct", "optimality_gap"):
                t.add_stat(p, "ours", a, o, metric, g[metric])
            v = paper.TABLE_III.get(p, {}).get((o, a))
            if v:
                t.rows.append([f"{o} objects, {a} agents", f"{paper.PAPER_NAMES[p]} (paper)",
                               _num(v[0], 2), _num(v[1]), _num(v[2]), "–"])
                for metric, value in zip(("sr", "dt", "ct"), v, strict=True):
                    t.add_stat(p, "paper", a, o, metric, value=value)
    return t


def table_iv(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
             n_boot: int = N_BOOT) -> Table:
    """Table IV: ablation rows (one per policy, pooled over the configurations present)."""
    idx = index_records(records)
    configs = sorted({(a, o) for (_, a, o) in idx})
    cfg_text = "; ".join(f"{o} objects, {a} agents" for a, o in configs)
    t = Table("table4", f"Table IV — ablations ({cfg_text})",
              ["Algorithm", "SR %", "DT m", "CT s", "DT / LB"])
    paper_cfg = (paper.TABLE_IV_CONFIG[1], paper.TABLE_IV_CONFIG[0])
    for p in policies:
        recs = [r for (q, a, o), rs in idx.items() if q == p for r in rs]
        if not recs:
            continue
        g = group_stats(recs, identity=(p, "table4"), n_boot=n_boot)
        t.rows.append([_label(p), fmt(g["sr"]), fmt(g["dt"]), fmt(g["ct"]),
                       _gap(g)])
        for metric in ("sr", "dt", "ct", "optimality_gap"):
            t.add_stat(p, "ours", "pooled", "pooled", metric, g[metric])
        v = paper.TABLE_IV.get(p)
        if v:
            t.rows.append([f"{paper.PAPER_NAMES[p]} (paper)", _num(v[0], 2), _num(v[1], 2),
                           _num(v[2]), "–"])
            for metric, value in zip(("sr", "dt", "ct"), v, strict=True):
                t.add_stat(p, "paper", paper_cfg[0], paper_cfg[1], metric, value=value)
    t.notes.append("Paper rows: 3 agents, 12 objects.")
    return t


def separation_table(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
                     n_boot: int = N_BOOT) -> Table:
    """Can the run tell its policies apart? Paired SR difference and DT ratio per pair
    (:mod:`maner_agents.bench.separation`), with the run's verdict as the note."""
    from maner_agents.bench.separation import pairwise_separation, verdict

    present = [p for p in policies if any(str(r["policy"]) == p for r in records)]
    seps = pairwise_separation(records, present, n_boot)
    t = Table("separation", "Can this run tell the policies apart? (paired, 95 % CI)",
              ["Pair", "Shared episodes", "SR difference (points)", "DT ratio (both solved)",
               "Separated"])
    for sep in seps:
        which = [m for m, ok in (("SR", sep["separated_sr"]), ("DT", sep["separated_dt"])) if ok]
        t.rows.append([f"{sep['a']} vs {sep['b']}", str(sep["n_episodes"]),
                       fmt(sep["sr_diff"]), fmt(sep["dt_ratio"], 2, key="ratio"),
                       f"yes ({', '.join(which)})" if which else "no"])
        pair = f"{sep['a']} vs {sep['b']}"
        t.add_stat(pair, "ours", "pooled", "pooled", "sr_diff", sep["sr_diff"])
        t.add_stat(pair, "ours", "pooled", "pooled", "dt_ratio", sep["dt_ratio"])
    t.notes.append(verdict(seps))
    return t


_BUILDERS = {"I": table_i, "II": table_ii, "III": table_iii, "IV": table_iv}


def build_tables(records: Sequence[Mapping[str, Any]], policies: Sequence[str] | None = None,
                 summary: Mapping[str, Any] | None = None,
                 which: Sequence[str] = ("I", "II", "III"), n_boot: int = N_BOOT) -> list[Table]:
    """The all-results table, the moves table (when the records carry move counts,
    :func:`moves_table`), the paper tables in ``which`` and (with two or more policies) the
    separation table (:func:`separation_table`).

    Parameters
    ----------
    records : sequence of dict
        De-duplicated episode records.
    policies : sequence of str, optional
        Row order (default: sorted policy names).
    summary : dict, optional
        The run's summary (for the paired ratios and the reference policy).
    which : sequence of {"I", "II", "III", "IV"}
        Paper tables to build.
    """
    bad = [w for w in which if w not in _BUILDERS]
    if bad:
        raise ValueError(f"which must contain only I, II, III, IV, got {bad}")
    if policies is None:
        policies = sorted({str(r["policy"]) for r in records})
    tables = [results_table(records, policies, summary, n_boot)]
    if has_moves(records):
        tables.append(moves_table(records, policies, n_boot))
    tables += [_BUILDERS[w](records, policies, n_boot) for w in which]
    if len(policies) > 1:
        tables.append(separation_table(records, policies, n_boot))
    setting = scene_setting(records)
    for t in tables:
        t.notes.insert(0, setting)
    return tables


def scene_setting(records: Sequence[Mapping[str, Any]]) -> str:
    """The note that says which scenes the records ran on (certified or not)."""
    n = len(records)
    k = sum(1 for r in records if r.get("certified"))
    if n and k == n:
        return ("Scenes: certified (certified=True): every episode comes with a witness that "
                "solves it, so every failure is the policy's; DT / tour LB uses the tour "
                "bound, Witness DT is the witness's distance on the solved episodes.")
    if k == 0:
        return ("Scenes: uncertified (certified=False, the paper's setting): some episodes may "
                "not be solvable at all.")
    return f"Scenes: mixed, {k} of {n} episodes on certified scenes."


def write_tables(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                 policies: Sequence[str] | None = None, summary: Mapping[str, Any] | None = None,
                 which: Sequence[str] = ("I", "II", "III"), n_boot: int = N_BOOT) -> list[Path]:
    """Write ``tables.md`` and one CSV per table into ``out_dir`` (atomically); return paths."""
    from maner_agents.bench.results import atomic_write_text

    out = Path(out_dir)
    tables = build_tables(records, policies, summary, which, n_boot)
    written = [out / "tables.md"]
    verdicts = [f"> {t.notes[-1]}\n" for t in tables if t.key == "separation"]
    atomic_write_text(written[0], "\n".join(verdicts + [t.markdown() for t in tables]))
    for t in tables:
        path = out / f"{t.key}.csv"
        atomic_write_text(path, t.csv())
        written.append(path)
    return written
