"""MANER's region proposal k-means checked by its definition, and MANER's determinism across
processes (issue 18 item 8 and "also missing").

The k-means facts are read from the policy's public decision record (``last_decision``:
``filtered`` = S, ``region_labels``, ``region_centers``, ``q_place``, ``geometry``), so the test
does not depend on which module runs the clustering.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import maner_env
from maner_agents.maner.policy import ManerOraclePolicy

ROOT = Path(__file__).resolve().parents[1]


def _kmeans_decisions():
    """Robot decisions of the first MANER decision on shuffle scenes (blocking objects are
    parked, so S holds hundreds of patches and k-means really runs)."""
    out = []
    for seed in (0, 1):
        env = maner_env.parallel_env(n_agents=2, n_objects=6, image_size=240, task="shuffle",
                                     n_obstacles=3, arena_size=4.5)
        obs, infos = env.reset(seed=seed)
        pol = ManerOraclePolicy(alpha=0.2)
        pol.reset(infos, seed=seed)
        pol.set_scene(env.unwrapped.scene.copy())
        pol.act(obs)
        d = pol.last_decision
        k = pol.config.effective_k
        out += [(d, rd, k) for rd in d.robots
                if rd.filtered is not None and int(rd.filtered.sum()) > k]
    return out


def test_kmeans_regions_are_nearest_centre_clusters_with_weighted_mean_centres():
    decisions = _kmeans_decisions()
    assert len(decisions) >= 2, "no decision clustered more than k patches"
    for d, rd, k in decisions:
        si, sj = np.nonzero(rd.filtered)
        pts = d.geometry.patch_center_world(np.column_stack([si, sj]))
        w = np.maximum(d.q_place[rd.robot][si, sj], 1e-9)  # the documented weights, Q_place
        lab = rd.region_labels[si, sj]
        assert np.all(rd.region_labels[~rd.filtered] == -1)
        assert sorted(set(lab.tolist())) == list(range(k))  # k non-empty regions
        # Centres: the Q_place-weighted mean of each region's patch centres (an unweighted mean
        # is 0.15-0.4 m away on these scenes).
        centres = np.array([np.average(pts[lab == j], axis=0, weights=w[lab == j])
                            for j in range(k)])
        unweighted = np.array([pts[lab == j].mean(axis=0) for j in range(k)])
        assert np.linalg.norm(centres - unweighted, axis=1).max() > 1e-3  # weights matter here
        # Assignment: every patch belongs to its nearest centre.
        dist = np.linalg.norm(pts[:, None] - centres[None], axis=2)
        assert np.all(dist[np.arange(len(pts)), lab] <= dist.min(axis=1) + 1e-9)
        # The proposed regions' centres are k-means centres (some may be dropped by snapping).
        assert 1 <= len(rd.region_centers) <= k
        gap = np.linalg.norm(rd.region_centers[:, None] - centres[None], axis=2).min(axis=1)
        assert gap.max() < 1e-9, gap


_DETERMINISM_SCRIPT = """
import json, sys
import torch
torch.set_num_threads(1)
import maner_env
from maner_agents.maner.policy import make_policy

# A shuffle scene: blocking objects are parked, so k-means (seeded from the policy's RNG) runs.
env = maner_env.parallel_env(n_agents=2, n_objects=6, image_size=240, task="shuffle",
                             n_obstacles=3, arena_size=4.5)
obs, infos = env.reset(seed=0)
pol = make_policy("maner")
pol.reset(infos, seed=0)
trace = []
for _ in range(2):
    if not env.agents:
        break
    act = pol.act(obs)
    trace.append({a: None if v is None else
                  {k: [float(x) for x in (v[k] if k != "mode" else [v[k]])] for k in sorted(v)}
                  if isinstance(v, dict) else [float(x) for x in v] for a, v in act.items()})
    obs, _, _, _, infos = env.step(act)
    trace.append({a: i["action_status"] for a, i in infos.items()})
    trace.append(sum(int(rd.region_labels is not None and rd.region_labels.max() >= 0
                         and int(rd.filtered.sum()) > pol.config.effective_k)
                     for rd in pol.last_decision.robots))
print("TRACE" + json.dumps(trace, sort_keys=True))
"""


def test_maner_is_deterministic_across_processes():
    # Same seed -> same actions in two fresh interpreters (different hash seeds), run at once.
    procs = []
    for hash_seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed, "OMP_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        procs.append(subprocess.Popen([sys.executable, "-c", _DETERMINISM_SCRIPT], cwd=ROOT,
                                      env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    traces = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        line = next(x for x in out.splitlines() if x.startswith("TRACE"))
        traces.append(json.loads(line[len("TRACE"):]))
    assert traces[0] == traces[1]
    actions = traces[0][::3]
    assert any(v is not None for step in actions for v in step.values()), traces[0]
    assert sum(traces[0][2::3]) >= 1, traces[0]  # k-means ran in these decisions


@pytest.mark.parametrize("seed", [3])
def test_maner_same_seed_same_actions_in_process(seed):
    # The in-process counterpart (cheap): a second policy and env with the same seed repeat it.
    def run():
        env = maner_env.parallel_env(n_agents=2, n_objects=6, image_size=240, task="shuffle",
                                     n_obstacles=3, arena_size=4.5)
        obs, infos = env.reset(seed=seed)
        pol = ManerOraclePolicy()
        pol.reset(infos, seed=seed)
        pol.set_scene(env.unwrapped.scene.copy())
        return pol.act(obs)

    a, b = run(), run()
    assert a.keys() == b.keys()
    for agent in a:
        if a[agent] is None:
            assert b[agent] is None
        else:
            for key in a[agent]:
                np.testing.assert_array_equal(np.asarray(a[agent][key]), np.asarray(b[agent][key]))
