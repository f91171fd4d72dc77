"""MANER's neural part: heatmap networks, dataset shards, training and checkpoints.

Importable on its own (it depends only on numpy, torch and safetensors)::

    from maner_agents.maner import preset, build_network, ShardWriter, train, load_checkpoint

See :mod:`.config` (NetConfig, TrainConfig, presets, Noam schedule), :mod:`.networks`
(HeatmapNet, input normalisation), :mod:`.dataset` (ShardWriter, ShardDataset, augmentation),
:mod:`.checkpoint` (safetensors checkpoints) and :mod:`.training` (train).
"""

from .checkpoint import (
    CheckpointError,
    CheckpointInfo,
    CheckpointNotFoundError,
    load_checkpoint,
    load_weights,
    read_checkpoint_info,
    save_checkpoint,
)
from .config import (
    NET_CHANNELS,
    NET_NAMES,
    PRESET_NAMES,
    ManerConfig,
    NetConfig,
    TrainConfig,
    in_channels,
    noam_lr,
    preset,
)
from .dataset import (
    AUGMENTATIONS,
    FORMAT_VERSION,
    ShardDataset,
    ShardGroupedSampler,
    ShardWriter,
    augment_sample,
    manifest_hash,
    read_manifest,
)
from .networks import HeatmapNet, build_network, count_parameters, encode_map, normalize_input
from .training import evaluate, read_log, train, train_step

__all__ = [
    "AUGMENTATIONS",
    "FORMAT_VERSION",
    "NET_CHANNELS",
    "NET_NAMES",
    "PRESET_NAMES",
    "CheckpointError",
    "CheckpointInfo",
    "CheckpointNotFoundError",
    "HeatmapNet",
    "ManerConfig",
    "NetConfig",
    "ShardDataset",
    "ShardGroupedSampler",
    "ShardWriter",
    "TrainConfig",
    "augment_sample",
    "build_network",
    "count_parameters",
    "encode_map",
    "evaluate",
    "in_channels",
    "load_checkpoint",
    "load_weights",
    "manifest_hash",
    "noam_lr",
    "normalize_input",
    "preset",
    "read_checkpoint_info",
    "read_log",
    "read_manifest",
    "save_checkpoint",
    "train",
    "train_step",
]
