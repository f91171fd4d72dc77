"""RL benchmark: PPO from scratch (patch-level view) vs fine-tuning from MANER (decision view).

    python benchmarks/rl.py throughput [--workers 2] [--steps 48]
    python benchmarks/rl.py learn [--steps 2048] [--seeds 0 1 2] [--eval-every 512] [--jobs 3]
    python benchmarks/rl.py harness [--episodes 50]       # after learn: maner bench on the models
    python benchmarks/rl.py all --quick                   # tiny end to end (a few minutes)
    python benchmarks/rl.py plot --out results/rl         # redraw curves.png from curves.csv

Config: 2 robots x 8 objects, the env's defaults (480 px images, ``max_cycles`` 32, mixed
tasks) on certified scenes (as the harness's suites; ``--uncertified`` to switch off). Threads
are pinned to one per process.

``throughput``
    ``SubprocVecEnv`` with ``--workers`` workers of ``maner_agents/RearrangeManer-v0``: env
    steps/s stepping the all-zeros (MANER) action and masked random actions, and MaskablePPO
    training steps/s with :class:`~maner_agents.rl.decision_policy.MaskableDecisionPolicy`
    (``n_steps`` 16 per worker); the workers' CPU seconds per step (from ``/proc``, so the
    figure does not depend on how loaded the machine is) and the load average beside them. In
    the same run, as the paired baseline, the patch-level view's MANER-initialised MaskablePPO
    (:mod:`maner_agents.rl.maner_sb3`) with the same workers and PPO settings
    (``--no-baseline`` skips it).

``learn``
    Two arms with the same env-step budget ``--steps`` and seeds ``--seeds``:

    * ``ppo_scratch``: PPO (``MultiInputPolicy``) from scratch on the patch-level central view
      ``maner_env/RearrangeCentral-v0`` (24 x 24 patches, 96 px observations);
    * ``finetune``: MaskablePPO with ``MaskableDecisionPolicy`` on the decision view, starting
      at MANER (``--maner-logit`` 3: Algorithm 1's choice leads every alternative by 3, so the
      deterministic policy is MANER and sampling explores), reward ``placed -
      distance_weight * metres`` (``--distance-weight`` 0.05).

    Each run evaluates its deterministic policy every ``--eval-every`` steps (and at 0) on the
    same ``--eval-episodes`` seeded scenes. Writes ``curves_raw.csv`` (one row per run and
    checkpoint), ``curves.csv`` (per arm and checkpoint: mean and 95 % CI over seeds, Student t,
    of SR, placed fraction, DT and CT; DT/CT over solved episodes), ``curves.png``,
    ``train_episodes.csv``, the models ``{arm}_seed{S}.zip`` and ``learn.json`` (budget, CPU
    seconds of every run including its workers, wall time, load average).

``harness``
    ``maner bench --policies maner finetune_seed{S}=sb3:... --agents 2 --objects 8 --episodes
    N --env task=mixed certified=True`` on the fine-tuned models (its own summary and paired
    ratios, in ``OUT/harness``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ARMS = ("ppo_scratch", "finetune")
METRICS = ("sr", "placed", "dt", "ct")
_TICK = os.sysconf("SC_CLK_TCK")


# ============================================================================ helpers
def cpu_seconds() -> float:
    """CPU seconds of this process and its finished (waited-for) children; SubprocVecEnv
    workers are children of multiprocessing's forkserver: count them with :func:`proc_cpu`."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def proc_cpu(pids: list[int]) -> float:
    """CPU seconds (user + system) of running processes, from ``/proc/PID/stat``."""
    total = 0.0
    for pid in pids:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / _TICK
    return total


def load() -> str:
    """The 1/5/15-minute load averages."""
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The experiment's env config."""
    kw: dict[str, Any] = {"n_agents": 2, "n_objects": args.objects}
    if args.quick:
        kw.update(image_size=240, max_cycles=8)
    if not args.uncertified:
        kw["certified"] = True
    return kw


def view_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The decision view's own keywords."""
    return {"objects_per_robot": args.objects_per_robot,
            "distance_weight": args.distance_weight}


def t_ci(values: list[float]) -> tuple[float, float, float]:
    """Mean and 95 % Student-t interval over ``values`` (NaNs dropped)."""
    from scipy import stats

    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if not len(v):
        return (math.nan, math.nan, math.nan)
    mean = float(v.mean())
    if len(v) < 2:
        return (mean, math.nan, math.nan)
    half = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))
    return (mean, mean - half, mean + half)


