"""``report.html``: one self-contained page of a benchmark run (``maner report DIR --html``).

The page holds, with every image inlined as a base64 ``data:`` URI (no file or network access
when it is opened):

* the separation verdict (:mod:`maner_agents.bench.separation`): can the run tell its policies
  apart, or is it indicative only;
* every table of ``tables.md`` (:func:`maner_agents.bench.tables.build_tables`): our values with
  95 % CIs, the paper's values in ``(paper)`` rows right under the matching policy;
* the PNG plots of :mod:`maner_agents.bench.plots`;
* one seeded episode per policy as a small GIF: the first recorded episode of the first
  configuration, replayed with the recorded policy, config and seed
  (:func:`maner_agents.maner.render_cmd.run_rendered_episode`), its replayed outcome beside
  the recorded one;
* breakdowns: how episodes ended per policy and configuration (solved, unsolved
  (max_cycles), errors...), and the moves per episode (macro-steps, ``act`` calls, collisions,
  plan failures) where the records have them, with the env's move accounting (the moves table
  of :func:`maner_agents.bench.tables.moves_table`: attempts to a target, elsewhere, off a
  target, failed) when the records carry it.
"""

from __future__ import annotations

import base64
import html
import io
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.bench.backends import outcome_label
from maner_agents.bench.summary import N_BOOT, bootstrap_mean_ci, stat_rng
from maner_agents.bench.tables import Table, build_tables, fmt, index_records

__all__ = ["GIF_HEIGHT", "GIF_MAX_FRAMES", "PLOTS", "episode_gif", "render_html",
           "write_html_report"]

#: Height in pixels of the episode GIFs (``current | target``, so about twice as wide).
GIF_HEIGHT = 128

#: Most frames per episode GIF (the replay's frames are subsampled evenly beyond this).
GIF_MAX_FRAMES = 40

#: Record fields counted in the "moves per episode" breakdown, with their column names.
MOVE_FIELDS: tuple[tuple[str, str], ...] = (
    ("steps", "macro-steps"), ("act_calls", "act calls"), ("collisions", "collisions"),
    ("plan_failures", "plan failures"), ("waits", "waits"),
)

