"""MANER data generation: shards validate, resume, determinism, corruption, states, CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from maner_agents.maner.datagen import (
    DatagenConfig,
    datagen_preset,
    dataset_fingerprint,
    generate_dataset,
    generate_shard,
    label_code,
    main_datagen,
    make_state,
    read_summary,
)
from maner_agents.maner.dataset import ShardDataset, read_manifest
from maner_env.config import EnvConfig
from maner_env.generator import generate_scene

TINY = datagen_preset("cpu", n_envs=2, configs_per_env=2, envs_per_shard=1, n_objects=(8,),
                      seed=5)


def _shard_hashes(d: Path) -> list[str]:
    return [s["sha256"] for s in read_manifest(d)["shards"]]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tiny")
    generate_dataset(out, TINY, workers=1, progress=False)
    return out


def test_tiny_run_writes_valid_shards(tiny: Path) -> None:
    for net, (ci, cm) in {"pick": (6, 1), "feas": (0, 2), "qual": (6, 3)}.items():
        man = read_manifest(tiny / net)
        assert len(man["shards"]) == TINY.n_shards == 2
        assert man["generator_config"]["n_envs"] == 2
        ds = ShardDataset(tiny / net)  # verifies checksums and shapes
        assert len(ds) >= 2 * 2 * 2 - 2  # >= one sample per robot (2-3 robots), per state
        item = ds.get_arrays(0)
        assert item["img"].shape == (ci, 96, 96) and item["map"].shape == (cm, 96, 96)
        y = item["y"].astype(np.float32)
        assert y.shape == (24, 24) and 0 <= y.min() and y.max() <= 1 and y.max() > 0
    # feas and qual samples are paired (one per chosen pick)
    assert len(ShardDataset(tiny / "feas")) == len(ShardDataset(tiny / "qual"))
    assert len(ShardDataset(tiny / "pick")) >= len(ShardDataset(tiny / "feas"))


def test_resume_continues_and_same_seed_gives_identical_shards(tmp_path: Path,
                                                              tiny: Path) -> None:
    generate_dataset(tmp_path, TINY, workers=1, progress=False, max_shards=1)
    assert len(read_manifest(tmp_path / "pick")["shards"]) == 1
    generate_dataset(tmp_path, TINY, workers=1, progress=False)  # resumes with shard 1
    for net in ("pick", "feas", "qual"):
        assert _shard_hashes(tmp_path / net) == _shard_hashes(tiny / net)
    generate_dataset(tmp_path, TINY, workers=1, progress=False)  # complete: nothing to do
    assert len(read_manifest(tmp_path / "pick")["shards"]) == 2
    # same seed -> same manifests -> same fingerprint; the summary keeps both calls' rates
    assert read_summary(tmp_path)["fingerprint"] == read_summary(tiny)["fingerprint"]
    assert [r["states"] for r in read_summary(tmp_path)["runs"]] == [2, 2]


def test_manifest_records_label_code_shard_meta_and_rate(tiny: Path) -> None:
    for net in ("pick", "feas", "qual"):
        man = read_manifest(tiny / net)
        assert man["format_version"] == 2 and man["label_code"] == label_code()
        assert [sh["meta"] for sh in man["shards"]] == [
            {"env_range": [0, 1], "n_states": 2}, {"env_range": [1, 2], "n_states": 2}]
    summary = read_summary(tiny)
    assert summary["states"] == summary["states_total"] == 4
    assert summary["samples"]["pick"] == len(ShardDataset(tiny / "pick"))
    assert summary["fingerprint"] == dataset_fingerprint(tiny)
    run = summary["runs"][-1]
    assert run["states"] == 4 and run["states_per_s"] > 0 and run["states_per_cpu_s"] > 0
    assert len(label_code()["source_sha256"]) == 64


def test_time_budget_stops_after_the_shard_in_hand_and_resumes(tmp_path: Path,
                                                               tiny: Path) -> None:
    generate_dataset(tmp_path, TINY, workers=2, progress=False, max_seconds=1e-6)
    assert len(read_manifest(tmp_path / "pick")["shards"]) == 1
    assert read_summary(tmp_path)["runs"][-1]["stopped"].startswith("time budget")
    generate_dataset(tmp_path, TINY, workers=1, progress=False)
    assert _shard_hashes(tmp_path / "pick") == _shard_hashes(tiny / "pick")


def test_resume_with_other_label_code_is_refused(tmp_path: Path, monkeypatch) -> None:
    from maner_agents.maner import datagen

    generate_dataset(tmp_path, TINY, progress=False, max_shards=1)
    monkeypatch.setattr(datagen, "label_code", lambda: {"module": "x", "version": 2})
    with pytest.raises(ValueError, match="cannot resume .* label_code"):
        generate_dataset(tmp_path, TINY, progress=False)


def test_resume_with_other_config_is_refused(tmp_path: Path) -> None:
    generate_dataset(tmp_path, dataclasses.replace(TINY, n_envs=1), progress=False)
    with pytest.raises(ValueError, match="cannot resume"):
        generate_dataset(tmp_path, dataclasses.replace(TINY, n_envs=1, seed=6), progress=False)


def test_parallel_workers_match_serial(tmp_path: Path, tiny: Path) -> None:
    generate_dataset(tmp_path, TINY, workers=2, progress=False)
    assert _shard_hashes(tmp_path / "qual") == _shard_hashes(tiny / "qual")


def test_truncated_shard_is_rejected(tmp_path: Path, tiny: Path) -> None:
    import shutil

    d = tmp_path / "feas"
    shutil.copytree(tiny / "feas", d)
    f = d / read_manifest(d)["shards"][1]["file"]
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(ValueError, match="checksum"):
        ShardDataset(d)
    with pytest.raises(ValueError, match="corrupt"):
        ShardDataset(d, verify=False).get_arrays(len(ShardDataset(d, verify=False)) - 1)


def test_generate_shard_is_deterministic() -> None:
    a = generate_shard(TINY, 0, 11)
    b = generate_shard(TINY, 0, 11)
    c = generate_shard(TINY, 0, 12)
    for net in a:
        assert len(a[net]) == len(b[net])
        for (ia, ma, ya), (ib, mb, yb) in zip(a[net], b[net], strict=True):
            assert (ia is None and ib is None) or np.array_equal(ia, ib)
            assert np.array_equal(ma, mb) and np.array_equal(ya, yb)
    assert not np.array_equal(a["pick"][0][0], c["pick"][0][0])
    with pytest.raises(ValueError, match="shard_index"):
        generate_shard(TINY, 5, 0)


def test_make_state_moves_objects_to_targets_and_keeps_clearances() -> None:
    rng = np.random.default_rng(0)
    scene = generate_scene(EnvConfig(n_agents=3, n_objects=12, task="random"), rng)
    cfg = dataclasses.replace(TINY, max_placed_fraction=1.0, displaced_prob=0.0)
    placed = []
    for _ in range(5):
        st = make_state(scene, cfg, rng)
        d_t = np.linalg.norm(st.object_positions[:, None] - st.target_positions[None], axis=-1)
        placed.append(int(np.sum(d_t.min(axis=1) < 1e-9)))
        ro, rr = st.robot.object_radius, st.robot.radius
        d_oo = np.linalg.norm(st.object_positions[:, None] - st.object_positions[None], axis=-1)
        assert np.all(d_oo[~np.eye(st.n_objects, dtype=bool)] >= 2 * ro)
        d_ro = np.linalg.norm(st.robot_poses[:, None, :2] - st.object_positions[None], axis=-1)
        assert np.all(d_ro >= rr + ro)
        np.testing.assert_array_equal(st.target_positions, scene.target_positions)
    assert max(placed) > 0
    assert scene.object_positions is not st.object_positions  # input untouched


def test_config_validation_and_round_trip() -> None:
    assert DatagenConfig.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError, match="n_envs"):
        DatagenConfig(n_envs=0)
    with pytest.raises(ValueError, match="n_agents"):
        DatagenConfig(n_agents=(0,))
    with pytest.raises(ValueError, match="intermediate_prob"):
        DatagenConfig(intermediate_prob=2.0)
    with pytest.raises(ValueError, match="workers"):
        generate_dataset("/nonexistent", TINY, workers=0)


def test_cli_entry(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main_datagen(["--preset", "cpu", "--out", str(tmp_path), "--envs", "1",
                         "--configs", "1", "--workers", "1", "--no-progress"])
    assert code == 0
    assert (tmp_path / "qual" / "manifest.json").is_file()
    assert "pick:" in capsys.readouterr().out
    assert read_summary(tmp_path)["config"]["labels"]["route_factor"] == 0.25  # the default


def test_label_overrides_reach_the_labels_and_bad_ones_fail(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from maner_agents.maner.datagen_config import parse_label_overrides
    from maner_agents.maner.label_config import DEFAULT_LABELS

    cfg = parse_label_overrides(["route_factor=1", "mode=paper"])
    assert cfg.route_factor == 1.0 and isinstance(cfg.route_factor, float)
    assert cfg.mode == "paper" and cfg.pick_scale == DEFAULT_LABELS.pick_scale
    assert parse_label_overrides(None) == DEFAULT_LABELS
    with pytest.raises(ValueError, match="unknown label field 'route'.*route_factor"):
        parse_label_overrides(["route=1"])
    with pytest.raises(ValueError, match="not KEY=VALUE"):
        parse_label_overrides(["route_factor"])
    with pytest.raises(ValueError, match="route_factor must be in"):
        parse_label_overrides(["route_factor=2"])
    # the CLI: the labels are recorded and are what the samples were labelled with
    code = main_datagen(["--preset", "cpu", "--out", str(tmp_path / "a"), "--envs", "1",
                         "--configs", "2", "--workers", "1", "--no-progress", "--seed", "5",
                         "--labels", "route_factor=1.0"])
    assert code == 0
    rec = read_summary(tmp_path / "a")["config"]
    assert rec["labels"]["route_factor"] == 1.0
    assert DatagenConfig.from_dict(rec).labels == dataclasses.replace(DEFAULT_LABELS,
                                                                       route_factor=1.0)
    code = main_datagen(["--preset", "cpu", "--out", str(tmp_path / "b"), "--envs", "1",
                         "--configs", "1", "--workers", "1", "--no-progress",
                         "--labels", "bogus=1"])
    assert code == 2
    assert "unknown label field 'bogus'" in capsys.readouterr().out
    assert not (tmp_path / "b" / "pick").exists()


def test_train_and_export_weights(tmp_path: Path, tiny: Path) -> None:
    import json

    from maner_agents.maner.checkpoint import load_checkpoint
    from maner_agents.maner.commands import export_weights
    from maner_agents.maner.config import ManerConfig, NetConfig, TrainConfig
    from maner_agents.maner.dataset import manifest_hash
    from maner_agents.maner.training import train

    cfg = ManerConfig(
        NetConfig(image_size=96, patch_size=4, d_model=8, depth=1, heads=1, mlp_ratio=1.0,
                  conv_widths=(4, 4)),
        TrainConfig(batch_size=4, epochs=1, warmup_steps=2, device="cpu", num_threads=1),
    )
    run = tmp_path / "run"
    train("qual", tiny / "qual", run, cfg, progress=False)
    out = export_weights(run, tiny, tmp_path / "weights", ["qual"],
                         extra={"qual": {"quality": {"x": 1.0}}})
    assert out["qual"].name == "qual.safetensors"
    side = json.loads((tmp_path / "weights" / "qual.json").read_text())
    assert side["data_manifest_sha256"] == manifest_hash(tiny / "qual")
    assert side["samples"] == len(ShardDataset(tiny / "qual"))
    assert side["epochs_run"] == 1 and side["quality"] == {"x": 1.0}
    from maner_agents.maner.checkpoint import file_sha256

    assert side["sha256"] == file_sha256(out["qual"])  # checked on load
    model, info = load_checkpoint(out["qual"], "qual")
    assert info.epoch == 1
    with pytest.raises(ValueError, match="best checkpoint"):
        export_weights(run, tiny, tmp_path / "weights", ["pick"])


def test_train_export_records_how_the_weights_were_made(tmp_path: Path, tiny: Path) -> None:
    import json

    from maner_agents.maner.checkpoint import DEFAULT_WEIGHTS_DIR, file_sha256
    from maner_agents.maner.commands import main_train

    argv = ["--preset", "cpu", "--data", str(tiny), "--out", str(tmp_path / "run"), "--nets",
            "pick", "--epochs", "1", "--threads", "1", "--rank-weight", "0.5", "--init-from",
            str(DEFAULT_WEIGHTS_DIR), "--export", str(tmp_path / "w"), "--no-progress"]
    assert main_train(argv) == 0
    side = json.loads((tmp_path / "w" / "pick.json").read_text())
    assert side["train"]["command"] == ["maner", "train", *argv]
    assert side["train"]["init_from"]["sha256"] == file_sha256(
        DEFAULT_WEIGHTS_DIR / "pick.safetensors")
    assert "commit" in side["train"]["git"] and side["train_config"]["rank_weight"] == 0.5
    assert side["generator_config"]["labels"] == dataclasses.asdict(TINY.labels)
    assert not (tmp_path / "w" / "feas.json").exists()


def test_recipe_one_command_generate_train_quality_export(tmp_path: Path) -> None:
    import json

    from maner_agents.maner.commands import main_recipe
    from maner_agents.maner.policy import ManerPolicy

    code = main_recipe(["--seed", "3", "--out", str(tmp_path), "--envs", "1", "--configs", "3",
                        "--epochs", "1", "--workers", "1", "--sequential", "--no-progress"])
    assert code == 0
    rec = json.loads((tmp_path / "recipe.json").read_text())
    assert rec["seed"] == 3 and rec["train_config"]["seed"] == 3
    assert rec["data"]["states"] == 3 and rec["data"]["config"]["seed"] == 3
    assert rec["data"]["fingerprint"] == dataset_fingerprint(tmp_path / "data")
    assert set(rec["phases"]) == {"datagen", "train", "quality", "export"}
    assert "pick_top1_objects" in rec["quality"] and "| figure |" in rec["quality_table"]
    # Every label peak lies on a goal position of the object's colour (the colour filter of
    # Φ_qual's class channels finds them); the network's peaks are scored the same way.
    assert rec["quality"]["qual_label_on_class_target"] == 1.0
    assert 0.0 <= rec["quality"]["qual_peak_on_class_target"] <= 1.0
    for net in ("pick", "feas", "qual"):
        side = json.loads((tmp_path / "weights" / f"{net}.json").read_text())
        assert side["recipe"]["seed"] == 3 and side["recipe"]["preset"] == "cpu"
        assert side["recipe"]["command"][:4] == ["python", "-m", "maner_agents.maner.commands",
                                                 "recipe"]
        assert "commit" in side["recipe"]["git"]
        assert side["data_fingerprint"] == rec["data"]["fingerprint"]
        assert side["training"]["steps"] == side["step"] >= 1
        assert side["quality"] == rec["quality"] and side["label_code"] == label_code()
    ManerPolicy.from_pretrained(tmp_path / "weights")  # loads (checksums, cpu NetConfig)
    assert rec["init_from"] is None
    # a fine-tuning recipe records what it started from (sha256 + that run's recipe)
    code = main_recipe(["--seed", "3", "--out", str(tmp_path / "ft"), "--envs", "1",
                        "--configs", "3", "--epochs", "1", "--workers", "1", "--sequential",
                        "--no-progress", "--init-from", str(tmp_path / "weights"),
                        "--labels", "route_factor=1.0", "--rank-weight", "0.5"])
    assert code == 0
    ft = json.loads((tmp_path / "ft" / "recipe.json").read_text())
    assert ft["data"]["config"]["labels"]["route_factor"] == 1.0
    assert ft["train_config"]["rank_weight"] == 0.5
    side = json.loads((tmp_path / "ft" / "weights" / "pick.json").read_text())
    assert side["train_config"]["rank_weight"] == 0.5
    # a partial recipe: only pick is trained and exported; the quality phase scores the others
    # from the starting weights; without them it is refused before any work
    code = main_recipe(["--seed", "3", "--out", str(tmp_path / "p"), "--envs", "1",
                        "--configs", "3", "--epochs", "1", "--workers", "1", "--sequential",
                        "--no-progress", "--init-from", str(tmp_path / "weights"),
                        "--nets", "pick"])
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "p" / "weights").iterdir()) == [
        "pick.json", "pick.safetensors"]
    part = json.loads((tmp_path / "p" / "recipe.json").read_text())
    assert part["nets"] == ["pick"] and set(part["training"]) == {"pick"}
    assert "feas_argmax_feasible" in part["quality"]
    side = json.loads((tmp_path / "p" / "weights" / "pick.json").read_text())
    assert side["recipe"]["nets"] == ["pick"]
    assert main_recipe(["--seed", "3", "--out", str(tmp_path / "q"), "--envs", "1",
                        "--no-progress", "--nets", "pick"]) == 2
    assert not (tmp_path / "q" / "data").exists()
    init = json.loads((tmp_path / "ft" / "weights" / "qual.json").read_text())["recipe"][
        "init_from"]
    from maner_agents.maner.checkpoint import file_sha256

    assert init["qual"]["sha256"] == file_sha256(tmp_path / "weights" / "qual.safetensors")
    assert init["qual"]["recipe"]["seed"] == 3
