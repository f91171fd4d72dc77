"""Benchmark your own policy against the classical greedy baseline on a tiny seeded suite.

    python examples/benchmark_my_policy.py [--out results/my_policy] [--episodes 3] [--objects 4]

The policy below ("nearest object first") sees only what any policy sees — the current and
target images and the camera from the reset infos — and uses the package's perception to find
objects and targets. Same command line: ``maner bench --policies
nearest=mymodule:NearestFirst greedy --agents 2 --objects 4 --episodes 3``.
"""

from __future__ import annotations

import argparse

import numpy as np

from maner_agents import BasePolicy, register
from maner_agents.bench import Suite, run_benchmark


class NearestFirst(BasePolicy):
    """Each robot carries the nearest misplaced object to the nearest free same-colour target."""

    name = "nearest"

    def act(self, observations: dict) -> dict:
        from maner_agents.perception import perceive, perceive_target
        from maner_env.actions import pick_place_action, wait_action
        from maner_env.matching import match_targets

        agents = list(observations)
        info = self.infos[agents[0]]
        cam, tol = info["camera"], info["config"]["success_tol"]
        now = perceive(observations[agents[0]]["current"], cam, n_robots=len(agents))
        goal = perceive_target(observations[agents[0]]["target"], cam)
        match = match_targets(now.object_positions, now.object_colors, goal.object_positions,
                              goal.object_colors, tolerance=tol)
        todo = set(np.flatnonzero(match.object_target < 0).tolist())
        free = set(np.flatnonzero(match.target_object < 0).tolist())
        actions = {a: wait_action() for a in agents}
        for i, agent in enumerate(agents):
            if not todo or not now.robot_found[i]:
                continue
            o = min(todo, key=lambda k: np.linalg.norm(now.object_positions[k]
                                                       - now.robot_positions[i]))
            same = [t for t in free if goal.object_colors[t] == now.object_colors[o]]
            if not same:
                continue
            t = min(same, key=lambda k: np.linalg.norm(goal.object_positions[k]
                                                       - now.object_positions[o]))
            todo.discard(o)
            free.discard(t)
            actions[agent] = pick_place_action(now.object_pixels[o], goal.object_pixels[t])
        return actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/my_policy")
    parser.add_argument("--episodes", type=int, default=3, help="seeded episodes per policy")
    parser.add_argument("--objects", type=int, default=4)
    args = parser.parse_args()
    register("nearest", f"{__name__}:NearestFirst", overwrite=True,
             description="nearest object first (examples/benchmark_my_policy.py)")
    suite = Suite("my-policy", policies=("nearest", "greedy"), agents=(2,),
                  objects=(args.objects,), episodes=args.episodes, reference="greedy")
    report = run_benchmark(suite, args.out)
    with open(f"{args.out}/tables.md", encoding="utf-8") as fh:
        print(fh.read().split("### Table I")[0])
    print(f"{report.n_run} episodes run; results in {args.out}/")


if __name__ == "__main__":
    main()
