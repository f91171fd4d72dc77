"""Figures of a benchmark run (matplotlib, Agg backend, PNG files in the results directory).

``sr_vs_objects.png``
    SR (%) against the number of objects, one line per policy (averaged over agent counts, 95 %
    CI error bars), the paper's Table I as dashed lines.
``dt_ct_bars.png``
    DT and CT bars per configuration and policy (successful episodes, 95 % CI).
``inference_time.png``
    Like the paper's Fig. 3: inference time against the number of objects, one panel per agent
    count; lines are ``policy.act`` CPU time (IT, 95 % CI), the grey bars the mean wall time
    spent in ``env.step`` (the env's planner σ and physics) per configuration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.bench import paper
from maner_agents.bench.summary import N_BOOT, group_stats
from maner_agents.bench.tables import index_records, stratified_sr

__all__ = ["write_plots"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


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


def write_plots(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                policies: Sequence[str] | None = None, n_boot: int = N_BOOT) -> list[Path]:
    """Write the three figures into ``out_dir``; returns their paths (none without records)."""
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
    paths: list[Path] = []

    # SR vs objects -------------------------------------------------------------------------
    fig, ax = plt.subplots(figsize=(6, 4))
    for p in policies:
        stats = [stratified_sr([idx.get((p, a, o), []) for a in agents], (p, "table1", o),
                                n_boot) for o in objects]
        e = np.array([_err(s) for s in stats])
        ax.errorbar(objects, e[:, 0], yerr=e[:, 1:].T, marker="o", capsize=3, label=p,
                    color=colors[p])
        if p in paper.TABLE_I:
            xs = sorted(paper.TABLE_I[p])
            ax.plot(xs, [paper.TABLE_I[p][x] for x in xs], "--", color=colors[p], alpha=0.6,
                    label=f"{p} (paper)")
    ax.set_xlabel("number of objects")
    ax.set_ylabel("SR (%)")
    ax.set_ylim(0, 105)
    shown = set(objects).union(*(paper.TABLE_I[p] for p in policies if p in paper.TABLE_I))
    ax.set_xticks(sorted(shown))
    ax.set_title(f"Placement success rate (averaged over {', '.join(map(str, agents))} agents)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / "sr_vs_objects.png"))
    plt.close(fig)

    # DT / CT bars --------------------------------------------------------------------------
    configs = [(a, o) for a in agents for o in objects if any((p, a, o) in idx for p in policies)]
    fig, axes = plt.subplots(1, 2, figsize=(max(9, 1.6 * len(configs) + 4), 4))
    width = 0.8 / max(1, len(policies))
    x = np.arange(len(configs))
    for k, p in enumerate(policies):
        gs = [group_stats(idx.get((p, a, o), []), identity=(p, "plot", a, o), n_boot=n_boot)
              for a, o in configs]
        for ax, metric in zip(axes, ("dt", "ct"), strict=True):
            e = np.array([_err(g[metric]) for g in gs])
            ax.bar(x + (k - (len(policies) - 1) / 2) * width, np.nan_to_num(e[:, 0]), width,
                   yerr=e[:, 1:].T, capsize=2, label=p, color=colors[p])
    for ax, label in zip(axes, ("DT (m)", "CT (s)"), strict=True):
        ax.set_xticks(x)
        ax.set_xticklabels([f"{a}a/{o}o" for a, o in configs])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("Distance travelled")
    axes[1].set_title("Completion time")
    fig.suptitle("Successful episodes, 95 % CI")
    fig.tight_layout()
    axes[0].legend(fontsize=7)
    paths.append(_save(fig, out / "dt_ct_bars.png"))
    plt.close(fig)

    # Inference time (Fig. 3) -----------------------------------------------------------------
    fig, axes = plt.subplots(1, len(agents), figsize=(4.5 * len(agents), 4), squeeze=False)
    for ax, a in zip(axes[0], agents, strict=True):
        env_step = []
        for o in objects:
            recs = [r for p in policies for r in idx.get((p, a, o), []) if r.get("success")]
            vals = [r.get("env_step_wall_s") for r in recs if r.get("env_step_wall_s") is not None]
            env_step.append(float(np.mean(vals)) if vals else np.nan)
        gaps = np.diff(objects) if len(objects) > 1 else np.array([8.0])
        ax.bar(objects, np.nan_to_num(env_step), width=0.6 * float(gaps.min()), color="0.85",
               label="env.step (planner σ + physics), wall", zorder=0)
        for p in policies:
            gs = [group_stats(idx.get((p, a, o), []), identity=(p, "plot", a, o), n_boot=n_boot)
                  for o in objects]
            e = np.array([_err(g["it"]) for g in gs])
            ax.errorbar(objects, e[:, 0], yerr=e[:, 1:].T, marker="o", capsize=3, label=p,
                        color=colors[p])
        ax.set_title(f"{a} agents")
        ax.set_xlabel("number of objects")
        ax.set_xticks(objects)
        ax.set_ylabel("inference time per episode (s, CPU)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Inference time (successful episodes)")
    paths.append(_save(fig, out / "inference_time.png"))
    plt.close(fig)
    return paths
