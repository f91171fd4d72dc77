"""The ecosystem's own API checks (pettingzoo.test) plus registration and space contracts."""

from __future__ import annotations

import subprocess
import sys
import types
import warnings
from contextlib import contextmanager
from functools import partial

import gymnasium
import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import maner_env
from maner_env.parallel import RearrangeParallelEnv

TINY = {"image_size": 96, "n_agents": 2, "n_objects": 3, "n_obstacles": 2, "max_cycles": 12}

#: Checker warnings known to be harmless: the action space is a Dict (mode, pick, place) by
#: design, which PettingZoo's api_test flags as "probably should be Box or Discrete".
HARMLESS_WARNINGS = (r"Action space for each agent probably should be gymnasium\.spaces",)


@contextmanager
def only_harmless_warnings():
    """Every warning other than :data:`HARMLESS_WARNINGS` raises inside the block (checker
    complaints fail the test instead of passing silently)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for pattern in HARMLESS_WARNINGS:
            warnings.filterwarnings("ignore", message=pattern, category=UserWarning)
        yield


def test_parallel_api():
    env = maner_env.parallel_env(**TINY)
    with only_harmless_warnings():
        parallel_api_test(env, num_cycles=20)


def test_parallel_seed():
    with only_harmless_warnings():
        parallel_seed_test(partial(maner_env.parallel_env, **TINY), num_cycles=20)


def test_aec_api():
    env = maner_env.env(**TINY)
    with only_harmless_warnings():
        api_test(env, num_cycles=20)


def test_aec_seed():
    with only_harmless_warnings():
        seed_test(partial(maner_env.env, **TINY), num_cycles=20)


def test_max_cycles():
    small = {k: v for k, v in TINY.items() if k != "max_cycles"}
    module = types.SimpleNamespace(parallel_env=partial(maner_env.parallel_env, **small),
                                   env=partial(maner_env.env, **small))
    with only_harmless_warnings():
        max_cycles_test(module)


def test_render():
    with only_harmless_warnings():
        render_test(partial(maner_env.env, **TINY))


def test_state():
    with only_harmless_warnings():
        state_test(maner_env.env(**TINY), maner_env.parallel_env(**TINY), num_cycles=5)


def test_metadata_and_spaces_are_stable_objects():
    env = maner_env.parallel_env(**TINY)
    md = env.metadata
    assert md["name"] and md["render_modes"] == ["rgb_array"] and md["render_fps"] > 0
    assert md["is_parallelizable"] is True
    assert isinstance(env, pettingzoo.ParallelEnv)
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
    a, b = env.possible_agents[:2]
    assert env.action_space(a) is not env.action_space(b)  # seeded independently
    obs_space = env.observation_space(a)
    assert obs_space["current"].shape == (96, 96, 3) and obs_space["current"].dtype == np.uint8
    assert obs_space["pose"].shape == (3,) and obs_space["pose"].dtype == np.float32
    with pytest.raises(ValueError, match="unknown agent"):
        env.action_space("robot_7")
    obs, infos = env.reset(seed=0)
    for agent in env.agents:
        assert obs_space.contains(obs[agent])
    # Each agent owns its image arrays.
    assert obs[a]["current"] is not obs[b]["current"]
    assert np.array_equal(obs[a]["current"], obs[b]["current"])
    assert isinstance(env.unwrapped, RearrangeParallelEnv)


def test_action_space_samples_are_accepted():
    env = maner_env.parallel_env(**TINY)
    env.reset(seed=3)
    for a in env.agents:
        env.action_space(a).seed(0)
    for _ in range(3):
        _, rewards, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert all(isinstance(r, float) for r in rewards.values())
        assert all(i["action_status"] in maner_env.parallel.ACTION_STATUSES
                   for i in infos.values())


def test_registrations():
    par = pettingzoo.make("parallel", maner_env.ENV_ID, **TINY)
    assert isinstance(par.unwrapped, RearrangeParallelEnv)
    aec = pettingzoo.make("aec", maner_env.ENV_ID, **TINY)
    assert isinstance(aec, pettingzoo.AECEnv)
    with only_harmless_warnings():
        central = gymnasium.make(maner_env.CENTRAL_ENV_ID, **TINY)
    obs, info = central.reset(seed=0)
    assert central.observation_space.contains(obs)
    central.close()


def test_import_is_light():
    code = ("import sys, maner_env; "
            "print(','.join(m for m in ('torch', 'pymunk', 'cv2', 'scipy', 'maner_env.parallel') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""
