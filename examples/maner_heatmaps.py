"""Look inside one MANER decision: Q_pick, Q_feas, Q_qual, Q_place and the k regions.

Runs MANER (the shipped weights, or the label-function oracle with ``--oracle`` / when no
weights are installed) for a few macro-steps and saves, per step, a PNG with the scene and the
2 x 2 heatmap panel of the decision, then prints what each robot chose.

    python examples/maner_heatmaps.py --seed 3 --steps 2 --out heatmaps/
"""

from __future__ import annotations

import argparse
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

import maner_env
from maner_agents.maner.checkpoint import CheckpointNotFoundError
from maner_agents.maner.policy import ManerOraclePolicy, ManerPolicy
from maner_agents.maner.visualize import decision_panel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--out", default="heatmaps")
    ap.add_argument("--oracle", action="store_true", help="label functions instead of networks")
    args = ap.parse_args()

    # full_heatmaps: evaluate every heatmap (by default a decision skips those that cannot
    # change it, and the panel would show them blank; the actions are the same either way).
    if args.oracle:
        policy = ManerOraclePolicy(full_heatmaps=True)
    else:
        try:
            policy = ManerPolicy.from_pretrained(full_heatmaps=True)
        except CheckpointNotFoundError as exc:
            print(f"{exc}\n-> using the label-function oracle instead")
            policy = ManerOraclePolicy(full_heatmaps=True)

    env = maner_env.parallel_env(n_agents=3, n_objects=8)
    obs, infos = env.reset(seed=args.seed)
    policy.reset(infos, seed=args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for step in range(args.steps):
        if policy.requires_privileged_scene:  # the oracle reads the ground truth
            policy.set_scene(env.unwrapped.scene.copy())
        actions = policy.act(obs)
        d = policy.last_decision
        scene_img = obs["robot_0"]["current"]
        frame = np.concatenate([scene_img, decision_panel(d, scene_img)], axis=1)
        path = out / f"step_{step:02d}.png"
        imageio.imwrite(path, frame)
        print(f"step {step}: {path}  ({d.timings['total']:.2f} s, {d.plan_calls} σ calls)")
        for rd in d.robots:
            where = "-" if rd.chosen is None else np.round(rd.place_xy[rd.chosen], 2).tolist()
            print(f"  robot {rd.robot}: object {rd.object_index}, {len(rd.place_xy)} regions, "
                  f"place {where}: {rd.status}")
        obs, _rewards, _terms, _truncs, infos = env.step(actions)
        print("  env:", {a: i["action_status"] for a, i in infos.items()})
        if not env.agents:
            break


if __name__ == "__main__":
    main()
