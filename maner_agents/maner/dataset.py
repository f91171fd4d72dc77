"""On-disk training data for MANER's heatmap networks: compressed shards + a JSON manifest.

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

Two readers:

* :class:`ShardDataset` -- map-style, random access (evaluation, small sets), with an LRU of
  decoded shards;
* :class:`ShardStream` -- an ``IterableDataset`` of ready-made batches for training on sets
  larger than memory: per epoch it shuffles the shard order by an explicit seed, walks it in
  windows of ``window`` shards and shuffles the samples within each window, holding at most
  ``2 * window`` decoded shards per worker. The batch sequence is a function of
  ``(seed, epoch)`` only -- the same with 0, 1 or 4 DataLoader workers.

A generator streams samples like this::

    with ShardWriter(out, "pick", image_size=96, grid_size=24, shard_size=256,
                     generator_config=cfg, base_seed=0) as writer:
        while writer.num_shards < n_shards:          # resumes after the last complete shard
            rng = np.random.default_rng(writer.current_seed)
            for _ in range(writer.shard_size):       # add() flushes when the shard fills
                writer.add(*make_sample(rng))
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import zipfile
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, Sampler, get_worker_info

from .config import NET_CHANNELS, check_net_name

FORMAT_VERSION = 2
SUPPORTED_VERSIONS = (1, 2)
MANIFEST_NAME = "manifest.json"
ARRAY_DTYPES: dict[str, str] = {"img": "uint8", "map": "int8", "y": "float16"}

#: Augmentations of paper IV-B: identity, horizontal flip, vertical flip, rotate 90° clockwise,
#: rotate 90° anticlockwise. Applied to the last two axes of every array of a sample.
AUGMENTATIONS: tuple[str, ...] = ("identity", "hflip", "vflip", "rot90cw", "rot90ccw")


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


def _load_shard(path: Path, entry: dict[str, Any], arrays: dict[str, Any]) -> dict[str, np.ndarray]:
    """Load one shard and check it against its manifest entry; ``ValueError`` names the file."""
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {name: data[name] for name in ARRAY_DTYPES}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"dataset shard {path} is unreadable or corrupt: {exc}") from None
    n = entry["n_samples"]
    for name, arr in out.items():
        spec = arrays[name]
        if arr.dtype != np.dtype(spec["dtype"]) or list(arr.shape) != [n, *spec["shape"]]:
            raise ValueError(
                f"dataset shard {path}: array {name!r} is {arr.dtype} {arr.shape}, manifest "
                f"declares {spec['dtype']} {(n, *spec['shape'])}"
            )
    return out


def _check_split_args(split: str, val_fraction: float, split_by: str) -> None:
    if split not in ("train", "val", "all"):
        raise ValueError(f"split must be 'train', 'val' or 'all', got {split!r}")
    if not (0.0 < val_fraction < 1.0):
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction!r}")
    if split_by not in ("sample", "shard"):
        raise ValueError(f"split_by must be 'sample' or 'shard', got {split_by!r}")


def _check_shard_files(directory: Path, shards: list[dict[str, Any]], verify: bool) -> None:
    """Every listed shard exists (and matches its sha256 when ``verify``); errors name the file."""
    if not shards:
        raise ValueError(f"dataset {directory} has no shards")
    for entry in shards:
        path = directory / entry["file"]
        if not path.is_file():
            raise ValueError(f"dataset shard {path} listed in the manifest is missing")
        if verify and sha256_file(path) != entry["sha256"]:
            raise ValueError(
                f"dataset shard {path} fails its checksum (truncated or corrupted file)"
            )


def split_items(
    counts: list[int] | np.ndarray,
    split: str = "all",
    val_fraction: float = 0.2,
    split_by: str = "sample",
    split_seed: int = 0,
    directory: str | os.PathLike[str] = "<dataset>",
) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic train / val split of a shard directory.

    Parameters
    ----------
    counts : sequence of int
        Samples per shard, in manifest order.
    split, val_fraction, split_by, split_seed
        As in :class:`ShardDataset`.
    directory : path
        Only for error messages.

    Returns
    -------
    shard_of, local : (n,) int arrays
        Shard number and index within the shard of every item of the split, in manifest order
        (item ``i`` of the split is ``(shard_of[i], local[i])``).
    """
    _check_split_args(split, val_fraction, split_by)
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    shard_of = np.repeat(np.arange(len(counts)), counts)
    local = np.arange(counts.sum()) - starts[shard_of]
    rng = np.random.default_rng(split_seed)
    if split_by == "sample":
        n = int(counts.sum())
        n_val = max(1, int(round(val_fraction * n))) if n > 1 else 0
        perm = rng.permutation(n)
        val_mask = np.zeros(n, dtype=bool)
        val_mask[perm[:n_val]] = True
    else:
        n_sh = len(counts)
        if n_sh < 2 and split != "all":
            raise ValueError(
                f"split_by='shard' needs >= 2 shards, {directory} has {n_sh}; "
                "use split_by='sample'"
            )
        n_val_sh = max(1, int(round(val_fraction * n_sh)))
        val_shards = rng.permutation(n_sh)[:n_val_sh]
        val_mask = np.isin(shard_of, val_shards)
    if split == "train":
        keep = ~val_mask
    elif split == "val":
        keep = val_mask
    else:
        keep = np.ones_like(val_mask)
    if not keep.any():
        raise ValueError(f"split {split!r} of {directory} is empty")
    return shard_of[keep], local[keep]


