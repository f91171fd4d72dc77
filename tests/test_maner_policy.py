"""MANER Algorithm 1 (maner_agents.maner.policy): oracle episodes, the decision invariants,
ablation variants, determinism and checkpoint loading. Small configs (240 px images)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import maner_env
from maner_agents.maner import build_network, preset, save_checkpoint
from maner_agents.maner.checkpoint import CheckpointError, CheckpointNotFoundError
from maner_agents.maner.policy import (
    VARIANTS,
    ManerOraclePolicy,
    ManerPolicy,
    ManerPolicyConfig,
    find_weights,
    make_policy,
)
from maner_agents.maner.workspace import Workspace
from maner_env.planning import validate_paths

SMALL = {"image_size": 240, "task": "random", "n_obstacles": 5, "arena_size": 4.5}


def _env(n_agents: int = 2, n_objects: int = 4, **kw):
    return maner_env.parallel_env(n_agents=n_agents, n_objects=n_objects, **{**SMALL, **kw})


def _run(policy, env, seed: int, max_steps: int | None = None):
    obs, infos = env.reset(seed=seed)
    policy.reset(infos, seed=seed)
    info, steps, actions = {}, 0, []
    while env.agents and (max_steps is None or steps < max_steps):
        if policy.requires_privileged_scene:
            policy.set_scene(env.unwrapped.scene.copy())
        act = policy.act(obs)
        actions.append(act)
        obs, _r, _te, _tr, info = env.step(act)
        steps += 1
    return info, actions


@pytest.fixture(scope="module")
def random_nets():
    cfg = preset("cpu").net
    return {n: build_network(n, cfg, seed=i).eval() for i, n in enumerate(("pick", "feas", "qual"))}


def _first_decision(seed: int = 5, **kw):
    env = _env(3, 8)
    obs, infos = env.reset(seed=seed)
    pol = ManerOraclePolicy(**kw)
    pol.reset(infos, seed=seed)
    pol.set_scene(env.unwrapped.scene.copy())
    actions = pol.act(obs)
    return pol, env, obs, actions, pol.last_decision


@pytest.fixture(scope="module")
def oracle_decision():
    """First decision of the (efficient) oracle on a 3-robot, 8-object scene, with its env."""
    return _first_decision()


@pytest.fixture(scope="module")
def paper_decision():
    """The same with the paper's labels and rules (``labels="paper"``)."""
    return _first_decision(labels="paper")


def test_oracle_solves_simple_scene():
    info, _ = _run(ManerOraclePolicy(), _env(), seed=0)
    final = info[next(iter(info))]
    assert final["success"] is True
    assert final["placed"] == final["n_targets"] == 4


def test_unique_objects_and_patches_per_robot(oracle_decision):
    _, _, _, actions, d = oracle_decision
    picked = [rd.object_index for rd in d.robots if rd.object_index is not None]
    assert len(picked) >= 2
    assert len(set(picked)) == len(picked)
    patches = d.geometry.patch_of_pixel(d.estimate.object_pixels[picked])
    assert len({tuple(p) for p in patches}) == len(picked)
    # Pick points are the picked objects' perceived pixel centroids.
    for a, rd in zip(sorted(actions), d.robots, strict=True):
        if rd.chosen is not None:
            np.testing.assert_allclose(actions[a]["pick"], rd.object_uv, atol=1e-3)


def test_greedy_pick_serves_the_best_pair_first(paper_decision):
    _, _, _, _, d = paper_decision
    ij = d.geometry.patch_of_pixel(d.estimate.object_pixels)
    score = np.where(d.offerable, d.q_pick[:, ij[:, 0], ij[:, 1]], -np.inf)
    r, o = np.unravel_index(np.argmax(score), score.shape)
    assert d.robots[r].object_index == o
    for rd in d.robots:
        if rd.object_index is not None:
            assert d.offerable[rd.robot, rd.object_index]


