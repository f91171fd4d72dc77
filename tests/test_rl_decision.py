"""Decision-level RL view (maner_agents/RearrangeManer-v0): registration, checkers, masks, the
all-zeros == maner equivalence, the MANER-initialised SB3 policies and the sb3: adapter.
Small configs (240 px images, 2 robots, 3-4 objects)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch

import maner_agents
from maner_agents.bench.runner import EpisodeTask, run_episode
from maner_agents.maner.candidates import FEATURES
from maner_agents.registry import resolve
from maner_agents.rl.decision_env import DECISION_ENV_ID, RearrangeManerEnv

torch.set_num_threads(1)

CFG = {"n_agents": 2, "n_objects": 4, "image_size": 240, "task": "random", "n_obstacles": 5,
       "arena_size": 4.5, "max_cycles": 6}
#: Shuffle scenes (targets start occupied): 6 macro-steps with waits, for the equivalence test.
EQUIV_CFG = {**CFG, "n_objects": 6, "task": "shuffle", "max_cycles": 10}
METRICS = ("placed", "success", "distance_m", "completion_time_s", "steps", "plan_failures",
           "collisions")


@pytest.fixture(scope="module")
def env():
    e = gymnasium.make(DECISION_ENV_ID, **CFG)
    yield e
    e.close()


def _feature(obs, env, name):
    return obs["features"].reshape(env.unwrapped.feature_shape)[..., FEATURES.index(name)]


def test_registered_on_import_and_action_masks_reachable_through_make(env):
    assert maner_agents.DECISION_ENV_ID == DECISION_ENV_ID in gymnasium.registry
    assert isinstance(env.unwrapped, RearrangeManerEnv)
    obs, _ = env.reset(seed=0)
    m, c = env.unwrapped.n_robots, env.unwrapped.n_candidates
    mask = env.action_masks()  # forwarded by the outermost wrapper
    assert mask.shape == (m * (c + 1),) and mask.dtype == bool
    np.testing.assert_array_equal(mask, env.get_wrapper_attr("action_masks")())
    # The central (patch-level) view too: it raised AttributeError before.
    central = gymnasium.make("maner_env/RearrangeCentral-v0", n_agents=2, n_objects=3,
                             image_size=96, max_cycles=2, max_episode_steps=2)
    central.reset(seed=0)
    cm = central.action_masks()
    np.testing.assert_array_equal(cm, central.unwrapped.action_masks())
    np.testing.assert_array_equal(cm, central.get_wrapper_attr("action_masks")())
    central.close()


def test_gymnasium_and_sb3_env_checkers_pass(env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded feature boxes are intended
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)


def test_masks_features_and_choices(env):
    u = env.unwrapped
    obs, info = env.reset(seed=1)
    m, c = u.n_robots, u.n_candidates
    mask = env.action_masks().reshape(m, c + 1)
    valid = _feature(obs, env, "valid") > 0
    np.testing.assert_array_equal(mask[:, :c], valid)
    assert mask[:, c].all() and mask[:, 0].all()  # wait, and Algorithm 1's choice, always
    assert (_feature(obs, env, "maner")[:, 0] == 1).all()
    assert (_feature(obs, env, "maner")[:, 1:] == 0).all()
    cset = u.candidates
    assert info["n_candidates"] == tuple(len(r) for r in cset.robots)
    for r, cands in enumerate(cset.robots):
        first = cands[0]
        for k, cand in enumerate(cands):
            fills = _feature(obs, env, "fills_target")[r, k]
            assert fills == float(cand.place_target >= 0) or cand.is_wait
            if k and not first.is_wait:  # no alternative duplicates Algorithm 1's choice
                assert not (cand.object_index == first.object_index
                            and np.allclose(cand.place_xy, first.place_xy))
        objs = [cand.object_index for cand in cands[1:]]
        assert len(set(objs) - {first.object_index}) <= u.objects_per_robot
    # An alternative is executed as itself; an empty slot waits and is counted.
    r_alt = next((r for r in range(m) if mask[r, 1]), None)
    assert r_alt is not None, "expected an alternative candidate on this scene"
    choice = np.full(m, c, dtype=np.int64)
    choice[r_alt] = 1
    expected = cset.actions(choice)
    assert expected[cset.agents[r_alt]] is cset.robots[r_alt][1].action
    empty = np.flatnonzero(~mask[1 - r_alt, :c])  # slots empty for the other robot
    if len(empty):
        choice[1 - r_alt] = int(empty[0])
    _, reward, *_rest, info = env.step(choice)
    assert isinstance(reward, float)
    assert info["action_status"][r_alt] != "wait"
    if len(empty):
        assert info["action_status"][1 - r_alt] == "wait" and info["empty_choices"] == 1
    with pytest.raises(ValueError, match="action entries"):
        env.step(np.array([c + 1, 0]))
    with pytest.raises(ValueError, match="objects_per_robot"):
        RearrangeManerEnv(objects_per_robot=0, **CFG)
    with pytest.raises(ValueError, match="obs_size"):
        RearrangeManerEnv(obs_size=8, **CFG)


@pytest.fixture(scope="module")
def equiv_env():
    e = gymnasium.make(DECISION_ENV_ID, **EQUIV_CFG)
    yield e
    e.close()


@pytest.mark.parametrize("seed", [3, 11])
def test_all_zeros_reproduces_maner_bench(equiv_env, seed):
    """Candidate 0 is Algorithm 1's own choice: all zeros == maner bench, same seed."""
    env = equiv_env
    rec = run_episode(EpisodeTask(resolve("maner"), EQUIV_CFG, seed, 0, lower_bound=False))
    assert rec["failure_reason"] in (None, "max_cycles"), rec["failure_reason"]
    assert rec["steps"] >= 4
    obs, _ = env.reset(seed=seed)
    done, info, steps = False, {}, 0
    zeros = np.zeros(env.unwrapped.n_robots, dtype=np.int64)
    while not done:
        obs, _, term, trunc, info = env.step(zeros)
        assert info["maner_choice"]
        steps += 1
        done = term or trunc
    for key in METRICS:
        assert info[key] == rec[key], key
    assert steps == rec["steps"]


