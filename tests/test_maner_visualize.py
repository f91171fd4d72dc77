"""MANER heatmap overlays and the render subcommand's episode frames (small configs)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import maner_env
from maner_agents.maner.policy import ManerOraclePolicy
from maner_agents.maner.render_cmd import configure, parse_env_options, render_episode
from maner_agents.maner.visualize import (
    HEATMAP_NAMES,
    decision_panel,
    decision_tiles,
    draw_regions,
    overlay_heatmap,
)

SMALL = {"image_size": 160, "task": "random", "n_obstacles": 5, "arena_size": 4.5,
         "n_agents": 2, "n_objects": 4}


@pytest.fixture(scope="module")
def decided():
    env = maner_env.parallel_env(**SMALL)
    obs, infos = env.reset(seed=1)
    pol = ManerOraclePolicy()
    pol.reset(infos, seed=1)
    pol.set_scene(env.unwrapped.scene.copy())
    pol.act(obs)
    return pol.last_decision, obs["robot_0"]["current"]


def test_overlay_shape_and_blend():
    img = np.full((40, 60, 3), 100, np.uint8)
    hm = np.zeros((4, 6))
    hm[1, 2] = 1.0
    out = overlay_heatmap(img, hm, alpha=0.5)
    assert out.shape == img.shape and out.dtype == np.uint8
    # The hot patch (rows 10-19, cols 20-29) differs from a cold one; one block per patch.
    assert not np.array_equal(out[15, 25], out[5, 5])
    assert np.all(out[10:20, 20:30] == out[15, 25])
    assert np.array_equal(overlay_heatmap(img, hm, alpha=0.0), img)
    nan = np.full((4, 6), np.nan)
    assert np.array_equal(overlay_heatmap(img, nan), img)  # NaN = transparent


def test_overlay_errors():
    img = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="image"):
        overlay_heatmap(np.zeros((8, 8)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="heatmap"):
        overlay_heatmap(img, np.zeros(4))
    with pytest.raises(ValueError, match="alpha"):
        overlay_heatmap(img, np.zeros((2, 2)), alpha=2.0)


def test_tiles_and_panel_shapes(decided):
    d, img = decided
    tiles = decision_tiles(d, img)
    assert set(tiles) == set(HEATMAP_NAMES)
    for t in tiles.values():
        assert t.shape == img.shape and t.dtype == np.uint8
    assert not np.array_equal(tiles["q_pick"], img)
    panel = decision_panel(d, img)
    assert panel.shape == img.shape and panel.dtype == np.uint8
    assert decision_panel(d, img, size=100).shape == (100, 100, 3)
    with pytest.raises(ValueError, match="size"):
        decision_panel(d, img, size=1)


def test_draw_regions_marks_place_points(decided):
    d, img = decided
    out = draw_regions(img, d)
    assert out.shape == img.shape
    assert not np.array_equal(out, img)
    rd = next(r for r in d.robots if r.chosen is not None)
    u, v = np.rint(d.estimate.camera.world_to_pixel(rd.place_xy[rd.chosen])).astype(int)
    assert np.abs(out[v - 1:v + 2, u - 1:u + 2].astype(int) - img[v - 1:v + 2, u - 1:u + 2]).sum()


def test_render_episode_frames():
    env = maner_env.parallel_env(**SMALL)
    frames = render_episode(ManerOraclePolicy(), env, seed=2, max_steps=2, interval=5.0)
    assert len(frames) >= 3
    s = SMALL["image_size"]
    assert all(f.shape == (s, 3 * s + 8, 3) and f.dtype == np.uint8 for f in frames)
    assert env.unwrapped.frame_callback is None
    bare = render_episode(ManerOraclePolicy(), env, seed=2, max_steps=1, panel=False)
    assert bare[0].shape == (s, 2 * s + 4, 3)


def test_render_cli_arguments(tmp_path):
    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(["--out", str(tmp_path / "x.avi")])
    with pytest.raises(SystemExit):
        args.run(args)
    assert parse_env_options(["n_agents=2", "task=sort", "arena_size=[4.5, 5]"]) == {
        "n_agents": 2, "task": "sort", "arena_size": (4.5, 5)}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_env_options(["n_agents"])