def augment_sample(
    arrays: dict[str, np.ndarray], op: str
) -> dict[str, np.ndarray]:
    """Apply one of :data:`AUGMENTATIONS` to the last two axes of every array.

    ``hflip`` mirrors columns (x), ``vflip`` mirrors rows (y), ``rot90cw`` / ``rot90ccw`` rotate
    the image by 90° clockwise / anticlockwise as displayed (row 0 at the top). Because the label
    grid is the image's patch grid, pixel arrays and label heatmaps stay aligned.
    """
    if op == "identity":
        return arrays
    out: dict[str, np.ndarray]
    if op == "hflip":
        out = {k: v[..., ::-1] for k, v in arrays.items()}
    elif op == "vflip":
        out = {k: v[..., ::-1, :] for k, v in arrays.items()}
    elif op == "rot90cw":
        out = {k: np.rot90(v, k=-1, axes=(-2, -1)) for k, v in arrays.items()}
    elif op == "rot90ccw":
        out = {k: np.rot90(v, k=1, axes=(-2, -1)) for k, v in arrays.items()}
    else:
        raise ValueError(f"augmentation op must be one of {list(AUGMENTATIONS)}, got {op!r}")
    # .copy() (not ascontiguousarray, which keeps negative strides on empty arrays)
    return {k: v.copy() for k, v in out.items()}


class ShardDataset(Dataset):
    """Torch dataset over a shard directory, with validation, split and augmentation.

    Parameters
    ----------
    directory : path
        Directory written by :class:`ShardWriter`.
    split : {"train", "val", "all"}
        Which part of the deterministic split to expose.
    val_fraction : float
        Fraction of samples (``split_by="sample"``) or shards (``"shard"``) held out, in (0, 1).
    split_by : {"sample", "shard"}
        Split unit. By shard keeps each split's reads local (good for large, lazy datasets).
    split_seed : int
        Seed of the split permutation.
    augment : bool
        Apply a random op of :data:`AUGMENTATIONS` per item, drawn from
        ``default_rng([aug_seed, epoch, index])`` (call :meth:`set_epoch` each epoch): the same
        item gets the same op in the same epoch regardless of worker or order.
    aug_seed : int
        Seed of the augmentation draws.
    verify : bool
        Check every shard's sha256 against the manifest on construction (recommended; hashing
        runs at disk speed). Shapes and dtypes are checked when a shard is loaded.
    max_cached_shards : int
        Size of the LRU cache of decoded shards. ``0`` loads (and keeps) every shard.

    Raises
    ------
    ValueError
        Missing / unparseable / unsupported manifest, a missing shard, a checksum mismatch
        (e.g. a truncated file) or arrays not matching the manifest -- naming the file.

    Notes
    -----
    Items are dicts of tensors: ``img`` uint8, ``map`` int8, ``y`` float32. Feed ``img`` and
    ``map`` to :func:`~maner_agents.maner.networks.normalize_input`.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        split: str = "all",
        val_fraction: float = 0.2,
        split_by: str = "sample",
        split_seed: int = 0,
        augment: bool = False,
        aug_seed: int = 0,
        verify: bool = True,
        max_cached_shards: int = 0,
    ) -> None:
        _check_split_args(split, val_fraction, split_by)
        if not (isinstance(max_cached_shards, int) and max_cached_shards >= 0):
            raise ValueError(f"max_cached_shards must be an int >= 0, got {max_cached_shards!r}")
        self.directory = Path(directory)
        self.manifest = read_manifest(self.directory)
        self.net_name: str = self.manifest["net"]
        self.shards: list[dict[str, Any]] = list(self.manifest["shards"])
        _check_shard_files(self.directory, self.shards, verify)
        self.augment = augment
        self.aug_seed = aug_seed
        self.max_cached_shards = max_cached_shards
        self.epoch = 0
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()

        self._shard_of, self._local = split_items(
            [entry["n_samples"] for entry in self.shards], split, val_fraction, split_by,
            split_seed, self.directory,
        )

    def __len__(self) -> int:
        return len(self._shard_of)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose augmentation draws are used."""
        self.epoch = int(epoch)

    def shard_indices(self) -> np.ndarray:
        """Shard number of every item (for shard-grouped sampling)."""
        return self._shard_of.copy()

    def _get_shard(self, i: int) -> dict[str, np.ndarray]:
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        entry = self.shards[i]
        data = _load_shard(self.directory / entry["file"], entry, self.manifest["arrays"])
        self._cache[i] = data
        if self.max_cached_shards and len(self._cache) > self.max_cached_shards:
            self._cache.popitem(last=False)
        return data

    def get_arrays(self, index: int) -> dict[str, np.ndarray]:
        """Item ``index`` as numpy arrays (augmented when enabled)."""
        if not (0 <= index < len(self)):
            raise IndexError(f"index {index} out of range [0, {len(self)})")
        shard = self._get_shard(int(self._shard_of[index]))
        j = int(self._local[index])
        arrays = {name: shard[name][j] for name in ARRAY_DTYPES}
        if self.augment:
            rng = np.random.default_rng([self.aug_seed, self.epoch, index])
            arrays = augment_sample(arrays, AUGMENTATIONS[rng.integers(len(AUGMENTATIONS))])
        return arrays

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        arrays = self.get_arrays(index)
        return {
            "img": torch.from_numpy(np.ascontiguousarray(arrays["img"])),
            "map": torch.from_numpy(np.ascontiguousarray(arrays["map"])),
            "y": torch.from_numpy(arrays["y"].astype(np.float32)),
        }


