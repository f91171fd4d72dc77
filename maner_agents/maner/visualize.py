"""Heatmap overlays of MANER decisions (Q_pick, Q_feas, Q_qual, Q_place and the k regions).

Every function returns ``uint8`` RGB images; nothing is shown or written. Heatmaps live on the
``H_l x W_l`` patch grid; they are upsampled to the image with nearest-neighbour interpolation
(one flat block per patch, as the networks score them), colour-mapped with an OpenCV colormap
and alpha-blended over the scene image.

>>> from maner_agents.maner.visualize import decision_panel          # doctest: +SKIP
>>> panel = decision_panel(policy.last_decision, obs["robot_0"]["current"])  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

__all__ = [
    "HEATMAP_NAMES",
    "decision_panel",
    "decision_tiles",
    "draw_regions",
    "label_panels",
    "overlay_heatmap",
]

#: Heatmaps of a :class:`~maner_agents.maner.policy.Decision`, in panel order.
HEATMAP_NAMES: tuple[str, ...] = ("q_pick", "q_feas", "q_qual", "q_place")


def _check_image(image: Any) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be an (H, W, 3) uint8 RGB array, got {img.dtype} {img.shape}")
    return img


def overlay_heatmap(image: np.ndarray, heatmap: np.ndarray, alpha: float = 0.5,
                    colormap: int = cv2.COLORMAP_JET, vmin: float | None = None,
                    vmax: float | None = None) -> np.ndarray:
    """Blend a patch heatmap over an image.

    Parameters
    ----------
    image : np.ndarray
        ``(H, W, 3)`` uint8 RGB.
    heatmap : np.ndarray
        ``(h, w)`` float scores (any range; NaN = transparent), upsampled to ``(H, W)`` by
        nearest neighbour.
    alpha : float
        Weight of the colour-mapped heatmap in ``[0, 1]``.
    colormap : int
        OpenCV colormap id.
    vmin, vmax : float, optional
        Score range mapped to the colormap (default: the heatmap's finite min and max).

    Returns
    -------
    np.ndarray
        ``(H, W, 3)`` uint8 RGB.

    Raises
    ------
    ValueError
        On a bad image, a non-2-D heatmap or ``alpha`` outside ``[0, 1]``.
    """
    img = _check_image(image)
    hm = np.asarray(heatmap, dtype=np.float64)
    if hm.ndim != 2 or hm.size == 0:
        raise ValueError(f"heatmap must be a non-empty 2-D array, got shape {hm.shape}")
    if not (0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha must be in [0, 1], got {alpha!r}")
    finite = np.isfinite(hm)
    if vmin is not None:
        lo = float(vmin)
    else:
        lo = float(np.min(hm[finite])) if finite.any() else 0.0
    if vmax is not None:
        hi = float(vmax)
    else:
        hi = float(np.max(hm[finite])) if finite.any() else 1.0
    scale = (hm - lo) / (hi - lo) if hi > lo else np.zeros_like(hm)
    u8 = np.clip(np.nan_to_num(scale, nan=0.0) * 255.0, 0, 255).astype(np.uint8)
    h, w = img.shape[:2]
    big = cv2.resize(u8, (w, h), interpolation=cv2.INTER_NEAREST)
    mask = cv2.resize(finite.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    colour = cv2.cvtColor(cv2.applyColorMap(big, colormap), cv2.COLOR_BGR2RGB)
    blend = cv2.addWeighted(img, 1.0 - alpha, colour, alpha, 0.0)
    return np.where(mask[..., None], blend, img).astype(np.uint8)


def _robot_rgb(r: int) -> tuple[int, int, int]:
    from maner_env.palette import ROBOT_ID_RGB

    return tuple(int(c) for c in ROBOT_ID_RGB[r % len(ROBOT_ID_RGB)])  # type: ignore[return-value]


def draw_regions(image: np.ndarray, decision: Any, robots: list[int] | None = None,
                 camera: Any = None) -> np.ndarray:
    """Mark each robot's regions (k-means centres ``+``, snapped place points ``o``, the chosen
    one filled) and its pick -> place arrow, in the robot's ring colour.

    Parameters
    ----------
    image : np.ndarray
        ``(S, S, 3)`` uint8 image in the camera's pixel frame (e.g. ``Z_t`` or an overlay).
    decision : Decision
        :attr:`ManerPolicy.last_decision`.
    robots : list of int, optional
        Robots to draw (default all).
    camera : Camera, optional
        World -> pixel mapping (default: the decision's perception camera).

    Returns
    -------
    np.ndarray
        A new ``(S, S, 3)`` uint8 image.
    """
    out = _check_image(image).copy()
    cam = camera if camera is not None else decision.estimate.camera
    scale = out.shape[1] / float(cam.image_size)
    sel = range(len(decision.robots)) if robots is None else robots
    rad = max(2, int(round(4 * scale)))
    for r in sel:
        rd = decision.robots[r]
        colour = _robot_rgb(rd.robot)
        for c in np.asarray(rd.region_centers).reshape(-1, 2):
            u, v = (cam.world_to_pixel(c) * scale).astype(int)
            cv2.drawMarker(out, (int(u), int(v)), colour, cv2.MARKER_CROSS, 3 * rad, 1)
        for j, p in enumerate(np.asarray(rd.place_xy).reshape(-1, 2)):
            u, v = (cam.world_to_pixel(p) * scale).astype(int)
            cv2.circle(out, (int(u), int(v)), rad, colour, -1 if rd.chosen == j else 1,
                       cv2.LINE_AA)
        if rd.chosen is not None and rd.object_uv is not None:
            a = tuple(int(x) for x in np.asarray(rd.object_uv) * scale)
            b = tuple(int(x) for x in cam.world_to_pixel(rd.place_xy[rd.chosen]) * scale)
            cv2.arrowedLine(out, a, b, colour, 1, cv2.LINE_AA, tipLength=0.2)
    return out


def _combined(decision: Any, name: str, robots: list[int] | None) -> np.ndarray | None:
    """Per-patch maximum over the selected robots of one heatmap (None if absent)."""
    maps = getattr(decision, name)
    if maps is None:
        return None
    maps = np.asarray(maps, dtype=np.float64)
    idx = list(range(len(maps))) if robots is None else list(robots)
    if name != "q_pick":  # only robots that picked an object have place heatmaps
        idx = [r for r in idx if decision.robots[r].object_index is not None]
    idx = [r for r in idx if not np.isnan(maps[r]).any()]  # NaN: not evaluated
    if not idx:
        return None
    return maps[idx].max(axis=0)


def decision_tiles(decision: Any, image: np.ndarray, robots: list[int] | None = None,
                   alpha: float = 0.55) -> dict[str, np.ndarray]:
    """One overlay per heatmap of a decision (maximum over ``robots``).

    Parameters
    ----------
    decision : Decision
        :attr:`ManerPolicy.last_decision`.
    image : np.ndarray
        ``(S, S, 3)`` uint8 scene image (``Z_t``).
    robots : list of int, optional
        Robots whose heatmaps are combined (default all).
    alpha : float
        Heatmap weight of the blend.

    Returns
    -------
    dict
        ``{name: (S, S, 3) uint8}`` for each of :data:`HEATMAP_NAMES`; a heatmap the variant
        does not compute (e.g. ``q_pick`` of ``no-pick``, or one the decision did not evaluate,
        see ``ManerPolicyConfig.full_heatmaps``) is the plain image. ``q_place`` also
        shows the regions (:func:`draw_regions`).
    """
    img = _check_image(image)
    out = {}
    for name in HEATMAP_NAMES:
        hm = _combined(decision, name, robots)
        tile = img.copy() if hm is None else overlay_heatmap(img, hm, alpha)
        if name == "q_place":
            tile = draw_regions(tile, decision, robots)
        out[name] = tile
    return out


def decision_panel(decision: Any, image: np.ndarray, robots: list[int] | None = None,
                   size: int | None = None, alpha: float = 0.55,
                   labels: bool = True) -> np.ndarray:
    """A 2 x 2 panel of :func:`decision_tiles` (Q_pick | Q_feas / Q_qual | Q_place + regions).

    Parameters
    ----------
    decision : Decision
    image : np.ndarray
        ``(S, S, 3)`` uint8 scene image.
    robots : list of int, optional
        Robots whose heatmaps are combined (default all).
    size : int, optional
        Side of the square panel in pixels (default ``S``; each tile is ``size // 2``).
    alpha : float
        Heatmap weight.
    labels : bool
        Write each tile's name in its corner.

    Returns
    -------
    np.ndarray
        ``(size, size, 3)`` uint8.
    """
    img = _check_image(image)
    side = img.shape[0] if size is None else int(size)
    if side < 2:
        raise ValueError(f"size must be >= 2 pixels, got {size!r}")
    half = side // 2
    tiles = decision_tiles(decision, img, robots, alpha)
    small = []
    for name in HEATMAP_NAMES:
        t = cv2.resize(tiles[name], (half, half), interpolation=cv2.INTER_AREA)
        if labels:
            cv2.putText(t, name.replace("q_", "Q_"), (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (255, 255, 255), 1, cv2.LINE_AA)
        small.append(t)
    panel = np.zeros((side, side, 3), dtype=np.uint8)
    panel[:half, :half] = small[0]
    panel[:half, half:2 * half] = small[1]
    panel[half:2 * half, :half] = small[2]
    panel[half:2 * half, half:2 * half] = small[3]
    return panel


def label_panels(frame: np.ndarray, names: list[str] | tuple[str, ...],
                 separator: int | None = None) -> np.ndarray:
    """Write a name in the top-left corner of each square panel of a side-by-side frame.

    The frame is ``len(names)`` square panels of side ``H`` (the frame's height) in a row,
    separated by columns of ``separator`` pixels (default: whatever width is left over, split
    evenly), e.g. ``Z_t | Z_T`` from :meth:`maner_env.render.SceneRenderer.side_by_side` with
    ``("current", "target")``. White text on a dark box in the bottom-left corner of each
    panel (clear of the heatmap tiles' own top-left names), scaled to the panel size.

    Returns
    -------
    np.ndarray
        A labelled copy of ``frame``.

    Raises
    ------
    ValueError
        On a bad frame, no names, or panels that do not fit the frame's width.
    """
    img = _check_image(frame).copy()
    h, w = img.shape[:2]
    n = len(names)
    if n < 1:
        raise ValueError("names must hold at least one panel name")
    spare = w - n * h
    if spare < 0 or (separator is not None and separator * (n - 1) != spare):
        raise ValueError(f"a {w} px wide frame does not hold {n} panels of {h} px"
                         + ("" if separator is None else f" with {separator} px separators"))
    gap = spare // (n - 1) if n > 1 else 0
    font_scale = max(0.3, 0.7 * h / 480.0)
    thick = max(1, int(round(1.5 * h / 480.0)))
    pad = max(2, h // 120)
    for k, name in enumerate(names):
        (tw, th), base = cv2.getTextSize(str(name), cv2.FONT_HERSHEY_SIMPLEX, font_scale, thick)
        x0 = k * (h + gap)
        y1 = h - 1
        y0 = max(0, y1 - th - base - 2 * pad)
        cv2.rectangle(img, (x0, y0), (min(w - 1, x0 + tw + 2 * pad), y1), (30, 30, 30), -1)
        cv2.putText(img, str(name), (x0 + pad, y1 - base - pad), cv2.FONT_HERSHEY_SIMPLEX,
                    font_scale, (255, 255, 255), thick, cv2.LINE_AA)
    return img