#: PNG files of :mod:`maner_agents.bench.plots` the page inlines, in order (those present).
PLOTS: tuple[str, ...] = ("sr_vs_objects.png", "dt_ct_bars.png", "inference_time.png",
                          "moves.png")

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;
color:#222;max-width:1400px}
h1{font-size:22px;margin-bottom:4px}h2{font-size:17px;margin-top:28px;border-bottom:1px solid
#ddd;padding-bottom:3px}h3{font-size:15px}
table{border-collapse:collapse;font-size:12.5px;margin:6px 0 4px 0}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#f0f0f0}tr.paper td{color:#555;font-style:italic;background:#fafafa}
.verdict{padding:8px 12px;border-left:5px solid #2a7;background:#eefaf3}
.verdict.indicative{border-color:#d80;background:#fff6e5}
.note{font-size:12px;color:#555;max-width:1100px}.meta{font-size:13px;color:#444}
figure{display:inline-block;margin:6px 14px 6px 0;vertical-align:top}
figcaption{font-size:12px;color:#333;max-width:420px}
img.plot{width:600px;max-width:100%;height:auto;border:1px solid #eee}
img.gif{image-rendering:pixelated;border:1px solid #ccc}
"""


def _data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _table_html(table: Table) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in table.header)
    body = []
    for row in table.rows:
        cls = ' class="paper"' if any("(paper)" in c for c in row) else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>")
    if not body:
        body.append(f'<tr><td colspan="{len(table.header)}">(no data)</td></tr>')
    notes = "".join(f'<p class="note">{html.escape(n)}</p>' for n in table.notes)
    return (f"<h3>{html.escape(table.title)}</h3><table><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table>{notes}")


def _simple_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>"
                   for r in rows)
    if not rows:
        body = f'<tr><td colspan="{len(header)}">(no data)</td></tr>'
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def outcome_breakdown(records: Sequence[Mapping[str, Any]],
                      policies: Sequence[str]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: per policy and configuration, how many episodes ended which way."""
    idx = index_records(records)
    labels = sorted({outcome_label(r) for r in records},
                    key=lambda s: (s != "solved", s.startswith("error"), s))
    rows = []
    for a, o in sorted({(a, o) for (_, a, o) in idx}):
        for p in policies:
            recs = idx.get((p, a, o))
            if not recs:
                continue
            counts = Counter(outcome_label(r) for r in recs)
            rows.append([p, str(a), str(o), str(len(recs))] + [str(counts.get(k, 0))
                                                               for k in labels])
    return ["Policy", "Robots", "Objects", "Episodes"] + labels, rows


def move_breakdown(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
                   n_boot: int = N_BOOT) -> tuple[list[str], list[list[str]]]:
    """Header and rows: per policy, the mean (95 % CI) of each move count over all its
    episodes, for the :data:`MOVE_FIELDS` the records have."""
    fields = [(k, name) for k, name in MOVE_FIELDS if any(r.get(k) is not None for r in records)]
    rows = []
    for p in policies:
        recs = [r for r in records if str(r["policy"]) == p]
        if not recs:
            continue
        row = [p, str(len(recs))]
        for key, _ in fields:
            values = [r.get(key) for r in recs if isinstance(r.get(key), int | float)]
            row.append(fmt(bootstrap_mean_ci(values, stat_rng(p, "moves", key), n_boot)))
        rows.append(row)
    return ["Policy", "Episodes"] + [f"{name} / episode" for _, name in fields], rows


def _even_subsample(frames: list[np.ndarray], limit: int) -> list[np.ndarray]:
    if len(frames) <= limit:
        return frames
    keep = np.unique(np.round(np.linspace(0, len(frames) - 1, limit)).astype(int))
    return [frames[i] for i in keep]


def episode_gif(record: Mapping[str, Any], height: int = GIF_HEIGHT,
                max_frames: int = GIF_MAX_FRAMES, fps: float = 4.0) -> tuple[bytes, dict]:
    """Replay a recorded episode (same policy, config and seed) and encode it as a GIF.

    Returns
    -------
    bytes, dict
        The GIF file's bytes and the replay's outcome (env episode metrics, ``steps``,
        ``frames``, ``seconds`` of wall time).
    """
    import imageio.v2 as imageio

    import maner_env
    from maner_agents.maner.render_cmd import run_rendered_episode
    from maner_agents.registry import PolicySpec

    t0 = time.perf_counter()
    spec = PolicySpec(str(record["policy"]), str(record["policy_entry_point"]),
                      tuple(sorted((record.get("policy_kwargs") or {}).items())))
    config = {k: tuple(v) if isinstance(v, list) else v for k, v in record["config"].items()}
    env = maner_env.parallel_env(**config)
    policy = spec.make()
    ct = record.get("completion_time_s")
    interval = max(0.5, float(ct) / max_frames) if isinstance(ct, int | float) and ct else 4.0
    try:
        episode = run_rendered_episode(policy, env, int(record["seed"]), interval=interval,
                                       panel=False, height=height)
    finally:
        for obj in (policy, env):
            close = getattr(obj, "close", None)
            if callable(close):
                close()
    frames = _even_subsample(episode.frames, max_frames)
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=1000.0 / fps, loop=0)
    outcome = {**episode.outcome, "frames": len(frames),
               "seconds": time.perf_counter() - t0}
    return buf.getvalue(), outcome


def _gif_records(records: Sequence[Mapping[str, Any]],
                 policies: Sequence[str]) -> list[Mapping[str, Any]]:
    """Per policy, its recorded episode on the first configuration's first seed."""
    def order(r: Mapping[str, Any]) -> tuple:
        return (int(r["n_agents"]), int(r["n_objects"]), str(r.get("config_key")),
                int(r.get("episode_index") or 0), int(r["seed"]))

    out = []
    for p in policies:
        mine = sorted((r for r in records if str(r["policy"]) == p
                       and r.get("policy_entry_point") and isinstance(r.get("config"), dict)),
                      key=order)
        if mine:
            out.append(mine[0])
    return out


def _outcome_text(o: Mapping[str, Any]) -> str:
    ok = "solved" if o.get("success") else "unsolved"
    dt, ct = o.get("distance_m"), o.get("completion_time_s")
    dt_s = "–" if dt is None else f"{float(dt):.1f} m"
    ct_s = "–" if ct is None else f"{float(ct):.1f} s"
    return f"placed {o.get('placed')}/{o.get('n_targets')}, {ok}, DT {dt_s}, CT {ct_s}"


def _gif_section(records: Sequence[Mapping[str, Any]], policies: Sequence[str],
                 height: int) -> str:
    figures = []
    for rec in _gif_records(records, policies):
        label = (f"{rec['policy']}: {rec['n_agents']} robots, {rec['n_objects']} objects, "
                 f"seed {rec['seed']}")
        try:
            data, replay = episode_gif(rec, height=height)
        except Exception as exc:  # a policy that cannot replay must not lose the report
            figures.append(f"<figure><figcaption>{html.escape(label)}: replay failed "
                           f"({html.escape(type(exc).__name__)}: {html.escape(str(exc))})"
                           "</figcaption></figure>")
            continue
        same = int(replay.get("placed", -1)) == int(rec.get("placed") or 0)
        caption = (f"<b>{html.escape(label)}</b><br>recorded: "
                   f"{html.escape(_outcome_text(rec))}<br>replay: "
                   f"{html.escape(_outcome_text(replay))}, {replay['frames']} frames"
                   + ("" if same else " (the replay differs from the recorded episode)"))
        figures.append(f'<figure><img class="gif" src="{_data_uri(data, "image/gif")}" '
                       f'alt="{html.escape(label)}" width="{2 * height}">'
                       f"<figcaption>{caption}</figcaption></figure>")
    if not figures:
        return "<p>No episode to replay.</p>"
    return ('<p class="note">Each panel pair is "current" (the scene) | "target"; one frame '
            'every few simulated seconds.</p>' + "".join(figures))


def render_html(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                policies: Sequence[str], summary: Mapping[str, Any] | None = None,
                which: Sequence[str] = ("I", "II", "III"), spec: Mapping[str, Any] | None = None,
                gifs: bool = True, gif_height: int = GIF_HEIGHT, n_boot: int = N_BOOT) -> str:
    """The report page as a string (see the module docstring); plots are read from
    ``out_dir`` (those that exist)."""
    out = Path(out_dir)
    tables = build_tables(records, policies, summary, which, n_boot)
    by_key = {t.key: t for t in tables}
    sep = by_key.get("separation")
    verdict = sep.notes[-1] if sep is not None and sep.notes else "Only one policy."
    indicative = verdict.startswith("INDICATIVE")
    suite = (spec or {}).get("suite", {})
    configs = sorted({(int(r["n_agents"]), int(r["n_objects"])) for r in records})
    meta = (f"{len(records)} episodes; policies: {', '.join(policies)}; configurations: "
            + "; ".join(f"{a} robots × {o} objects" for a, o in configs))
    if suite:
        meta = (f"suite <b>{html.escape(str(suite.get('name')))}</b>, "
                f"{suite.get('episodes')} seeded episodes per configuration, base seed "
                f"{suite.get('seed')}; " + html.escape(meta))
    else:
        meta = html.escape(meta)
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>maner bench report: {html.escape(out.name)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>maner bench report: {html.escape(str(out))}</h1><p class='meta'>{meta}</p>",
        f"<p class='verdict{' indicative' if indicative else ''}'>{html.escape(verdict)}</p>",
        "<h2>Paper tables (ours with 95 % CI; the paper's values in the rows below)</h2>",
    ]
    parts += [_table_html(t) for t in tables if t.key.startswith("table")]
    if gifs:
        parts.append("<h2>One seeded episode per policy</h2>")
        parts.append(_gif_section(records, policies, gif_height))
    plots = [p for p in PLOTS if (out / p).exists()]
    parts.append("<h2>Plots</h2>")
    parts += [f'<figure><img class="plot" src="{_data_uri((out / p).read_bytes(), "image/png")}"'
              f' alt="{p}"><figcaption>{p}</figcaption></figure>' for p in plots]
    if not plots:
        parts.append("<p>No plots (the run was reported with --no-plots).</p>")
    parts.append("<h2>How the episodes ended</h2>")
    parts.append(_simple_table(*outcome_breakdown(records, policies)))
    parts.append('<p class="note">unsolved (max_cycles): the env\'s step limit ended the '
                 "episode before every object was placed; unsolved (time_limit): the policy's "
                 "inference-time cap; unsolved (stalled): the policy reported that it could "
                 "make no more progress; error (...): the policy or env raised.</p>")
    header, rows = move_breakdown(records, policies, n_boot)
    moves = by_key.get("moves")
    if len(header) > 2 or moves is not None:
        parts.append("<h2>Moves per episode (all episodes, mean with 95 % CI)</h2>")
    if len(header) > 2:
        parts.append(_simple_table(header, rows))
    if moves is not None:
        parts.append(_table_html(moves))
    parts.append("<h2>Separation and all results</h2>")
    parts += [_table_html(t) for t in tables
              if not t.key.startswith("table") and t.key != "moves"]
    parts.append("</body></html>")
    return "\n".join(parts)


def write_html_report(out_dir: str | Path, records: Sequence[Mapping[str, Any]],
                      policies: Sequence[str], summary: Mapping[str, Any] | None = None,
                      which: Sequence[str] = ("I", "II", "III"),
                      spec: Mapping[str, Any] | None = None, gifs: bool = True,
                      gif_height: int = GIF_HEIGHT, n_boot: int = N_BOOT) -> Path:
    """Write ``out_dir/report.html`` (atomically) and return its path.

    Parameters
    ----------
    out_dir : path
        The results directory (plots are read from it).
    records : sequence of dict
        De-duplicated episode records.
    policies : sequence of str
        Policy order.
    summary : dict, optional
        The run's summary (paired ratios, reference).
    which : sequence of str
        Paper tables to include.
    spec : dict, optional
        The run specification (``run.json``).
    gifs : bool
        Replay one episode per policy as a GIF (costs one episode per policy).
    gif_height : int
        GIF height in pixels.
    """
    from maner_agents.bench.results import atomic_write_text

    path = Path(out_dir) / "report.html"
    atomic_write_text(path, render_html(out_dir, records, policies, summary, which, spec,
                                        gifs, gif_height, n_boot))
    return path
