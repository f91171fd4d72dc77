"""MANER data generation speed and trained-network quality on a validation split.

Usage::

    python benchmarks/maner_datagen.py speed [--states 40] [--repeats 3]
    python benchmarks/maner_datagen.py quality --data DATA --weights maner_agents/weights

``speed`` prints the median seconds per state (render + ground-truth inputs + labels, all three
networks) of the ``cpu`` recipe. ``quality`` evaluates checkpoints ``{net}_best.safetensors`` (or
``{net}.safetensors``) on the deterministic validation split the trainer used (same
``val_fraction``, ``split_by`` and seed; :func:`maner_agents.maner.quality.quality`, streamed,
bounded memory) and prints the figures below, then issue 13's table (value, target, gap):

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
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from maner_agents.maner.config import TrainConfig, preset
from maner_agents.maner.quality import quality, quality_table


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


def _split_config(weights: Path, seed: int | None) -> TrainConfig:
    """The trainer's split: ``--seed`` if given, else the seed in an exported sidecar's
    ``train_config``, else the ``cpu`` preset's."""
    tcfg = preset("cpu").train
    if seed is None:
        side = weights / "pick.json"
        if side.is_file():
            seed = json.loads(side.read_text()).get("train_config", {}).get("seed")
    return tcfg if seed is None else dataclasses.replace(tcfg, seed=int(seed))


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
    qp.add_argument("--seed", type=int,
                    help="training seed whose split to use (default: the sidecar's, else 0)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.cmd == "speed":
        speed(args.states, args.repeats)
        return 0
    res = quality(args.data, args.weights, args.limit, _split_config(args.weights, args.seed))
    for k, v in res.items():
        print(f"{k}: {v:.4f}" if isinstance(v, float) else f"{k}: {v}")
    print()
    print(quality_table(res))
    print(f"(load average {tuple(round(x, 2) for x in os.getloadavg())})")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
