"""Quality of trained MANER networks on held-out validation data (issue 13's table).

:func:`quality` streams a dataset's validation split (the one the trainer used: same
``val_fraction``, ``split_by`` and seed, bounded memory) through checkpoints and returns the
figures that ``benchmarks/maner_datagen.py quality`` and the recipe print; :func:`quality_table`
sets them beside :data:`QUALITY_TARGETS`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .config import TrainConfig, preset
from .dataset import ShardStream
from .networks import normalize_input

__all__ = ["QUALITY_TARGETS", "class_target_patches", "predict_split", "quality",
           "quality_table"]


def _input(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    img = batch["img"] if batch["img"].shape[-3] else None
    return normalize_input(img, batch["map"], device=torch.device("cpu"))

#: Weights of Q_place = W_F * Q_feas + W_Q * Q_qual (Algorithm 1, line 17) and the α of its
#: region filter, as :func:`quality` scores them.
PLACE_W_FEAS, PLACE_W_QUAL, PLACE_ALPHA = 0.2, 0.8, 0.8

#: Issue 13's quality targets: figure -> (comparison, target).
QUALITY_TARGETS: dict[str, tuple[str, float]] = {
    "pick_top1_objects": (">=", 0.85),
    "qual_peak_dist_patches": ("<=", 1.0),
    "place_region_iou": (">=", 0.6),
    "feas_argmax_feasible": (">=", 0.99),
}


def _checkpoint_in(weights: Path, net: str) -> Path:
    for name in (f"{net}_best.safetensors", f"{net}.safetensors"):
        if (weights / name).is_file():
            return weights / name
    raise ValueError(f"no checkpoint for {net} in {weights} ({net}_best.safetensors or "
                     f"{net}.safetensors)")


@torch.no_grad()
def predict_split(checkpoint: str | os.PathLike[str], data_dir: str | os.PathLike[str],
                  net_name: str, train_config: TrainConfig | None = None,
                  limit: int | None = None, batch_size: int = 64
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Predictions and labels of a checkpoint on the validation split the trainer used.

    The split is ``train_config``'s (default: the ``cpu`` preset's ``val_fraction``,
    ``split_by`` and ``seed``), streamed in manifest order (:class:`ShardStream`, bounded
    memory); ``limit`` keeps the first ``limit`` validation samples. Returns
    ``(pred, label)``, both ``(n, H_l, W_l)`` float32.
    """
    from .checkpoint import load_checkpoint

    tcfg = train_config or preset("cpu").train
    stream = ShardStream(data_dir, batch_size, "val", val_fraction=tcfg.val_fraction,
                         split_by=tcfg.split_by, split_seed=tcfg.seed, shuffle=False,
                         verify=False)
    model, _ = load_checkpoint(checkpoint, net_name)
    model.eval()
    preds, labels, n = [], [], 0
    for batch in stream:
        x = _input(batch)
        preds.append(model(x).numpy())
        labels.append(batch["y"].numpy())
        n += len(labels[-1])
        if limit is not None and n >= limit:
            break
    pred, label = np.concatenate(preds), np.concatenate(labels)
    return (pred, label) if limit is None else (pred[:limit], label[:limit])


#: A patch holds a target of the picked object's colour when the peak of :func:`~.networks.
#: class_filter` on ``Z_T`` within it reaches this (relative to the image's peak).
CLASS_TARGET_MIN = 0.25


@torch.no_grad()
def class_target_patches(data_dir: str | os.PathLike[str],
                         train_config: TrainConfig | None = None, limit: int | None = None,
                         batch_size: int = 64) -> np.ndarray:
    """``(n, H_l, W_l)`` bool: the patches of each Φ_qual validation sample (the split of
    :func:`predict_split`) that hold a goal position of the picked object's colour, by the
    colour filter of Φ_qual's class channels on ``Z_T``. :func:`quality` scores how many
    predicted and label peaks lie on one (``qual_peak_on_class_target``)."""
    from .networks import class_filter, qual_class_weights

    tcfg = train_config or preset("cpu").train
    stream = ShardStream(data_dir, batch_size, "val", val_fraction=tcfg.val_fraction,
                         split_by=tcfg.split_by, split_seed=tcfg.seed, shuffle=False,
                         verify=False)
    if stream.net_name != "qual":
        raise ValueError(f"class_target_patches needs a qual dataset, got {data_dir}")
    out, n = [], 0
    for batch in stream:
        x = _input(batch)
        mask = class_filter(x[:, 3:6], qual_class_weights(x))
        cells = x.shape[-1] // batch["y"].shape[-1]
        out.append((F.max_pool2d(mask[:, None], cells)[:, 0] >= CLASS_TARGET_MIN).numpy())
        n += len(out[-1])
        if limit is not None and n >= limit:
            break
    res = np.concatenate(out) if out else np.zeros((0, 0, 0), dtype=bool)
    return res if limit is None else res[:limit]


def _argmax2(a: np.ndarray) -> np.ndarray:
    flat = a.reshape(len(a), -1).argmax(axis=1)
    return np.stack(np.unravel_index(flat, a.shape[1:]), axis=1)


