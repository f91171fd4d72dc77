"""Shard format and writer of MANER's training data: compressed shards + a JSON manifest.

Layout of a dataset directory (one directory per network)::

    manifest.json          format version, net name, generator config, label code, array specs,
                           shard list
    shard-00000.npz        np.savez_compressed arrays: img (N,Ci,H,W) uint8, map (N,Cm,H,W) int8,
    shard-00001.npz        y (N,H_l,W_l) float16
    ...

A *sample* is three arrays:

* ``img`` -- uint8 ``(Ci, H, W)`` image channels (Z_t, Z_T RGB; ``Ci = 0`` for Φ_feas);
* ``map`` -- int8 ``(Cm, H, W)`` signed map channels, values in [-1, 1] quantised by
  :func:`~maner_agents.maner.networks.encode_map` (M_r; B_t and M_f; M_seg);
* ``y`` -- float16 ``(H_l, W_l)`` label heatmap in [0, 1].

The channel counts per network are :data:`~maner_agents.maner.config.NET_CHANNELS`.

The manifest holds, per shard, the file name, sample count, the seed the generator used for it,
the sha256 of the file and (format 2) a free ``meta`` object (the data generator records the
environment range, state count and compute seconds of the shard there). Format 2 adds the
top-level ``label_code``: which label code produced ``y`` (a writer refuses to resume a
directory written by other label code, so one dataset never mixes two teachers). Format 1
datasets (no ``label_code``) still load; they cannot be resumed. Shards are written to a
temporary file and renamed into place, and the manifest is rewritten the same way after each
shard, so a killed writer leaves at worst an unlisted shard (overwritten on resume), never a
listed half-shard. Arrays are loaded with ``allow_pickle=False``.

The readers are in :mod:`.dataset`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .config import NET_CHANNELS, check_net_name

__all__ = [
    "ARRAY_DTYPES",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "SUPPORTED_VERSIONS",
    "ShardWriter",
    "manifest_hash",
    "read_manifest",
    "sha256_file",
]

FORMAT_VERSION = 2
SUPPORTED_VERSIONS = (1, 2)
MANIFEST_NAME = "manifest.json"
ARRAY_DTYPES: dict[str, str] = {"img": "uint8", "map": "int8", "y": "float16"}


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _atomic_write_bytes(path: Path, write: Any) -> None:
    """Write via ``write(fileobj)`` into a temp file beside ``path`` then rename over it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _sample_shapes(net_name: str, image_size: int, grid_size: int) -> dict[str, list[int]]:
    n_img, n_map = NET_CHANNELS[net_name]
    return {
        "img": [n_img, image_size, image_size],
        "map": [n_map, image_size, image_size],
        "y": [grid_size, grid_size],
    }


