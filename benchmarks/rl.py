"""RL fine-tuning benchmark: PPO vs MaskablePPO vs MANER-initialised MaskablePPO (equal budgets).

    python benchmarks/rl.py [--steps 1024] [--eval-episodes 10] [--out results/rl]
    python benchmarks/rl.py --quick [--random-init]      # a few hundred steps, end to end

Config: 2 robots, 8 objects, ``maner_env/RearrangeCentral-v0`` with 24 x 24 patches and 96 x 96
observations (``max_cycles`` 30, 10 with ``--quick``). Arms, each with the same env-step budget
``--steps`` and seed:

* ``ppo``: PPO from scratch (``MultiInputPolicy``, no masks);
* ``maskable_ppo``: MaskablePPO from scratch with the env's action masks;
* ``maner_ppo``: MaskablePPO with :class:`~maner_agents.rl.maner_sb3.ManerActorCriticPolicy`,
  networks from the pretrained weights (skipped with a message when they are missing, unless
  ``--random-init``, which labels the arm ``maner_ppo_random``);
* ``maner`` (reference, no training): the pretrained MANER policy (skipped without weights).

Outputs in ``--out``: ``curves.csv`` (one row per training episode: arm, timesteps, return,
success, placed), ``eval.csv`` (one row per evaluation episode through the benchmark harness,
:func:`maner_agents.bench.runner.run_episode`, the trained models via the ``sb3:`` adapter on the
same seeds), ``summary.json`` and ``curves.png`` (episode return and success rate vs steps).
Printed: per arm the training wall time, steps/s, training episodes, mean return of the last
episodes, evaluation SR and mean placed fraction. The machine is shared: wall times are noisy.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maner_agents.bench.runner import EpisodeTask, run_episode
from maner_agents.maner.checkpoint import CheckpointNotFoundError
from maner_agents.maner.policy import find_weights
from maner_agents.registry import resolve
from maner_agents.rl.train import (
    EpisodeLogCallback,
    TqdmCallback,
    build_model,
    configure_logger,
    make_central_vec_env,
)

ARMS = ("ppo", "maskable_ppo", "maner_ppo")


def train_arm(arm: str, args: argparse.Namespace, env_kwargs: dict[str, Any],
              out: Path) -> dict[str, Any]:
    """Train one arm; returns its record (or a ``skipped`` reason)."""
    label = arm
    random_init = False
    if arm == "maner_ppo" and args.random_init:
        label, random_init = "maner_ppo_random", True
    env = make_central_vec_env(1, seed=args.seed, **env_kwargs)
    try:
        model = build_model(arm, env, seed=args.seed, n_steps=args.n_steps,
                            batch_size=args.batch_size, n_epochs=4,
                            learning_rate=args.lr_maner if arm == "maner_ppo" else args.lr,
                            weights=args.weights, random_init=random_init)
    except CheckpointNotFoundError as exc:
        env.close()
        return {"arm": label, "skipped": f"{exc} (use --random-init)"}
    model.set_logger(configure_logger(out / "logs" / label, stdout=False))
    log = EpisodeLogCallback()
    cbs = [log] + ([] if args.no_progress else [TqdmCallback(args.steps, label)])
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=cbs)
    wall = time.perf_counter() - t0
    path = out / f"{label}.zip"
    model.save(path)
    env.close()
    return {"arm": label, "model": str(path), "train_wall_s": wall,
            "steps": int(model.num_timesteps), "steps_per_s": model.num_timesteps / wall,
            "episodes": log.episodes}


def evaluate(token: str, label: str, config: dict[str, Any], seeds: list[int],
             **policy_kwargs: Any) -> list[dict]:
    """Run ``token`` on the evaluation seeds through the benchmark harness.

    Raises
    ------
    RuntimeError
        If the harness reports that the policy could not be built.
    """
    spec = resolve(token)
    if policy_kwargs:
        spec = spec.with_kwargs(**policy_kwargs)
    rows = []
    for i, seed in enumerate(seeds):
        rec = run_episode(EpisodeTask(spec, config, seed, i, time_limit_s=600.0,
                                      lower_bound=False))
        if str(rec.get("failure_reason") or "").startswith("policy_init_error"):
            raise RuntimeError(f"{label}: {rec['failure_reason']}")
        rows.append({"arm": label, "seed": seed, "success": bool(rec.get("success")),
                     "placed_frac": rec.get("placed", 0) / max(rec.get("n_targets", 1), 1),
                     "steps": rec.get("steps"), "distance_m": rec.get("distance_m"),
                     "inference_time_s": rec.get("inference_time_s"),
                     "failure_reason": rec.get("failure_reason")})
    return rows


def plot(curves: list[dict], path: Path) -> None:
    """Episode return and success rate (moving average) against training steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for arm in sorted({c["arm"] for c in curves}):
        rows = [c for c in curves if c["arm"] == arm]
        t = np.array([r["timesteps"] for r in rows])
        w = max(1, len(rows) // 10)
        for ax, key in zip(axes, ("return", "success"), strict=True):
            y = np.array([r[key] for r in rows], dtype=float)
            ys = np.convolve(y, np.ones(w) / w, mode="valid")
            ax.plot(t[w - 1:], ys, label=arm, marker="." if len(ys) < 20 else None)
    axes[0].set(xlabel="env steps", ylabel="episode return", title="return")
    axes[1].set(xlabel="env steps", ylabel="success rate", title="SR (training episodes)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark; returns the summary."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1024, help="env steps per arm")
    ap.add_argument("--quick", action="store_true", help="a few hundred steps, 2 eval episodes")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--n-steps", type=int, default=128, help="rollout length")
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--lr-maner", type=float, default=1e-4)
    ap.add_argument("--weights", default=None, help="pretrained MANER weights folder")
    ap.add_argument("--random-init", action="store_true",
                    help="run the MANER arm from random networks when weights are missing")
    ap.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS))
    ap.add_argument("--no-reference", action="store_true", help="skip pretrained MANER eval")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="results/rl")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps = min(args.steps, 192)
        args.n_steps, args.batch_size = 64, 32
        args.eval_episodes = min(args.eval_episodes, 2)
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    max_cycles = 10 if args.quick else 30
    env_kwargs = {"n_agents": 2, "n_objects": 8, "max_cycles": max_cycles}
    eval_config = dict(env_kwargs)
    seeds = [10_000 + i for i in range(args.eval_episodes)]

    results, curves, evals = [], [], []
    for arm in args.arms:
        res = train_arm(arm, args, env_kwargs, out)
        results.append(res)
        if "skipped" in res:
            print(f"[{res['arm']}] skipped: {res['skipped']}")
            continue
        curves += [{"arm": res["arm"], **e} for e in res.pop("episodes")]
        t0 = time.perf_counter()
        evals += evaluate(f"{res['arm']}=sb3:{res['model']}", res["arm"], eval_config, seeds)
        res["eval_wall_s"] = time.perf_counter() - t0
    if not args.no_reference:
        ref = "maner (pretrained, no RL)"
        kw = {} if args.weights is None else {"weights": args.weights}
        try:
            find_weights(args.weights)
            evals += evaluate("maner", ref, eval_config, seeds, **kw)
            results.append({"arm": ref, "steps": 0})
        except (CheckpointNotFoundError, RuntimeError) as exc:
            results.append({"arm": ref, "skipped": str(exc)})
            print(f"[{ref}] skipped: {exc}")

    with open(out / "curves.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["arm", "timesteps", "return", "length", "success", "placed"])
        w.writeheader()
        w.writerows(curves)
    with open(out / "eval.csv", "w", newline="") as f:
        fields = ["arm", "seed", "success", "placed_frac", "steps", "distance_m",
                  "inference_time_s", "failure_reason"]
        w = csv.DictWriter(f, fields)
        w.writeheader()
        w.writerows(evals)
    if curves:
        plot(curves, out / "curves.png")

    print(f"\nRL benchmark: 2 robots x 8 objects, {args.steps} env steps per arm, "
          f"{args.eval_episodes} eval episodes, torch threads {args.threads}")
    print(f"{'arm':<28}{'train s':>9}{'steps/s':>9}{'train ep':>9}{'last ret':>10}"
          f"{'eval SR':>9}{'placed':>8}")
    for res in results:
        arm = res["arm"]
        if "skipped" in res:
            print(f"{arm:<28}  skipped")
            continue
        ep = [c for c in curves if c["arm"] == arm]
        last = ep[-5:]
        ev = [e for e in evals if e["arm"] == arm]
        res["train_episodes"] = len(ep)
        res["last_return"] = float(np.mean([e["return"] for e in last])) if last else None
        res["eval_sr"] = float(np.mean([e["success"] for e in ev])) if ev else None
        res["eval_placed"] = float(np.mean([e["placed_frac"] for e in ev])) if ev else None
        lr = "-" if res["last_return"] is None else f"{res['last_return']:.2f}"
        print(f"{arm:<28}{res.get('train_wall_s', 0):>9.1f}{res.get('steps_per_s', 0):>9.2f}"
              f"{len(ep):>9}{lr:>10}{res['eval_sr'] or 0:>9.2f}{res['eval_placed'] or 0:>8.2f}")
    summary = {"steps": args.steps, "quick": args.quick, "eval_seeds": seeds,
               "env": env_kwargs, "arms": results}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"wrote {out}/curves.csv, eval.csv, summary.json" + (", curves.png" if curves else ""))
    return summary


if __name__ == "__main__":
    main()
