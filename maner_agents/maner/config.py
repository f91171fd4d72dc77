"""Configuration of MANER's heatmap networks and their training (paper IV-C).

Three frozen dataclasses:

* :class:`NetConfig` -- the architecture shared by Φ_pick, Φ_feas and Φ_qual (input resolution,
  patch size ``p``, latent size ``d``, transformer depth/heads/MLP ratio, dropout, FCN widths).
* :class:`TrainConfig` -- optimiser, Noam learning-rate schedule, batch size, epochs, seed, device.
* :class:`ManerConfig` -- one of each; what :func:`preset` returns and what
  :func:`maner_agents.maner.training.train` consumes.

Two presets are provided: ``"paper"`` (480×480 input, p = 20, d = 512, batch 120, 100 epochs,
warm-up 3,200 steps; depth 6 / 8 heads / MLP ratio 4 follow the base Transformer [18] that the
paper cites, since the paper does not state them) and ``"cpu"`` (96×96 input, p = 4, so the same
24×24 token grid, d = 64, 2 blocks, 2 epochs on the 20,000-state ``cpu`` dataset; chosen from
``benchmarks/maner_train_speed.py`` so that data generation and the training of all three
networks take about an hour on 2 idle CPU cores).

The stored input channels of each network are fixed by the paper (see :data:`NET_CHANNELS`).
``NetConfig.class_channels`` adds two channels to Φ_qual that the network computes from those
inputs itself (a fixed colour filter, see :mod:`maner_agents.maner.networks`); the ``cpu`` preset
sets it, the ``paper`` preset does not.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

#: Channel layout of each network's input: (image channels stored uint8, map channels stored int8).
#: pick: Z_t, Z_T (RGB each) + M_r;  feas: B_t + M_f;  qual: Z_t, Z_T + M_seg (3 channels).
NET_CHANNELS: dict[str, tuple[int, int]] = {
    "pick": (6, 1),
    "feas": (0, 2),
    "qual": (6, 3),
}

NET_NAMES: tuple[str, ...] = tuple(NET_CHANNELS)


def check_net_name(net_name: str) -> str:
    """Return ``net_name`` if it names one of the three networks, else raise ``ValueError``."""
    if net_name not in NET_CHANNELS:
        raise ValueError(f"net_name must be one of {list(NET_NAMES)}, got {net_name!r}")
    return net_name


def in_channels(net_name: str) -> int:
    """Total number of input channels of network ``net_name`` (7, 2 or 9)."""
    n_img, n_map = NET_CHANNELS[check_net_name(net_name)]
    return n_img + n_map


def prime_factors(n: int) -> tuple[int, ...]:
    """Prime factors of ``n`` in ascending order (``20 -> (2, 2, 5)``; ``1 -> ()``)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    out: list[int] = []
    f = 2
    while f * f <= n:
        while n % f == 0:
            out.append(f)
            n //= f
        f += 1
    if n > 1:
        out.append(n)
    return tuple(out)


