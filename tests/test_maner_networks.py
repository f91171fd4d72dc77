"""Tests of MANER's configs, heatmap networks, input normalisation and checkpoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from maner_agents.maner import (
    CheckpointError,
    CheckpointNotFoundError,
    NetConfig,
    TrainConfig,
    build_network,
    encode_map,
    in_channels,
    load_checkpoint,
    load_weights,
    noam_lr,
    normalize_input,
    preset,
    read_checkpoint_info,
    save_checkpoint,
)

TINY = NetConfig(image_size=16, patch_size=4, d_model=16, depth=1, heads=2, mlp_ratio=2.0)



@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny nets run fastest on one thread (and multi-threading thrashes on a shared machine)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

# ----------------------------------------------------------------------------- config
def test_presets_and_unknown_name() -> None:
    paper = preset("paper")
    assert (paper.net.image_size, paper.net.patch_size, paper.net.d_model) == (480, 20, 512)
    assert paper.net.grid_size == 24 and paper.net.pool_factors == (2, 2, 5)
    assert (paper.train.batch_size, paper.train.epochs, paper.train.warmup_steps) == (
        120,
        100,
        3200,
    )
    assert paper.train.betas == (0.9, 0.98) and paper.train.eps == 1e-9
    assert paper.net.dropout == 0.1
    assert preset("cpu").net.grid_size == 24
    with pytest.raises(ValueError, match="unknown preset 'gpu'.*paper"):
        preset("gpu")


def test_configs_are_frozen_and_roundtrip() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        TINY.d_model = 8  # type: ignore[misc]
    cfg = preset("cpu")
    assert NetConfig.from_dict(cfg.net.to_dict()) == cfg.net
    assert TrainConfig.from_dict(cfg.train.to_dict()) == cfg.train
    with pytest.raises(ValueError, match="unknown NetConfig keys"):
        NetConfig.from_dict({**cfg.net.to_dict(), "bogus": 1})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"image_size": 30, "patch_size": 4}, "patch_size .* must divide"),
        ({"d_model": 10, "heads": 3}, "heads .* must divide"),
        ({"dropout": 1.0}, r"dropout must be in \[0, 1\)"),
        ({"patch_size": 20, "conv_widths": (8, 8)}, "one entry per prime factor"),
        ({"output_activation": "relu"}, "output_activation"),
    ],
)
def test_netconfig_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NetConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"batch_size": 0}, "batch_size must be an int >= 1"),
        ({"val_fraction": 1.0}, "val_fraction"),
        ({"device": "tpu"}, "device must be"),
        ({"betas": (0.9, 1.0)}, "betas"),
    ],
)
def test_trainconfig_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kwargs)


def test_noam_schedule_values() -> None:
    d, w = 512, 3200
    peak = noam_lr(w, d, w)
    assert peak == pytest.approx(512**-0.5 * 3200**-0.5)
    assert noam_lr(1, d, w) == pytest.approx(512**-0.5 * 3200**-1.5)
    assert noam_lr(w // 2, d, w) == pytest.approx(peak / 2)  # linear warm-up
    assert noam_lr(4 * w, d, w) == pytest.approx(peak / 2)  # 1/sqrt decay
    steps = np.arange(1, 4 * w)
    lrs = np.array([noam_lr(int(s), d, w) for s in steps])
    assert int(np.argmax(lrs)) + 1 == w
    assert noam_lr(w, d, w, scale=2.0) == pytest.approx(2 * peak)
    with pytest.raises(ValueError, match="step must be >= 1"):
        noam_lr(0, d, w)


# ----------------------------------------------------------------------------- networks
@pytest.mark.parametrize(("net", "channels"), [("pick", 7), ("feas", 2), ("qual", 9)])
def test_output_shapes_small(net: str, channels: int) -> None:
    assert in_channels(net) == channels
    model = build_network(net, TINY, seed=0)
    out = model(torch.rand(3, channels, 16, 16))
    assert out.shape == (3, 4, 4)
    assert torch.all((out > 0) & (out < 1))  # sigmoid output
    with pytest.raises(ValueError, match=f"expects input \\(B, {channels}, 16, 16\\)"):
        model(torch.rand(3, channels + 1, 16, 16))


def test_paper_token_grid_with_tiny_width() -> None:
    cfg = dataclasses.replace(
        preset("paper").net, d_model=8, heads=2, depth=1, conv_widths=(4, 4, 8)
    )
    model = build_network("pick", cfg, seed=0)
    tokens = model.encoder(torch.rand(1, 7, 480, 480))
    assert tokens.shape == (1, 8, 24, 24)
    with torch.no_grad():
        assert model(torch.rand(1, 7, 480, 480)).shape == (1, 24, 24)


def test_robots_batched_along_batch_dim_are_independent() -> None:
    model = build_network("feas", TINY, seed=1).eval()
    x = torch.rand(4, 2, 16, 16)
    with torch.no_grad():
        together = model(x)
        alone = torch.stack([model(x[i : i + 1])[0] for i in range(4)])
    torch.testing.assert_close(together, alone, atol=1e-5, rtol=1e-5)


def test_seeded_build_is_reproducible_and_leaves_global_rng() -> None:
    state = torch.get_rng_state()
    a, b = build_network("qual", TINY, seed=3), build_network("qual", TINY, seed=3)
    assert torch.equal(torch.get_rng_state(), state)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    c = build_network("qual", TINY, seed=4)
    assert not torch.equal(next(a.parameters()), next(c.parameters()))


def test_normalize_input_ranges_and_errors() -> None:
    img = np.array([[[0, 255]]], dtype=np.uint8)  # (1, 1, 2)
    maps = encode_map(np.array([[[-1.0, 1.0]]]))
    assert maps.dtype == np.int8 and maps.tolist() == [[[-127, 127]]]
    x = normalize_input(img, maps)
    assert x.shape == (2, 1, 2) and x.dtype == torch.float32
    assert x[0].flatten().tolist() == [0.0, 1.0]
    assert x[1].flatten().tolist() == [-1.0, 1.0]
    only_maps = normalize_input(None, encode_map(np.zeros((2, 2, 4, 4))))
    assert only_maps.shape == (2, 2, 4, 4)
    with pytest.raises(ValueError, match="images must have dtype torch.uint8"):
        normalize_input(img.astype(np.float32), maps)
    with pytest.raises(ValueError, match=r"in \[-1, 1\]"):
        encode_map(np.array([1.5]))


def test_predict_matches_forward_in_eval_mode() -> None:
    rng = np.random.default_rng(0)
    model = build_network("pick", TINY, seed=0)
    img = rng.integers(0, 256, (2, 6, 16, 16), dtype=np.uint8)
    maps = encode_map(rng.uniform(-1, 1, (2, 1, 16, 16)))
    y = model.predict(img, maps)
    assert model.training  # mode restored
    model.eval()
    with torch.no_grad():
        ref = model(normalize_input(img, maps)).numpy()
    np.testing.assert_allclose(y, ref, atol=1e-6)
    assert model.predict(img[0], maps[0]).shape == (4, 4)


@pytest.mark.parametrize("net", ["pick", "feas", "qual"])
def test_predict_channels_last_equals_plain_forward_on_cpu_preset(net: str) -> None:
    """The inference path (channels-last input, no train/eval switch in eval mode) gives the
    values of a plain NCHW forward on the ``cpu`` preset's geometry (bit-identical here; the
    bound leaves room for other CPU kernels)."""
    rng = np.random.default_rng(1)
    cfg = preset("cpu").net
    model = build_network(net, cfg, seed=3).eval()
    n_img, n_map = {"pick": (6, 1), "feas": (0, 2), "qual": (6, 3)}[net]
    s = cfg.image_size
    img = rng.integers(0, 256, (3, n_img, s, s), dtype=np.uint8) if n_img else None
    maps = encode_map(rng.uniform(-1, 1, (3, n_map, s, s)))
    y = model.predict(img, maps, batch_size=3)
    assert not model.training  # an eval-mode network stays in eval mode
    with torch.no_grad():
        ref = model(normalize_input(img, maps)).numpy()
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-6)
    # Chunking does not change the values either.
    np.testing.assert_allclose(model.predict(img, maps, batch_size=2), ref, rtol=0, atol=1e-6)


# ----------------------------------------------------------------------------- checkpoints
def test_checkpoint_roundtrip_identical_outputs(tmp_path) -> None:
    model = build_network("qual", TINY, seed=0).eval()
    path = save_checkpoint(tmp_path / "q.safetensors", model, data_manifest_sha256="ab" * 32,
                           step=7, epoch=2, val_loss=0.125)
    loaded, info = load_checkpoint(path)
    assert (info.net_name, info.step, info.epoch, info.val_loss) == ("qual", 7, 2, 0.125)
    assert info.net_config == TINY and info.data_manifest_sha256 == "ab" * 32
    x = torch.rand(2, 9, 16, 16)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
    other = build_network("qual", TINY, seed=5)
    load_weights(other, path)
    other.eval()
    with torch.no_grad():
        assert torch.equal(model(x), other(x))
    assert read_checkpoint_info(path).net_config == TINY


def test_checkpoint_errors(tmp_path) -> None:
    model = build_network("pick", TINY, seed=0)
    path = save_checkpoint(tmp_path / "p.safetensors", model)
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(CheckpointNotFoundError, match="nope.safetensors"):
        load_checkpoint(missing)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(missing)
    # another config
    bigger = build_network("pick", dataclasses.replace(TINY, d_model=32), seed=0)
    with pytest.raises(CheckpointError, match="p.safetensors.*different NetConfig"):
        load_weights(bigger, path)
    with pytest.raises(CheckpointError, match="different NetConfig"):
        load_checkpoint(path, net_config=dataclasses.replace(TINY, depth=2))
    # another network
    with pytest.raises(CheckpointError, match="for network 'pick', not 'feas'"):
        load_weights(build_network("feas", TINY), path)
    # corrupt: truncated file and garbage bytes
    data = path.read_bytes()
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="trunc.safetensors"):
        load_checkpoint(trunc)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(CheckpointError, match="garbage.safetensors"):
        load_checkpoint(garbage)
    assert isinstance(CheckpointError("x"), ValueError)


# ----------------------------------------------------------------------------- Φ_qual colour
def _disc_image(size: int = 32, gain: float = 1.0) -> np.ndarray:
    """A grey floor with a red disc, a half-covered red pixel, a green disc and a pink pixel
    (robot 6's ID colour, the nearest to red), as a (3, size, size) float image in [0, 1]."""
    from maner_env.palette import OBJECT_CLASS_RGB, ROBOT_ID_RGB

    img = np.full((size, size, 3), 170.0)
    yy, xx = np.mgrid[:size, :size]
    img[(yy - 8) ** 2 + (xx - 8) ** 2 <= 4] = OBJECT_CLASS_RGB[0]
    img[20, 5] = 0.5 * np.asarray(OBJECT_CLASS_RGB[0]) + 0.5 * 170.0
    img[(yy - 20) ** 2 + (xx - 24) ** 2 <= 4] = OBJECT_CLASS_RGB[1]
    img[4, 28] = ROBOT_ID_RGB[5]
    img[28, 28] = 25.0  # an obstacle pixel
    return np.clip(img * gain / 255.0, 0, 1).transpose(2, 0, 1).astype(np.float32)


def test_class_filter_selects_the_class_and_nothing_else() -> None:
    from maner_agents.maner.networks import class_filter

    img = torch.as_tensor(_disc_image())[None].repeat(2, 1, 1, 1)
    weights = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    mask = class_filter(img, weights).numpy()
    red, green = mask
    assert red[8, 8] == pytest.approx(1.0) and green[20, 24] == pytest.approx(1.0)
    assert red[20, 5] == pytest.approx(0.5, abs=0.02)  # the covered fraction
    assert red[20, 24] == 0 and green[8, 8] == 0  # the other class
    assert red[4, 28] < 0.15  # a robot ID ring close to red
    assert red[0, 0] == 0 and red[28, 28] == 0 and green[0, 0] == 0  # floor, obstacle
    # A lighting gain leaves the normalised mask as it is.
    dim = class_filter(torch.as_tensor(_disc_image(gain=0.8))[None], weights[:1]).numpy()[0]
    np.testing.assert_allclose(dim, red, atol=0.02)
    # No pixel of the class: all zero, not NaN.
    assert not class_filter(img[:1], torch.tensor([[0.0, 0.0, 1.0]])).any()


def test_qual_class_channels_widen_only_qual() -> None:
    cfg = dataclasses.replace(TINY, class_channels=True)
    qual = build_network("qual", cfg, seed=0)
    assert qual.encoder.net[0].in_channels == 11 and qual.config.class_channels
    pick = build_network("pick", cfg, seed=0)
    assert pick.encoder.net[0].in_channels == 7 and pick.config == TINY  # for_net
    assert preset("cpu").net.class_channels and not preset("paper").net.class_channels
    # The input the network takes is still the stored 9 channels.
    with torch.no_grad():
        assert qual(torch.rand(2, 9, 16, 16)).shape == (2, 4, 4)
    with pytest.raises(ValueError, match="class_channels must be a bool"):
        NetConfig(class_channels=1)


def test_qual_class_channels_change_the_output_with_the_class() -> None:
    """The extra channels carry the class: the same images with another M_seg class give
    another heatmap, and its weights of the colour channels are what differs."""
    cfg = dataclasses.replace(TINY, image_size=32, class_channels=True)
    model = build_network("qual", cfg, seed=0).eval()
    img = torch.as_tensor(_disc_image(32))
    x = torch.zeros(2, 9, 32, 32)
    x[:, 0:3] = x[:, 3:6] = img
    x[0, 6, 8, 8] = 1.0  # M_seg: a red object
    x[1, 7, 8, 8] = 1.0  # the same mask, green
    extra = model._with_class_channels(x)
    assert extra.shape == (2, 11, 32, 32)
    assert extra[0, 9, 8, 8] == pytest.approx(1.0) and extra[0, 9, 20, 24] == 0
    assert extra[1, 9, 20, 24] == pytest.approx(1.0) and extra[1, 9, 8, 8] == 0
    with torch.no_grad():
        y = model(x)
    assert not torch.allclose(y[0], y[1])


def test_widening_warm_start_starts_as_the_checkpoint(tmp_path) -> None:
    old = build_network("qual", TINY, seed=0).eval()
    path = save_checkpoint(tmp_path / "q.safetensors", old)
    new = build_network("qual", dataclasses.replace(TINY, class_channels=True), seed=7)
    with pytest.raises(CheckpointError, match="different NetConfig"):
        load_weights(new, path)  # exact load: the encoder has two more inputs
    load_weights(new, path, widen=True)
    new.eval()
    x = torch.rand(3, 9, 16, 16)
    with torch.no_grad():
        torch.testing.assert_close(new(x), old(x), rtol=0, atol=1e-6)
    assert torch.count_nonzero(new.encoder.net[0].weight[:, 9:]) == 0
    # Widening never narrows, nor crosses architectures.
    narrow = build_network("qual", TINY, seed=1)
    wide_path = save_checkpoint(tmp_path / "w.safetensors", new)
    with pytest.raises(CheckpointError, match="different NetConfig"):
        load_weights(narrow, wide_path, widen=True)
    with pytest.raises(CheckpointError, match="different NetConfig"):
        load_weights(build_network("qual", dataclasses.replace(TINY, d_model=32,
                                                                class_channels=True)),
                     path, widen=True)
    # A preset check accepts either input option; the network keeps the checkpoint's own.
    loaded, _ = load_checkpoint(path, net_config=dataclasses.replace(TINY, class_channels=True))
    assert not loaded.config.class_channels
