"""Checkpoints of MANER's heatmap networks: safetensors weights with JSON metadata.

A checkpoint is one ``.safetensors`` file. Its header metadata (string -> string, readable
without loading any tensor) holds, under the key ``"maner"``, a JSON object with:

``format_version``, ``net`` (pick / feas / qual), ``net_config`` (:meth:`NetConfig.to_dict`),
``data_manifest_sha256`` (the dataset it was trained on, or null), ``step``, ``epoch``,
``val_loss`` and ``package_version``.

Loading validates the file exists, parses, carries MANER metadata of a supported version, and
that its net name and config match the network it is loaded into; every failure raises
:class:`CheckpointError` (a ``ValueError``) naming the file. An exported checkpoint (e.g. the
shipped weights) has a JSON sidecar ``{stem}.json`` whose ``"sha256"`` is the digest of the
whole ``.safetensors`` file: loading recomputes it and refuses a file that does not match
(corrupted tensor data would otherwise load silently). The optimiser/scheduler state used
to resume training is stored separately by :mod:`maner_agents.maner.training` with
``torch.save`` and read back with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from .config import NET_NAMES, NetConfig, check_net_name, config_json
from .networks import FIRST_CONV_WEIGHT, HeatmapNet, encoder_channels

CHECKPOINT_FORMAT_VERSION = 1
METADATA_KEY = "maner"


def _package_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("maner-gym")
    except PackageNotFoundError:
        return "0+unknown"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or does not match the network it is loaded into."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """The checkpoint file does not exist."""


@dataclass(frozen=True)
class CheckpointInfo:
    """Metadata stored with a checkpoint."""

    path: Path
    net_name: str
    net_config: NetConfig
    data_manifest_sha256: str | None
    step: int
    epoch: int
    val_loss: float | None
    package_version: str
    format_version: int


def save_checkpoint(
    path: str | os.PathLike[str],
    model: HeatmapNet,
    *,
    data_manifest_sha256: str | None = None,
    step: int = 0,
    epoch: int = 0,
    val_loss: float | None = None,
) -> Path:
    """Write ``model``'s weights and metadata to ``path`` (atomically: temp file + rename).

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "net": model.net_name,
        "net_config": model.config.to_dict(),
        "data_manifest_sha256": data_manifest_sha256,
        "step": int(step),
        "epoch": int(epoch),
        "val_loss": None if val_loss is None else float(val_loss),
        "package_version": _package_version(),
    }
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    tmp = path.with_name(f".{path.name}.tmp")
    save_file(tensors, str(tmp), metadata={METADATA_KEY: json.dumps(meta, sort_keys=True)})
    os.replace(tmp, path)
    return path


