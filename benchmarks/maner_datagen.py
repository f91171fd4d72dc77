"""MANER data generation speed and trained-network quality on a validation split.

Usage::

    python benchmarks/maner_datagen.py speed [--states 40] [--repeats 3]
    python benchmarks/maner_datagen.py quality --data DATA --weights maner_agents/weights

``speed`` prints the median seconds per state (render + ground-truth inputs + labels, all three
networks) of the ``cpu`` recipe. ``quality`` evaluates checkpoints ``{net}_best.safetensors`` (or
``{net}.safetensors``) on the deterministic validation split the trainer used (same
``val_fraction``, ``split_by`` and seed) and prints:

* **pick** -- top-1 patch agreement (prediction argmax == label argmax) and *hit rate* (the
  predicted patch's label is >= 90 % of the label maximum, i.e. a near-best object);
* **feas** -- share of predicted argmax patches with a non-zero label (a feasible place) and the
  mean absolute error;
* **qual** -- mean distance in patches between the predicted and label peaks;
* **place** -- ``Q_place = 0.2 Q_feas + 0.8 Q_qual`` (Algorithm 1, line 17) built from the paired
  feas/qual samples (the two datasets hold the same (state, pick) pairs in the same order):
  IoU of the regions ``Q_place > alpha * max`` (alpha = 0.8) of prediction and label, and the
  share of predicted argmax patches inside the label region.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from maner_agents.maner.checkpoint import load_checkpoint
from maner_agents.maner.config import preset
from maner_agents.maner.dataset import ShardDataset
from maner_agents.maner.networks import normalize_input

W_F, W_Q, ALPHA = 0.2, 0.8, 0.8


def speed(states: int, repeats: int) -> None:
    from maner_agents.maner.datagen import _environment_states, datagen_preset, state_samples

    cfg = datagen_preset("cpu", configs_per_env=states)
    runs = []
    for rep in range(repeats):
        rng = np.random.default_rng(rep)
        t0 = time.perf_counter()
        n = 0
        for scene in _environment_states(cfg, rng):
            state_samples(scene, cfg, rng)
            n += 1
        runs.append((time.perf_counter() - t0) / n)
    print(f"datagen: {statistics.median(runs) * 1e3:.1f} ms per state (median of {repeats} x "
          f"{states} states; runs {[round(r * 1e3, 1) for r in runs]})")


def _predict(path: Path, data: Path, net: str, limit: int | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    tcfg = preset("cpu").train
    ds = ShardDataset(data / net, "val", val_fraction=tcfg.val_fraction, split_by=tcfg.split_by,
                      split_seed=tcfg.seed, verify=False)
    model, _ = load_checkpoint(path, net)
    preds, labels = [], []
    n = len(ds) if limit is None else min(limit, len(ds))
    with torch.no_grad():
        for lo in range(0, n, 64):
            items = [ds.get_arrays(i) for i in range(lo, min(lo + 64, n))]
            img = np.stack([it["img"] for it in items])
            maps = np.stack([it["map"] for it in items])
            x = normalize_input(img if img.shape[1] else None, maps)
            preds.append(model(x).numpy())
            labels.append(np.stack([it["y"].astype(np.float32) for it in items]))
    return np.concatenate(preds), np.concatenate(labels)


def _ckpt(weights: Path, net: str) -> Path:
    for name in (f"{net}_best.safetensors", f"{net}.safetensors"):
        if (weights / name).is_file():
            return weights / name
    raise SystemExit(f"no checkpoint for {net} in {weights}")


def _argmax2(a: np.ndarray) -> np.ndarray:
    flat = a.reshape(len(a), -1).argmax(axis=1)
    return np.stack(np.unravel_index(flat, a.shape[1:]), axis=1)


def quality(data: Path, weights: Path, limit: int | None = None) -> dict[str, float]:
    out: dict[str, float] = {}
    pp, pl = _predict(_ckpt(weights, "pick"), data, "pick", limit)
    pa, la = _argmax2(pp), _argmax2(pl)
    n = len(pl)
    at = pl[np.arange(n), pa[:, 0], pa[:, 1]]
    out["pick_top1"] = float(np.mean(np.all(pa == la, axis=1)))
    out["pick_hit"] = float(np.mean(at >= 0.9 * pl.reshape(n, -1).max(axis=1)))
    # Restricted to the patches of reachable objects (label > 0), as a policy that maps the
    # heatmap onto perceived objects does: does the best-scored object patch hold the best object?
    masked = np.where(pl > 0, pp, -np.inf)
    ma = _argmax2(masked)
    has = pl.reshape(n, -1).max(axis=1) > 0
    out["pick_top1_objects"] = float(np.mean(np.all(ma == la, axis=1)[has]))
    at_m = pl[np.arange(n), ma[:, 0], ma[:, 1]]
    out["pick_hit_objects"] = float(np.mean((at_m >= 0.9 * pl.reshape(n, -1).max(axis=1))[has]))
    k = pl.reshape(n, -1)
    n_obj = (k > 0).sum(axis=1)
    out["pick_chance_objects"] = float(np.mean(1.0 / np.maximum(n_obj[has], 1)))
    out["pick_val_samples"] = n
    fp, fl = _predict(_ckpt(weights, "feas"), data, "feas", limit)
    qp, ql = _predict(_ckpt(weights, "qual"), data, "qual", limit)
    fa = _argmax2(fp)
    m = len(fl)
    out["feas_argmax_feasible"] = float(np.mean(fl[np.arange(m), fa[:, 0], fa[:, 1]] > 0))
    out["feas_mae"] = float(np.mean(np.abs(fp - fl)))
    out["qual_peak_dist_patches"] = float(np.mean(np.linalg.norm(_argmax2(qp) - _argmax2(ql),
                                                                 axis=1)))
    out["feas_qual_val_samples"] = m
    if len(fl) == len(ql):
        qpl = W_F * fp + W_Q * qp
        qll = W_F * fl + W_Q * ql
        rp = qpl > ALPHA * qpl.reshape(m, -1).max(axis=1)[:, None, None]
        rl = qll > ALPHA * qll.reshape(m, -1).max(axis=1)[:, None, None]
        inter = (rp & rl).reshape(m, -1).sum(1)
        union = (rp | rl).reshape(m, -1).sum(1)
        out["place_region_iou"] = float(np.mean(inter / np.maximum(union, 1)))
        pa = _argmax2(qpl)
        out["place_argmax_in_label_region"] = float(np.mean(rl[np.arange(m), pa[:, 0], pa[:, 1]]))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("speed")
    sp.add_argument("--states", type=int, default=40)
    sp.add_argument("--repeats", type=int, default=3)
    qp = sub.add_parser("quality")
    qp.add_argument("--data", type=Path, required=True)
    qp.add_argument("--weights", type=Path, default=Path("maner_agents/weights"))
    qp.add_argument("--json", type=Path, help="also write the figures to this file")
    qp.add_argument("--limit", type=int, help="evaluate only the first N validation samples")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.cmd == "speed":
        speed(args.states, args.repeats)
        return 0
    res = quality(args.data, args.weights, args.limit)
    for k, v in res.items():
        print(f"{k}: {v:.4f}" if isinstance(v, float) else f"{k}: {v}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
