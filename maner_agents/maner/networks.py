"""MANER's heatmap network: FCN patch encoder + transformer encoder + 1×1 conv head (paper IV-C-1).

One architecture, :class:`HeatmapNet`, is instantiated three times (Φ_pick with 7 input channels,
Φ_feas with 2, Φ_qual with 9). It maps ``(B, C, H, W)`` float inputs to ``(B, H/p, W/p)`` scores.
The paper's per-robot output ``H_l × W_l × m`` is obtained by evaluating the network once per
robot with that robot's encoding: stack the robots along the batch dimension.

Inputs are stored compactly (images uint8, signed maps int8) and turned into floats by
:func:`normalize_input` -- the single function training and inference both use:

* image channels (uint8 0..255) -> ``x / 255`` in [0, 1];
* map channels (int8 -127..127, encoding values in [-1, 1]) -> ``x / 127`` in [-1, 1]
  (use :func:`encode_map` to quantise float maps, e.g. M_f with +1 / -1 / 0).

The transformer is **pre-norm** (LayerNorm before attention and before the MLP, a residual around
each, dropout ``NetConfig.dropout`` on both residual branches, inside the GELU MLP and on the
embeddings; attention-weight dropout ``NetConfig.attn_dropout``, 0 by default), with a final
LayerNorm before the head. The output activation is a sigmoid by default (labels
are in [0, 1] and the loss is L2); ``NetConfig(output_activation="none")`` returns raw scores.

Φ_qual's colour channels (``NetConfig.class_channels``, the ``cpu`` preset): before the encoder,
Φ_qual appends two channels it computes from its own input with :func:`class_filter`, a fixed
colour filter: the pixels of ``Z_T`` (the goal positions) and of ``Z_t`` whose colour is the
picked object's class, read from ``M_seg``'s colour one-hot. They are not learned and not stored;
training and inference compute them the same way, from the same stored inputs.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import NET_CHANNELS, NetConfig, check_net_name, in_channels

IMAGE_SCALE = 255.0
MAP_SCALE = 127.0

#: State-dict key of the encoder's first convolution (the one whose input channels
#: ``NetConfig.class_channels`` widens).
FIRST_CONV_WEIGHT = "encoder.net.0.weight"

#: :func:`class_filter`: a pixel belongs to a class when the angle between its chroma and the
#: class's is below ``acos(CLASS_COS_FULL)`` (full weight), fading to 0 at ``acos(CLASS_COS_MIN)``
#: (18 and 26 degrees). Object colours vary by ~8 degrees (``OBJECT_COLOR_NOISE_STD``); the
#: nearest robot ID colour to a class (pink to red) is 24 degrees off, at a tenth of the weight.
CLASS_COS_MIN, CLASS_COS_FULL = 0.90, 0.95

_QUAL_EXTRA_CHANNELS = 2


def encoder_channels(net_name: str, config: NetConfig) -> int:
    """Input channels of network ``net_name``'s encoder: its stored inputs
    (:func:`~.config.in_channels`) plus Φ_qual's two colour channels when
    ``config.class_channels``."""
    extra = _QUAL_EXTRA_CHANNELS if net_name == "qual" and config.class_channels else 0
    return in_channels(net_name) + extra


def qual_class_weights(x: torch.Tensor) -> torch.Tensor:
    """``(B, 3)`` colour-class weights of normalised Φ_qual inputs ``(B, 9, H, W)``: the peak of
    each ``M_seg`` channel (the colour one-hot of the picked object), summing to 1 (all 0 for
    an empty mask)."""
    weights = x[:, 6:9].flatten(2).amax(dim=2).clamp_min(0.0)
    return weights / weights.sum(dim=1, keepdim=True).clamp_min(1e-6)


def class_filter(images: torch.Tensor, class_weights: torch.Tensor) -> torch.Tensor:
    """Soft colour-class masks of RGB images: ``(B, 3, H, W)`` in [0, 1] -> ``(B, H, W)``.

    A pixel's *chroma* is its RGB minus its grey level (``rgb - mean(rgb)``): 0 on the grey
    floor, the robot bodies and the near-black obstacles, and ``a * c_k`` on a pixel that an
    object of class ``k`` (chroma ``c_k`` of :data:`maner_env.palette.OBJECT_CLASS_RGB`) covers
    by the fraction ``a`` (area downsampling mixes it with the floor). The mask of class ``k``
    is ``clip(<c, c_k> / |c_k|^2, 0, 1)`` (that fraction, a lighting gain scales it) times an
    angle gate (:data:`CLASS_COS_MIN`, :data:`CLASS_COS_FULL`); the result is
    ``sum_k class_weights[:, k] * mask_k``, rescaled so that each image's peak is 1 (as
    ``M_seg``), or all 0 when no pixel is of the class.

    Parameters
    ----------
    images : (B, 3, H, W) float tensor in [0, 1]
    class_weights : (B, 3) float tensor
        Weight of each colour class (one-hot: the picked object's class).
    """
    from maner_env.palette import OBJECT_CLASS_RGB

    ref = torch.tensor(OBJECT_CLASS_RGB, dtype=images.dtype, device=images.device) / IMAGE_SCALE
    ref = ref - ref.mean(dim=1, keepdim=True)  # (3 classes, 3 rgb)
    chroma = images - images.mean(dim=1, keepdim=True)
    dot = torch.einsum("bchw,kc->bkhw", chroma, ref)  # (B, classes, H, W)
    ref_norm = ref.norm(dim=1)[None, :, None, None]
    cos = dot / (chroma.norm(dim=1, keepdim=True) * ref_norm).clamp_min(1e-6)
    gate = ((cos - CLASS_COS_MIN) / (CLASS_COS_FULL - CLASS_COS_MIN)).clamp(0.0, 1.0)
    frac = (dot / ref_norm**2).clamp(0.0, 1.0)
    mask = torch.einsum("bkhw,bk->bhw", frac * gate, class_weights)
    peak = mask.flatten(1).amax(dim=1)
    return mask / torch.where(peak > 0, peak, torch.ones_like(peak))[:, None, None]


def encode_map(values: np.ndarray) -> np.ndarray:
    """Quantise a float map with values in [-1, 1] to int8 (``round(v * 127)``).

    Raises
    ------
    ValueError
        If any value lies outside [-1, 1] or is not finite.
    """
    values = np.asarray(values, dtype=np.float32)
    if not np.all(np.isfinite(values)) or values.size and (values.min() < -1 or values.max() > 1):
        raise ValueError("map values must be finite and in [-1, 1]")
    return np.rint(values * MAP_SCALE).astype(np.int8)


def normalize_input(
    images: torch.Tensor | np.ndarray | None,
    maps: torch.Tensor | np.ndarray | None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Turn stored network inputs into the float tensor the networks consume.

    Parameters
    ----------
    images : (B, Ci, H, W) uint8 or (Ci, H, W), optional
        Image channels (RGB of Z_t, Z_T ...), scaled to [0, 1]. ``None`` or ``Ci = 0`` for none.
    maps : (B, Cm, H, W) int8 or (Cm, H, W), optional
        Signed map channels (M_r, B_t, M_f, M_seg ...) quantised by :func:`encode_map`, scaled to
        [-1, 1]. ``None`` or ``Cm = 0`` for none.
    dtype, device
        Output dtype and device.

    Returns
    -------
    torch.Tensor
        ``(B, Ci + Cm, H, W)`` (or ``(Ci + Cm, H, W)`` for unbatched input), images first.
    """
    parts = []
    for arr, expected, scale, name in (
        (images, torch.uint8, IMAGE_SCALE, "images"),
        (maps, torch.int8, MAP_SCALE, "maps"),
    ):
        if arr is None:
            continue
        t = torch.as_tensor(arr)
        if t.dtype != expected:
            raise ValueError(f"{name} must have dtype {expected}, got {t.dtype}")
        if t.ndim not in (3, 4):
            raise ValueError(
                f"{name} must be (B, C, H, W) or (C, H, W), got shape {tuple(t.shape)}"
            )
        parts.append(t.to(device=device).to(dtype) / scale)
    if not parts:
        raise ValueError("normalize_input needs images or maps")
    if len(parts) == 2 and parts[0].shape[-2:] != parts[1].shape[-2:]:
        raise ValueError(
            f"images and maps must share H, W; got {tuple(parts[0].shape)} and "
            f"{tuple(parts[1].shape)}"
        )
    return torch.cat(parts, dim=-3)


class PatchEncoder(nn.Module):
    """FCN encoder: ``Conv3x3 -> ReLU -> MaxPool(f)`` per prime factor f of p, then 1×1 to d."""

    def __init__(self, in_ch: int, config: NetConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        ch = in_ch
        for width, factor in zip(config.resolved_conv_widths, config.pool_factors, strict=True):
            layers += [
                nn.Conv2d(ch, width, kernel_size=3, padding=1),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(factor),
            ]
            ch = width
        layers.append(nn.Conv2d(ch, config.d_model, kernel_size=1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W) -> (B, d, H/p, W/p)``."""
        return self.net(x)


class EncoderBlock(nn.Module):
    """Pre-norm transformer block: ``x + Drop(MSA(LN(x)))`` then ``x + Drop(MLP(LN(x)))``.

    Attention uses :func:`torch.nn.functional.scaled_dot_product_attention` (fused kernels);
    ``attn_dropout`` drops attention weights (0 by default: the paper applies *residual* dropout,
    and attention-weight dropout makes CPU training ~10× slower by forcing the unfused path).
    """

    def __init__(
        self, d_model: int, heads: int, mlp_dim: int, dropout: float, attn_dropout: float
    ) -> None:
        super().__init__()
        self.heads = heads
        self.attn_dropout = attn_dropout
        self.norm1 = nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.mlp = nn.Sequential(
            nn.Linear(d_model, mlp_dim),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(mlp_dim, d_model),
        )
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, d) -> (B, N, d)``."""
        b, n, d = x.shape
        qkv = self.qkv(self.norm1(x)).reshape(b, n, 3, self.heads, d // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (B, heads, N, d_head)
        att = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.attn_dropout if self.training else 0.0
        )
        x = x + self.drop(self.proj(att.transpose(1, 2).reshape(b, n, d)))
        return x + self.drop(self.mlp(self.norm2(x)))


class HeatmapNet(nn.Module):
    """One MANER heatmap network (Φ_pick, Φ_feas or Φ_qual).

    Parameters
    ----------
    net_name : {"pick", "feas", "qual"}
        Which network; fixes the number of input channels (7, 2, 9).
    config : NetConfig
        Architecture.

    Notes
    -----
    ``forward`` takes normalised float input ``(B, C, H, W)`` with ``H == W ==
    config.image_size`` (see :func:`normalize_input`) and returns ``(B, H_l, W_l)`` scores in
    (0, 1) with the default sigmoid output.
    """

    def __init__(self, net_name: str, config: NetConfig) -> None:
        super().__init__()
        self.net_name = check_net_name(net_name)
        config = config.for_net(net_name)
        self.config = config
        self.in_channels = in_channels(net_name)
        g = config.grid_size
        self.encoder = PatchEncoder(encoder_channels(net_name, config), config)
        self.pos_embed = nn.Parameter(torch.zeros(1, g * g, config.d_model))
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        self.embed_dropout = nn.Dropout(config.dropout)
        mlp_dim = max(1, round(config.d_model * config.mlp_ratio))
        self.blocks = nn.Sequential(
            *(
                EncoderBlock(
                    config.d_model, config.heads, mlp_dim, config.dropout, config.attn_dropout
                )
                for _ in range(config.depth)
            )
        )
        self.norm = nn.LayerNorm(config.d_model)
        self.head = nn.Conv2d(config.d_model, 1, kernel_size=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Score every patch: ``(B, C, H, W) -> (B, H/p, W/p)``."""
        cfg = self.config
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[2:] != (
            cfg.image_size,
            cfg.image_size,
        ):
            raise ValueError(
                f"{self.net_name} network expects input (B, {self.in_channels}, "
                f"{cfg.image_size}, {cfg.image_size}), got {tuple(x.shape)}"
            )
        b = x.shape[0]
        g = cfg.grid_size
        if cfg.class_channels:
            x = self._with_class_channels(x)
        tokens = self.encoder(x).flatten(2).transpose(1, 2)  # (B, g*g, d)
        tokens = self.embed_dropout(tokens + self.pos_embed)
        tokens = self.norm(self.blocks(tokens))
        grid = tokens.transpose(1, 2).reshape(b, cfg.d_model, g, g)
        out = self.head(grid)[:, 0]
        if cfg.output_activation == "sigmoid":
            out = torch.sigmoid(out)
        return out

    @staticmethod
    def _with_class_channels(x: torch.Tensor) -> torch.Tensor:
        """Φ_qual input ``(Z_t, Z_T, M_seg)`` + the colour masks of ``Z_T`` and ``Z_t`` for
        ``M_seg``'s class (:func:`class_filter`)."""
        weights = qual_class_weights(x)
        extra = torch.stack([class_filter(x[:, 3:6], weights), class_filter(x[:, 0:3], weights)],
                            dim=1)
        out = torch.cat([x, extra], dim=1)
        if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
            out = out.contiguous(memory_format=torch.channels_last)
        return out

    @torch.no_grad()
    def predict(
        self,
        images: np.ndarray | torch.Tensor | None,
        maps: np.ndarray | torch.Tensor | None,
        batch_size: int = 64,
    ) -> np.ndarray:
        """Inference on stored-format inputs (uint8 images, int8 maps) -> float32 heatmaps.

        Accepts batched ``(B, C, H, W)`` or single ``(C, H, W)`` inputs; evaluates in eval mode
        (no dropout) in chunks of ``batch_size`` and restores the previous train/eval mode.

        The input is handed to the network in channels-last memory layout: the same values
        (the encoder's convolutions give bit-identical outputs, tested) at about a quarter of
        the encoder's CPU time. A network already in eval mode is not switched (``train()``
        walks every sub-module: ~1 ms a call).
        """
        was_training = self.training
        if was_training:
            self.eval()
        try:
            device = next(self.parameters()).device
            x = normalize_input(images, maps, device=device)
            single = x.ndim == 3
            if single:
                x = x[None]
            outs = [self(x[i : i + batch_size].contiguous(memory_format=torch.channels_last))
                    for i in range(0, x.shape[0], batch_size)]
            y = (outs[0] if len(outs) == 1 else torch.cat(outs)).float().cpu().numpy()
            return y[0] if single else y
        finally:
            if was_training:
                self.train(True)


def build_network(net_name: str, config: NetConfig, seed: int | None = None) -> HeatmapNet:
    """Create a :class:`HeatmapNet`; ``seed`` makes the initial weights reproducible.

    The seed is applied through a forked torch RNG, so the global torch RNG is left untouched.
    """
    check_net_name(net_name)
    if seed is None:
        return HeatmapNet(net_name, config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return HeatmapNet(net_name, config)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


__all__ = [
    "NET_CHANNELS",
    "HeatmapNet",
    "EncoderBlock",
    "PatchEncoder",
    "build_network",
    "count_parameters",
    "encode_map",
    "normalize_input",
]
