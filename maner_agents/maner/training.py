"""Training loop for MANER's heatmap networks (paper IV-C-2).

:func:`train` trains one network (pick, feas or qual) on a shard directory
(:mod:`maner_agents.maner.dataset`) with the L2 loss, Adam (β = 0.9, 0.98, ε = 1e-9) and the
Noam learning-rate schedule, evaluates the validation loss after every epoch and writes to
``out_dir``:

* ``{net}_best.safetensors`` -- lowest validation loss so far (returned path);
* ``{net}_last.safetensors`` -- end of the latest epoch;
* ``{net}_resume.pt`` -- model, optimiser, scheduler, epoch, step, best loss, RNG state and configs
  (``torch.save``; read back with ``torch.load(weights_only=True)``);
* ``{net}_log.jsonl`` -- one JSON line per epoch (epoch, step, train_loss, val_loss, val_top1,
  lr, seconds); ``val_top1`` is the fraction of validation samples whose predicted best patch
  (among the label's non-zero patches) is a best patch of the label (:func:`top1_hits`).

Re-running :func:`train` with the same arguments resumes after the last completed epoch; a run
whose epochs are all done returns the best checkpoint at once. More ``epochs`` (or another
device / thread count, :data:`RUNTIME_FIELDS`) extend a run; resuming with a different network,
recipe or dataset raises ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset

from .checkpoint import (
    CheckpointError,
    checkpoint_names,
    find_checkpoint,
    load_weights,
    save_checkpoint,
)
from .config import (
    NET_NAMES,
    PRESET_NAMES,
    ManerConfig,
    TrainConfig,
    check_net_name,
    config_json,
    noam_lr,
    preset,
)
from .dataset import ShardStream, manifest_hash
from .networks import HeatmapNet, build_network, normalize_input
from .quality import predict_split, quality, quality_table  # re-exported (moved to .quality)

RESUME_FORMAT_VERSION = 1


def resolve_device(device: str) -> torch.device:
    """``"auto"`` -> CUDA when available else CPU; other strings are passed to torch."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} requested but CUDA is not available")
    return torch.device(device)


def make_optimizer(
    model: torch.nn.Module, train_cfg: TrainConfig, d_model: int
) -> tuple[torch.optim.Adam, torch.optim.lr_scheduler.LambdaLR]:
    """Adam with the paper's betas/eps and a per-step Noam ``LambdaLR`` (base lr 1)."""
    opt = torch.optim.Adam(
        model.parameters(),
        lr=1.0,
        betas=train_cfg.betas,
        eps=train_cfg.eps,
        weight_decay=train_cfg.weight_decay,
    )
    warmup, scale = train_cfg.warmup_steps, train_cfg.lr_scale
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda i: noam_lr(i + 1, d_model, warmup, scale)
    )
    return opt, sched


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor,
                 label_weight: float = 0.0, rank_weight: float = 0.0,
                 rank_temperature: float = 0.25) -> torch.Tensor:
    """L2 loss over patches and batch: ``mean((1 + label_weight * y) * (pred - y)**2)``, plus
    ``rank_weight`` times :func:`rank_loss` when it is positive.

    ``label_weight = rank_weight = 0`` is the paper's plain mean squared error.
    """
    if label_weight == 0.0:
        loss = torch.nn.functional.mse_loss(pred, target)
    else:
        loss = ((1.0 + label_weight * target) * (pred - target).square()).mean()
    if rank_weight > 0.0:
        loss = loss + rank_weight * rank_loss(pred, target, rank_temperature)
    return loss