def test_alpha_filter_and_kmeans_regions(oracle_decision):
    pol, _, _, _, d = oracle_decision
    alpha, k = pol.config.alpha, pol.config.k
    proposing = [rd for rd in d.robots if rd.filtered is not None]
    assert proposing
    for rd in proposing:
        q = d.q_place[rd.robot]
        assert not np.any(rd.filtered & ~rd.valid_patches)
        qmax = q[rd.valid_patches].max()
        above = rd.valid_patches & (q > alpha * qmax)
        # Every valid patch above the threshold is in S ...
        assert np.all(rd.filtered[above])
        # ... and S is padded with the next-best valid patches up to k, no further.
        n_s = int(rd.filtered.sum())
        assert n_s == max(int(above.sum()), min(k, int(rd.valid_patches.sum())))
        extra = rd.filtered & ~above
        if extra.any():
            rest = rd.valid_patches & ~rd.filtered
            assert not rest.any() or q[extra].min() >= q[rest].max()
        labels = rd.region_labels[rd.filtered]
        assert set(np.unique(labels)) == set(range(min(k, n_s)))
        assert np.all(rd.region_labels[~rd.filtered] == -1)
        assert 1 <= len(rd.place_xy) <= k
        assert len(rd.region_centers) == len(rd.place_xy) == len(rd.place_target)


def test_place_points_respect_place_rule(oracle_decision):
    _, _, _, _, d = oracle_decision
    ws = Workspace(d.scene, 0.02)
    spec = d.scene.robot
    for rd in d.robots:
        if not len(rd.place_xy):
            continue
        assert ws.valid_points(rd.place_xy, rd.robot, rd.object_index).all()
        others = np.delete(d.scene.object_positions, rd.object_index, axis=0)
        dist = np.linalg.norm(rd.place_xy[:, None] - others[None], axis=-1)
        assert dist.min() >= 2 * spec.object_radius
        robots = d.scene.robot_poses[:, :2]
        assert np.linalg.norm(rd.place_xy[:, None] - robots[None], axis=-1).min() >= (
            spec.radius + spec.object_radius)


def test_chosen_combination_is_feasible(oracle_decision):
    _, _, _, _, d = oracle_decision
    assert d.plan is not None and d.plan_calls >= 1
    chosen = [rd for rd in d.robots if rd.chosen is not None]
    assert chosen
    inp = d.plan_inputs
    paths = [np.asarray(p) for p in d.plan.paths]
    errors = validate_paths(inp["grid"], paths, inp["radius"], inp["speed"], inp["starts"],
                            inp["goals"], inp["dwell"])
    assert errors == []
    places = np.array([rd.place_xy[rd.chosen] for rd in chosen])
    if len(places) > 1:
        gap = np.linalg.norm(places[:, None] - places[None], axis=-1)
        np.fill_diagonal(gap, np.inf)
        assert gap.min() >= 2 * d.scene.robot.object_radius


def test_timings_reported(oracle_decision):
    _, _, _, _, d = oracle_decision
    assert set(d.timings) == {"perception", "networks", "kmeans", "sigma", "total"}
    assert all(v >= 0 for v in d.timings.values())
    assert d.timings["total"] >= d.timings["sigma"]


def test_determinism_same_seed_same_actions():
    _, a1 = _run(ManerOraclePolicy(), _env(3, 6), seed=2, max_steps=2)
    _, a2 = _run(ManerOraclePolicy(), _env(3, 6), seed=2, max_steps=2)
    assert len(a1) == len(a2)
    for s1, s2 in zip(a1, a2, strict=True):
        assert s1.keys() == s2.keys()
        for a in s1:
            assert s1[a]["mode"] == s2[a]["mode"]
            np.testing.assert_array_equal(s1[a]["pick"], s2[a]["pick"])
            np.testing.assert_array_equal(s1[a]["place"], s2[a]["place"])


def test_k1_proposes_one_region():
    env = _env(3, 8)
    obs, infos = env.reset(seed=5)
    pol = ManerOraclePolicy(k=1)
    assert pol.config.effective_k == 1
    pol.reset(infos, seed=5)
    pol.set_scene(env.unwrapped.scene.copy())
    pol.act(obs)
    rds = [rd for rd in pol.last_decision.robots if rd.object_index is not None]
    assert rds and all(len(rd.place_xy) <= 1 for rd in rds)
    assert all(int(rd.filtered.sum()) == 0 or set(np.unique(rd.region_labels[rd.filtered])) == {0}
               for rd in rds if rd.filtered is not None)


