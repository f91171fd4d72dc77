"""Smoke tests of every script in ``benchmarks/`` and ``examples/`` (issue 18 item 11).

The README quotes these scripts' output, so each must at least run end to end. Each runs once,
in its own interpreter, with its smallest settings (quick flags, one episode/seed/step, tiny
images); two run at a time (the suite's machines have 2 cores). A test per script then checks
the exit status and a line of the output it must print. The figures themselves are not
asserted: these runs are too small to mean anything.

``benchmarks/maner_datagen.py quality`` needs a generated dataset (``--data``) and is not run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: name -> (script and arguments; ``{out}`` is a temporary folder, text the output must hold)
SCRIPTS: dict[str, tuple[list[str], str]] = {
    "benchmarks/env.py": (["--quick", "--resets", "1", "--episodes", "1", "--steps", "1",
                           "--image-size", "96"], "both renders"),
    "benchmarks/classical_baselines.py": (["--episodes", "1", "--agents", "2", "--objects", "2",
                                           "--image-size", "96", "--policies", "greedy"],
                                          "greedy"),
    "benchmarks/harness.py": (["--episodes", "1", "--records", "20", "--repeats", "1"],
                              "targets:"),
    "benchmarks/maner_datagen.py": (["speed", "--states", "1", "--repeats", "1"], ""),
    "benchmarks/maner_policy.py": (["--robots", "2", "--objects", "2", "--fixed-robots", "2",
                                    "--fixed-objects", "2", "--target-config", "2", "2",
                                    "--episodes", "1", "--image-size", "96", "--uncertified",
                                    "--max-cycles-factor", "1", "--oracle"], "growth exponent"),
    "benchmarks/maner_train_speed.py": (["--quick", "--cpu-only", "--iters", "1", "--repeats",
                                         "1", "--threads", "1"], "cpu preset"),
    "benchmarks/perception.py": (["--n", "2", "--n-noise", "1"], "recall"),
    "benchmarks/planner.py": (["--quick", "--cells", "50", "--robots", "2"], ""),
    "benchmarks/scenes.py": (["--agents", "2", "--objects", "3", "--seeds", "1", "--out",
                              "{out}/scenes.jsonl"], ""),
    "benchmarks/rl.py": (["learn", "--quick", "--steps", "8", "--n-steps", "8", "--batch-size",
                          "8", "--eval-episodes", "1", "--eval-every", "8", "--seeds", "0",
                          "--workers", "1", "--out", "{out}/rl"], "budget:"),
    "examples/benchmark_my_policy.py": (["--out", "{out}/my", "--episodes", "1", "--objects",
                                         "2"], "episodes run"),
    "examples/maner_heatmaps.py": (["--steps", "1", "--oracle", "--out", "{out}/hm"], "step 0"),
    "examples/quickstart.py": (["--out", "{out}/ep.gif", "--agents", "2", "--objects", "2",
                                "--image-size", "96"], "wrote"),
    "examples/sb3_finetune_maner.py": (["--steps", "8", "--random-init", "--n-steps", "8",
                                        "--batch-size", "8", "--max-cycles", "1", "--n-agents",
                                        "2", "--n-objects", "2", "--log-dir", "{out}/ftlog",
                                        "--out", "{out}/ft.zip", "--no-progress"], "saved"),
    "examples/sb3_ppo.py": (["--steps", "8", "--n-envs", "1", "--n-steps", "8", "--max-cycles",
                             "1", "--n-agents", "2", "--n-objects", "2", "--log-dir",
                             "{out}/ppolog", "--out", "{out}/ppo.zip", "--no-progress"], ""),
}


def test_every_script_has_a_smoke_run():
    scripts = {str(p.relative_to(ROOT)) for d in ("benchmarks", "examples")
               for p in (ROOT / d).glob("*.py")}
    assert scripts == set(SCRIPTS), scripts ^ set(SCRIPTS)


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg", "TQDM_DISABLE": "1"}

    def run(name: str) -> tuple[subprocess.CompletedProcess, float]:
        args = [a.replace("{out}", str(out)) for a in SCRIPTS[name][0]]
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, str(ROOT / name), *args], cwd=out, env=env,
                              capture_output=True, text=True, timeout=600)
        return proc, time.perf_counter() - t0

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(SCRIPTS, pool.map(run, SCRIPTS), strict=True))


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_script_runs(smoke_runs, name):
    proc, _wall = smoke_runs[name]
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    assert proc.stdout.strip(), f"{name} printed nothing"
    expected = SCRIPTS[name][1]
    assert expected in proc.stdout, f"{name}: {expected!r} not in\n{proc.stdout[-2000:]}"