def rank_loss(pred: torch.Tensor, target: torch.Tensor, temperature: float = 0.25,
              eps: float = 1e-6) -> torch.Tensor:
    """Listwise ranking loss over each sample's labelled patches (``target > 0``).

    The predicted distribution is the softmax of the logits ``logit(pred)`` (``pred`` is a
    sigmoid output in (0, 1)) over the labelled patches; the target distribution is
    ``target**(1 / temperature)`` normalised over the same patches. Returns the mean
    cross-entropy over samples with at least two labelled patches (0 when there are none): it
    is minimal when the predicted order of the labelled patches is the label's, whatever the
    values.
    """
    p = pred.flatten(1).clamp(eps, 1.0 - eps)
    y = target.flatten(1)
    mask = y > 0
    keep = mask.sum(dim=1) >= 2
    if not bool(keep.any()):
        return pred.sum() * 0.0
    p, y, mask = p[keep], y[keep], mask[keep]
    neg = torch.full_like(p, -torch.inf)
    logq = torch.log_softmax(torch.where(mask, torch.logit(p), neg), dim=1)
    w = torch.softmax(torch.where(mask, torch.log(y.clamp_min(eps)) / temperature, neg), dim=1)
    return -(w * torch.where(mask, logq, torch.zeros_like(logq))).sum(dim=1).mean()


def top1_hits(pred: torch.Tensor, target: torch.Tensor, rel: float = 0.95) -> torch.Tensor:
    """Per sample: whether the predicted best patch among the label's non-zero patches has a
    label within ``rel`` of the label's maximum (what the policy's argmax relies on).

    Samples whose label is all zero count as hits. Returns a ``(B,)`` bool tensor.
    """
    p = pred.flatten(1)
    y = target.flatten(1)
    masked = torch.where(y > 0, p, torch.full_like(p, -torch.inf))
    idx = masked.argmax(dim=1, keepdim=True)
    ymax = y.max(dim=1).values
    return (y.gather(1, idx).squeeze(1) >= rel * ymax) | (ymax <= 0)


def train_step(
    model: HeatmapNet,
    batch: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
    grad_clip: float | None = None,
    label_weight: float = 0.0,
    channels_last: bool = False,
    rank_weight: float = 0.0,
    rank_temperature: float = 0.25,
) -> float:
    """One optimiser step on a batch of stored-format tensors; returns the loss before the step
    (:func:`heatmap_loss` with ``label_weight``, ``rank_weight`` and ``rank_temperature``).
    ``channels_last`` feeds the input in
    channels-last memory format (the model should have been converted likewise)."""
    device = next(model.parameters()).device
    model.train()
    x = _input(batch, device, channels_last)
    y = batch["y"].to(device=device, dtype=torch.float32)
    optimizer.zero_grad(set_to_none=True)
    loss = heatmap_loss(model(x), y, label_weight, rank_weight, rank_temperature)
    loss.backward()
    if grad_clip is not None:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()
    if scheduler is not None:
        scheduler.step()
    return float(loss.detach())


def _input(batch: dict[str, torch.Tensor], device: torch.device,
           channels_last: bool) -> torch.Tensor:
    img = batch["img"] if batch["img"].shape[-3] else None
    x = normalize_input(img, batch["map"], device=device)
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


@torch.no_grad()
def evaluate(model: HeatmapNet, loader: DataLoader | IterableDataset,
             label_weight: float = 0.0, with_top1: bool = False,
             channels_last: bool = False, rank_weight: float = 0.0,
             rank_temperature: float = 0.25) -> float | tuple[float, float]:
    """Mean loss over a loader (eval mode, sample-weighted; :func:`heatmap_loss`).

    With ``with_top1`` also returns the fraction of :func:`top1_hits`.
    """
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    total, n, hits = 0.0, 0, 0
    for batch in loader:
        x = _input(batch, device, channels_last)
        y = batch["y"].to(device=device, dtype=torch.float32)
        pred = model(x)
        total += float(heatmap_loss(pred, y, label_weight, rank_weight,
                                    rank_temperature)) * y.shape[0]
        if with_top1:
            hits += int(top1_hits(pred, y).sum())
        n += y.shape[0]
    model.train(was_training)
    loss = total / max(n, 1)
    return (loss, hits / max(n, 1)) if with_top1 else loss