# ============================================================================ evaluation
def evaluate(model: Any, env: Any, seeds: list[int], maskable: bool) -> dict[str, float]:
    """Deterministic episodes of ``model`` on ``env`` (a single gymnasium env): SR, mean placed
    fraction, DT and CT (means over solved episodes; NaN when none)."""
    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        done, info = False, {}
        while not done:
            kw = {"action_masks": env.action_masks()} if maskable else {}
            action, _ = model.predict(obs, deterministic=True, **kw)
            obs, _, term, trunc, info = env.step(np.asarray(action).reshape(-1))
            done = term or trunc
        rows.append(info)
    solved = [r for r in rows if r.get("success")]
    return {"sr": float(np.mean([bool(r.get("success")) for r in rows])),
            "placed": float(np.mean([r["placed"] / max(r["n_targets"], 1) for r in rows])),
            "dt": float(np.mean([r["distance_m"] for r in solved])) if solved else math.nan,
            "ct": float(np.mean([r["completion_time_s"] for r in solved])) if solved
            else math.nan}


def _curve_callback(eval_fn: Any, every: int) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class CurveCallback(BaseCallback):
        """Evaluate at every multiple of ``every`` env steps."""

        def __init__(self) -> None:
            super().__init__()
            self.points: list[dict[str, float]] = []
            self.next = every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.points.append({"step": float(self.num_timesteps), **eval_fn(self.model)})
                while self.next <= self.num_timesteps:
                    self.next += every
            return True

    return CurveCallback()


# ============================================================================ throughput
def throughput(args: argparse.Namespace) -> dict[str, Any]:
    """Env and training steps/s of the decision view with SubprocVecEnv workers."""
    import warnings

    from maner_agents.rl.decision_policy import build_decision_model
    from maner_agents.rl.train import make_decision_vec_env

    warnings.filterwarnings("ignore")
    torch.set_num_threads(1)
    kw = {**env_kwargs(args), **view_kwargs(args)}
    t0 = time.perf_counter()
    venv = make_decision_vec_env(args.workers, seed=0, subproc=args.workers > 1, **kw)
    venv.reset()
    setup = time.perf_counter() - t0
    pids = [p.pid for p in venv.processes] if hasattr(venv, "processes") else [os.getpid()]
    out: dict[str, Any] = {"workers": args.workers, "env": kw, "setup_s": setup,
                           "load_before": load()}
    rng = np.random.default_rng(0)
    m = kw["n_agents"]
    for mode in ("zeros", "masked_random"):
        c0, w0 = proc_cpu(pids), time.perf_counter()
        for _ in range(math.ceil(args.steps / args.workers)):
            if mode == "zeros":
                act = np.zeros((args.workers, m), np.int64)
            else:
                masks = np.stack(venv.env_method("action_masks")).reshape(args.workers, m, -1)
                act = np.array([[rng.choice(np.flatnonzero(row)) for row in env_m]
                                for env_m in masks])
            venv.step(act)
        wall = time.perf_counter() - w0
        n = math.ceil(args.steps / args.workers) * args.workers
        cpu = proc_cpu(pids) - c0
        out[mode] = {"steps": n, "wall_s": wall, "steps_per_s": n / wall,
                     "worker_cpu_s_per_step": cpu / n, "load": load()}
        print(f"[{mode:>13}] {n} env steps in {wall:.1f} s: {n / wall:.2f} env steps/s; "
              f"worker CPU {1000 * cpu / n:.0f} ms/step ({args.workers} workers -> "
              f"{args.workers / max(cpu / n, 1e-9):.1f} steps/s on {args.workers} free cores); "
              f"load {load()}")
    model = build_decision_model(venv, n_steps=16, batch_size=16, n_epochs=2)
    main0 = cpu_seconds()
    c0, w0 = proc_cpu(pids), time.perf_counter()
    model.learn(args.steps)
    wall = time.perf_counter() - w0
    cpu = proc_cpu(pids) - c0 + cpu_seconds() - main0
    n = int(model.num_timesteps)
    out["maskable_ppo_learn"] = {"steps": n, "wall_s": wall, "steps_per_s": n / wall,
                                 "cpu_s_per_step": cpu / n, "load": load()}
    print(f"[MaskablePPO learn] {n} env steps in {wall:.1f} s: {n / wall:.2f} steps/s; CPU "
          f"(workers + learner) {1000 * cpu / n:.0f} ms/step; load {load()}")
    venv.close()
    if not args.no_baseline:  # paired: the patch-level MANER-initialised arm (issue: 0.9/s)
        from maner_agents.rl.train import build_model, make_central_vec_env

        ckw = env_kwargs(args)
        cvenv = make_central_vec_env(args.workers, seed=0, subproc=args.workers > 1, **ckw)
        cvenv.reset()
        cpids = [p.pid for p in cvenv.processes] if hasattr(cvenv, "processes") else []
        base = build_model("maner_ppo", cvenv, n_steps=16, batch_size=16, n_epochs=2)
        main0 = cpu_seconds()
        c0, w0 = proc_cpu(cpids), time.perf_counter()
        base.learn(args.baseline_steps)
        wall = time.perf_counter() - w0
        cpu = proc_cpu(cpids) - c0 + cpu_seconds() - main0
        n = int(base.num_timesteps)
        out["baseline_central_maner_ppo_learn"] = {"steps": n, "wall_s": wall,
                                                   "steps_per_s": n / wall,
                                                   "cpu_s_per_step": cpu / n, "load": load()}
        print(f"[baseline: central view, MANER-initialised MaskablePPO learn] {n} env steps in "
              f"{wall:.1f} s: {n / wall:.2f} steps/s; CPU {1000 * cpu / n:.0f} ms/step; "
              f"load {load()}")
        cvenv.close()
    path = Path(args.out) / "throughput.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")
    return out


