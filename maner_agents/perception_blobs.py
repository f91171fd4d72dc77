"""Blob work of the classical perception (:mod:`maner_agents.perception`, steps 3 and 5).

* Grouping the saturated pixels into single-class blobs: components whose pixels hold several
  significant colour classes (touching objects of different colours) are split by class, then
  by connectivity (:func:`blobs`), with per-blob coverage weights (:func:`blob_weights`).
* Splitting a blob of touching same-colour discs (:func:`split_blob`): a weighted k-means on
  pixel coordinates seeded at the distance-transform maxima, for several candidate counts,
  keeping the count whose re-rendering best explains the blob.

Private to the perception package: the names and signatures may change.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from maner_env.palette import OBJECT_CLASS_RGB

_N_CLASSES = len(OBJECT_CLASS_RGB)
_SCAN_CALLS = 16  # members_of: full scans up to this many groups, one sort beyond


def _farthest_points(x: np.ndarray, w: np.ndarray, k: int, seeds: np.ndarray) -> np.ndarray:
    """k-means initialisation: the given seed points, completed by farthest-point sampling."""
    heavy = w > 0.5
    chosen = [np.asarray(p, dtype=np.float64) for p in seeds[:k]]
    if not chosen:
        c0 = (x * w[:, None]).sum(0) / w.sum()
        chosen.append(x[int(np.argmax(((x - c0) ** 2).sum(1) * heavy))])
    dmin = np.min([((x - c) ** 2).sum(1) for c in chosen], axis=0)
    while len(chosen) < k:
        j = int(np.argmax(dmin * heavy))
        chosen.append(x[j])
        dmin = np.minimum(dmin, ((x - x[j]) ** 2).sum(1))
    return np.array(chosen, dtype=np.float64)


def _weighted_kmeans(
    x: np.ndarray, w: np.ndarray, k: int, iters: int, seeds: np.ndarray | None = None
) -> np.ndarray:
    """Weighted Lloyd iterations on pixel coordinates; returns each pixel's cluster index."""
    centres = _farthest_points(x, w, k, np.zeros((0, 2)) if seeds is None else seeds)
    assign = np.full(x.shape[0], -1, dtype=np.int64)
    for _ in range(iters):
        d = ((x[:, None, :] - centres[None, :, :]) ** 2).sum(2)
        new = np.argmin(d, axis=1)
        if np.array_equal(new, assign):
            break
        assign = new
        mass = np.bincount(assign, weights=w, minlength=k)
        for dim in range(2):
            s = np.bincount(assign, weights=w * x[:, dim], minlength=k)
            centres[:, dim] = np.where(mass > 0, s / np.maximum(mass, 1e-12), centres[:, dim])
    return assign


def _dt_peaks(x: np.ndarray, w: np.ndarray, r_obj: float) -> np.ndarray:
    """Disc-centre candidates of a blob: maxima of the distance transform of its core mask.

    ``x`` are pixel centres ``(P, 2)``; the core is the pixels of coverage >= 1/2. Maxima at
    least ``r_obj / 2`` deep, non-maximum-suppressed within ``1.3 r_obj``, deepest first.
    """
    core = x[w >= 0.5]
    if core.shape[0] == 0:
        return np.zeros((0, 2))
    ij = np.floor(core).astype(np.int64)
    lo = ij.min(0) - 2
    size = ij.max(0) - lo + 3
    mask = np.zeros((int(size[1]), int(size[0])), np.uint8)
    mask[ij[:, 1] - lo[1], ij[:, 0] - lo[0]] = 1
    dt = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    ksz = max(3, int(r_obj) | 1)
    dil = cv2.dilate(dt, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ksz, ksz)))
    py, px = np.nonzero((dt >= dil - 1e-4) & (dt >= 0.5 * r_obj))
    order = np.argsort(-dt[py, px], kind="stable")
    pts = np.stack([px[order] + lo[0] + 0.5, py[order] + lo[1] + 0.5], axis=1)
    kept: list[np.ndarray] = []
    for p in pts:
        if all(((p - q) ** 2).sum() > (1.3 * r_obj) ** 2 for q in kept):
            kept.append(p)
    return np.array(kept).reshape(-1, 2)


