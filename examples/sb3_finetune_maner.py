"""Fine-tune MANER's heatmap networks with MaskablePPO on the centralized rearrangement env.

The policy (:class:`maner_agents.rl.maner_sb3.ManerActorCriticPolicy`) takes its pick logits
from Φ_pick and its place logits from the paper's ``Q_place = 0.2 Q_feas + 0.8 Q_qual`` (as
``log`` scores, conditioned on the sampled pick), masked by the env's ``action_masks()``; the
value head is a separate CNN. The networks start from the pretrained weights
(``maner_agents/weights`` or ``--weights DIR``); without them the script stops with an error
naming the folder, unless you pass ``--random-init``.

Run::

    python examples/sb3_finetune_maner.py --steps 1000 --out runs/maner_ppo.zip
    python examples/sb3_finetune_maner.py --random-init --steps 200      # no weights needed
    maner bench --policies sb3:runs/maner_ppo.zip maner --episodes 5 --agents 2 --objects 8

(SB3 zips contain pickled objects: only load models from trusted sources.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from maner_agents.maner.checkpoint import CheckpointNotFoundError
from maner_agents.rl.train import (
    EpisodeLogCallback,
    TqdmCallback,
    build_model,
    configure_logger,
    make_central_vec_env,
)


def main(argv: list[str] | None = None) -> Path:
    """Parse arguments, fine-tune, save; returns the model path."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1024, help="total env steps")
    ap.add_argument("--weights", default=None, help="pretrained weights folder")
    ap.add_argument("--random-init", action="store_true",
                    help="start from random networks (no pretrained weights needed)")
    ap.add_argument("--n-envs", type=int, default=1)
    ap.add_argument("--n-agents", type=int, default=2)
    ap.add_argument("--n-objects", type=int, default=8)
    ap.add_argument("--max-cycles", type=int, default=30)
    ap.add_argument("--n-steps", type=int, default=64, help="rollout length per env")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--learning-rate", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--log-dir", default="runs/maner_ppo_logs")
    ap.add_argument("--out", default="runs/maner_ppo.zip")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    env = make_central_vec_env(args.n_envs, seed=args.seed, n_agents=args.n_agents,
                               n_objects=args.n_objects, max_cycles=args.max_cycles)
    try:
        model = build_model("maner_ppo", env, seed=args.seed, n_steps=args.n_steps,
                            batch_size=args.batch_size, n_epochs=4,
                            learning_rate=args.learning_rate, weights=args.weights,
                            random_init=args.random_init)
    except CheckpointNotFoundError as exc:
        sys.exit(f"error: {exc}\n(pass --random-init to fine-tune from random networks)")
    model.set_logger(configure_logger(args.log_dir))
    episodes = EpisodeLogCallback()
    callbacks = [episodes] + ([] if args.no_progress else [TqdmCallback(args.steps, "maner")])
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