def test_variant_k1_forces_one_region(random_nets):
    pol = ManerPolicy(random_nets, variant="k1", k=3)
    assert pol.config.effective_k == 1 and pol.name == "maner-k1"


def test_no_pick_picks_random_valid_objects(random_nets):
    env = _env(3, 8)
    obs, infos = env.reset(seed=5)
    chosen = []
    for seed in range(4):
        pol = ManerPolicy(random_nets, variant="no-pick")
        pol.reset(infos, seed=seed)
        pol.act(obs)
        d = pol.last_decision
        assert d.q_pick is None
        picks = [rd.object_index for rd in d.robots if rd.object_index is not None]
        assert picks and len(set(picks)) == len(picks)
        assert all(0 <= o < d.estimate.n_objects for o in picks)
        chosen.append(tuple(rd.object_index for rd in d.robots))
    assert len(set(chosen)) > 1  # random, not argmax: differs across seeds
    ref = ManerOraclePolicy()
    ref.reset(infos, seed=0)
    ref.set_scene(env.unwrapped.scene.copy())
    ref.act(obs)
    argmax = tuple(rd.object_index for rd in ref.last_decision.robots)
    assert any(c != argmax for c in chosen)


def test_no_place_uses_random_valid_place_points(random_nets):
    env = _env(3, 8)
    obs, infos = env.reset(seed=5)
    points = []
    for seed in range(3):
        pol = ManerPolicy(random_nets, variant="no-place")
        pol.reset(infos, seed=seed)
        pol.act(obs)
        d = pol.last_decision
        assert d.q_place is None and d.q_feas is None and d.q_qual is None
        ws = Workspace(d.scene, pol.config.place_margin)
        for rd in d.robots:
            if rd.object_index is None or not len(rd.place_xy):
                continue
            assert rd.filtered is None
            cand = ws.candidates(rd.robot, rd.object_index)
            # Each random point is one of the valid place points (cell centres).
            assert np.linalg.norm(rd.place_xy[:, None] - cand[None], axis=-1).min(axis=1).max() \
                < 1e-9
            points.append(np.round(rd.place_xy, 6).tobytes())
    assert len(set(points)) > 1


def test_network_policy_acts_with_valid_actions(random_nets):
    env = _env(2, 4)
    obs, infos = env.reset(seed=1)
    pol = ManerPolicy(random_nets)
    pol.reset(infos, seed=1)
    actions = pol.act(obs)
    d = pol.last_decision
    g = preset("cpu").net.grid_size
    assert d.q_pick.shape == (2, g, g)
    assert d.q_place.shape == (2, g, g)
    np.testing.assert_allclose(d.q_place, 0.2 * d.q_feas + 0.8 * d.q_qual)
    space = env.action_space("robot_0")
    for a in actions.values():
        assert space.contains(a)
    env.step(actions)  # accepted by the env


def test_config_validation():
    with pytest.raises(ValueError, match="alpha"):
        ManerPolicyConfig(alpha=1.0)
    with pytest.raises(ValueError, match="variant"):
        ManerPolicyConfig(variant="nope")
    with pytest.raises(ValueError, match="k must be"):
        ManerPolicyConfig(k=0)
    with pytest.raises(ValueError, match="w_feas"):
        ManerPolicyConfig(w_feas=0.0)
    with pytest.raises(ValueError, match="unknown ManerPolicy options"):
        ManerOraclePolicy(alpah=0.5)
    with pytest.raises(ValueError, match="needs the networks"):
        ManerPolicy(None, variant="maner")
    with pytest.raises(ValueError, match="variant"):
        make_policy("bogus")
    assert set(VARIANTS) == {"maner", "k1", "no-pick", "no-place", "oracle", "oracle-pick",
                             "oracle-place"}
    with pytest.raises(ValueError, match=r"needs the networks \['feas', 'qual'\]"):
        ManerPolicy(None, variant="oracle-pick")


@pytest.mark.parametrize(("variant", "labels_for"), [("oracle-pick", "pick"),
                                                     ("oracle-place", "place")])