def quality(data_dir: str | os.PathLike[str], weights: str | os.PathLike[str],
            limit: int | None = None, train_config: TrainConfig | None = None
            ) -> dict[str, float]:
    """Quality figures of checkpoints on held-out validation data (issue 13's table).

    Parameters
    ----------
    data_dir : path
        Dataset root with ``pick``, ``feas``, ``qual`` shard directories.
    weights : path
        Folder with ``{net}_best.safetensors`` (a run) or ``{net}.safetensors`` (exported).
    limit : int, optional
        Only the first ``limit`` validation samples of each network.
    train_config : TrainConfig, optional
        Whose split to use (default: the ``cpu`` preset's).

    Returns
    -------
    dict
        * ``pick_top1`` -- predicted argmax patch == label argmax (all patches);
        * ``pick_top1_objects`` -- among the labelled (reachable object) patches, the
          highest-scored one holds the best object; ``pick_hit_objects`` -- its label is
          >= 90 % of the best; ``pick_chance_objects`` -- 1 / labelled patches, averaged;
        * ``feas_argmax_feasible`` -- the predicted best place has a non-zero label;
          ``feas_mae``;
        * ``qual_peak_dist_patches`` -- mean distance (patches) between predicted and label
          peaks; ``qual_peak_on_class_target`` / ``qual_label_on_class_target`` -- share of
          predicted / label peaks on a patch holding a goal position of the picked object's
          colour (:func:`class_target_patches`): a peak off them chose no target at all;
        * ``place_region_iou`` -- IoU of the regions ``Q_place > α max`` of prediction and
          label, ``Q_place = 0.2 Q_feas + 0.8 Q_qual`` from the paired feas / qual samples
          (same (state, pick) pairs in the same order); ``place_argmax_in_label_region``;
        * sample counts.
    """
    data, w = Path(data_dir), Path(weights)
    out: dict[str, float] = {}
    pp, pl = predict_split(_checkpoint_in(w, "pick"), data / "pick", "pick", train_config,
                           limit)
    n = len(pl)
    flat = pl.reshape(n, -1)
    pa, la = _argmax2(pp), _argmax2(pl)
    at = pl[np.arange(n), pa[:, 0], pa[:, 1]]
    out["pick_top1"] = float(np.mean(np.all(pa == la, axis=1)))
    out["pick_hit"] = float(np.mean(at >= 0.9 * flat.max(axis=1)))
    ma = _argmax2(np.where(pl > 0, pp, -np.inf))
    has = flat.max(axis=1) > 0
    out["pick_top1_objects"] = float(np.mean(np.all(ma == la, axis=1)[has]))
    at_m = pl[np.arange(n), ma[:, 0], ma[:, 1]]
    out["pick_hit_objects"] = float(np.mean((at_m >= 0.9 * flat.max(axis=1))[has]))
    out["pick_chance_objects"] = float(np.mean(1.0 / np.maximum((flat > 0).sum(axis=1)[has],
                                                                1)))
    out["pick_val_samples"] = n
    fp, fl = predict_split(_checkpoint_in(w, "feas"), data / "feas", "feas", train_config,
                           limit)
    qp, ql = predict_split(_checkpoint_in(w, "qual"), data / "qual", "qual", train_config,
                           limit)
    m = len(fl)
    fa = _argmax2(fp)
    out["feas_argmax_feasible"] = float(np.mean(fl[np.arange(m), fa[:, 0], fa[:, 1]] > 0))
    out["feas_mae"] = float(np.mean(np.abs(fp - fl)))
    out["qual_peak_dist_patches"] = float(
        np.mean(np.linalg.norm(_argmax2(qp) - _argmax2(ql), axis=1)))
    on_class = class_target_patches(data / "qual", train_config, limit)
    if len(on_class) == len(qp):
        k = np.arange(len(qp))
        qa, la_q = _argmax2(qp), _argmax2(ql)
        out["qual_peak_on_class_target"] = float(np.mean(on_class[k, qa[:, 0], qa[:, 1]]))
        out["qual_label_on_class_target"] = float(np.mean(on_class[k, la_q[:, 0], la_q[:, 1]]))
    out["feas_qual_val_samples"] = m
    if len(fl) == len(ql):
        qpl = PLACE_W_FEAS * fp + PLACE_W_QUAL * qp
        qll = PLACE_W_FEAS * fl + PLACE_W_QUAL * ql
        rp = qpl > PLACE_ALPHA * qpl.reshape(m, -1).max(axis=1)[:, None, None]
        rl = qll > PLACE_ALPHA * qll.reshape(m, -1).max(axis=1)[:, None, None]
        inter = (rp & rl).reshape(m, -1).sum(1)
        union = (rp | rl).reshape(m, -1).sum(1)
        out["place_region_iou"] = float(np.mean(inter / np.maximum(union, 1)))
        qa = _argmax2(qpl)
        out["place_argmax_in_label_region"] = float(np.mean(rl[np.arange(m), qa[:, 0],
                                                               qa[:, 1]]))
    return out


def quality_table(figures: dict[str, float]) -> str:
    """Issue 13's quality table (figure, value, target, met / gap) as Markdown."""
    rows = ["| figure | value | target | met |", "|---|---:|---:|---|"]
    for name, (op, target) in QUALITY_TARGETS.items():
        if name not in figures:
            continue
        v = figures[name]
        ok = v >= target if op == ">=" else v <= target
        gap = "yes" if ok else f"no (gap {abs(v - target):.3f})"
        rows.append(f"| {name} | {v:.3f} | {op} {target:g} | {gap} |")
    return "\n".join(rows)