# ============================================================================ learning
def train_run(arm: str, seed: int, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Train one (arm, seed); returns its curve points, training episodes and costs."""
    import warnings

    from maner_agents.rl.decision_env import RearrangeManerEnv
    from maner_agents.rl.decision_policy import build_decision_model
    from maner_agents.rl.train import (
        EpisodeLogCallback,
        build_model,
        make_central_vec_env,
        make_decision_vec_env,
    )
    from maner_env.central import RearrangeCentralEnv

    warnings.filterwarnings("ignore")
    torch.set_num_threads(1)
    cpu0, wall0 = cpu_seconds(), time.perf_counter()
    ekw = env_kwargs(args)
    subproc = args.workers > 1
    if arm == "ppo_scratch":
        venv = make_central_vec_env(args.workers, seed=seed, subproc=subproc, **ekw)
        model = build_model("ppo", venv, seed=seed, n_steps=args.n_steps,
                            batch_size=args.batch_size, n_epochs=4, learning_rate=args.lr)
        eval_env: Any = RearrangeCentralEnv(**ekw)
        maskable = False
    else:
        vkw = view_kwargs(args)
        venv = make_decision_vec_env(args.workers, seed=seed, subproc=subproc, **ekw, **vkw)
        model = build_decision_model(venv, "maskable_ppo", seed=seed, n_steps=args.n_steps,
                                     batch_size=args.batch_size, n_epochs=4,
                                     learning_rate=args.lr_finetune, target_kl=args.target_kl,
                                     maner_logit=args.maner_logit)
        eval_env = RearrangeManerEnv(**ekw, **vkw)
        maskable = True
    seeds = [50_000 + i for i in range(args.eval_episodes)]

    def eval_fn(mdl: Any) -> dict[str, float]:
        return evaluate(mdl, eval_env, seeds, maskable)

    curve = _curve_callback(eval_fn, args.eval_every)
    log = EpisodeLogCallback()
    points = [{"step": 0.0, **eval_fn(model)}]
    model.learn(total_timesteps=args.steps, callback=[curve, log])
    points += curve.points
    if points[-1]["step"] < model.num_timesteps:
        points.append({"step": float(model.num_timesteps), **eval_fn(model)})
    path = out / f"{arm}_seed{seed}.zip"
    model.save(path)
    # SubprocVecEnv workers are forkserver children, not ours: read their CPU before closing.
    workers = proc_cpu([p.pid for p in getattr(venv, "processes", [])])
    venv.close()
    eval_env.close()
    rec = {"arm": arm, "seed": seed, "model": str(path), "steps": int(model.num_timesteps),
           "cpu_s": cpu_seconds() - cpu0 + workers, "wall_s": time.perf_counter() - wall0,
           "load_end": load(), "points": points, "episodes": log.episodes}
    last = points[-1]
    print(f"[{arm} seed {seed}] {rec['steps']} steps, {rec['cpu_s'] / 60:.1f} CPU-min, "
          f"{rec['wall_s'] / 60:.1f} wall-min (load {load()}); final SR {last['sr']:.2f}, "
          f"placed {last['placed']:.2f}, DT {last['dt']:.1f} m, CT {last['ct']:.1f} s "
          f"(step 0: SR {points[0]['sr']:.2f}, DT {points[0]['dt']:.1f} m)", flush=True)
    return rec


def summarise_curves(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per arm and checkpoint: mean and 95 % CI over seeds of each metric."""
    rows = []
    for arm in ARMS:
        mine = [r for r in runs if r["arm"] == arm]
        if not mine:
            continue
        steps = sorted({p["step"] for r in mine for p in r["points"]})
        for step in steps:
            vals = {k: [p[k] for r in mine for p in r["points"] if p["step"] == step]
                    for k in METRICS}
            row: dict[str, Any] = {"arm": arm, "step": int(step),
                                   "n_seeds": len(vals["sr"])}
            for k in METRICS:
                mean, lo, hi = t_ci(vals[k])
                row.update({k: mean, f"{k}_lo": lo, f"{k}_hi": hi})
            rows.append(row)
    return rows


def plot_curves(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """SR, placed fraction, DT and CT against env steps (mean and 95 % CI band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {"sr": "SR", "placed": "placed fraction", "dt": "DT (m, solved)",
              "ct": "CT (s, solved)"}
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    for arm in ARMS:
        r = [x for x in rows if x["arm"] == arm]
        if not r:
            continue
        t = np.array([x["step"] for x in r])
        for ax, k in zip(axes, METRICS, strict=True):
            y = np.array([x[k] for x in r], dtype=float)
            lo = np.array([x[f"{k}_lo"] for x in r], dtype=float)
            hi = np.array([x[f"{k}_hi"] for x in r], dtype=float)
            label = "finetune (step 0 = pretrained MANER)" if arm == "finetune" else arm
            line, = ax.plot(t, y, marker="o", label=label)
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2)
    for ax, k in zip(axes, METRICS, strict=True):
        ax.set(xlabel="env steps", title=labels[k])
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def learn(args: argparse.Namespace) -> dict[str, Any]:
    """Both arms on every seed; curves and costs (see the module docstring)."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wall0, load0 = time.perf_counter(), load()
    todo = [(arm, seed) for seed in args.seeds for arm in args.arms]
    if args.jobs > 1:  # (arm, seed) runs in parallel processes; results in the same order
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(train_run, arm, seed, args, out) for arm, seed in todo]
            runs = [f.result() for f in futures]
    else:
        runs = [train_run(arm, seed, args, out) for arm, seed in todo]
    rows = summarise_curves(runs)
    with open(out / "curves_raw.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["arm", "seed", "step", *METRICS])
        w.writeheader()
        for r in runs:
            for p in r["points"]:
                w.writerow({"arm": r["arm"], "seed": r["seed"], "step": int(p["step"]),
                            **{k: p[k] for k in METRICS}})
    with open(out / "curves.csv", "w", newline="") as f:
        keys = ["arm", "step", "n_seeds"] + [f"{k}{s}" for k in METRICS
                                             for s in ("", "_lo", "_hi")]
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(rows)
    with open(out / "train_episodes.csv", "w", newline="") as f:
        keys = ["arm", "seed", "timesteps", "return", "length", "success", "placed",
                "distance_m", "completion_time_s"]
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for r in runs:
            for e in r["episodes"]:
                w.writerow({"arm": r["arm"], "seed": r["seed"], **e})
    cpu = sum(r["cpu_s"] for r in runs)
    title = (f"2 robots x {args.objects} objects, {args.steps} env steps per run, seeds "
             f"{args.seeds}, {args.eval_episodes} eval scenes; {cpu / 60:.0f} CPU-min in all")
    plot_curves(rows, out / "curves.png", title)
    summary = {"steps_per_run": args.steps, "seeds": args.seeds, "arms": args.arms,
               "env": env_kwargs(args), "view": view_kwargs(args),
               "eval_episodes": args.eval_episodes, "eval_every": args.eval_every,
               "cpu_min_total": cpu / 60, "wall_min_total": (time.perf_counter() - wall0) / 60,
               "load_start": load0, "load_end": load(),
               "runs": [{k: v for k, v in r.items() if k != "episodes"} for r in runs]}
    (out / "learn.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"\n{'arm':<12}{'step':>7}{'n':>3}  " + "  ".join(f"{k:>22}" for k in METRICS))
    for r in rows:
        cells = [f"{r[k]:7.2f} [{r[k + '_lo']:6.2f},{r[k + '_hi']:6.2f}]" for k in METRICS]
        print(f"{r['arm']:<12}{r['step']:>7}{r['n_seeds']:>3}  " + "  ".join(cells))
    print(f"budget: {args.steps} env steps x {len(args.seeds)} seeds x {len(args.arms)} arms; "
          f"{cpu / 60:.1f} CPU-min (incl. workers), "
          f"{(time.perf_counter() - wall0) / 60:.1f} wall-min; load {load0} -> {load()}")
    print(f"wrote {out}/curves.csv, curves_raw.csv, curves.png, train_episodes.csv, learn.json")
    return summary


def replot(args: argparse.Namespace) -> int:
    """Redraw ``curves.png`` from ``curves.csv`` and ``learn.json`` in ``--out``."""
    out = Path(args.out)
    with open(out / "curves.csv", newline="") as f:
        rows = [{k: (v if k == "arm" else float(v) if v not in ("", "nan") else math.nan)
                 for k, v in r.items()} for r in csv.DictReader(f)]
    meta = json.loads((out / "learn.json").read_text())
    title = (f"2 robots x {meta['env']['n_objects']} objects, {meta['steps_per_run']} env steps "
             f"per run, seeds {meta['seeds']}, {meta['eval_episodes']} eval scenes; "
             f"{meta['cpu_min_total']:.0f} CPU-min in all")
    plot_curves(rows, out / "curves.png", title)
    print(f"wrote {out}/curves.png")
    return 0


# ============================================================================ harness
def harness(args: argparse.Namespace) -> int:
    """``maner bench`` on pretrained MANER and the fine-tuned models."""
    out = Path(args.out)
    models = sorted(out.glob("finetune_seed*.zip"))
    if not models:
        print(f"no finetune_seed*.zip in {out}: run `learn` first")
        return 1
    tokens = ["maner"] + [f"{p.stem}=sb3:{p}" for p in models]
    cmd = [sys.executable, "-m", "maner_agents.cli", "bench", "--policies", *tokens,
           "--agents", "2", "--objects", str(args.objects), "--episodes", str(args.episodes),
           "--out", str(out / "harness"), "--workers", str(args.workers), "--no-gifs",
           "--no-progress", "--extend", "--time-limit-clock", "cpu",
           "--env", "task=mixed", f"certified={not args.uncertified}"]
    if args.quick:
        cmd += ["image_size=240", "max_cycles=8"]
    print(" ".join(cmd), flush=True)
    t0, load0 = time.perf_counter(), load()
    rc = subprocess.call(cmd)
    print(f"harness: {(time.perf_counter() - t0) / 60:.1f} wall-min, load {load0} -> {load()}")
    return rc


# ============================================================================ main
def main(argv: list[str] | None = None) -> Any:
    """Parse the arguments and run the chosen part."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=("throughput", "learn", "harness", "all", "plot"))
    ap.add_argument("--quick", action="store_true",
                    help="tiny end-to-end run (240 px images, max_cycles 8, few steps)")
    ap.add_argument("--steps", type=int, default=2048, help="env steps per run")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS))
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--objects-per-robot", type=int, default=2)
    ap.add_argument("--distance-weight", type=float, default=0.05,
                    help="decision view reward: penalty per metre driven")
    ap.add_argument("--workers", type=int, default=2, help="SubprocVecEnv workers")
    ap.add_argument("--jobs", type=int, default=1,
                    help="learn: (arm, seed) runs in this many parallel processes")
    ap.add_argument("--n-steps", type=int, default=64, help="rollout length per worker")
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-4, help="PPO from scratch")
    ap.add_argument("--lr-finetune", type=float, default=3e-4)
    ap.add_argument("--target-kl", type=float, default=0.03)
    ap.add_argument("--maner-logit", type=float, default=3.0,
                    help="fine-tuning: initial lead of Algorithm 1's candidate")
    ap.add_argument("--eval-every", type=int, default=512)
    ap.add_argument("--eval-episodes", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=50, help="harness episodes")
    ap.add_argument("--uncertified", action="store_true",
                    help="uncertified scenes (default: certified, as the harness's suites)")
    ap.add_argument("--no-baseline", action="store_true",
                    help="throughput: skip the paired patch-level MANER-initialised arm")
    ap.add_argument("--baseline-steps", type=int, default=32)
    ap.add_argument("--out", default="results/rl")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps = min(args.steps, 64)
        args.n_steps, args.batch_size = min(args.n_steps, 16), min(args.batch_size, 16)
        args.eval_every = min(args.eval_every, 32)
        args.eval_episodes = min(args.eval_episodes, 2)
        args.episodes = min(args.episodes, 2)
        args.objects = min(args.objects, 4)
        if args.part in ("learn", "all"):
            args.seeds = args.seeds[:2]
    if args.part == "throughput":
        args.steps = 16 if args.quick else (args.steps if args.steps != 2048 else 48)
        return throughput(args)
    if args.part == "plot":
        return replot(args)
    if args.part in ("learn", "all"):
        learn(args)
    if args.part in ("harness", "all"):
        return harness(args)
    return 0


if __name__ == "__main__":
    main()