@dataclass(frozen=True)
class NetConfig:
    """Architecture of one heatmap network (paper IV-C-1).

    The FCN encoder has one stage per prime factor of ``patch_size`` (``p = 20`` -> pooling by 2,
    2 and 5): each stage is ``Conv3x3 -> ReLU -> MaxPool(factor)``; a final 1×1 convolution maps to
    ``d_model`` channels. The result is an ``H/p × W/p × d`` token grid (each token sees its p×p×C
    window and some context), to which learned positional embeddings are added, followed by a
    pre-norm transformer encoder and a 1×1 conv head giving one score per patch.

    Attributes
    ----------
    image_size : int
        Side of the square input image in pixels (paper: 480).
    patch_size : int
        Patch side ``p`` in pixels; must divide ``image_size`` (paper: 20 -> 24×24 tokens).
    d_model : int
        Latent size ``d`` of the transformer (paper: 512).
    depth : int
        Number of transformer encoder blocks.
    heads : int
        Attention heads; must divide ``d_model``.
    mlp_ratio : float
        Hidden width of the MLP block as a multiple of ``d_model``.
    dropout : float
        Residual, MLP and embedding dropout in [0, 1) (paper: residual dropout 0.1).
    attn_dropout : float
        Dropout on the attention weights in [0, 1) (default 0: the paper states residual dropout
        only, and attention dropout forces PyTorch's unfused attention, ~10× slower on CPU).
    conv_widths : tuple of int, optional
        Output channels of each FCN stage, one per prime factor of ``patch_size``. ``None`` gives
        ``min(d_model, 32 * 2**(i+1))`` for stage ``i``.
    output_activation : {"sigmoid", "none"}
        ``"sigmoid"`` maps scores to (0, 1), matching labels in [0, 1] under the L2 loss.
    class_channels : bool
        Φ_qual only (ignored by the other networks, whose config :meth:`for_net` normalises to
        ``False``): append two fixed, not learned, input channels computed from the stored
        inputs -- the pixels of ``Z_T`` and of ``Z_t`` whose colour is the picked object's class
        (the class is read from ``M_seg``'s colour one-hot), see
        :func:`maner_agents.maner.networks.class_filter`. Not in the paper's input set: the
        ``cpu`` network did not learn to condition its peak on the object's colour from a
        one-pixel mask (most of its peaks lay on no target of that colour).
    """

    image_size: int = 480
    patch_size: int = 20
    d_model: int = 512
    depth: int = 6
    heads: int = 8
    mlp_ratio: float = 4.0
    dropout: float = 0.1
    attn_dropout: float = 0.0
    conv_widths: tuple[int, ...] | None = None
    output_activation: str = "sigmoid"
    class_channels: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.image_size, int) and self.image_size >= 1):
            raise ValueError(f"NetConfig.image_size must be an int >= 1, got {self.image_size!r}")
        if not (isinstance(self.patch_size, int) and 1 <= self.patch_size <= self.image_size):
            raise ValueError(
                f"NetConfig.patch_size must be an int in [1, image_size={self.image_size}], "
                f"got {self.patch_size!r}"
            )
        if self.image_size % self.patch_size:
            raise ValueError(
                f"NetConfig.patch_size ({self.patch_size}) must divide image_size "
                f"({self.image_size})"
            )
        for name in ("d_model", "depth", "heads"):
            value = getattr(self, name)
            lo = 0 if name == "depth" else 1
            if not (isinstance(value, int) and value >= lo):
                raise ValueError(f"NetConfig.{name} must be an int >= {lo}, got {value!r}")
        if self.d_model % self.heads:
            raise ValueError(
                f"NetConfig.heads ({self.heads}) must divide d_model ({self.d_model})"
            )
        if not (self.mlp_ratio > 0):
            raise ValueError(f"NetConfig.mlp_ratio must be > 0, got {self.mlp_ratio!r}")
        if not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"NetConfig.dropout must be in [0, 1), got {self.dropout!r}")
        if not (0.0 <= self.attn_dropout < 1.0):
            raise ValueError(
                f"NetConfig.attn_dropout must be in [0, 1), got {self.attn_dropout!r}"
            )
        if self.conv_widths is not None:
            widths = tuple(self.conv_widths)
            object.__setattr__(self, "conv_widths", widths)
            n_stages = len(prime_factors(self.patch_size))
            if len(widths) != n_stages:
                raise ValueError(
                    f"NetConfig.conv_widths must have one entry per prime factor of patch_size "
                    f"{self.patch_size} ({n_stages} stages: {prime_factors(self.patch_size)}), "
                    f"got {len(widths)}"
                )
            if any(not (isinstance(w, int) and w >= 1) for w in widths):
                raise ValueError(f"NetConfig.conv_widths must be ints >= 1, got {widths!r}")
        if self.output_activation not in ("sigmoid", "none"):
            raise ValueError(
                "NetConfig.output_activation must be 'sigmoid' or 'none', "
                f"got {self.output_activation!r}"
            )
        if not isinstance(self.class_channels, bool):
            raise ValueError(
                f"NetConfig.class_channels must be a bool, got {self.class_channels!r}"
            )

    def for_net(self, net_name: str) -> NetConfig:
        """This config as network ``net_name`` uses it: fields that do not apply to it
        (``class_channels`` outside Φ_qual) set to their defaults, so that the three networks
        of one preset compare equal to checkpoints saved without those fields."""
        if check_net_name(net_name) != "qual" and self.class_channels:
            return dataclasses.replace(self, class_channels=False)
        return self

    def same_architecture(self, other: NetConfig) -> bool:
        """Whether ``other`` equals this config up to the input options (``class_channels``):
        what a preset check needs (an older checkpoint without the option is still of the
        preset), not what loading weights into a built network needs (exact equality)."""
        base = dataclasses.replace(self, class_channels=False)
        return base == dataclasses.replace(other, class_channels=False)

    @property
    def grid_size(self) -> int:
        """Side ``H_l = H / p`` of the output heatmap."""
        return self.image_size // self.patch_size

    @property
    def pool_factors(self) -> tuple[int, ...]:
        """Max-pool factor of each FCN stage (prime factors of ``patch_size``)."""
        return prime_factors(self.patch_size)

    @property
    def resolved_conv_widths(self) -> tuple[int, ...]:
        """Conv widths actually used (``conv_widths`` or the default rule)."""
        if self.conv_widths is not None:
            return tuple(self.conv_widths)
        return tuple(min(self.d_model, 32 * 2 ** (i + 1)) for i in range(len(self.pool_factors)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (inverse of :meth:`from_dict`)."""
        out = dataclasses.asdict(self)
        if out["conv_widths"] is not None:
            out["conv_widths"] = list(out["conv_widths"])
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NetConfig:
        """Build from :meth:`to_dict` output; unknown keys raise ``ValueError``."""
        return _from_dict(cls, data)


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters (paper IV-C-2).

    The learning rate follows the Transformer ("Noam") schedule
    ``lr(step) = lr_scale * d_model**-0.5 * min(step**-0.5, step * warmup**-1.5)`` (step counted
    from 1), see :func:`noam_lr`. Adam uses ``betas`` and ``eps``; the loss is the mean squared
    (L2) error between predicted and label heatmaps, optionally weighted per patch by
    ``1 + label_weight * label`` (see :func:`~maner_agents.maner.training.heatmap_loss`).

    Attributes
    ----------
    batch_size : int
        Samples per optimiser step (paper: 120).
    epochs : int
        Passes over the training split (paper: 100).
    warmup_steps : int
        Noam warm-up steps (paper: 3,200); the learning rate peaks at this step.
    lr_scale : float
        Multiplier of the Noam schedule.
    betas : tuple of float
        Adam (β1, β2) (paper: 0.9, 0.98).
    eps : float
        Adam ε (paper: 1e-9).
    weight_decay : float
        Adam L2 weight decay (paper: none).
    grad_clip : float, optional
        Clip the global gradient norm to this value; ``None`` disables clipping.
    val_fraction : float
        Fraction of samples held out for validation (paper: 0.2).
    split_by : {"sample", "shard"}
        Split the dataset by sample or by whole shard (deterministic either way).
    augment : bool
        Random flips / ±90° rotations of training samples (paper IV-B).
    seed : int
        Seed of model init, shuffling, augmentation and the split.
    device : str
        ``"auto"`` (CUDA when available, else CPU), ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
    num_threads : int, optional
        ``torch.set_num_threads`` value; ``None`` leaves torch's default.
    num_workers : int
        DataLoader worker processes (0 = load in the main process).
    max_cached_shards : int
        LRU size of decoded shards of map-style readers (:class:`~.dataset.ShardDataset`, used
        by evaluation; 0 = keep every decoded shard). Training streams
        (:class:`~.dataset.ShardStream`) and holds at most ``2 * stream_window`` shards.
    stream_window : int
        Shards whose samples are shuffled together per window of the training stream (the
        shard order is shuffled too); a batch mixes up to this many shards.
    max_batches_per_epoch : int, optional
        Cap an epoch at this many training batches (a different random subset of the stream
        each epoch; ``None`` = a full pass). With large datasets this sets how often a
        checkpoint is written and validated.
    val_max_batches : int, optional
        Validate on the first this-many batches of the validation split (a fixed subset;
        ``None`` = all of it).
    channels_last : bool
        Run the FCN encoder in channels-last memory format (+25 % training samples/s on CPU,
        ``benchmarks/maner_train_speed.py --variants``; same numbers up to float rounding).
    label_weight : float
        ``λ >= 0`` of the label-weighted L2 loss ``mean((1 + λ y) (ŷ - y)²)``. ``0`` is the
        paper's plain L2. A positive ``λ`` stops a sparse label (Φ_pick's is non-zero only on
        the few patches holding objects) from being fitted by an all-zero map: the patches the
        policy reads (high label values) weigh up to ``1 + λ`` times more.
    rank_weight : float
        ``μ >= 0`` of a listwise ranking term added to the L2 loss (not in the paper; ``0``
        disables it): per sample, the cross-entropy between the softmax of the predicted logits
        over the labelled patches (``y > 0``) and the softmax of ``log(y) / rank_temperature``
        over the same patches. The L2 loss fits label values; the policy reads only the
        *order* of the objects' scores (argmax, top-K, Hungarian on ``-log Q``), which this term
        trains directly. See :func:`~maner_agents.maner.training.heatmap_loss`.
    rank_temperature : float
        ``τ > 0`` of the ranking target: the target weights are ``y**(1/τ)`` normalised, so
        ``τ = 1`` matches the label's own proportions and a small ``τ`` approaches the one-hot
        best patch.
    """

    batch_size: int = 120
    epochs: int = 100
    warmup_steps: int = 3200
    lr_scale: float = 1.0
    betas: tuple[float, float] = (0.9, 0.98)
    eps: float = 1e-9
    weight_decay: float = 0.0
    grad_clip: float | None = None
    val_fraction: float = 0.2
    split_by: str = "sample"
    augment: bool = True
    seed: int = 0
    device: str = "auto"
    num_threads: int | None = None
    num_workers: int = 0
    max_cached_shards: int = 0
    label_weight: float = 0.0
    rank_weight: float = 0.0
    rank_temperature: float = 0.25
    stream_window: int = 8
    max_batches_per_epoch: int | None = None
    val_max_batches: int | None = None
    channels_last: bool = True

    def __post_init__(self) -> None:
        for name in ("batch_size", "epochs", "warmup_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"TrainConfig.{name} must be an int >= 1, got {value!r}")
        if not (self.lr_scale > 0):
            raise ValueError(f"TrainConfig.lr_scale must be > 0, got {self.lr_scale!r}")
        betas = tuple(float(b) for b in self.betas)
        object.__setattr__(self, "betas", betas)
        if len(betas) != 2 or not all(0.0 <= b < 1.0 for b in betas):
            raise ValueError(f"TrainConfig.betas must be two values in [0, 1), got {betas!r}")
        if not (self.eps > 0):
            raise ValueError(f"TrainConfig.eps must be > 0, got {self.eps!r}")
        if not (self.weight_decay >= 0):
            raise ValueError(f"TrainConfig.weight_decay must be >= 0, got {self.weight_decay!r}")
        if self.grad_clip is not None and not (self.grad_clip > 0):
            raise ValueError(f"TrainConfig.grad_clip must be > 0 or None, got {self.grad_clip!r}")
        if not (0.0 < self.val_fraction < 1.0):
            raise ValueError(
                f"TrainConfig.val_fraction must be in (0, 1), got {self.val_fraction!r}"
            )
        if self.split_by not in ("sample", "shard"):
            raise ValueError(
                f"TrainConfig.split_by must be 'sample' or 'shard', got {self.split_by!r}"
            )
        if not isinstance(self.device, str) or not (
            self.device in ("auto", "cpu") or self.device.startswith("cuda")
        ):
            raise ValueError(
                f"TrainConfig.device must be 'auto', 'cpu' or 'cuda[:N]', got {self.device!r}"
            )
        if self.num_threads is not None and not (
            isinstance(self.num_threads, int) and self.num_threads >= 1
        ):
            raise ValueError(
                f"TrainConfig.num_threads must be an int >= 1 or None, got {self.num_threads!r}"
            )
        if not (isinstance(self.num_workers, int) and self.num_workers >= 0):
            raise ValueError(
                f"TrainConfig.num_workers must be an int >= 0, got {self.num_workers!r}"
            )

        if not (math.isfinite(self.label_weight) and self.label_weight >= 0):
            raise ValueError(
                f"TrainConfig.label_weight must be a finite float >= 0, got {self.label_weight!r}"
            )
        if not (math.isfinite(self.rank_weight) and self.rank_weight >= 0):
            raise ValueError(
                f"TrainConfig.rank_weight must be a finite float >= 0, got {self.rank_weight!r}"
            )
        if not (math.isfinite(self.rank_temperature) and self.rank_temperature > 0):
            raise ValueError(
                "TrainConfig.rank_temperature must be a finite float > 0, got "
                f"{self.rank_temperature!r}"
            )
        if isinstance(self.stream_window, bool) or not (
            isinstance(self.stream_window, int) and self.stream_window >= 1
        ):
            raise ValueError(
                f"TrainConfig.stream_window must be an int >= 1, got {self.stream_window!r}"
            )
        for name in ("max_batches_per_epoch", "val_max_batches"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not (isinstance(v, int) and v >= 1)):
                raise ValueError(f"TrainConfig.{name} must be an int >= 1 or None, got {v!r}")
        if not isinstance(self.channels_last, bool):
            raise ValueError(
                f"TrainConfig.channels_last must be a bool, got {self.channels_last!r}"
            )
        if not (isinstance(self.max_cached_shards, int) and self.max_cached_shards >= 0):
            raise ValueError(
                f"TrainConfig.max_cached_shards must be an int >= 0, got {self.max_cached_shards!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (inverse of :meth:`from_dict`)."""
        out = dataclasses.asdict(self)
        out["betas"] = list(out["betas"])
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Build from :meth:`to_dict` output; unknown keys raise ``ValueError``."""
        return _from_dict(cls, data)


@dataclass(frozen=True)
class ManerConfig:
    """A network architecture plus its training recipe (what a preset names)."""

    net: NetConfig = field(default_factory=NetConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict."""
        return {"net": self.net.to_dict(), "train": self.train.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ManerConfig:
        """Inverse of :meth:`to_dict`."""
        if set(data) != {"net", "train"}:
            raise ValueError(f"ManerConfig dict needs keys 'net' and 'train', got {sorted(data)}")
        return cls(NetConfig.from_dict(data["net"]), TrainConfig.from_dict(data["train"]))


def _from_dict(cls: type, data: dict[str, Any]) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {sorted(unknown)}; allowed: {sorted(names)}")
    kwargs = dict(data)
    for key in ("conv_widths", "betas"):
        if key in kwargs and isinstance(kwargs[key], list):
            kwargs[key] = tuple(kwargs[key])
    return cls(**kwargs)


def config_json(obj: NetConfig | TrainConfig | ManerConfig) -> str:
    """Canonical JSON text of a config (sorted keys) used for equality checks on disk."""
    return json.dumps(obj.to_dict(), sort_keys=True)


_PRESETS: dict[str, ManerConfig] = {
    "paper": ManerConfig(
        net=NetConfig(
            image_size=480,
            patch_size=20,
            d_model=512,
            depth=6,
            heads=8,
            mlp_ratio=4.0,
            dropout=0.1,
            conv_widths=(64, 128, 256),
        ),
        train=TrainConfig(batch_size=120, epochs=100, warmup_steps=3200),
    ),
    # Chosen from benchmarks/maner_train_speed.py: the paper's 24×24 token grid at 1/5 of the
    # resolution (96×96, p = 4), d = 64, 2 blocks: ~50 training samples per CPU-second and core
    # (channels-last; half of it is the attention over 576 tokens), so one epoch of pick + feas
    # + qual on the 20,000-state cpu dataset (~39,000 training samples each) costs ~40 core-min.
    # Two epochs (~2,400 steps per net, as many as 20 epochs on the earlier 2,000 states) keep
    # data generation + training near an hour on 2 idle cores. The Noam warm-up is shortened to
    # the shorter run and scaled so the peak lr is ~1.4e-3.
    "cpu": ManerConfig(
        net=NetConfig(
            image_size=96,
            patch_size=4,
            d_model=64,
            depth=2,
            heads=4,
            mlp_ratio=2.0,
            dropout=0.1,
            conv_widths=(16, 32),
            # Φ_qual's colour filter channels (NetConfig.class_channels): with the paper's
            # inputs alone the cpu Φ_qual put 66 % of its held-out peaks on no target of the
            # object's colour (session 8 diagnosis, README "Φ_qual's colour channels").
            class_channels=True,
        ),
        # label_weight = 10: with the plain L2 the sparse pick label was fitted by an all-zero
        # map for the first 5 epochs (val top-1 at chance); weighting the labelled patches
        # makes the object patches, the only ones the policy reads, dominate the loss.
        train=TrainConfig(
            batch_size=32, epochs=2, warmup_steps=300, lr_scale=0.2, num_threads=2,
            label_weight=10.0,
        ),
    ),
}

PRESET_NAMES: tuple[str, ...] = tuple(_PRESETS)


def preset(name: str) -> ManerConfig:
    """Return the named preset (``"paper"`` or ``"cpu"``).

    Raises
    ------
    ValueError
        If ``name`` is not a known preset.
    """
    try:
        return _PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r}; available: {list(PRESET_NAMES)}") from None


def noam_lr(step: int, d_model: int, warmup_steps: int, scale: float = 1.0) -> float:
    """Transformer ("Noam") learning rate at optimiser step ``step`` (counted from 1).

    ``scale * d_model**-0.5 * min(step**-0.5, step * warmup_steps**-1.5)``: linear warm-up to the
    peak ``scale * (d_model * warmup_steps)**-0.5`` at ``step == warmup_steps``, then ∝ 1/√step.
    """
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    if d_model < 1 or warmup_steps < 1:
        raise ValueError(
            f"d_model and warmup_steps must be >= 1, got {d_model}, {warmup_steps}"
        )
    return scale * d_model**-0.5 * min(step**-0.5, step * warmup_steps**-1.5)