def read_manifest(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate ``directory/manifest.json``.

    Raises
    ------
    ValueError
        If the manifest is missing, not valid JSON, of an unsupported format version, or lacks
        required fields (the message names the file).
    """
    path = Path(directory) / MANIFEST_NAME
    if not path.is_file():
        raise ValueError(f"dataset manifest not found: {path}")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"dataset manifest {path} is not valid JSON: {exc}") from None
    if not isinstance(manifest, dict):
        raise ValueError(f"dataset manifest {path} must hold a JSON object")
    version = manifest.get("format_version")
    if version not in SUPPORTED_VERSIONS:
        raise ValueError(
            f"dataset manifest {path} has format_version {version!r}; "
            f"supported: {list(SUPPORTED_VERSIONS)}"
        )
    required = ["net", "arrays", "shards", "generator_config"]
    if version >= 2:
        required.append("label_code")
    for key in required:
        if key not in manifest:
            raise ValueError(f"dataset manifest {path} lacks the field {key!r}")
    try:
        check_net_name(manifest["net"])
        for name, dtype in ARRAY_DTYPES.items():
            spec = manifest["arrays"][name]
            if spec["dtype"] != dtype or not all(
                isinstance(s, int) and s >= 0 for s in spec["shape"]
            ):
                raise ValueError(f"array {name!r} spec {spec!r} (dtype must be {dtype})")
        for shard in manifest["shards"]:
            if not (
                isinstance(shard["file"], str)
                and "/" not in shard["file"]
                and isinstance(shard["n_samples"], int)
                and shard["n_samples"] >= 1
                and isinstance(shard["sha256"], str)
                and isinstance(shard.get("meta", {}), dict)
            ):
                raise ValueError(f"shard entry {shard!r}")
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"dataset manifest {path} is malformed: {exc}") from None
    return manifest


def manifest_hash(directory: str | os.PathLike[str]) -> str:
    """sha256 of the manifest file (identifies the exact data a checkpoint was trained on)."""
    path = Path(directory) / MANIFEST_NAME
    if not path.is_file():
        raise ValueError(f"dataset manifest not found: {path}")
    return sha256_file(path)


class ShardWriter:
    """Append samples to a shard directory; resumable.

    Parameters
    ----------
    directory : path
        Dataset directory (created if missing).
    net_name : {"pick", "feas", "qual"}
        Network the samples are for (fixes the channel counts).
    image_size : int
        Input side ``H = W`` in pixels.
    grid_size : int
        Label side ``H_l = W_l``.
    shard_size : int
        Samples per shard (``K``); a shard is flushed as soon as it holds ``K`` samples.
    generator_config : dict
        Opaque, JSON-serialisable description of the generator, stored in the manifest.
    base_seed : int
        Seed from which per-shard seeds are derived (:meth:`shard_seed`).
    label_code : JSON-serialisable, optional
        Identity of the label code that produces ``y`` (stored as the manifest's
        ``label_code``; the data generator stores the label module's version and source hash).

    Notes
    -----
    Re-opening an existing directory continues after its last complete shard, provided the net,
    shapes, shard size, base seed, generator config and label code match (else ``ValueError``);
    a format-1 directory is never resumed. Leftover
    temporary files and shard files not listed in the manifest are ignored and overwritten.
    Call :meth:`close` (or use a ``with`` block) to flush a final partial shard.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        net_name: str,
        image_size: int,
        grid_size: int,
        shard_size: int = 256,
        generator_config: dict[str, Any] | None = None,
        base_seed: int = 0,
        label_code: Any = None,
    ) -> None:
        check_net_name(net_name)
        for name, value in (
            ("image_size", image_size),
            ("grid_size", grid_size),
            ("shard_size", shard_size),
        ):
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if not (isinstance(base_seed, int) and base_seed >= 0):
            raise ValueError(f"base_seed must be an int >= 0, got {base_seed!r}")
        generator_config = dict(generator_config or {})
        try:
            gen_json = json.loads(json.dumps(generator_config, sort_keys=True))
            label_json = json.loads(json.dumps(label_code, sort_keys=True))
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"generator_config and label_code must be JSON-serialisable: {exc}"
            ) from None
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.net_name = net_name
        self.shard_size = shard_size
        self.base_seed = base_seed
        self._shapes = _sample_shapes(net_name, image_size, grid_size)
        self._buffer: dict[str, list[np.ndarray]] = {k: [] for k in ARRAY_DTYPES}
        self._meta: dict[str, Any] = {}
        for tmp in self.directory.glob(".*.tmp"):
            tmp.unlink()
        if (self.directory / MANIFEST_NAME).exists():
            manifest = read_manifest(self.directory)
            if manifest["format_version"] < 2:
                raise ValueError(
                    f"cannot resume {self.directory}: it was written in dataset format "
                    f"{manifest['format_version']} (no label_code); it still loads for training, "
                    "but new shards must go into a new directory"
                )
            expected = {
                "net": net_name,
                "arrays": {k: {"dtype": ARRAY_DTYPES[k], "shape": v} for k, v in
                           self._shapes.items()},
                "generator_config": gen_json,
                "label_code": label_json,
                "shard_size": shard_size,
                "base_seed": base_seed,
            }
            for key, value in expected.items():
                if manifest.get(key) != value:
                    raise ValueError(
                        f"cannot resume {self.directory}: manifest {key} is "
                        f"{manifest.get(key)!r}, writer has {value!r}"
                    )
            self._manifest = manifest
        else:
            self._manifest = {
                "format_version": FORMAT_VERSION,
                "net": net_name,
                "arrays": {
                    k: {"dtype": ARRAY_DTYPES[k], "shape": v} for k, v in self._shapes.items()
                },
                "generator_config": gen_json,
                "label_code": label_json,
                "shard_size": shard_size,
                "base_seed": base_seed,
                "shards": [],
            }
            self._write_manifest()

    # -- seeds / progress ---------------------------------------------------------------------
    def shard_seed(self, index: int) -> int:
        """Deterministic seed of shard ``index`` (from ``base_seed`` via ``SeedSequence``)."""
        return int(np.random.SeedSequence([self.base_seed, index]).generate_state(1)[0])

    @property
    def num_shards(self) -> int:
        """Complete shards on disk (listed in the manifest)."""
        return len(self._manifest["shards"])

    @property
    def num_samples(self) -> int:
        """Samples in complete shards plus samples buffered for the current shard."""
        done = sum(s["n_samples"] for s in self._manifest["shards"])
        return done + len(self._buffer["y"])

    @property
    def current_seed(self) -> int:
        """Seed of the shard being filled (the generator should draw its samples from it)."""
        return self.shard_seed(self.num_shards)

    # -- writing ------------------------------------------------------------------------------
    def add(self, img: np.ndarray | None, map_: np.ndarray, y: np.ndarray) -> None:
        """Append one sample (``img`` may be ``None`` for Φ_feas); flushes when a shard fills.

        Raises
        ------
        ValueError
            If an array has the wrong shape or dtype, or ``y`` is outside [0, 1].
        """
        if img is None:
            img = np.zeros(self._shapes["img"], dtype=np.uint8)
        arrays = {"img": np.asarray(img), "map": np.asarray(map_), "y": np.asarray(y)}
        if arrays["y"].dtype != np.float16:
            if not np.issubdtype(arrays["y"].dtype, np.floating):
                raise ValueError(f"y must be a float array, got dtype {arrays['y'].dtype}")
            arrays["y"] = arrays["y"].astype(np.float16)
        for name, arr in arrays.items():
            if list(arr.shape) != self._shapes[name] or arr.dtype != np.dtype(ARRAY_DTYPES[name]):
                raise ValueError(
                    f"{name} must be {ARRAY_DTYPES[name]} of shape {tuple(self._shapes[name])}, "
                    f"got {arr.dtype} of shape {arr.shape}"
                )
        y_ = arrays["y"]
        if not np.all(np.isfinite(y_)) or y_.min() < 0 or y_.max() > 1:
            raise ValueError("y (label heatmap) must be finite and in [0, 1]")
        for name, arr in arrays.items():
            self._buffer[name].append(arr)
        if len(self._buffer["y"]) >= self.shard_size:
            self.flush()

    def set_meta(self, meta: dict[str, Any]) -> None:
        """Metadata (JSON-serialisable) of the shard being filled, stored as its ``meta``
        when it is flushed (also by :meth:`add`'s automatic flush)."""
        self._meta = json.loads(json.dumps(dict(meta), sort_keys=True))

    def flush(self, meta: dict[str, Any] | None = None) -> Path | None:
        """Write buffered samples as the next shard (no-op when empty); returns its path.

        ``meta`` (JSON-serialisable) is stored as the shard entry's ``meta`` (default: what
        :meth:`set_meta` gave, else ``{}``).
        """
        n = len(self._buffer["y"])
        if n == 0:
            return None
        meta_json = (json.loads(json.dumps(meta, sort_keys=True)) if meta is not None
                     else self._meta)
        index = self.num_shards
        path = self.directory / f"shard-{index:05d}.npz"
        stacked = {name: np.stack(self._buffer[name]) for name in ARRAY_DTYPES}
        _atomic_write_bytes(path, lambda f: np.savez_compressed(f, **stacked))
        self._manifest["shards"].append(
            {
                "file": path.name,
                "n_samples": n,
                "seed": self.shard_seed(index),
                "sha256": sha256_file(path),
                "meta": meta_json,
            }
        )
        self._write_manifest()
        self._buffer = {k: [] for k in ARRAY_DTYPES}
        self._meta = {}
        return path

    def _write_manifest(self) -> None:
        text = json.dumps(self._manifest, indent=1, sort_keys=True).encode()
        _atomic_write_bytes(self.directory / MANIFEST_NAME, lambda f: f.write(text))

    def close(self) -> None:
        """Flush a final partial shard."""
        self.flush()

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        # On an exception the partial shard is dropped: its samples may be inconsistent.
        if exc_type is None:
            self.close()