def _rng_state() -> dict[str, Any]:
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _atomic_torch_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def train(
    net_name: str,
    data_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: ManerConfig | str = "cpu",
    progress: bool = True,
    max_epochs: int | None = None,
    init_from: str | os.PathLike[str] | None = None,
) -> Path:
    """Train one heatmap network; resumable.

    Parameters
    ----------
    net_name : {"pick", "feas", "qual"}
        Network to train; must match the dataset's ``net``.
    data_dir : path
        Shard directory written by :class:`~maner_agents.maner.dataset.ShardWriter`.
    out_dir : path
        Where checkpoints, resume state and the log go (created if missing).
    config : ManerConfig or str
        Architecture + training recipe, or a preset name (``"cpu"``, ``"paper"``). The dataset's
        image/label shapes must match ``config.net``.
    progress : bool
        Show tqdm progress bars (epochs and batches) with the running losses.
    max_epochs : int, optional
        Stop after this many epochs *in this call* (the run stays resumable); ``None`` runs to
        ``config.train.epochs``.
    init_from : path, optional
        Warm start (fine-tuning): a ``.safetensors`` checkpoint of this network and NetConfig,
        or a directory holding ``{net}.safetensors`` (e.g. the shipped weights) or
        ``{net}_best.safetensors``. Used only when ``out_dir`` has no resume state; the
        optimiser and schedule start fresh.

    Returns
    -------
    Path
        The best checkpoint (``out_dir/{net}_best.safetensors``).

    Raises
    ------
    ValueError
        Bad arguments, a dataset for another network or of other shapes, or a resume state that
        was produced with another config or dataset.
    """
    check_net_name(net_name)
    if isinstance(config, str):
        config = preset(config)
    if not isinstance(config, ManerConfig):
        raise ValueError(f"config must be a ManerConfig or preset name, got {type(config)}")
    # Dropout draws from torch's global RNG: seed it inside a fork so the caller's RNG is left
    # as it was and the run is reproducible (the state is saved for resume).
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(config.train.seed)
        return _train(net_name, data_dir, out_dir, config, progress, max_epochs, init_from)


#: TrainConfig fields that may change between a run and its resumption: how long and where
#: it runs, not what it learns.
RUNTIME_FIELDS: tuple[str, ...] = ("epochs", "device", "num_threads", "num_workers",
                                   "max_cached_shards", "channels_last")


def _recipe(cfg_text: str) -> dict[str, Any]:
    """A stored config without :data:`RUNTIME_FIELDS` (what must match to resume)."""
    data = json.loads(cfg_text)
    train = data.get("train", {})
    for name in RUNTIME_FIELDS:
        train.pop(name, None)
    return data


def _init_path(init_from: str | os.PathLike[str], net_name: str) -> Path:
    path = Path(init_from)
    if path.is_dir():
        found = find_checkpoint(path, net_name)
        if found is None:
            first, second = checkpoint_names(net_name)
            raise ValueError(f"init_from directory {path} holds neither {first} nor {second}")
        return found
    if not path.is_file():
        raise ValueError(f"init_from checkpoint {path} not found")
    return path


