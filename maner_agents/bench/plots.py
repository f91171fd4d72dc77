"""Figures of a benchmark run (matplotlib, Agg backend, PNG files in the results directory).

``sr_vs_objects.png``
    SR (%) against the number of objects, one line per policy (averaged over robot counts, 95 %
    CI error bars dodged sideways so that no two overlap), the paper's Table I as dashed lines.
``dt_ct_bars.png``
    DT and CT bars per configuration ("2 robots, 8 objects") and policy (successful episodes,
    95 % CI), the paper's Table II value of each bar as a black diamond.
``inference_time.png``
    Like the paper's Fig. 3, one clock per axis: the top row is ``policy.act`` process CPU time
    per episode (IT, 95 % CI), the bottom row the wall time spent in ``env.step`` (the env's
    planner σ and physics) per episode; one column per robot count, successful episodes.
``moves.png``
    The env's move accounting: per configuration and policy one stacked bar of the mean
    pick-place attempts per episode (all episodes with the counts), split into moves that
    placed an object newly, retargets (an already-placed object moved onto a target), moves
    elsewhere (parking, relocation), moves off a target (an already-placed object moved to no
    target) and failed attempts; the error bar is the 95 % CI of the attempts, the label on
    top the share that went to a target. Written only when some record carries the counts.

Legends sit outside the axes, so they never cover data.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.bench import paper
from maner_agents.bench.summary import N_BOOT, group_stats
from maner_agents.bench.tables import has_moves, index_records, stratified_sr

__all__ = ["config_label", "dodge_offsets", "write_plots"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def config_label(n_agents: int, n_objects: int) -> str:
    """Tick label of one configuration: ``"2 robots, 8 objects"``."""
    robots = "robot" if n_agents == 1 else "robots"
    objects = "object" if n_objects == 1 else "objects"
    return f"{n_agents} {robots}, {n_objects} {objects}"


def dodge_offsets(n: int, spacing: float) -> np.ndarray:
    """Horizontal offsets of ``n`` series centred on 0, ``spacing`` apart."""
    return (np.arange(n) - (n - 1) / 2.0) * spacing


def _err(stat: Mapping[str, Any]) -> tuple[float, float, float]:
    m = stat.get("mean")
    if m is None:
        return np.nan, 0.0, 0.0
    lo = stat.get("ci_low", m)
    hi = stat.get("ci_high", m)
    return float(m), float(m - lo), float(hi - m)


def _save(fig: Any, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    tmp.replace(path)
    return path


def _legend_outside(ax: Any, **kwargs: Any) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8,
              **kwargs)


def _spacing(xs: Sequence[float], n_series: int) -> float:
    """Dodge step: the series of one x value fill at most 40 % of the gap to the next."""
    gap = float(np.min(np.diff(sorted(xs)))) if len(xs) > 1 else 4.0
    return 0.4 * gap / max(1, n_series)


def write_plots(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                policies: Sequence[str] | None = None, n_boot: int = N_BOOT) -> list[Path]:
    """Write the figures into ``out_dir`` (three, and ``moves.png`` when the records carry
    move counts); returns their paths (none without records)."""
    if not records:
        return []
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if policies is None:
        policies = sorted({str(r["policy"]) for r in records})
    idx = index_records(records)
    policies = [p for p in policies if any(k[0] == p for k in idx)]
    objects = sorted({o for (_, _, o) in idx})
    agents = sorted({a for (_, a, _) in idx})
    colors = {p: f"C{i % 10}" for i, p in enumerate(policies)}
    paths = [
        _sr_plot(plt, out, idx, policies, objects, agents, colors, n_boot),
        _dt_ct_plot(plt, out, idx, policies, objects, agents, colors, n_boot),
        _time_plot(plt, out, idx, policies, objects, agents, colors, n_boot),
    ]
    if has_moves(records):
        paths.append(_moves_plot(plt, out, idx, policies, objects, agents, n_boot))
    return paths


#: Segments of a ``moves.png`` bar: (label, colour, value from a group's stats).
_MOVE_SEGMENTS: tuple[tuple[str, str], ...] = (
    ("to a target, newly placed", "#2a9d55"),
    ("retarget (placed object moved onto a target)", "#a8dcb5"),
    ("elsewhere (parking, relocation)", "#f0a030"),
    ("off a target (placed object moved to no target)", "#d04040"),
    ("failed (no pick or no placement)", "#9a9a9a"),
)


def _moves_plot(plt: Any, out: Path, idx: Mapping, policies: Sequence[str],
                objects: list[int], agents: list[int], n_boot: int) -> Path:
    configs = [(a, o) for a in agents for o in objects if any((p, a, o) in idx for p in policies)]
    bars: list[tuple[float, str, dict[str, Any]]] = []
    centres = []
    width = 0.8 / max(1, len(policies))
    offsets = dodge_offsets(len(policies), width)
    for c, (a, o) in enumerate(configs):
        centres.append(float(c))
        for k, p in enumerate(policies):
            recs = idx.get((p, a, o), [])
            g = group_stats(recs, identity=(p, "moves", a, o), n_boot=n_boot) if recs else None
            if g is not None and g["n_with_moves"]:
                bars.append((c + offsets[k], p, g))
    fig, ax = plt.subplots(figsize=(max(7.0, 0.55 * len(bars) + 4.5), 4.6))
    top = 0.0
    for x, _, g in bars:
        again = g["moves_retarget"]["mean"] or 0.0
        to = max((g["moves_to_target"]["mean"] or 0.0) - again, 0.0)
        off = g["moves_off_target"]["mean"] or 0.0
        parked = max((g["moves_elsewhere"]["mean"] or 0.0) - off, 0.0)
        failed = g["moves_failed"]["mean"] or 0.0
        bottom = 0.0
        for (label, color), value in zip(_MOVE_SEGMENTS, (to, again, parked, off, failed),
                                         strict=True):
            ax.bar(x, value, width * 0.92, bottom=bottom, color=color, label=label)
            bottom += value
        m, lo, hi = _err(g["move_attempts"])
        if np.isfinite(m):
            ax.errorbar(x, m, yerr=[[lo], [hi]], color="black", capsize=2, linewidth=0.8)
            top = max(top, m + hi)
        share = g["share_to_target"].get("ratio")
        ax.text(x, (m + hi if np.isfinite(m) else bottom), "–" if share is None
                else f"{share:.0f} %", ha="center", va="bottom", fontsize=7)
    ax.set_xticks([x for x, _, _ in bars])
    ax.set_xticklabels([p for _, p, _ in bars], rotation=45, ha="right", fontsize=8)
    for c, (a, o) in zip(centres, configs, strict=True):
        ax.text(c, -0.24, config_label(a, o), ha="center", va="top", fontsize=8,
                transform=ax.get_xaxis_transform())
    ax.set_ylim(0, 1.12 * top if top > 0 else 1.0)
    ax.set_ylabel("pick-place attempts per episode")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("Moves per episode (env move accounting; bar top: % to a target; "
                 "error bar: 95 % CI of attempts)", fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(list(unique.values()), list(unique), loc="upper left", bbox_to_anchor=(1.02, 1.0),
              borderaxespad=0.0, fontsize=8)
    fig.tight_layout()
    path = _save(fig, out / "moves.png")
    plt.close(fig)
    return path


def _sr_plot(plt: Any, out: Path, idx: Mapping, policies: Sequence[str], objects: list[int],
             agents: list[int], colors: Mapping[str, str], n_boot: int) -> Path:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    shown = sorted(set(objects).union(*(paper.TABLE_I[p] for p in policies
                                        if p in paper.TABLE_I)))
    offsets = dodge_offsets(len(policies), _spacing(shown, len(policies)))
    for k, p in enumerate(policies):
        stats = [stratified_sr([idx.get((p, a, o), []) for a in agents], (p, "table1", o),
                               n_boot) for o in objects]
        e = np.array([_err(s) for s in stats])
        ax.errorbar(np.asarray(objects, float) + offsets[k], e[:, 0], yerr=e[:, 1:].T,
                    marker="o", capsize=3, label=f"{p} (ours, 95 % CI)", color=colors[p])
        if p in paper.TABLE_I:
            xs = sorted(paper.TABLE_I[p])
            ax.plot(xs, [paper.TABLE_I[p][x] for x in xs], "--", color=colors[p], alpha=0.6,
                    marker="x", label=f"{p} (paper)")
    ax.set_xlabel("number of objects")
    ax.set_ylabel("SR: mean % of targets placed")
    ax.set_ylim(0, 105)
    ax.set_xticks(shown)
    pad = _spacing(shown, 1)
    ax.set_xlim(min(shown) - pad, max(shown) + pad)
    robots = ", ".join(map(str, agents))
    ax.set_title(f"Placement success rate (mean over {robots} robots)")
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    path = _save(fig, out / "sr_vs_objects.png")
    plt.close(fig)
    return path


def _dt_ct_plot(plt: Any, out: Path, idx: Mapping, policies: Sequence[str], objects: list[int],
                agents: list[int], colors: Mapping[str, str], n_boot: int) -> Path:
    configs = [(a, o) for a in agents for o in objects if any((p, a, o) in idx for p in policies)]
    fig, axes = plt.subplots(1, 2, figsize=(max(9.0, 2.2 * len(configs) + 5), 4.2))
    width = 0.8 / max(1, len(policies))
    x = np.arange(len(configs))
    offsets = dodge_offsets(len(policies), width)
    paper_shown = False
    for k, p in enumerate(policies):
        gs = [group_stats(idx.get((p, a, o), []), identity=(p, "plot", a, o), n_boot=n_boot)
              for a, o in configs]
        ref = paper.TABLE_II.get(p, {})
        for m, (ax, metric) in enumerate(zip(axes, ("dt", "ct"), strict=True)):
            e = np.array([_err(g[metric]) for g in gs])
            ax.bar(x + offsets[k], np.nan_to_num(e[:, 0]), width, yerr=e[:, 1:].T, capsize=2,
                   label=f"{p} (ours, 95 % CI)", color=colors[p])
            for xi in (x + offsets[k])[~np.isfinite(e[:, 0])]:
                ax.text(xi, 0, "none\nsolved", ha="center", va="bottom", fontsize=6,
                        rotation=90, color=colors[p])
            pv = [ref[(o, a)][m] if (o, a) in ref else np.nan for a, o in configs]
            if np.isfinite(pv).any():
                ax.plot(x + offsets[k], pv, linestyle="none", marker="D", markersize=5,
                        markerfacecolor="black", markeredgecolor="white",
                        label="paper (Table II)" if not paper_shown and m == 0 else None)
                paper_shown = paper_shown or m == 0
    for ax, label in zip(axes, ("DT: distance travelled (m)", "CT: completion time (s)"),
                         strict=True):
        ax.set_xticks(x)
        ax.set_xticklabels([config_label(a, o) for a, o in configs], rotation=20, ha="right")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("Distance travelled")
    axes[1].set_title("Completion time")
    fig.suptitle("Successful episodes: mean with 95 % CI; ◆ = the paper's value")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[1].legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                   borderaxespad=0.0, fontsize=8)
    fig.tight_layout()
    path = _save(fig, out / "dt_ct_bars.png")
    plt.close(fig)
    return path


def _time_plot(plt: Any, out: Path, idx: Mapping, policies: Sequence[str], objects: list[int],
               agents: list[int], colors: Mapping[str, str], n_boot: int) -> Path:
    fig, axes = plt.subplots(2, len(agents), figsize=(4.5 * len(agents) + 2.5, 6.5),
                             squeeze=False, sharex=True)
    offsets = dodge_offsets(len(policies), _spacing(objects, len(policies)))
    rows = (("it", "policy.act CPU time\nper episode (s)"),
            ("env_step_s", "env.step wall time\nper episode (s)"))
    for col, a in enumerate(agents):
        for row, (metric, ylabel) in enumerate(rows):
            ax = axes[row][col]
            for k, p in enumerate(policies):
                gs = [group_stats(idx.get((p, a, o), []), identity=(p, "plot", a, o),
                                  n_boot=n_boot) for o in objects]
                e = np.array([_err(g[metric]) for g in gs])
                ax.errorbar(np.asarray(objects, float) + offsets[k], e[:, 0], yerr=e[:, 1:].T,
                            marker="o", capsize=3, label=p, color=colors[p])
            ax.set_xticks(objects)
            pad = _spacing(objects, 1)
            ax.set_xlim(min(objects) - pad, max(objects) + pad)
            ax.grid(alpha=0.3)
            ax.set_ylim(bottom=0)
            if col == 0:
                ax.set_ylabel(ylabel)
            if row == 0:
                ax.set_title(f"{a} robot{'s' if a != 1 else ''}")
            else:
                ax.set_xlabel("number of objects")
    _legend_outside(axes[0][-1])
    fig.suptitle("Inference time (top, CPU clock) and env step time (bottom, wall clock); "
                 "successful episodes, 95 % CI")
    fig.tight_layout()
    path = _save(fig, out / "inference_time.png")
    plt.close(fig)
    return path