def _vec(n: int = 1):
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(lambda: gymnasium.make(DECISION_ENV_ID, **CFG), n_envs=n, seed=0)


@pytest.mark.parametrize("algo", ["maskable_ppo", "ppo"])
def test_policy_starts_at_maner_trains_saves_and_benchmarks(tmp_path, algo):
    from maner_agents.rl.decision_adapter import DecisionSB3Policy
    from maner_agents.rl.decision_policy import build_decision_model
    from maner_agents.rl.sb3_policy import SB3Policy

    venv = _vec()
    model = build_decision_model(venv, algo=algo, n_steps=8, batch_size=4, n_epochs=1)
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, 0)  # the deterministic policy is MANER
    obs_t, _ = model.policy.obs_to_tensor(obs)
    with torch.no_grad():
        logits = model.policy.mlp_extractor.forward_actor(model.policy.extract_features(obs_t))
    m, c = model.policy.n_robots, model.policy.n_candidates
    probs = torch.softmax(logits.reshape(m, c + 1), dim=-1)
    assert float(probs[:, 0].min()) > 0.9  # sampled actions mostly keep Algorithm 1's choice
    untrained = tmp_path / "untrained.zip"
    model.save(untrained)
    model.learn(8)
    trained = tmp_path / "trained.zip"
    model.save(trained)
    venv.close()
    # sb3:PATH.zip drives the PettingZoo env with Algorithm 1's candidates and the model.
    adapter = SB3Policy(str(untrained))
    assert isinstance(adapter, DecisionSB3Policy)
    assert adapter.maskable == (algo == "maskable_ppo")
    ref = run_episode(EpisodeTask(resolve("maner"), CFG, 3, 0, lower_bound=False))
    rec = run_episode(EpisodeTask(resolve(f"sb3:{untrained}"), CFG, 3, 0, lower_bound=False))
    for key in METRICS:
        assert rec[key] == ref[key], key
    rec = run_episode(EpisodeTask(resolve(f"sb3:{trained}"), CFG, 3, 0, lower_bound=False))
    assert rec["failure_reason"] in (None, "max_cycles"), rec["failure_reason"]
    assert rec["steps"] >= 1