def test_mixed_oracle_variants_take_one_stage_from_the_labels(random_nets, variant, labels_for):
    """One stage from the label functions (privileged scene), the other from the networks: the
    label stage's heatmaps equal ``maner-oracle``'s on the same state, the network stage's
    equal ``maner``'s."""
    from maner_agents.maner.heatmaps import MixedHeatmaps

    pol = ManerPolicy(random_nets, variant=variant)
    assert pol.requires_privileged_scene is True and pol.name == f"maner-{variant}"
    assert isinstance(pol._source, MixedHeatmaps)
    env = _env(3, 8)
    obs, infos = env.reset(seed=5)
    pol.reset(infos, seed=5)
    with pytest.raises(RuntimeError, match="set_scene"):
        pol.act(obs)
    pol.reset(infos, seed=5)
    pol.set_scene(env.unwrapped.scene.copy())
    pol.act(obs)
    mixed = pol.last_decision
    oracle = ManerOraclePolicy()
    oracle.reset(infos, seed=5)
    oracle.set_scene(env.unwrapped.scene.copy())
    oracle.act(obs)
    net = ManerPolicy(random_nets)
    net.reset(infos, seed=5)
    net.act(obs)
    same_pick = oracle.last_decision if labels_for == "pick" else net.last_decision
    np.testing.assert_allclose(mixed.q_pick, same_pick.q_pick)
    # Φ_qual comes from the other source (it depends on the picked object only): equal where
    # both picked the same object.
    other = net.last_decision if labels_for == "pick" else oracle.last_decision
    shared = [a.robot for a, b in zip(mixed.robots, other.robots, strict=True)
              if a.object_index is not None and a.object_index == b.object_index]
    for r in shared:
        np.testing.assert_allclose(mixed.q_qual[r], other.q_qual[r], atol=1e-6)
    assert shared


def test_oracle_label_options_reach_the_teacher():
    pol = make_policy("oracle", route_factor=1.0, carry_weight=0.5)
    assert pol._source.label_config.route_factor == 1.0
    assert pol._source.label_config.carry_weight == 0.5
    assert make_policy("oracle")._source.label_config.route_factor == 0.25  # the label default
    with pytest.raises(ValueError, match="route_factor"):
        ManerPolicyConfig(route_factor=1.5)


def test_oracle_is_privileged_and_needs_scene():
    pol = make_policy("oracle")
    assert pol.requires_privileged_scene is True and pol.name == "maner-oracle"
    env = _env()
    obs, infos = env.reset(seed=0)
    pol.reset(infos, seed=0)
    with pytest.raises(RuntimeError, match="set_scene"):
        pol.act(obs)


def test_act_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        ManerOraclePolicy().act({})


# ------------------------------------------------------------------ checkpoints
def _save_all(folder: Path, cfg, names=("pick", "feas", "qual")) -> None:
    for i, n in enumerate(names):
        save_checkpoint(folder / f"{n}.safetensors", build_network(n, cfg, seed=i))


def test_from_pretrained_missing(tmp_path):
    with pytest.raises(CheckpointNotFoundError, match="weights folder not found"):
        ManerPolicy.from_pretrained(tmp_path / "nowhere")
    _save_all(tmp_path, preset("cpu").net, names=("pick", "feas"))
    with pytest.raises(CheckpointNotFoundError, match="'qual'"):
        ManerPolicy.from_pretrained(tmp_path)


def test_from_pretrained_corrupt(tmp_path):
    _save_all(tmp_path, preset("cpu").net)
    (tmp_path / "feas.safetensors").write_bytes(b"not a safetensors file at all")
    with pytest.raises(CheckpointError, match="feas.safetensors"):
        ManerPolicy.from_pretrained(tmp_path)


def test_from_pretrained_wrong_config_or_net(tmp_path):
    small = preset("cpu").net.__class__(image_size=48, patch_size=4, d_model=16, depth=1,
                                        heads=2, conv_widths=(8, 8))
    _save_all(tmp_path, small)
    with pytest.raises(CheckpointError, match="different NetConfig"):
        ManerPolicy.from_pretrained(tmp_path)  # preset "cpu" expected
    # A checkpoint of another network under a network's name.
    other = tmp_path / "other"
    _save_all(other, small)
    (other / "pick.safetensors").write_bytes((other / "qual.safetensors").read_bytes())
    with pytest.raises(CheckpointError, match="for network 'qual'"):
        ManerPolicy.from_pretrained(other, preset=None)


