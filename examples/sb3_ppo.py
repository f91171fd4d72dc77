"""Train PPO or MaskablePPO from scratch on the centralized rearrangement env, then benchmark it.

The centralized view ``maner_env/RearrangeCentral-v0`` gives one agent all robots: per robot a
(pick patch, place patch) choice on a 24 x 24 grid (index 576 = wait), downsampled images and
poses, and ``action_masks()`` for MaskablePPO. Logs (SB3 logger: ``progress.csv``, plus
tensorboard events when ``tensorboard`` is installed) go to ``--log-dir``; the model to ``--out``.

Run::

    python examples/sb3_ppo.py --algo maskable_ppo --steps 2000 --out runs/mppo.zip
    maner bench --policies sb3:runs/mppo.zip --episodes 5 --agents 2 --objects 8

(SB3 zips contain pickled objects: only load models from trusted sources.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from maner_agents.rl.train import (
    EpisodeLogCallback,
    TqdmCallback,
    build_model,
    configure_logger,
    make_central_vec_env,
)


def main(argv: list[str] | None = None) -> Path:
    """Parse arguments, train, save; returns the model path."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", choices=("ppo", "maskable_ppo"), default="maskable_ppo")
    ap.add_argument("--steps", type=int, default=2048, help="total env steps")
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--subproc", action="store_true", help="SubprocVecEnv instead of Dummy")
    ap.add_argument("--n-agents", type=int, default=2)
    ap.add_argument("--n-objects", type=int, default=8)
    ap.add_argument("--max-cycles", type=int, default=30)
    ap.add_argument("--n-steps", type=int, default=128, help="rollout length per env")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--log-dir", default="runs/sb3_ppo_logs")
    ap.add_argument("--out", default="runs/sb3_ppo.zip")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    env = make_central_vec_env(args.n_envs, seed=args.seed, subproc=args.subproc,
                               n_agents=args.n_agents, n_objects=args.n_objects,
                               max_cycles=args.max_cycles)
    model = build_model(args.algo, env, seed=args.seed, n_steps=args.n_steps)
    model.set_logger(configure_logger(args.log_dir))
    episodes = EpisodeLogCallback()
    callbacks = [episodes] + ([] if args.no_progress else [TqdmCallback(args.steps, args.algo)])
    model.learn(total_timesteps=args.steps, callback=callbacks)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    env.close()
    n = len(episodes.episodes)
    sr = sum(e["success"] for e in episodes.episodes) / max(n, 1)
    print(f"saved {out} ({n} training episodes, training SR {sr:.2f}); logs in {args.log_dir}")
    return out


if __name__ == "__main__":
    main()
