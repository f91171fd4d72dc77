"""On-disk training data for MANER's heatmap networks: compressed shards + a JSON manifest.

A dataset directory (one per network) holds ``manifest.json`` and compressed ``shard-*.npz``
files of samples (``img`` uint8, ``map`` int8, ``y`` float16). The format and the writer live
in :mod:`.shards` (re-exported here); see its docstring for the layout, the sample arrays, the
manifest's fields and how a killed writer leaves at worst an unlisted shard. Arrays are loaded
with ``allow_pickle=False``.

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

import os
import zipfile
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, Sampler, get_worker_info

from .shards import (
    ARRAY_DTYPES,
    FORMAT_VERSION,
    ShardWriter,
    manifest_hash,
    read_manifest,
    sha256_file,
)

#: Augmentations of paper IV-B: identity, horizontal flip, vertical flip, rotate 90° clockwise,
#: rotate 90° anticlockwise. Applied to the last two axes of every array of a sample.
AUGMENTATIONS: tuple[str, ...] = ("identity", "hflip", "vflip", "rot90cw", "rot90ccw")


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