def test_from_pretrained_tiny_checkpoints_act(tmp_path):
    small = preset("cpu").net.__class__(image_size=48, patch_size=2, d_model=16, depth=1,
                                        heads=2, conv_widths=(8,))
    _save_all(tmp_path, small)
    files = find_weights(tmp_path)
    assert set(files) == {"pick", "feas", "qual"}
    pol = ManerPolicy.from_pretrained(tmp_path, preset=None, variant="maner")
    assert pol.net_config.grid_size == 24
    env = _env(2, 4)
    obs, infos = env.reset(seed=3)
    pol.reset(infos, seed=3)
    actions = pol.act(obs)
    assert set(actions) == set(obs)


def test_shipped_weights_solve_simple_scene():
    pol = make_policy("maner")  # the weights ship with the package: missing ones fail here
    info, _ = _run(pol, _env(), seed=0)
    final = info[next(iter(info))]
    assert final["success"] is True


@pytest.fixture
def corridor_scene(make_scene):
    """``corridor_scene(object_xy)``: a 4 m x 4 m arena split at x = 2 m by a wall with one
    0.8 m gap (y in [1.6, 2.4]); one robot on the left, one object at ``object_xy``."""

    def make(object_xy):
        walls = [(1.95, 0.0, 2.05, 1.6), (1.95, 2.4, 2.05, 4.0)]
        return make_scene(4.0, [(0.8, 2.0)], [object_xy], [0], [(3.2, 3.2)], [0], walls,
                          floor_gray=180)

    return make


def test_cuts_access_detects_a_place_that_walls_off_a_key_point(corridor_scene):
    ws = Workspace(corridor_scene((3.0, 1.0)), 0.02)
    ws.set_key_points(np.array([[3.0, 1.0], [3.2, 3.2]]))  # the object and its target
    assert ws.key_reach.tolist() == [True, True]
    assert ws.cuts_access(np.array([2.0, 2.0]))  # an object in the gap walls the right half
    # ... unless the only key point behind it is ignored
    assert not ws.cuts_access(np.array([2.0, 2.0]), ignore=np.array([True, True]))
    assert not ws.cuts_access(np.array([1.0, 3.2]))  # open floor on the robot's side
    assert ws.opens_access(0) == 0  # lifting the object opens nothing new


def test_opens_access_counts_what_a_blocking_object_frees(corridor_scene):
    ws = Workspace(corridor_scene((2.0, 2.0)), 0.02)  # the object sits in the gap
    ws.set_key_points(np.array([[3.2, 3.2], [3.0, 1.0]]))
    assert ws.key_reach.tolist() == [False, False]
    assert ws.opens_access(0) == 2
    # with the object lifted, putting it back in the gap would cut both again
    assert ws.cuts_access(np.array([2.0, 2.0]), lifted=0)
    assert not ws.cuts_access(np.array([1.0, 3.2]), lifted=0)


def test_relocate_distance_validated():
    with pytest.raises(ValueError, match="relocate_distance"):
        ManerPolicyConfig(relocate_distance=0.0)


@pytest.mark.parametrize("variant", ["efficient", "paper"])
def test_first_decision_moves_are_purposeful(variant, oracle_decision, paper_decision):
    """Every offered object can fill a target now or must make room; a chosen move of an object
    that is not blocking a needed target goes to a target (no wasted parking at step 0)."""
    pol, _, _, _, d = oracle_decision if variant == "efficient" else paper_decision
    assert pol._blocking_mask is not None
    chosen = [rd for rd in d.robots if rd.chosen is not None]
    assert chosen
    for rd in chosen:
        assert d.offerable[rd.robot, rd.object_index]
        if not pol._blocking_mask[rd.object_index]:
            assert rd.place_target[rd.chosen] >= 0