def _disc_model(
    centres: np.ndarray, r_obj: float, blur_var: float, origin: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    """Coverage image of equal discs (as the renderer draws them), blurred by ``blur_var``."""
    canvas = np.zeros(shape, np.uint8)
    r = max(int(round((r_obj - 0.5) * 16)), 1)
    for c in centres:
        u, v = np.rint((c - origin - 0.5) * 16).astype(int)
        cv2.circle(canvas, (int(u), int(v)), r, 255, -1, cv2.LINE_AA, 4)
    model = canvas.astype(np.float32) / 255.0
    if blur_var > 0.04:
        sig = float(np.sqrt(blur_var))
        model = cv2.GaussianBlur(model, (0, 0), sigmaX=sig, sigmaY=sig)
    return model


def split_blob(
    x: np.ndarray, w: np.ndarray, pm: np.ndarray, k_mass: int, r_obj: float, blur_var: float,
    iters: int,
) -> np.ndarray:
    """Split a same-colour blob of touching discs; returns each pixel's cluster index.

    Candidate counts are the mass estimate +-1 (widened downwards under blur) and the number
    of distance-transform peaks;
    each is fitted with a weighted k-means seeded at the peaks, and the count whose rendering
    (k discs of the object radius at the cluster centroids, blurred like the image, with a
    least-squares intensity) best explains the blob's chroma ``pm`` wins.
    """
    peaks = _dt_peaks(x, w, r_obj)
    # Blur spreads a disc's chroma, so the interior value that normalises the mass is low and
    # the mass overestimates the count: widen the candidate range downwards with the blur.
    k_lo = k_mass - 1
    if blur_var > 0.5:
        k_lo = min(k_lo, int(np.floor(k_mass / (1.0 + 2.0 * blur_var / r_obj**2))))
    cands = sorted({k for k in (*range(k_lo, k_mass + 2), peaks.shape[0]) if k >= 1})
    pad = int(np.ceil(3 * np.sqrt(blur_var) + 2))
    ij = np.floor(x).astype(np.int64)
    lo = ij.min(0) - pad
    shape = (int(ij[:, 1].max() - lo[1] + pad + 1), int(ij[:, 0].max() - lo[0] + pad + 1))
    obs = np.zeros(shape, np.float32)
    obs[ij[:, 1] - lo[1], ij[:, 0] - lo[0]] = np.maximum(pm, 0.0)
    best, best_score = np.zeros(x.shape[0], np.int64), np.inf
    for k in cands:
        assign = np.zeros(x.shape[0], np.int64) if k == 1 else _weighted_kmeans(
            x, w, k, iters, peaks)
        m = np.maximum(np.bincount(assign, weights=w, minlength=k), 1e-12)
        centres = np.stack([np.bincount(assign, weights=w * x[:, 0], minlength=k) / m,
                            np.bincount(assign, weights=w * x[:, 1], minlength=k) / m], axis=1)
        model = _disc_model(centres, r_obj, blur_var, lo.astype(np.float64), shape)
        mm = float((model * model).sum())
        if mm <= 0:
            continue
        gain = float((obs * model).sum()) / mm
        score = float(((obs - gain * model) ** 2).sum())
        if score < best_score:
            best, best_score = assign, score
    return best


def group_scale(values: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
    """Per-group interior value: the mean of the values at or above the group's mean.

    For an anti-aliased disc (or ring) the fully covered pixels outnumber the fringe, so this
    is the full-coverage chroma; two ``bincount`` passes, no sorting. 0 for empty groups.
    """
    if values.size == 0:
        return np.zeros(n_groups, dtype=np.float64)
    cnt = np.bincount(groups, minlength=n_groups)
    mean = np.bincount(groups, weights=values, minlength=n_groups) / np.maximum(cnt, 1)
    up = values >= mean[groups]
    cnt_up = np.bincount(groups[up], minlength=n_groups)
    return np.bincount(groups[up], weights=values[up], minlength=n_groups) / np.maximum(cnt_up, 1)


def blobs(
    lab: np.ndarray, pix_cls: np.ndarray, proj: np.ndarray, xs: np.ndarray, ys: np.ndarray,
    n_lab: int, min_split: float, min_ring: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Single-class blobs from the components: per-pixel blob id and per-blob palette class.

    A component whose pixels hold several significant colour classes (objects of different
    colours touching) is split: every pixel goes to the best of the significant classes, then
    each class is split by connectivity. Class ids: 0..2 objects, ``3 + i`` ring of robot i.
    """
    n_cls = proj.shape[1]
    ar = np.arange(lab.size)

    def class_mass(cls: np.ndarray) -> np.ndarray:
        pm = proj[ar, cls]
        scale = np.maximum(group_scale(pm, lab, n_lab), 1e-6)
        per = np.bincount(lab * n_cls + cls, weights=pm, minlength=n_lab * n_cls)
        return per.reshape(n_lab, n_cls) / scale[:, None]

    per = class_mass(pix_cls)
    # A ring colour counts in a component only with a ring's mass. Other ring-coloured pixels
    # are object pixels whose hue drifted (colour noise) or mixtures of two touching object
    # colours (red+green ~ amber, green+blue ~ cyan, blue+red ~ magenta): they take their
    # nearest object class.
    ring_sig = per[:, _N_CLASSES:] >= max(min_split, min_ring)
    drift = pix_cls >= _N_CLASSES
    if drift.any():
        drift[drift] = ~ring_sig[lab[drift], pix_cls[drift] - _N_CLASSES]
        if drift.any():
            pix_cls = pix_cls.copy()
            pix_cls[drift] = np.argmax(proj[drift, :_N_CLASSES], axis=1)
            per = class_mass(pix_cls)
    need = np.where(np.arange(n_cls) < _N_CLASSES, min_split, max(min_split, min_ring))
    sig = per >= need[None, :]
    bid = lab.astype(np.int64)
    bcls = list(np.argmax(per, axis=1))
    multi = np.flatnonzero(sig.sum(1) > 1)
    members = members_of(lab, n_lab, multi.size)
    for comp in multi:
        idx = members(comp)
        significant = np.flatnonzero(sig[comp])
        sub_cls = significant[np.argmax(proj[idx][:, significant], axis=1)]
        x0, y0 = int(xs[idx].min()), int(ys[idx].min())
        bw, bh = int(xs[idx].max()) - x0 + 1, int(ys[idx].max()) - y0 + 1
        for c in significant:
            sel = idx[sub_cls == c]
            crop = np.zeros((bh, bw), np.uint8)
            crop[ys[sel] - y0, xs[sel] - x0] = 1
            nl, sl = cv2.connectedComponents(crop, connectivity=8)
            sub_lab = sl[ys[sel] - y0, xs[sel] - x0]  # 1..nl-1 on every selected pixel
            bid[sel] = len(bcls) + sub_lab - 1
            bcls.extend([int(c)] * (nl - 1))
    return bid, np.asarray(bcls, dtype=np.int64)


def members_of(groups: np.ndarray, n_groups: int, calls: int) -> Callable[[int], np.ndarray]:
    """``members(g)``: the ascending indices ``i`` with ``groups[i] == g``.

    For up to :data:`_SCAN_CALLS` expected ``calls`` each call scans ``groups``; beyond, one
    stable sort serves every call, so a saturated image with thousands of components costs
    ``P log P`` instead of ``P`` per component.
    """
    if calls <= _SCAN_CALLS:
        return lambda g: np.flatnonzero(groups == g)
    order = np.argsort(groups, kind="stable")
    counts = np.bincount(groups, minlength=n_groups)
    ends = np.cumsum(counts)

    def members(g: int) -> np.ndarray:
        return order[ends[g] - counts[g]:ends[g]]

    return members


def blob_weights(
    proj: np.ndarray, bid: np.ndarray, bcls: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel chroma along its blob's class, coverage weight, and per-blob mass."""
    n = bcls.size
    pm = proj[np.arange(bid.size), bcls[bid]]
    scale = np.maximum(group_scale(pm, bid, n), 1e-6)
    wgt = np.clip(pm / scale[bid], 0.0, 1.5)
    return pm, wgt, np.bincount(bid, weights=wgt, minlength=n)
