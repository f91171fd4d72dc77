"""MANER (the paper's method): heatmap networks, labels, data, training and Algorithm 1.

Importing the package loads the neural part only (numpy, torch, safetensors)::

    from maner_agents.maner import preset, build_network, ShardWriter, train, load_checkpoint

The policy (Algorithm 1) is imported from its module, ``from maner_agents.maner.policy import
ManerPolicy`` (the registry names ``maner``, ``maner-k1``, ... load it lazily).

Networks and training
    :mod:`.config` (NetConfig, TrainConfig, presets, Noam schedule), :mod:`.networks`
    (HeatmapNet = Φ_pick / Φ_feas / Φ_qual, input normalisation), :mod:`.encoding` (network
    inputs from perception), :mod:`.labels` (the IV-B label functions), :mod:`.datagen` and
    :mod:`.dataset` (shards, augmentation), :mod:`.training` (train), :mod:`.checkpoint`
    (safetensors checkpoints, :func:`~.checkpoint.find_weights`, the shipped weights folder).
Algorithm 1 (one module per step)
    :mod:`.policy` (ManerPolicy: perception, the decision loop, variants), :mod:`.object_selection`
    (lines 7-11), :mod:`.region_proposal` (lines 12-24), :mod:`.sigma_choice` (line 25),
    :mod:`.heatmaps` (network / label heatmap sources), :mod:`.decision` (decision records),
    :mod:`.policy_config` (ManerPolicyConfig), :mod:`.workspace` (planning geometry of the
    perceived scene on :mod:`maner_env.rules`).
Tools
    :mod:`.commands` / :mod:`.render_cmd` (the ``maner`` sub-commands), :mod:`.visualize`.

``docs/paper_map.md`` maps each paper concept to its file and function.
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