@pytest.mark.parametrize("labels", ["efficient", "paper"])
def test_shuffle_first_moves_only_make_room(labels):
    """Shuffle: every target starts under a wrong-coloured object, so nothing is ready and the
    first moves must be blocking objects parked off every target they cannot fill."""
    env = _env(3, 8, task="shuffle")
    obs, infos = env.reset(seed=2)
    pol = ManerOraclePolicy(labels=labels)
    pol.reset(infos, seed=2)
    pol.set_scene(env.unwrapped.scene.copy())
    pol.act(obs)
    d = pol.last_decision
    chosen = [rd for rd in d.robots if rd.chosen is not None]
    assert chosen
    tpos = d.target_estimate.object_positions
    tcol = d.target_estimate.object_colors
    for rd in chosen:
        o = rd.object_index
        assert pol._blocking_mask[o]
        p = rd.place_xy[rd.chosen]
        other = tcol != d.estimate.object_colors[o]
        assert np.linalg.norm(tpos[other] - p, axis=1).min() >= 2 * d.scene.robot.object_radius


# ============================================================================ efficient rules
def test_rule_presets_and_variant_names():
    eff, paper = ManerPolicyConfig(), ManerPolicyConfig(labels="paper")
    assert (eff.rule_assignment, eff.rule_parking) == ("joint", "cycles")
    assert (paper.rule_assignment, paper.rule_parking) == ("greedy", "blocking")
    assert paper.rule_makespan_weight == paper.rule_quality_weight == 0.0
    assert ManerPolicyConfig(labels="paper", assignment="joint").rule_assignment == "joint"
    pol = ManerOraclePolicy(labels="paper")
    assert pol._source.label_config.mode == "paper"
    assert ManerOraclePolicy()._source.label_config.mode == "efficient"
    with pytest.raises(ValueError, match="labels"):
        ManerPolicyConfig(labels="fast")
    with pytest.raises(ValueError, match="makespan_weight"):
        ManerPolicyConfig(makespan_weight=-1.0)
    from maner_agents.registry import resolve

    spec = resolve("maner-oracle[labels=paper]")
    made = spec.make()
    assert made.config.labels == "paper" and made.config.variant == "oracle"
    assert made._source.label_config.mode == "paper"


def test_joint_assignment_minimises_the_summed_cost():
    """Greedy serves the best pair first (0.9) and leaves robot 1 with 0.1; the joint
    assignment takes 0.8 + 0.85, the larger product of scores."""
    from types import SimpleNamespace

    pol = ManerOraclePolicy()
    pol._plan = None
    score = np.array([[0.9, 0.8], [0.85, 0.1]])
    patches = np.array([[0, 0], [5, 5]])
    ws = SimpleNamespace(pick_cost=np.ones((2, 2)))
    assert pol._joint_assignment(score, patches, ws) == [1, 0]
    # Both objects in one patch: only one of them may be chosen.
    assert sum(c is not None for c in pol._joint_assignment(score, np.zeros((2, 2), int),
                                                              ws)) == 1


def _hand_env(make_scene, objects, colors, robots, targets, target_colors):
    sc = make_scene(4.0, robots, objects, colors, targets, target_colors)
    env = maner_env.parallel_env(n_agents=len(robots), n_objects=len(objects), image_size=240,
                                 arena_size=4.0)
    obs, infos = env.reset(seed=0, options={"scene": sc})
    return env, obs, infos


@pytest.mark.parametrize("labels", ["efficient", "paper"])
def test_no_parking_while_the_planned_target_is_free(labels, make_scene):
    """A robot next to an object whose target is free takes it there, in both variants; the
    efficient one also takes the far object to its target instead of parking the near one."""
    env, obs, infos = _hand_env(make_scene, [(1.0, 1.0), (3.0, 1.0)], [0, 1],
                                [(0.5, 1.0), (3.5, 1.0)], [(1.0, 3.0), (3.0, 3.0)], [0, 1])
    pol = ManerOraclePolicy(labels=labels)
    pol.reset(infos, seed=0)
    pol.set_scene(env.unwrapped.scene.copy())
    pol.act(obs)
    chosen = [rd for rd in pol.last_decision.robots if rd.chosen is not None]
    assert len(chosen) == 2
    for rd in chosen:
        assert rd.place_target[rd.chosen] >= 0


