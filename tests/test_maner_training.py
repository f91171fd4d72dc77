"""Tests of MANER's dataset shards, augmentation, training loop and resume."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from maner_agents.maner import (
    AUGMENTATIONS,
    ManerConfig,
    NetConfig,
    ShardDataset,
    ShardWriter,
    TrainConfig,
    augment_sample,
    build_network,
    encode_map,
    load_checkpoint,
    read_log,
    read_manifest,
    train,
    train_step,
)
from maner_agents.maner.training import heatmap_loss, make_optimizer, rank_loss, top1_hits

SIZE, GRID = 16, 4
TINY = NetConfig(image_size=SIZE, patch_size=4, d_model=16, depth=1, heads=2, mlp_ratio=2.0)


def _sample(rng: np.random.Generator, net: str = "pick"):
    """A learnable toy sample: the label is hot at the patch of the brightest map pixel."""
    n_img = {"pick": 6, "feas": 0, "qual": 6}[net]
    n_map = {"pick": 1, "feas": 2, "qual": 3}[net]
    img = rng.integers(0, 256, (n_img, SIZE, SIZE), dtype=np.uint8)
    maps = np.zeros((n_map, SIZE, SIZE))
    r, c = rng.integers(0, SIZE, 2)
    maps[0, r, c] = 1.0
    y = np.zeros((GRID, GRID), dtype=np.float16)
    y[r // 4, c // 4] = 1.0
    return img, encode_map(maps), y


def _write(directory, n: int, shard_size: int = 8, net: str = "pick", seed: int = 0):
    with ShardWriter(directory, net, SIZE, GRID, shard_size=shard_size,
                     generator_config={"kind": "toy", "n": n}, base_seed=seed) as writer:
        rng = np.random.default_rng(writer.current_seed)
        for _ in range(n):
            writer.add(*_sample(rng, net))
    return writer



@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny nets run fastest on one thread (and multi-threading thrashes on a shared machine)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

# ----------------------------------------------------------------------------- shards
def test_writer_manifest_and_dataset_roundtrip(tmp_path) -> None:
    writer = _write(tmp_path, 20, shard_size=8)
    manifest = read_manifest(tmp_path)
    assert manifest["format_version"] == 2 and manifest["net"] == "pick"
    assert [s["n_samples"] for s in manifest["shards"]] == [8, 8, 4]
    assert manifest["generator_config"] == {"kind": "toy", "n": 20}
    assert manifest["arrays"]["img"] == {"dtype": "uint8", "shape": [6, SIZE, SIZE]}
    assert manifest["arrays"]["y"] == {"dtype": "float16", "shape": [GRID, GRID]}
    assert [s["seed"] for s in manifest["shards"]] == [writer.shard_seed(i) for i in range(3)]
    assert len({s["sha256"] for s in manifest["shards"]}) == 3
    ds = ShardDataset(tmp_path)
    assert len(ds) == 20
    rng = np.random.default_rng(writer.shard_seed(0))
    img, maps, y = _sample(rng)
    item = ds[0]
    assert item["img"].dtype == torch.uint8 and item["map"].dtype == torch.int8
    assert np.array_equal(item["img"].numpy(), img) and np.array_equal(item["map"].numpy(), maps)
    assert np.array_equal(item["y"].numpy(), y.astype(np.float32))
    assert not list(tmp_path.glob(".*.tmp"))


def test_writer_rejects_bad_samples(tmp_path) -> None:
    writer = ShardWriter(tmp_path, "feas", SIZE, GRID, shard_size=4)
    _, maps, y = _sample(np.random.default_rng(0), "feas")
    with pytest.raises(ValueError, match="map must be int8 of shape"):
        writer.add(None, maps.astype(np.float32), y)
    with pytest.raises(ValueError, match=r"y \(label heatmap\) must be finite and in \[0, 1\]"):
        writer.add(None, maps, y * 2)
    with pytest.raises(ValueError, match="net_name must be one of"):
        ShardWriter(tmp_path / "x", "place", SIZE, GRID)
    writer.add(None, maps, y)  # img=None is fine for feas
    writer.close()
    assert ShardDataset(tmp_path)[0]["img"].shape == (0, SIZE, SIZE)


def test_writer_resumes_after_last_complete_shard(tmp_path) -> None:
    writer = ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=4, base_seed=3)
    rng = np.random.default_rng(writer.current_seed)
    for _ in range(6):  # one complete shard + 2 buffered samples, then "killed"
        writer.add(*_sample(rng))
    (tmp_path / ".shard-00001.npz.abc.tmp").write_bytes(b"half a shard")
    del writer
    resumed = ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=4, base_seed=3)
    assert resumed.num_shards == 1 and resumed.num_samples == 4
    assert resumed.current_seed == resumed.shard_seed(1)
    assert not list(tmp_path.glob(".*.tmp"))
    rng = np.random.default_rng(resumed.current_seed)
    for _ in range(4):
        resumed.add(*_sample(rng))
    assert resumed.num_shards == 2 and len(ShardDataset(tmp_path)) == 8
    with pytest.raises(ValueError, match="cannot resume .* shard_size"):
        ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=5, base_seed=3)
    with pytest.raises(ValueError, match="cannot resume .* net"):
        ShardWriter(tmp_path, "qual", SIZE, GRID, shard_size=4, base_seed=3)


def test_dataset_validation_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="manifest not found"):
        ShardDataset(tmp_path)
    _write(tmp_path, 16, shard_size=8)
    shard = tmp_path / "shard-00001.npz"
    good = shard.read_bytes()
    # truncated shard
    shard.write_bytes(good[: len(good) // 2])
    with pytest.raises(ValueError, match="shard-00001.npz fails its checksum"):
        ShardDataset(tmp_path)
    # truncated shard when checksums are skipped: caught on load, naming the file
    lazy = ShardDataset(tmp_path, verify=False)
    with pytest.raises(ValueError, match="shard-00001.npz is unreadable or corrupt"):
        [lazy.get_arrays(i) for i in range(len(lazy))]
    # same length, one flipped byte
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0xFF
    shard.write_bytes(bytes(bad))
    with pytest.raises(ValueError, match="shard-00001.npz fails its checksum"):
        ShardDataset(tmp_path)
    shard.write_bytes(good)
    assert len(ShardDataset(tmp_path)) == 16
    # manifest declaring other shapes
    mpath = tmp_path / "manifest.json"
    manifest = json.loads(mpath.read_text())
    manifest["arrays"]["y"]["shape"] = [5, 5]
    mpath.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="shard-00000.npz: array 'y'"):
        ShardDataset(tmp_path).get_arrays(0)
    manifest["format_version"] = 99
    mpath.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="format_version 99"):
        ShardDataset(tmp_path)
    mpath.write_text("{not json")
    with pytest.raises(ValueError, match="manifest.json is not valid JSON"):
        ShardDataset(tmp_path)


@pytest.mark.parametrize("split_by", ["sample", "shard"])
def test_split_is_deterministic_and_disjoint(tmp_path, split_by: str) -> None:
    _write(tmp_path, 50, shard_size=5)

    def keys(split: str) -> set[bytes]:
        ds = ShardDataset(tmp_path, split, split_by=split_by, split_seed=1)
        return {ds.get_arrays(i)["img"].tobytes() for i in range(len(ds))}

    train_k, val_k = keys("train"), keys("val")
    assert len(train_k) == 40 and len(val_k) == 10
    assert not train_k & val_k
    assert keys("val") == val_k
    other = ShardDataset(tmp_path, "val", split_by=split_by, split_seed=2)
    assert {other.get_arrays(i)["img"].tobytes() for i in range(len(other))} != val_k


def test_lru_cache_bounds_open_shards(tmp_path) -> None:
    _write(tmp_path, 24, shard_size=4)
    ds = ShardDataset(tmp_path, max_cached_shards=2)
    for i in range(len(ds)):
        ds.get_arrays(i)
    assert len(ds._cache) == 2



# ----------------------------------------------------------------------------- streaming
def _stream_samples(loader) -> list[dict[str, np.ndarray]]:
    out = []
    for batch in loader:
        for j in range(batch["y"].shape[0]):
            out.append({k: v[j].numpy() for k, v in batch.items()})
    return out


def test_stream_matches_dataset_sample_for_sample(tmp_path) -> None:
    from maner_agents.maner.dataset import ShardStream

    _write(tmp_path, 50, shard_size=6)
    ds = ShardDataset(tmp_path, "train", split_seed=1, augment=True, aug_seed=4)
    st = ShardStream(tmp_path, batch_size=8, split="train", split_seed=1, seed=2, window=2,
                     augment=True, aug_seed=4)
    assert st.num_samples == len(ds) == 40 and len(st) == 5
    for epoch in (0, 1):
        ds.set_epoch(epoch)
        st.set_epoch(epoch)
        order = st.order()
        assert sorted(order[:, 1].tolist()) == list(range(40))  # each sample once per epoch
        got = _stream_samples(st)
        for (_, pos), item in zip(order.tolist(), got, strict=True):
            want = ds.get_arrays(pos)
            assert np.array_equal(item["img"], want["img"])
            assert np.array_equal(item["y"], want["y"].astype(np.float32))
    assert not np.array_equal(st.order(0), st.order(1))  # reshuffled per epoch
    assert np.array_equal(st.order(1), ShardStream(tmp_path, 8, "train", split_seed=1, seed=2,
                                                   window=2).order(1))
    # without shuffling: manifest order, the split ShardDataset exposes
    plain = ShardStream(tmp_path, 16, "val", split_seed=1, shuffle=False, drop_last=False)
    val = ShardDataset(tmp_path, "val", split_seed=1)
    assert [s["img"].tobytes() for s in _stream_samples(plain)] == [
        val.get_arrays(i)["img"].tobytes() for i in range(len(val))]


def test_stream_shuffles_across_shards_and_bounds_decoded_shards(tmp_path, monkeypatch) -> None:
    from maner_agents.maner import dataset as dataset_mod
    from maner_agents.maner.dataset import ShardStream

    _write(tmp_path, 48, shard_size=4)  # 12 shards
    loads: list[str] = []
    real = dataset_mod._load_shard

    def counting(path, entry, arrays):
        loads.append(path.name)
        return real(path, entry, arrays)

    monkeypatch.setattr(dataset_mod, "_load_shard", counting)
    st = ShardStream(tmp_path, batch_size=4, seed=0, window=3)
    batches = list(st)
    assert len(loads) == 12 and len(set(loads)) == 12  # each shard decoded once per epoch
    order = st.order()
    first_window = set(order[:12, 0].tolist())
    assert len(first_window) == 3  # a window mixes 3 shards ...
    assert len(set(order[:4, 0].tolist())) > 1  # ... so a batch is not one shard
    assert sum(b["y"].shape[0] for b in batches) == 48


def test_stream_is_the_same_with_loader_workers(tmp_path) -> None:
    from torch.utils.data import DataLoader

    from maner_agents.maner.dataset import ShardStream

    _write(tmp_path, 30, shard_size=4)
    st = ShardStream(tmp_path, batch_size=4, seed=3, window=2, augment=True, drop_last=True)
    st.set_epoch(2)
    ys = {w: [b["y"].numpy() for b in DataLoader(st, batch_size=None, num_workers=w)]
          for w in (0, 2)}
    assert len(ys[0]) == 7
    assert all(np.array_equal(a, b) for a, b in zip(ys[0], ys[2], strict=True))


def test_format_1_datasets_still_load_but_do_not_resume(tmp_path) -> None:
    from maner_agents.maner.dataset import ShardStream

    _write(tmp_path, 10, shard_size=4)
    mpath = tmp_path / "manifest.json"
    manifest = json.loads(mpath.read_text())
    manifest["format_version"] = 1
    del manifest["label_code"]
    for sh in manifest["shards"]:
        del sh["meta"]
    mpath.write_text(json.dumps(manifest))
    assert len(ShardDataset(tmp_path)) == 10
    assert ShardStream(tmp_path, 4).num_samples == 10
    with pytest.raises(ValueError, match="dataset format 1"):
        ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=4,
                    generator_config={"kind": "toy", "n": 10})
    manifest["format_version"] = 2  # format 2 without label_code is malformed
    mpath.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="lacks the field 'label_code'"):
        ShardDataset(tmp_path)


def test_writer_refuses_to_resume_with_other_label_code(tmp_path) -> None:
    w = ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=2, label_code={"v": 1})
    w.set_meta({"env_range": [0, 1]})
    rng = np.random.default_rng(0)
    for _ in range(3):
        w.add(*_sample(rng))
    w.close()
    shards = read_manifest(tmp_path)["shards"]
    assert shards[0]["meta"] == {"env_range": [0, 1]} and shards[1]["meta"] == {}
    assert ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=2,
                       label_code={"v": 1}).num_shards == 2
    with pytest.raises(ValueError, match="cannot resume .* label_code"):
        ShardWriter(tmp_path, "pick", SIZE, GRID, shard_size=2, label_code={"v": 2})

# ----------------------------------------------------------------------------- augmentation
# Hot pixel at (row 1, col 6) of an 8x8 image, i.e. patch (0, 1) of a 2x2 grid (p = 4).
EXPECTED_PATCH = {
    "identity": (0, 1),
    "hflip": (0, 0),
    "vflip": (1, 1),
    "rot90cw": (1, 1),  # top-right quadrant -> bottom-right when turned clockwise
    "rot90ccw": (0, 0),  # top-right -> top-left when turned anticlockwise
}
EXPECTED_PIXEL = {
    "identity": (1, 6),
    "hflip": (1, 1),
    "vflip": (6, 6),
    "rot90cw": (6, 6),
    "rot90ccw": (1, 1),
}


@pytest.mark.parametrize("op", AUGMENTATIONS)
def test_augmentation_moves_input_and_label_consistently(op: str) -> None:
    img = np.zeros((3, 8, 8), dtype=np.uint8)
    img[:, 1, 6] = 255
    maps = np.zeros((1, 8, 8), dtype=np.int8)
    maps[0, 1, 6] = 127
    y = np.zeros((2, 2), dtype=np.float16)
    y[0, 1] = 1
    out = augment_sample({"img": img, "map": maps, "y": y}, op)
    assert tuple(np.argwhere(out["img"][0])[0]) == EXPECTED_PIXEL[op]
    assert tuple(np.argwhere(out["map"][0])[0]) == EXPECTED_PIXEL[op]
    assert tuple(np.argwhere(out["y"])[0]) == EXPECTED_PATCH[op]
    r, c = EXPECTED_PIXEL[op]
    assert (r // 4, c // 4) == EXPECTED_PATCH[op]  # pixel still lies in its labelled patch
    with pytest.raises(ValueError, match="augmentation op must be one of"):
        augment_sample({"y": y}, "shear")


def test_augmented_feas_items_have_empty_image_and_collate(tmp_path) -> None:
    _write(tmp_path, 10, net="feas")
    ds = ShardDataset(tmp_path, augment=True)
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    assert batch["img"].shape == (10, 0, SIZE, SIZE) and batch["map"].shape == (10, 2, SIZE, SIZE)


def test_dataset_augmentation_is_seeded_and_consistent(tmp_path) -> None:
    _write(tmp_path, 40, shard_size=10)
    a = ShardDataset(tmp_path, augment=True, aug_seed=5)
    b = ShardDataset(tmp_path, augment=True, aug_seed=5)
    plain = ShardDataset(tmp_path)
    changed = 0
    for i in range(len(a)):
        xa, xb = a.get_arrays(i), b.get_arrays(i)
        assert all(np.array_equal(xa[k], xb[k]) for k in xa)
        r, c = np.argwhere(xa["map"][0])[0]
        assert xa["y"][r // 4, c // 4] == 1  # label follows the hot pixel
        changed += not np.array_equal(xa["map"], plain.get_arrays(i)["map"])
    assert changed > 20  # 4 of 5 ops move a random pixel
    a.set_epoch(1)
    assert any(
        not np.array_equal(a.get_arrays(i)["map"], b.get_arrays(i)["map"]) for i in range(len(a))
    )


# ----------------------------------------------------------------------------- training
def test_few_steps_overfit_a_fixed_batch() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    samples = [_sample(rng) for _ in range(8)]
    batch = {
        "img": torch.from_numpy(np.stack([s[0] for s in samples])),
        "map": torch.from_numpy(np.stack([s[1] for s in samples])),
        "y": torch.from_numpy(np.stack([s[2] for s in samples]).astype(np.float32)),
    }
    model = build_network("pick", TINY, seed=0)
    tcfg = TrainConfig(warmup_steps=10, lr_scale=2.0)
    opt, sched = make_optimizer(model, tcfg, TINY.d_model)
    losses = [train_step(model, batch, opt, sched) for _ in range(40)]
    assert losses[1] < losses[0]
    assert losses[-1] < 0.5 * losses[0]
    assert sched.get_last_lr()[0] == pytest.approx(2.0 * 16**-0.5 * 41**-0.5)


def _cfg(epochs: int) -> ManerConfig:
    return ManerConfig(
        net=TINY,
        train=TrainConfig(batch_size=8, epochs=epochs, warmup_steps=20, lr_scale=2.0,
                          num_threads=1, device="cpu", seed=0),
    )


def test_train_writes_checkpoints_log_and_resumes(tmp_path) -> None:
    data, out = tmp_path / "data", tmp_path / "out"
    _write(data, 40, shard_size=10)
    best = train("pick", data, out, _cfg(3), progress=False, max_epochs=2)
    log = read_log(out, "pick")
    assert [r["epoch"] for r in log] == [1, 2] and log[-1]["step"] == 8  # 32 train / batch 8
    assert all(np.isfinite(r["val_loss"]) for r in log)
    assert best == out / "pick_best.safetensors" and (out / "pick_last.safetensors").is_file()
    # resume continues from the saved epoch
    train("pick", data, out, _cfg(3), progress=False)
    log = read_log(out, "pick")
    assert [r["epoch"] for r in log] == [1, 2, 3] and log[-1]["step"] == 12
    model, info = load_checkpoint(out / "pick_last.safetensors", net_name="pick", net_config=TINY)
    assert (info.epoch, info.step) == (3, 12)
    assert info.val_loss == pytest.approx(log[-1]["val_loss"])
    best_info = load_checkpoint(best)[1]
    assert best_info.val_loss == pytest.approx(min(r["val_loss"] for r in log))
    # all epochs done: returns at once, nothing appended
    train("pick", data, out, _cfg(3), progress=False)
    assert len(read_log(out, "pick")) == 3
    # more epochs extend the run; another recipe or net mismatch is refused
    train("pick", data, out, _cfg(4), progress=False)
    assert [r["epoch"] for r in read_log(out, "pick")] == [1, 2, 3, 4]
    other = _cfg(5)
    other = dataclasses.replace(other, train=dataclasses.replace(other.train, lr_scale=1.0))
    with pytest.raises(ValueError, match="different config"):
        train("pick", data, out, other, progress=False)
    with pytest.raises(ValueError, match="is for network 'pick', not 'feas'"):
        train("feas", data, tmp_path / "o2", _cfg(1), progress=False)


def test_resumed_run_equals_uninterrupted_run(tmp_path) -> None:
    data = tmp_path / "data"
    _write(data, 24, shard_size=8)
    train("pick", data, tmp_path / "a", _cfg(2), progress=False)
    train("pick", data, tmp_path / "b", _cfg(2), progress=False, max_epochs=1)
    train("pick", data, tmp_path / "b", _cfg(2), progress=False)
    la, lb = read_log(tmp_path / "a", "pick"), read_log(tmp_path / "b", "pick")
    assert [r["val_loss"] for r in la] == pytest.approx([r["val_loss"] for r in lb], rel=1e-5)
    ma, _ = load_checkpoint(tmp_path / "a" / "pick_last.safetensors")
    mb, _ = load_checkpoint(tmp_path / "b" / "pick_last.safetensors")
    for pa, pb in zip(ma.parameters(), mb.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6)


def test_epochs_capped_at_max_batches(tmp_path) -> None:
    from maner_agents.maner.dataset import ShardStream

    data = tmp_path / "data"
    _write(data, 40, shard_size=8)
    st = ShardStream(data, 4, "train", seed=1, max_batches=3)
    assert len(st) == 3 and len(list(st)) == 3
    subsets = [set(st.order(e)[:12, 1].tolist()) for e in (0, 1)]
    assert subsets[0] != subsets[1]  # another random subset each epoch
    cfg = _cfg(2)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, max_batches_per_epoch=2, val_max_batches=1))
    train("pick", data, tmp_path / "o", cfg, progress=False)
    log = read_log(tmp_path / "o", "pick")
    assert [r["step"] for r in log] == [2, 4]
    assert log[0]["train_samples"] == 2 * cfg.train.batch_size


def test_train_rejects_mismatched_shapes(tmp_path) -> None:
    _write(tmp_path / "d", 16, shard_size=8)
    cfg = ManerConfig(net=NetConfig(image_size=32, patch_size=4, d_model=16, depth=1, heads=2),
                      train=_cfg(1).train)
    with pytest.raises(ValueError, match="NetConfig expects 32x32 inputs"):
        train("pick", tmp_path / "d", tmp_path / "o", cfg, progress=False)
    with pytest.raises(ValueError, match="unknown preset"):
        train("pick", tmp_path / "d", tmp_path / "o", "huge", progress=False)


def test_label_weighted_loss_and_top1_hits() -> None:
    y = torch.zeros(2, 4, 4)
    y[:, 1, 2] = 1.0
    y[1, 3, 3] = 0.5
    pred = torch.zeros(2, 4, 4)
    # plain L2 = MSE; weighting scales the error on labelled patches by (1 + λ y)
    assert float(heatmap_loss(pred, y)) == pytest.approx(float(((pred - y) ** 2).mean()))
    w = float(heatmap_loss(pred, y, label_weight=9.0))
    assert w == pytest.approx(float(((1 + 9 * y) * y**2).mean()))
    assert w > float(heatmap_loss(pred, y))
    # top-1 among the labelled patches: sample 0 trivially right (one labelled patch),
    # sample 1 wrong when the 0.5 patch is predicted higher than the 1.0 patch
    pred[1, 3, 3] = 0.9
    pred[1, 0, 0] = 5.0  # an unlabelled patch is ignored
    assert top1_hits(pred, y).tolist() == [True, False]
    pred[1, 1, 2] = 1.0
    assert top1_hits(pred, y).tolist() == [True, True]
    with pytest.raises(ValueError, match="label_weight"):
        TrainConfig(label_weight=-1.0)


def test_rank_loss_orders_labelled_patches_only() -> None:
    y = torch.zeros(3, 4, 4)
    y[0, 0, 0], y[0, 2, 2] = 1.0, 0.5     # two labelled patches
    y[1, 1, 1] = 1.0                      # one labelled patch: no order to learn
    y[2, 0, 1], y[2, 3, 0] = 0.2, 0.8
    right = torch.full((3, 4, 4), 0.5)
    right[0, 0, 0], right[0, 2, 2] = 0.9, 0.1
    right[2, 0, 1], right[2, 3, 0] = 0.1, 0.9
    wrong = right.clone()
    wrong[0, 0, 0], wrong[0, 2, 2] = 0.1, 0.9
    # the right order costs less; unlabelled patches and values other than the order do not
    # matter: the same order with other values and a huge unlabelled patch keeps the loss low
    lr, lw = float(rank_loss(right, y)), float(rank_loss(wrong, y))
    assert lr < lw
    other = right.clone()
    other[0, 3, 3] = 1.0 - 1e-4
    assert float(rank_loss(other, y)) == pytest.approx(lr)
    # samples with fewer than two labelled patches are left out of the mean
    assert float(rank_loss(right[1:2], y[1:2])) == 0.0
    assert float(rank_loss(right[[0, 2]], y[[0, 2]])) == pytest.approx(lr)
    # a sharper target (smaller temperature) punishes a wrong order more
    assert float(rank_loss(wrong, y, temperature=0.1)) > float(rank_loss(wrong, y, 1.0))
    # the term adds to the L2 loss with its weight, and gradients flow through it
    base = float(heatmap_loss(right, y, 10.0))
    assert float(heatmap_loss(right, y, 10.0, rank_weight=0.5)) == pytest.approx(base + 0.5 * lr)
    p = wrong.clone().requires_grad_(True)
    rank_loss(p, y).backward()
    assert p.grad[0, 0, 0] < 0 < p.grad[0, 2, 2]  # pushes the best patch up, the other down
    assert float(p.grad[1].abs().sum()) == 0.0
    with pytest.raises(ValueError, match="rank_weight"):
        TrainConfig(rank_weight=-1.0)
    with pytest.raises(ValueError, match="rank_temperature"):
        TrainConfig(rank_temperature=0.0)


def test_train_warm_start_from_checkpoint(tmp_path) -> None:
    data = tmp_path / "data"
    _write(data, 24, shard_size=8)
    first = train("pick", data, tmp_path / "a", _cfg(1), progress=False)
    init = tmp_path / "init"
    init.mkdir()
    (init / "pick.safetensors").write_bytes(first.read_bytes())
    cfg = _cfg(1)
    # lr_scale tiny: one epoch barely moves the weights, so the warm start must show
    tiny = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, lr_scale=1e-6))
    warm = train("pick", data, tmp_path / "b", tiny, progress=False, init_from=init)
    cold = train("pick", data, tmp_path / "c", tiny, progress=False)
    m0, _ = load_checkpoint(first)
    mw, _ = load_checkpoint(warm)
    mc, _ = load_checkpoint(cold)
    dw = sum(float((a - b).detach().abs().max()) for a, b in zip(m0.parameters(), mw.parameters(),
                                                        strict=True))
    dc = sum(float((a - b).detach().abs().max()) for a, b in zip(m0.parameters(), mc.parameters(),
                                                        strict=True))
    assert dw < 1e-3 < dc
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds neither"):
        train("pick", data, tmp_path / "d", tiny, progress=False, init_from=tmp_path / "empty")
    with pytest.raises(ValueError, match="not found"):
        train("pick", data, tmp_path / "d", tiny, progress=False,
              init_from=tmp_path / "missing.safetensors")


def test_train_cli_overrides_reach_the_config() -> None:
    import argparse

    from maner_agents.maner.commands import _config, configure_train

    parser = argparse.ArgumentParser()
    configure_train(parser)
    args = parser.parse_args(["--data", "d", "--out", "o", "--label-weight", "0",
                              "--init-from", "maner_agents/weights", "--epochs", "3"])
    assert args.init_from == "maner_agents/weights"
    cfg = _config("cpu", args.epochs, None, None, args.label_weight)
    assert cfg.train.label_weight == 0.0 and cfg.train.epochs == 3
    assert _config("cpu", None, None, None).train.label_weight == 10.0  # the preset's