def _train(
    net_name: str,
    data_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: ManerConfig,
    progress: bool,
    max_epochs: int | None,
    init_from: str | os.PathLike[str] | None = None,
) -> Path:
    if max_epochs is not None and not (isinstance(max_epochs, int) and max_epochs >= 1):
        raise ValueError(f"max_epochs must be an int >= 1 or None, got {max_epochs!r}")
    net_cfg, tcfg = config.net, config.train
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if tcfg.num_threads is not None:
        torch.set_num_threads(tcfg.num_threads)
    device = resolve_device(tcfg.device)

    common = dict(
        batch_size=tcfg.batch_size, val_fraction=tcfg.val_fraction, split_by=tcfg.split_by,
        split_seed=tcfg.seed, window=tcfg.stream_window,
    )
    train_ds = ShardStream(data_dir, split="train", shuffle=True, seed=tcfg.seed,
                           augment=tcfg.augment, aug_seed=tcfg.seed, drop_last=True,
                           max_batches=tcfg.max_batches_per_epoch, **common)
    val_ds = ShardStream(data_dir, split="val", shuffle=False, verify=False,
                         max_batches=tcfg.val_max_batches, **common)
    if train_ds.net_name != net_name:
        raise ValueError(
            f"dataset {data_dir} is for network {train_ds.net_name!r}, not {net_name!r}"
        )
    shapes = train_ds.manifest["arrays"]
    if shapes["img"]["shape"][1:] != [net_cfg.image_size] * 2 or shapes["y"]["shape"] != [
        net_cfg.grid_size
    ] * 2:
        raise ValueError(
            f"dataset {data_dir} has inputs {shapes['img']['shape']} and labels "
            f"{shapes['y']['shape']}, but the NetConfig expects {net_cfg.image_size}x"
            f"{net_cfg.image_size} inputs and {net_cfg.grid_size}x{net_cfg.grid_size} labels"
        )
    data_hash = manifest_hash(data_dir)

    model = build_network(net_name, net_cfg, seed=tcfg.seed).to(device)
    if tcfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    optimizer, scheduler = make_optimizer(model, tcfg, net_cfg.d_model)
    pin = device.type == "cuda"
    # Streams yield whole batches (batch_size=None); the batch sequence does not depend on
    # num_workers (see ShardStream).
    train_loader = DataLoader(train_ds, batch_size=None, num_workers=tcfg.num_workers,
                              pin_memory=pin)
    val_loader = DataLoader(val_ds, batch_size=None, num_workers=tcfg.num_workers,
                            pin_memory=pin)

    best_path = out_dir / f"{net_name}_best.safetensors"
    last_path = out_dir / f"{net_name}_last.safetensors"
    resume_path = out_dir / f"{net_name}_resume.pt"
    log_path = out_dir / f"{net_name}_log.jsonl"
    cfg_text = config_json(config)

    start_epoch, step, best_val = 0, 0, math.inf
    if resume_path.is_file():
        try:
            state = torch.load(resume_path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unpickling failure means a bad file
            raise ValueError(f"resume state {resume_path} is unreadable: {exc}") from None
        if state.get("format_version") != RESUME_FORMAT_VERSION:
            raise ValueError(f"resume state {resume_path} has an unsupported format_version")
        if _recipe(state["config"]) != _recipe(cfg_text):
            raise ValueError(
                f"cannot resume from {resume_path}: it was trained with a different config "
                f"(delete {out_dir} or use another out_dir)"
            )
        if state["data_manifest_sha256"] != data_hash:
            raise ValueError(
                f"cannot resume from {resume_path}: it was trained on a different dataset"
            )
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        _set_rng_state(state["rng"])
        start_epoch, step, best_val = state["epoch"], state["step"], state["best_val"]
    else:
        log_path.unlink(missing_ok=True)  # a fresh run starts a fresh log
        if init_from is not None:
            try:
                load_weights(model, _init_path(init_from, net_name), widen=True)
            except CheckpointError as exc:
                raise ValueError(f"cannot warm-start {net_name}: {exc}") from None

    end_epoch = tcfg.epochs if max_epochs is None else min(tcfg.epochs, start_epoch + max_epochs)
    tqdm = _tqdm(progress)
    epoch_bar = tqdm(
        range(start_epoch, end_epoch), desc=f"train {net_name}", initial=start_epoch,
        total=tcfg.epochs, unit="epoch",
    )
    for epoch in epoch_bar:
        t0 = time.perf_counter()
        train_ds.set_epoch(epoch)
        losses: list[float] = []
        batch_bar = tqdm(train_loader, desc=f"epoch {epoch + 1}", leave=False, unit="batch")
        for batch in batch_bar:
            losses.append(train_step(model, batch, optimizer, scheduler, tcfg.grad_clip,
                                     tcfg.label_weight, tcfg.channels_last,
                                     tcfg.rank_weight, tcfg.rank_temperature))
            step += 1
            batch_bar.set_postfix(loss=f"{losses[-1]:.4f}")
        train_seconds = time.perf_counter() - t0
        val_loss, val_top1 = evaluate(model, val_loader, tcfg.label_weight, with_top1=True,
                                      channels_last=tcfg.channels_last,
                                      rank_weight=tcfg.rank_weight,
                                      rank_temperature=tcfg.rank_temperature)
        train_loss = float(np.mean(losses)) if losses else float("nan")
        improved = val_loss < best_val
        if improved:
            best_val = val_loss
            save_checkpoint(best_path, model, data_manifest_sha256=data_hash, step=step,
                            epoch=epoch + 1, val_loss=val_loss)
        save_checkpoint(last_path, model, data_manifest_sha256=data_hash, step=step,
                        epoch=epoch + 1, val_loss=val_loss)
        _atomic_torch_save(
            {
                "format_version": RESUME_FORMAT_VERSION,
                "config": cfg_text,
                "data_manifest_sha256": data_hash,
                "epoch": epoch + 1,
                "step": step,
                "best_val": best_val,
                "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "rng": _rng_state(),
            },
            resume_path,
        )
        record = {
            "epoch": epoch + 1,
            "step": step,
            "train_loss": train_loss,
            "val_loss": val_loss,
            "val_top1": val_top1,
            "best": improved,
            "lr": scheduler.get_last_lr()[0],
            "seconds": round(time.perf_counter() - t0, 3),
            "train_samples": len(losses) * tcfg.batch_size,
            "train_samples_per_s": round(len(losses) * tcfg.batch_size / max(train_seconds, 1e-9),
                                         2),
        }
        with open(log_path, "a") as f:
            f.write(json.dumps(record) + "\n")
        epoch_bar.set_postfix(train=f"{train_loss:.4f}", val=f"{val_loss:.4f}")
    if not best_path.is_file():
        raise ValueError(f"no epoch completed in {out_dir}; nothing to return")
    return best_path


def read_log(out_dir: str | os.PathLike[str], net_name: str) -> list[dict[str, Any]]:
    """Per-epoch records written by :func:`train` (empty list when none)."""
    path = Path(out_dir) / f"{check_net_name(net_name)}_log.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _tqdm(enabled: bool) -> Any:
    if enabled:
        from tqdm.auto import tqdm

        return tqdm

    def passthrough(iterable: Any, **_: Any) -> Any:
        return _Quiet(iterable)

    return passthrough


class _Quiet:
    """Stand-in for a tqdm bar when progress is off."""

    def __init__(self, iterable: Any) -> None:
        self._it = iterable

    def __iter__(self) -> Any:
        return iter(self._it)

    def set_postfix(self, **_: Any) -> None:
        """No-op."""


def main(argv: list[str] | None = None) -> None:
    """Command line: ``python -m maner_agents.maner NET DATA_DIR OUT_DIR [--preset cpu]``."""
    import argparse

    parser = argparse.ArgumentParser(description="Train one MANER heatmap network (resumable).")
    parser.add_argument("net", choices=list(NET_NAMES))
    parser.add_argument("data_dir")
    parser.add_argument("out_dir")
    parser.add_argument("--preset", default="cpu", choices=list(PRESET_NAMES))
    parser.add_argument("--epochs", type=int, help="override the preset's epochs")
    parser.add_argument("--threads", type=int, help="torch.set_num_threads")
    parser.add_argument("--device", help="auto / cpu / cuda")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    cfg = preset(args.preset)
    overrides: dict[str, Any] = {}
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    if args.threads is not None:
        overrides["num_threads"] = args.threads
    if args.device is not None:
        overrides["device"] = args.device
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **overrides))
    best = train(args.net, args.data_dir, args.out_dir, cfg, progress=not args.no_progress)
    print(best)


__all__ = [
    "evaluate",
    "main",
    "heatmap_loss",
    "make_optimizer",
    "predict_split",
    "quality",
    "quality_table",
    "read_log",
    "resolve_device",
    "top1_hits",
    "train",
    "train_step",
]