@pytest.mark.parametrize("labels, moves", [("efficient", 1), ("paper", 2)])
def test_a_blocking_cycle_is_broken_by_one_parking_move(labels, moves, make_scene):
    """Two objects lie on each other's targets: the efficient rules park one of them (the other
    robot waits: parking both only costs distance), the paper's rules park both."""
    env, obs, infos = _hand_env(make_scene, [(1.0, 2.0), (3.0, 2.0)], [0, 1],
                                [(1.0, 1.0), (3.0, 1.0)], [(3.0, 2.0), (1.0, 2.0)], [0, 1])
    pol = ManerOraclePolicy(labels=labels)
    pol.reset(infos, seed=0)
    pol.set_scene(env.unwrapped.scene.copy())
    pol.act(obs)
    d = pol.last_decision
    chosen = [rd for rd in d.robots if rd.chosen is not None]
    assert len(chosen) == moves
    for rd in chosen:
        assert rd.place_target[rd.chosen] < 0  # a parking move
    if labels == "efficient":
        assert pol._plan.cycle[0] == pol._plan.cycle[1] >= 0


def test_efficient_oracle_solves_a_shuffle_with_few_parking_moves(make_scene):
    """The two-object cycle takes three pick-places (one park, two to target)."""
    env, obs, infos = _hand_env(make_scene, [(1.0, 2.0), (3.0, 2.0)], [0, 1],
                                [(1.0, 1.0), (3.0, 1.0)], [(3.0, 2.0), (1.0, 2.0)], [0, 1])
    pol = ManerOraclePolicy()
    pol.reset(infos, seed=0)
    info, steps = {}, 0
    while env.agents and steps < 10:
        pol.set_scene(env.unwrapped.scene.copy())
        obs, _r, _te, _tr, info = env.step(pol.act(obs))
        steps += 1
    final = info[next(iter(info))]
    assert final["success"] is True
    assert final["team_moves_to_target"] == 2 and final["team_moves_elsewhere"] == 1


@pytest.mark.parametrize("release", [False, True])
def test_reselect_offers_failed_objects_to_idle_robots_only_with_release(release):
    """Robot 0's object 2 found no path, robot 1 keeps object 0, robot 2 is idle. Without
    ``release`` only robot 0 chooses again, among the objects nobody took; with it robot 2
    chooses too and may take object 2; robot 0 never takes object 2 again."""
    from types import SimpleNamespace

    from maner_agents.maner.decision import RobotDecision

    pol = ManerOraclePolicy()
    pol._plan = None
    robots = [RobotDecision(r, np.zeros(2)) for r in range(3)]
    robots[0].object_index, robots[0].status = 2, "wait: σ found no path"
    robots[1].object_index, robots[1].status = 0, "pick-place"
    decision = SimpleNamespace(robots=robots)
    seen = {}

    def select(q_pick, ok2, ctx, ws):
        seen["ok"] = ok2.copy()
        return [1, None, 2 if release else None]

    pol._select_objects = select
    pol._propose_regions = lambda d, choice, redo, *a: seen.setdefault("redo", list(redo))
    ctx = SimpleNamespace(robot_positions=np.zeros((3, 2)))
    choice = [2, 0, None]
    assert pol._reselect(decision, choice, np.ones((3, 4), bool), np.zeros((3, 1, 1)),
                         {"wait: σ found no path"}, ctx, None, {}, release=release)
    ok2 = seen["ok"]
    assert not ok2[1].any() and not ok2[:, 0].any()
    assert ok2[0, 1] and ok2[0, 3]
    assert not ok2[0, 2]  # the robot that failed with object 2 chooses another
    assert ok2[2].any() == release and ok2[2, 2] == release
    assert choice == ([1, 0, 2] if release else [1, 0, None])
    assert seen["redo"] == ([0, 2] if release else [0])
    assert isinstance(decision.robots[0], RobotDecision) and decision.robots[1] is robots[1]


def test_reselect_unplanned_option():
    assert ManerPolicyConfig().reselect_unplanned is True
    with pytest.raises(ValueError, match="reselect_unplanned"):
        ManerPolicyConfig(reselect_unplanned=1)
    from maner_agents.registry import resolve

    made = resolve("maner-oracle[reselect_unplanned=False]").make()
    assert made.config.reselect_unplanned is False