def read_checkpoint_info(path: str | os.PathLike[str]) -> CheckpointInfo:
    """Read and validate a checkpoint's metadata without loading its tensors.

    Raises
    ------
    CheckpointNotFoundError
        If the file does not exist.
    CheckpointError
        If the file is not a safetensors file, lacks MANER metadata, or the metadata is invalid.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(f"checkpoint not found: {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(
            f"checkpoint {path} is corrupt or not a safetensors file: {exc}"
        ) from None
    if METADATA_KEY not in metadata:
        raise CheckpointError(f"checkpoint {path} has no {METADATA_KEY!r} metadata")
    try:
        meta = json.loads(metadata[METADATA_KEY])
        version = meta["format_version"]
        if version != CHECKPOINT_FORMAT_VERSION:
            raise ValueError(
                f"format_version {version!r} (supported: {CHECKPOINT_FORMAT_VERSION})"
            )
        return CheckpointInfo(
            path=path,
            net_name=check_net_name(meta["net"]),
            net_config=NetConfig.from_dict(meta["net_config"]),
            data_manifest_sha256=meta.get("data_manifest_sha256"),
            step=int(meta["step"]),
            epoch=int(meta["epoch"]),
            val_loss=None if meta.get("val_loss") is None else float(meta["val_loss"]),
            package_version=str(meta.get("package_version", "")),
            format_version=int(version),
        )
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} has invalid metadata: {exc}") from None


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex sha256 digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """The JSON sidecar of a checkpoint: ``{stem}.json`` next to ``{stem}.safetensors``."""
    return Path(path).with_suffix(".json")


def verify_checksum(path: str | os.PathLike[str]) -> str | None:
    """Check a checkpoint against the ``"sha256"`` of its JSON sidecar, if it has one.

    Returns
    -------
    str or None
        The verified digest, or ``None`` when there is no sidecar or it records no digest
        (training checkpoints, exports of older versions).

    Raises
    ------
    CheckpointError
        The sidecar is not a JSON object or its ``sha256`` is not a hex digest (naming the
        sidecar), or the file's digest differs (naming the checkpoint and the sidecar).
    """
    path = Path(path)
    side = sidecar_path(path)
    if not side.is_file():
        return None
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint sidecar {side} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"checkpoint sidecar {side} must hold a JSON object")
    want = meta.get("sha256")
    if want is None:
        return None
    if not isinstance(want, str) or len(want) != 64 or any(
        ch not in "0123456789abcdef" for ch in want
    ):
        raise CheckpointError(f"checkpoint sidecar {side} has an invalid sha256 {want!r}")
    got = file_sha256(path)
    if got != want:
        raise CheckpointError(
            f"checkpoint {path} is corrupt: its sha256 {got} differs from the {want} recorded "
            f"in {side} (re-download or re-export the weights)"
        )
    return got


def _read_tensors(path: Path) -> dict[str, torch.Tensor]:
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt: {exc}") from None


def load_weights(model: HeatmapNet, path: str | os.PathLike[str],
                 widen: bool = False) -> CheckpointInfo:
    """Load a checkpoint into an existing network after checking that it matches.

    Parameters
    ----------
    model : HeatmapNet
    path : path
    widen : bool
        Also accept a checkpoint without the network's extra input channels (a Φ_qual saved
        with ``class_channels=False`` into one with ``class_channels=True``): the first
        convolution's weights for the extra channels are set to zero, so the network starts
        as exactly the checkpoint's function (a warm start, see ``maner train --init-from``).

    Raises
    ------
    CheckpointError
        Missing or corrupt file (including a sha256 mismatch with its sidecar, see
        :func:`verify_checksum`), or a checkpoint of another network or another config.
    """
    info = read_checkpoint_info(path)
    if info.net_name != model.net_name:
        raise CheckpointError(
            f"checkpoint {info.path} is for network {info.net_name!r}, "
            f"not {model.net_name!r}"
        )
    extra = (encoder_channels(model.net_name, model.config)
             - encoder_channels(info.net_name, info.net_config))
    exact = config_json(info.net_config) == config_json(model.config)
    if not exact and not (widen and extra > 0
                          and model.config.same_architecture(info.net_config)):
        raise CheckpointError(
            f"checkpoint {info.path} was saved with a different NetConfig:\n"
            f"  checkpoint: {info.net_config}\n  network:    {model.config}"
        )
    verify_checksum(info.path)
    tensors = _read_tensors(info.path)
    if not exact:
        key = FIRST_CONV_WEIGHT
        w = tensors[key]
        tensors[key] = torch.cat([w, w.new_zeros((w.shape[0], extra, *w.shape[2:]))], dim=1)
    device = next(model.parameters()).device
    try:
        model.load_state_dict({k: v.to(device) for k, v in tensors.items()}, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {info.path} does not fit the network: {exc}") from None
    return info


def load_checkpoint(
    path: str | os.PathLike[str],
    net_name: str | None = None,
    net_config: NetConfig | None = None,
    device: str | torch.device = "cpu",
) -> tuple[HeatmapNet, CheckpointInfo]:
    """Build a network from a checkpoint (in eval mode).

    Parameters
    ----------
    path : path
        ``.safetensors`` checkpoint.
    net_name, net_config : optional
        When given, the checkpoint must be of this network / architecture (else
        ``CheckpointError``); input options (``NetConfig.class_channels``) may differ, the
        network is built with the checkpoint's own config.
    device : str or torch.device
        Where to put the network.
    """
    info = read_checkpoint_info(path)
    if net_name is not None and info.net_name != check_net_name(net_name):
        raise CheckpointError(
            f"checkpoint {info.path} is for network {info.net_name!r}, not {net_name!r}"
        )
    if net_config is not None and not net_config.same_architecture(info.net_config):
        raise CheckpointError(
            f"checkpoint {info.path} was saved with a different NetConfig:\n"
            f"  checkpoint: {info.net_config}\n  requested:  {net_config}"
        )
    model = HeatmapNet(info.net_name, info.net_config).to(device)
    load_weights(model, info.path)
    model.eval()
    return model, info


def checkpoint_names(net_name: str) -> tuple[str, str]:
    """File names a weights folder may hold for ``net_name``, in the order they are looked
    for: ``{net}.safetensors`` (exported, e.g. the shipped weights), then
    ``{net}_best.safetensors`` (the training run's best epoch)."""
    return f"{net_name}.safetensors", f"{net_name}_best.safetensors"


def find_checkpoint(folder: str | os.PathLike[str], net_name: str) -> Path | None:
    """The first existing :func:`checkpoint_names` file of ``net_name`` in ``folder``, or
    ``None``."""
    for name in checkpoint_names(net_name):
        if (Path(folder) / name).is_file():
            return Path(folder) / name
    return None


#: Where :func:`find_weights` (and :meth:`ManerPolicy.from_pretrained`) look by default: the
#: shipped weights of the ``cpu`` preset.
DEFAULT_WEIGHTS_DIR: Path = Path(__file__).resolve().parent.parent / "weights"


def find_weights(path: str | os.PathLike[str] | None = None) -> dict[str, Path]:
    """The checkpoint file of each network in a weights folder.

    For each of ``pick``, ``feas``, ``qual`` the first existing :func:`checkpoint_names` file
    (``{net}.safetensors``, then ``{net}_best.safetensors``) is used.

    Parameters
    ----------
    path : str or Path, optional
        Folder (default :data:`DEFAULT_WEIGHTS_DIR`).

    Raises
    ------
    CheckpointNotFoundError
        If the folder or a network's checkpoint does not exist.
    """
    folder = Path(path) if path is not None else DEFAULT_WEIGHTS_DIR
    if not folder.is_dir():
        raise CheckpointNotFoundError(
            f"MANER weights folder not found: {folder} (expected pick/feas/qual .safetensors "
            f"checkpoints; train them with 'maner train' or pass path=...)"
        )
    out = {}
    for net in NET_NAMES:
        found = find_checkpoint(folder, net)
        if found is None:
            first, second = checkpoint_names(net)
            raise CheckpointNotFoundError(
                f"MANER checkpoint for network {net!r} not found in {folder} "
                f"(looked for {first} and {second})"
            )
        out[net] = found
    return out


def info_to_dict(info: CheckpointInfo) -> dict[str, Any]:
    """JSON-serialisable view of a :class:`CheckpointInfo`."""
    return {
        "path": str(info.path),
        "net": info.net_name,
        "net_config": info.net_config.to_dict(),
        "data_manifest_sha256": info.data_manifest_sha256,
        "step": info.step,
        "epoch": info.epoch,
        "val_loss": info.val_loss,
        "package_version": info.package_version,
        "format_version": info.format_version,
    }


__all__ = [
    "CHECKPOINT_FORMAT_VERSION",
    "CheckpointError",
    "CheckpointInfo",
    "CheckpointNotFoundError",
    "DEFAULT_WEIGHTS_DIR",
    "checkpoint_names",
    "file_sha256",
    "find_checkpoint",
    "find_weights",
    "info_to_dict",
    "load_checkpoint",
    "load_weights",
    "read_checkpoint_info",
    "save_checkpoint",
    "sidecar_path",
    "verify_checksum",
]