class ShardGroupedSampler(Sampler[int]):
    """Shuffle shard order, then items within each shard: few shard loads per epoch with an LRU.

    Deterministic given ``seed`` and the epoch set by :meth:`set_epoch`.
    """

    def __init__(self, shard_of: np.ndarray, seed: int = 0) -> None:
        self.shard_of = np.asarray(shard_of)
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch's permutation."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.shard_of)

    def __iter__(self) -> Iterator[int]:
        rng = np.random.default_rng([self.seed, self.epoch])
        order: list[int] = []
        for s in rng.permutation(np.unique(self.shard_of)):
            idx = np.flatnonzero(self.shard_of == s)
            order.extend(rng.permutation(idx).tolist())
        return iter(order)


def _to_tensors(arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {
        "img": torch.from_numpy(np.ascontiguousarray(arrays["img"])),
        "map": torch.from_numpy(np.ascontiguousarray(arrays["map"])),
        "y": torch.from_numpy(arrays["y"].astype(np.float32)),
    }


class ShardStream(IterableDataset):
    """Streaming, shuffled batches over a shard directory (never the whole set in memory).

    Parameters
    ----------
    directory : path
        Directory written by :class:`ShardWriter` (format 1 or 2).
    batch_size : int
        Samples per yielded batch.
    split, val_fraction, split_by, split_seed
        The same deterministic split as :class:`ShardDataset` (:func:`split_items`).
    shuffle : bool
        Shuffle per epoch: the order of the shards, then the samples within windows of
        ``window`` consecutive shards (so a batch mixes up to ``window`` shards -- i.e. that many
        groups of environments). ``False`` keeps manifest order (validation).
    seed : int
        Seed of the shuffle: epoch ``e`` uses ``default_rng([seed, e])``.
    window : int
        Shards mixed per window; at most ``2 * window`` decoded shards are held per worker.
    augment : bool
        Random op of :data:`AUGMENTATIONS` per sample, drawn exactly as :class:`ShardDataset`
        draws it (``default_rng([aug_seed, epoch, index])``, ``index`` = the sample's position
        in the split), so stream and map-style dataset agree sample for sample.
    aug_seed : int
        Seed of the augmentation draws.
    drop_last : bool
        Drop a final partial batch (only when there is more than one batch).
    verify : bool
        Check every shard's sha256 against the manifest on construction.
    max_batches : int, optional
        Yield only the first ``max_batches`` batches of each epoch's sequence (with shuffling: a
        different random subset per epoch; without: a fixed prefix).

    Notes
    -----
    Use with ``DataLoader(stream, batch_size=None, num_workers=W)``. Worker ``w`` of ``W`` builds
    the batches ``w, w + W, ...`` of the epoch's batch sequence; the DataLoader returns workers'
    batches round-robin, so the sequence is the same for every ``W`` (including 0). Call
    :meth:`set_epoch` before each epoch. Batches are dicts of tensors: ``img`` uint8, ``map``
    int8, ``y`` float32. Shard files are validated (shape, dtype) when decoded, with errors
    naming the file.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        batch_size: int,
        split: str = "all",
        val_fraction: float = 0.2,
        split_by: str = "sample",
        split_seed: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        window: int = 8,
        augment: bool = False,
        aug_seed: int = 0,
        drop_last: bool = False,
        verify: bool = True,
        max_batches: int | None = None,
    ) -> None:
        super().__init__()
        if max_batches is not None and (isinstance(max_batches, bool) or not (
                isinstance(max_batches, int) and max_batches >= 1)):
            raise ValueError(f"max_batches must be an int >= 1 or None, got {max_batches!r}")
        for name, value in (("batch_size", batch_size), ("window", window)):
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        self.directory = Path(directory)
        self.manifest = read_manifest(self.directory)
        self.net_name: str = self.manifest["net"]
        self.shards: list[dict[str, Any]] = list(self.manifest["shards"])
        _check_shard_files(self.directory, self.shards, verify)
        shard_of, local = split_items([e["n_samples"] for e in self.shards], split,
                                      val_fraction, split_by, split_seed, self.directory)
        self._shard_of, self._local = shard_of, local
        #: per shard: (positions in the split, local indices) of its items
        self._items: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for sh in np.unique(shard_of):
            pos = np.flatnonzero(shard_of == sh)
            self._items[int(sh)] = (pos, local[pos])
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.window = window
        self.augment = augment
        self.aug_seed = aug_seed
        self.drop_last = drop_last
        self.max_batches = max_batches
        self.epoch = 0

    @property
    def num_samples(self) -> int:
        """Samples in the split."""
        return len(self._shard_of)

    def __len__(self) -> int:
        """Batches per epoch."""
        n, b = self.num_samples, self.batch_size
        full = n // b if self.drop_last and n > b else -(-n // b)
        return full if self.max_batches is None else min(full, self.max_batches)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose shuffle and augmentation draws are used."""
        self.epoch = int(epoch)

    def order(self, epoch: int | None = None) -> np.ndarray:
        """The epoch's sample sequence as ``(n, 2)`` rows ``(shard, position in the split)``."""
        epoch = self.epoch if epoch is None else int(epoch)
        shards = np.array(sorted(self._items), dtype=np.int64)
        parts: list[np.ndarray] = []
        if not self.shuffle:
            for sh in shards:
                pos = self._items[int(sh)][0]
                parts.append(np.stack([np.full(len(pos), sh), pos], axis=1))
            return np.concatenate(parts)
        rng = np.random.default_rng([self.seed, epoch])
        shards = rng.permutation(shards)
        for lo in range(0, len(shards), self.window):
            group = shards[lo : lo + self.window]
            rows = np.concatenate([
                np.stack([np.full(len(self._items[int(sh)][0]), sh), self._items[int(sh)][0]],
                         axis=1)
                for sh in group
            ])
            parts.append(rows[rng.permutation(len(rows))])
        return np.concatenate(parts)

    def _batches(self, epoch: int) -> list[np.ndarray]:
        rows = self.order(epoch)
        n, b = len(rows), self.batch_size
        stop = (n // b) * b if self.drop_last and n > b else n
        batches = [rows[lo : min(lo + b, stop)] for lo in range(0, stop, b)]
        return batches if self.max_batches is None else batches[: self.max_batches]

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = get_worker_info()
        wid, n_workers = (0, 1) if info is None else (info.id, info.num_workers)
        epoch = self.epoch
        cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        local_of = {int(sh): dict(zip(pos.tolist(), loc.tolist(), strict=True))
                    for sh, (pos, loc) in self._items.items()}
        for k, rows in enumerate(self._batches(epoch)):
            if k % n_workers != wid:
                continue
            items = []
            for sh, pos in rows.tolist():
                if sh in cache:
                    cache.move_to_end(sh)
                else:
                    entry = self.shards[sh]
                    cache[sh] = _load_shard(self.directory / entry["file"], entry,
                                            self.manifest["arrays"])
                    if len(cache) > 2 * self.window:
                        cache.popitem(last=False)
                shard = cache[sh]
                j = local_of[sh][pos]
                arrays = {name: shard[name][j] for name in ARRAY_DTYPES}
                if self.augment:
                    rng = np.random.default_rng([self.aug_seed, epoch, pos])
                    arrays = augment_sample(arrays,
                                            AUGMENTATIONS[rng.integers(len(AUGMENTATIONS))])
                items.append(arrays)
            yield _to_tensors({name: np.stack([it[name] for it in items])
                               for name in ARRAY_DTYPES})


__all__ = [
    "AUGMENTATIONS",
    "FORMAT_VERSION",
    "ShardDataset",
    "ShardGroupedSampler",
    "ShardStream",
    "ShardWriter",
    "augment_sample",
    "manifest_hash",
    "read_manifest",
    "sha256_file",
    "split_items",
]