def _count_samples(pol):
    """Wrap ``pol``'s network runs; returns ``{net: samples}`` filled as the policy acts."""
    counts = {"pick": 0, "feas": 0, "qual": 0}
    inner = pol._source._run

    def run(name, imgs, maps):
        counts[name] += len(maps)
        return inner(name, imgs, maps)

    pol._source._run = run
    return counts


def test_lazy_heatmaps_same_actions_fewer_network_samples():
    """``full_heatmaps=False`` (default) evaluates only the heatmaps that can change the
    decision: the same actions, fewer network samples, NaN where not evaluated."""
    runs = {}
    for full in (True, False):
        pol = make_policy("maner", full_heatmaps=full)
        counts = _count_samples(pol)
        env = _env(3, 8)
        obs, infos = env.reset(seed=6)
        pol.reset(infos, seed=6)
        actions, decisions = [], []
        for _ in range(6):
            if not env.agents:
                break
            act = pol.act(obs)
            actions.append(act)
            decisions.append(pol.last_decision)
            obs, *_ = env.step(act)
        runs[full] = (actions, decisions, counts)
    (a_full, d_full, c_full), (a_lazy, d_lazy, c_lazy) = runs[True], runs[False]
    assert len(a_full) == len(a_lazy)
    for x, y in zip(a_full, a_lazy, strict=True):
        assert x.keys() == y.keys()
        for agent in x:
            assert x[agent].keys() == y[agent].keys()
            assert all(np.array_equal(x[agent][f], y[agent][f]) for f in x[agent])
    assert sum(c_lazy.values()) < sum(c_full.values())
    assert c_lazy["qual"] <= c_full["qual"] and c_lazy["feas"] < c_full["feas"]
    k = ManerPolicyConfig().effective_k
    for d in d_full:
        assert not np.isnan(d.q_pick).any()
    skipped_pick = evaluated_place = skipped_place = 0
    for d in d_lazy:
        offered = d.offerable.any(axis=1)
        assert np.isnan(d.q_pick[~offered]).all() and not np.isnan(d.q_pick[offered]).any()
        skipped_pick += int((~offered).sum())
        if d.q_place is None:
            continue
        for rd in d.robots:
            if rd.object_index is None or rd.valid_patches is None:
                continue
            # Q_place is evaluated exactly where the filter ranks more than k valid patches.
            many = int(rd.valid_patches.sum()) > k
            assert np.isnan(d.q_place[rd.robot]).any() != many
            evaluated_place += many
            skipped_place += not many
    assert skipped_pick and evaluated_place and skipped_place  # the scene shows each case


def test_heatmap_sources_evaluate_the_rows_asked_for(random_nets):
    from maner_agents.maner.heatmaps import NetworkHeatmaps

    env = _env(3, 6)
    obs, infos = env.reset(seed=2)
    pol = ManerPolicy(random_nets, full_heatmaps=True)
    pol.reset(infos, seed=2)
    pol.act(obs)
    ctx, _ws = pol.last_context
    src = NetworkHeatmaps(random_nets)
    full = src.pick(ctx)
    part = src.pick(ctx, [2, 0])
    assert np.isnan(part[1]).all()
    np.testing.assert_allclose(part[[0, 2]], full[[0, 2]], atol=1e-6)
    assert np.isnan(src.pick(ctx, [])).all()
    picked = [0, 3]
    q_f, q_q = src.place(ctx, picked)
    np.testing.assert_allclose(src.feas(ctx, picked, [1])[0], q_f[1], atol=1e-6)
    np.testing.assert_allclose(src.qual(ctx, picked, [0])[0], q_q[0], atol=1e-6)
    assert src.feas(ctx, picked, []).shape == (0, *q_f.shape[1:])
    with pytest.raises(ValueError, match="out of range"):
        src.pick(ctx, [3])
    with pytest.raises(ValueError, match="out of range"):
        src.qual(ctx, picked, [2])


def test_full_heatmaps_validated_and_switched_on_by_the_candidates(random_nets):
    from maner_agents.maner.candidates import CandidateGenerator

    with pytest.raises(ValueError, match="full_heatmaps"):
        ManerPolicyConfig(full_heatmaps=1)
    pol = ManerPolicy(random_nets)
    assert pol.config.full_heatmaps is False
    CandidateGenerator(pol)
    assert pol.config.full_heatmaps is True
