"""Classical perception ``Φ_seg``: objects, robots, obstacles and free space from a top-down image.

The paper (III-A) runs an instance-segmentation network on the bird's-eye images; this module
does the same job on the package's rendered images (:mod:`maner_env.render`) with a classical
colour pipeline, accurate and fast enough that perception is never why a policy fails:

1. **Denoise** (automatic): the pixel-noise level is estimated from horizontal differences of
   the image (robust MAD); above :attr:`PerceptionConfig.denoise_above` a Gaussian blur is
   applied first (centroids of blurred discs are unbiased).
2. **Chroma**: the floor, the obstacles and the robot bodies are (nearly) achromatic, objects
   and robot ID rings are saturated. Each pixel's opponent-colour vector
   ``(a, b) = (R - (G + B) / 2, sqrt(3) / 2 * (G - B))`` is zero for any grey and scales
   *linearly* with a disc's coverage of an anti-aliased pixel, whatever the grey behind it.
   Its projection on the class direction, normalised by the blob's interior value, is the
   pixel's coverage, so centroids (coverage-weighted) are sub-pixel and blob masses count
   objects; everything is invariant to the floor grey (128-255) and to global lighting.
3. **Components**: ``cv2.connectedComponents`` on the saturated mask; each pixel's hue angle
   is classified to the nearest palette colour (3 object classes + the robots' ring colours).
   Ring-coloured pixels count as a ring only with a ring's mass in their component (otherwise
   they are object pixels whose hue drifted, or the mixed edge between a red and a green
   object, which looks amber). Components holding several significant object classes (e.g. a
   red and a green object touching) are split by class, then by connectivity.
4. **Robots**: ring-coloured blobs with at least :attr:`PerceptionConfig.min_ring_mass` of the
   ring's area. Centre = coverage-weighted centroid of the annulus (the heading tick inside the
   ring is excluded), heading = direction of the tick pixels.
5. **Objects**: every other blob; pixels inside a found robot's body are dropped (objects
   never lie under robots). A blob's object count starts from ``mass / single-object mass``
   (the unit mass is the median over blobs that are clearly single discs); blobs of several
   touching discs are split by a weighted k-means on pixel coordinates seeded at the maxima of
   the distance transform, trying the mass count +-1 (wider under blur) and the number of
   maxima, and keeping the count whose re-rendering (discs of the known radius, blurred by the
   blur measured on the single discs and the ID rings) best explains the blob. For equal
   touching discs the k-means cut is the tangent line, so centres stay sub-pixel; dense packs
   of 25+ touching objects are resolved on clean images.
6. **Obstacles**: dark achromatic pixels, below half-way between the obstacle grey and the
   floor brightness (a quadratic fit when the lighting is uneven), minus the robot discs.
   ``blocked`` (``B_t`` of paper III-B) = obstacles | object pixels (coverage >= 1/2); robots
   are **not** counted as blocked (the paper counts static obstacles and objects; use
   :attr:`SceneEstimate.robot_mask` to add them).

Cost is bounded on any uint8 image: at most :attr:`PerceptionConfig.max_components` components
(the largest) are considered, a blob heavier than :attr:`PerceptionConfig.max_blob_objects`
objects is not split (reported blocked), and an image whose blobs hold more than
:attr:`PerceptionConfig.max_objects` objects is not a scene (no objects, blobs blocked). A robot
whose heading tick cannot be measured is not found, so found robots never have a NaN pose.
Images smaller than :data:`MIN_IMAGE_SIZE` pixels raise ``ValueError``. The blob grouping and
splitting live in :mod:`maner_agents.perception_blobs`.

Accuracy and speed are measured by ``benchmarks/perception.py`` (1,000 randomized scenes and
every image-side noise knob).

The camera comes from the env's reset infos (``infos[agent]["camera"]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from maner_agents.perception_blobs import (
    blob_weights,
    blobs,
    group_scale,
    members_of,
    split_blob,
)
from maner_env.camera import Camera
from maner_env.palette import OBJECT_CLASS_RGB, OBSTACLE_RGB, ROBOT_ID_RGB
from maner_env.render import (
    ROBOT_RING_INNER_FRAC,
    ROBOT_RING_OUTER_FRAC,
    ROBOT_TICK_HALF_WIDTH_FRAC,
)
from maner_env.robot import DEFAULT_ROBOT, RobotSpec

__all__ = ["PerceptionConfig", "SceneEstimate", "perceive", "perceive_target", "opponent"]

_SQ3_2 = float(np.sqrt(3.0) / 2.0)

#: Smallest image side perception accepts (the renderer's minimum).
MIN_IMAGE_SIZE = 8
_N_CLASSES = len(OBJECT_CLASS_RGB)


def opponent(rgb: np.ndarray) -> np.ndarray:
    """Opponent-colour vector ``(a, b)`` of RGB values ``(..., 3)`` (zero for every grey).

    ``a = R - (G + B) / 2``, ``b = sqrt(3)/2 * (G - B)``; its angle is the hue, its length the
    chroma, and both are linear in alpha-blending with any grey.
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    a = rgb[..., 0] - 0.5 * (rgb[..., 1] + rgb[..., 2])
    b = _SQ3_2 * (rgb[..., 1] - rgb[..., 2])
    return np.stack([a, b], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class PerceptionConfig:
    """Thresholds of the classical pipeline (defaults work for every render setting).

    Attributes
    ----------
    chroma_threshold : float
        Minimum max-minus-min channel spread (grey levels) of a pixel to count as saturated
        (at the minimum; raised automatically to ``noise_factor`` times the residual noise).
    noise_factor : float
        Saturation threshold in units of the (post-denoise) estimated pixel-noise std.
    denoise_above : float
        Estimated pixel-noise std (grey levels) above which the image is blurred first.
    denoise_sigma : float or None
        Sigma in pixels of that blur; ``None`` scales it with the noise (1.0 up to std 10,
        1.5 up to 30, 2.0 above).
    min_object_mass : float
        Blobs lighter than this fraction of one object's area are discarded as noise.
    min_ring_mass : float
        A ring-coloured blob is a robot only if its mass is at least this fraction of the
        ring's area (otherwise it is an object of the nearest object colour).
    split_class_mass : float
        A second colour class inside one blob is split off only if it holds at least this
        fraction of one object's area.
    kmeans_iters : int
        Maximum Lloyd iterations when splitting touching same-colour objects.
    max_components : int
        At most this many saturated connected components are considered, the largest first
        (a rendered scene has one per object group and robot ring; a random or saturated
        image has thousands, whose smallest are dropped), which bounds the cost of any image.
    max_blob_objects : int
        A blob holding the mass of more objects than this is not split into objects (the
        env has at most 32; the k-means split costs pixels x objects): it is reported as
        blocked space and no object (an all-red image gives no objects, not 2,418).
    max_objects : int
        When the blobs together hold more objects than this (8x the env's maximum), the image
        is not a rendered scene: no objects are reported and every object-coloured blob is
        blocked (robots are still looked for).
    """

    chroma_threshold: float = 24.0
    noise_factor: float = 4.0
    denoise_above: float = 2.0
    denoise_sigma: float | None = None
    min_object_mass: float = 0.35
    min_ring_mass: float = 0.45
    split_class_mass: float = 0.3
    kmeans_iters: int = 30
    max_components: int = 512
    max_blob_objects: int = 64
    max_objects: int = 256

    def __post_init__(self) -> None:
        for name in ("chroma_threshold", "noise_factor", "denoise_above", "min_object_mass",
                     "min_ring_mass", "split_class_mass"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"PerceptionConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.denoise_sigma is not None and not (self.denoise_sigma > 0):
            raise ValueError(
                f"PerceptionConfig.denoise_sigma must be None or > 0, got {self.denoise_sigma!r}"
            )
        for name in ("kmeans_iters", "max_components", "max_blob_objects", "max_objects"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"PerceptionConfig.{name} must be an int >= 1, got {v!r}")


DEFAULT_PERCEPTION = PerceptionConfig()


@dataclass(frozen=True)
class SceneEstimate:
    """What perception sees in one image; names mirror :class:`maner_env.scene.Scene`.

    For a target image (:func:`perceive_target`) the objects are the targets and there are no
    robots.

    Attributes
    ----------
    object_positions : np.ndarray
        ``(N, 2)`` float64 object centres in world metres.
    object_colors : np.ndarray
        ``(N,)`` int64 colour class (index into :data:`maner_env.palette.COLOR_NAMES`).
    object_pixels : np.ndarray
        ``(N, 2)`` float64 sub-pixel centroids ``(u, v)`` (pixel ``(c, r)`` centred at
        ``(c + .5, r + .5)``).
    object_mass : np.ndarray
        ``(N,)`` float64 coverage-weighted area of each object in pixels (~``pi r_px^2``).
    object_labels : np.ndarray
        ``(H, W)`` int32 label image: ``i + 1`` on pixels of object ``i`` (any coverage), 0
        elsewhere. :meth:`object_mask` gives one object's mask.
    robot_positions : np.ndarray
        ``(M, 2)`` float64 robot centres in metres, in robot-index (ring colour) order; a NaN
        row for a robot not found. ``M`` is ``n_robots`` when given, else one more than the
        highest ring index found.
    robot_headings : np.ndarray
        ``(M,)`` float64 headings in radians (world frame), NaN where not found.
    robot_pixels : np.ndarray
        ``(M, 2)`` float64 robot centres ``(u, v)`` in pixels (NaN where not found).
    robot_found : np.ndarray
        ``(M,)`` bool.
    robot_mask : np.ndarray
        ``(H, W)`` bool discs of the found robots.
    obstacle_mask : np.ndarray
        ``(H, W)`` bool static obstacles (coverage >= 1/2).
    blocked : np.ndarray
        ``(H, W)`` bool occupancy image ``B_t``: obstacles | objects; robots not included.
    floor_gray : float
        Estimated median floor brightness.
    noise_std : float
        Estimated pixel-noise std of the input image (grey levels).
    camera : Camera
        The camera used for pixel -> world.
    """

    object_positions: np.ndarray
    object_colors: np.ndarray
    object_pixels: np.ndarray
    object_mass: np.ndarray
    object_labels: np.ndarray
    robot_positions: np.ndarray
    robot_headings: np.ndarray
    robot_pixels: np.ndarray
    robot_found: np.ndarray
    robot_mask: np.ndarray
    obstacle_mask: np.ndarray
    blocked: np.ndarray
    floor_gray: float
    noise_std: float
    camera: Camera = field(repr=False)

    @property
    def n_objects(self) -> int:
        """Number of objects found."""
        return int(self.object_positions.shape[0])

    @property
    def n_robots(self) -> int:
        """Length of the robot arrays (found or not)."""
        return int(self.robot_positions.shape[0])

    def object_mask(self, i: int) -> np.ndarray:
        """``(H, W)`` bool mask of object ``i``."""
        if not (0 <= i < self.n_objects):
            raise ValueError(f"i must be in [0, {self.n_objects - 1}], got {i}")
        return self.object_labels == (i + 1)

    def objects_of_color(self, color: int) -> np.ndarray:
        """Indices of the objects of colour class ``color``."""
        return np.flatnonzero(self.object_colors == color)


# ============================================================================ helpers
def _check_image(image: object, camera: Camera, name: str) -> np.ndarray:
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a maner_env.camera.Camera, got {type(camera).__name__}")
    if not isinstance(image, np.ndarray):
        raise ValueError(
            f"{name} must be a numpy uint8 (H, W, 3) array, got {type(image).__name__}"
        )
    if image.dtype != np.uint8:
        raise ValueError(f"{name} must have dtype uint8, got {image.dtype}")
    s = camera.image_size
    if image.shape != (s, s, 3):
        raise ValueError(
            f"{name} must have shape ({s}, {s}, 3) (camera.image_size = {s}), got {image.shape}"
        )
    if s < MIN_IMAGE_SIZE:
        raise ValueError(f"{name} must be at least {MIN_IMAGE_SIZE} x {MIN_IMAGE_SIZE} pixels "
                         f"(as the renderer draws them), got {image.shape}")
    return np.ascontiguousarray(image)


def _estimate_noise(image: np.ndarray) -> float:
    """Robust pixel-noise std (grey levels) from horizontal differences of the green channel.

    The median absolute difference of neighbouring pixels (interpolated within its histogram
    bin) is dominated by flat floor/obstacle areas; edges are outliers that it ignores.
    """
    g = np.ascontiguousarray(image[::6, :, 1])
    d = cv2.absdiff(g[:, 1:], g[:, :-1])
    hist = np.bincount(d.ravel(), minlength=256).astype(np.float64) / d.size
    cdf = np.cumsum(hist)
    k = int(np.searchsorted(cdf, 0.5))
    below = cdf[k - 1] if k > 0 else 0.0
    lo, width = (k - 0.5, 1.0) if k > 0 else (0.0, 0.5)
    med = lo + width * (0.5 - below) / max(hist[k], 1e-12)
    return float(1.4826 * med / np.sqrt(2.0))


def _floor_level(v: np.ndarray, chroma: np.ndarray) -> tuple[np.ndarray | float, float]:
    """Floor brightness: a scalar for a uniform floor, else a quadratic fit ``(H, W)`` map.

    Fitted to the brightness ``V`` of achromatic bright pixels on a coarse subsample (the
    floor dominates them), with one round of outlier rejection. Returns ``(level, median)``.
    """
    h, w = v.shape
    step = max(min(h, w) // 60, 1)
    vs = v[::step, ::step].astype(np.float32).ravel()
    cs = chroma[::step, ::step].ravel()
    achrom = cs < 16
    med = float(np.median(vs[achrom])) if achrom.sum() >= 12 else float(np.median(vs))
    keep = achrom & (vs > 0.6 * med)
    z = vs[keep]
    if z.size < 12:
        return med, med
    lo, hi = np.percentile(z, [5, 95])
    if hi - lo <= 6 + 0.03 * med:
        return float(np.median(z)), float(np.median(z))
    rr, cc = np.divmod(np.flatnonzero(keep), (w + step - 1) // step)
    x = (cc * step + 0.5) / w - 0.5
    y = (rr * step + 0.5) / h - 0.5
    for _ in range(2):
        a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
        coef = np.linalg.solve(a.T @ a + 1e-9 * np.eye(6), a.T @ z)
        resid = np.abs(z - a @ coef)
        good = resid < 3.0 * np.median(resid) + 4.0
        if good.sum() < 12:
            break
        x, y, z = x[good], y[good], z[good]
    n = 32
    gy, gx = (np.mgrid[0:n, 0:n] + 0.5) / n - 0.5
    small = (coef[0] + coef[1] * gx + coef[2] * gy + coef[3] * gx * gx + coef[4] * gx * gy
             + coef[5] * gy * gy).astype(np.float32)
    if float(np.ptp(small)) <= 4 + 0.03 * med:
        # The spread came from edges (e.g. blurred obstacle borders), not from the lighting.
        return float(np.median(z)), float(np.median(z))
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR), float(np.median(z))


def _robot_pose(
    x: np.ndarray, wgt: np.ndarray, r_in: float, r_tick: float, rot: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray]:
    """Ring centre (coverage-weighted annulus centroid, tick excluded), world heading, and
    the unit tick direction in the image (zeros when no tick is visible)."""
    u, v = x[:, 0], x[:, 1]
    wsum = wgt.sum()
    cu, cv = float(wgt @ u) / wsum, float(wgt @ v) / wsum
    for _ in range(3):
        wa = wgt * (((u - cu) ** 2 + (v - cv) ** 2) >= r_in * r_in)
        m = wa.sum()
        if m <= 0:
            break
        nu, nv = float(wa @ u) / m, float(wa @ v) / m
        done = abs(nu - cu) + abs(nv - cv) < 1e-3
        cu, cv = nu, nv
        if done:
            break
    wt = wgt * (((u - cu) ** 2 + (v - cv) ** 2) < r_tick * r_tick)
    heading = float("nan")
    d_unit = np.zeros(2)
    d_img = np.array([wt @ (u - cu), wt @ (v - cv)])
    norm = float(np.hypot(*d_img))
    if norm > 0:
        d_unit = d_img / norm
        d_world = d_img @ rot  # inverse of the camera rotation (orthonormal)
        heading = float(np.arctan2(d_world[1], d_world[0]))
    return np.array([cu, cv]), heading, d_unit


def _robust_blur(estimates: np.ndarray, r_obj: float) -> float:
    """Median of the finite blur-variance estimates, clipped to ``[0, 4 r_obj^2]`` (0 if none)."""
    bv = np.asarray(estimates, dtype=np.float64)
    bv = bv[np.isfinite(bv)]
    return float(np.clip(np.median(bv), 0.0, 4.0 * r_obj**2)) if bv.size else 0.0


def _ring_blur_var(
    x: np.ndarray, wgt: np.ndarray, c: np.ndarray, d_unit: np.ndarray, r_in: float,
    r_out: float, half_width: float,
) -> float:
    """Blur variance (px^2) of the image measured on one ID ring: the radial variance of the
    ring's coverage minus that of the sharp annulus (the tick's strip is left out)."""
    dx = x - c
    along = dx @ d_unit
    across = np.abs(dx @ np.array([-d_unit[1], d_unit[0]]))
    keep = ~((along > 0) & (across < half_width + 2.5)) if d_unit.any() else np.ones(len(x), bool)
    rho = np.hypot(dx[keep, 0], dx[keep, 1])
    wk = wgt[keep]
    if wk.sum() <= 0:
        return float("nan")
    mean = (rho * wk).sum() / wk.sum()
    var = ((rho - mean) ** 2 * wk).sum() / wk.sum()
    e1 = 2 * (r_out**3 - r_in**3) / (3 * (r_out**2 - r_in**2))
    e2 = (r_out**2 + r_in**2) / 2
    return float(var - (e2 - e1 * e1) - 1.0 / 12.0)


# ============================================================================ main entry
def perceive(
    image: np.ndarray,
    camera: Camera,
    *,
    n_robots: int | None = None,
    robot: RobotSpec = DEFAULT_ROBOT,
    config: PerceptionConfig = DEFAULT_PERCEPTION,
) -> SceneEstimate:
    """Segment a top-down image into objects, robots, obstacles and free space.

    Parameters
    ----------
    image : np.ndarray
        ``(S, S, 3)`` uint8 RGB image with ``S = camera.image_size`` (``Z_t`` or ``Z_T``).
    camera : Camera
        Pixel <-> world calibration (from the env's reset infos).
    n_robots : int, optional
        Number of robots in the arena: only the first ``n_robots`` ring colours are
        candidates and the robot arrays have this length. ``None`` looks for every ring colour
        of :data:`~maner_env.palette.ROBOT_ID_RGB` (arrays as long as the highest ring found).
        ``0`` for target images.
    robot : RobotSpec
        Robot and object radii (defaults: :data:`maner_env.robot.DEFAULT_ROBOT`).
    config : PerceptionConfig
        Pipeline thresholds.

    Returns
    -------
    SceneEstimate

    Raises
    ------
    ValueError
        If ``image`` is not a ``(S, S, 3)`` uint8 array matching ``camera.image_size``, or
        ``n_robots`` is not in ``[0, len(ROBOT_ID_RGB)]``.
    """
    img = _check_image(image, camera, "image")
    if n_robots is None:
        n_ring = len(ROBOT_ID_RGB)
    else:
        if isinstance(n_robots, bool) or int(n_robots) != n_robots or not (
            0 <= int(n_robots) <= len(ROBOT_ID_RGB)
        ):
            raise ValueError(
                f"n_robots must be None or an int in [0, {len(ROBOT_ID_RGB)}], got {n_robots!r}"
            )
        n_ring = int(n_robots)
    h, w = img.shape[:2]
    ppm = camera.pixels_per_meter
    r_obj = robot.object_radius * ppm
    r_rob = robot.radius * ppm
    m_obj = np.pi * r_obj**2
    r_in, r_out = ROBOT_RING_INNER_FRAC * r_rob, ROBOT_RING_OUTER_FRAC * r_rob
    m_ring = np.pi * (r_out**2 - r_in**2)
    r_tick = r_in - max(1.0, ROBOT_TICK_HALF_WIDTH_FRAC * r_rob)

    # 1. denoise ----------------------------------------------------------------------------
    noise = _estimate_noise(img)
    work = img
    resid = noise
    if noise > config.denoise_above:
        sigma = config.denoise_sigma or (1.0 if noise <= 10 else 1.5 if noise <= 30 else 2.0)
        work = cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma,
                                borderType=cv2.BORDER_REFLECT)
        resid = noise / (2 * np.sqrt(np.pi) * sigma)

    # 2. chroma, saturated mask ---------------------------------------------------------------
    ch = cv2.split(work)
    vmax = cv2.max(cv2.max(ch[0], ch[1]), ch[2])
    chroma = cv2.subtract(vmax, cv2.min(cv2.min(ch[0], ch[1]), ch[2]))
    # The max-min spread of pure noise on grey has std ~1.7x the per-channel noise.
    thr = max(config.chroma_threshold, config.noise_factor * 1.7 * resid)
    sat = (chroma > thr).view(np.uint8)
    if noise > config.denoise_above:
        # Noise speckles (e.g. where a bright floor clips a channel) are a pixel or two wide;
        # a 3x3 opening removes them and keeps every disc (objects are ~10 px across).
        sat = cv2.morphologyEx(sat, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))

    # 3. components, per-pixel classes, single-class blobs -----------------------------------
    pts = cv2.findNonZero(sat)
    palette = np.asarray(list(OBJECT_CLASS_RGB) + list(ROBOT_ID_RGB[:n_ring]), np.float32)
    dirs = _unit(opponent(palette))  # (C, 2)
    if pts is None:
        xs = ys = np.zeros(0, np.int64)
        proj = np.zeros((0, dirs.shape[0]), np.float32)
        bid, bcls = np.zeros(0, np.int64), np.zeros(1, np.int64)
    else:
        pts = pts.reshape(-1, 2)
        xs, ys = pts[:, 0].astype(np.int64), pts[:, 1].astype(np.int64)
        n_lab, labels = cv2.connectedComponents(sat, connectivity=8, ltype=cv2.CV_32S)
        if n_lab - 1 > config.max_components:
            # Keep the largest components (stable: ties by label), relabelled 1..max.
            area = np.bincount(labels[ys, xs], minlength=n_lab)[1:]
            kept = np.sort(np.argsort(-area, kind="stable")[:config.max_components]) + 1
            remap = np.zeros(n_lab, np.int32)
            remap[kept] = np.arange(1, kept.size + 1, dtype=np.int32)
            keep_px = remap[labels[ys, xs]] > 0
            xs, ys = xs[keep_px], ys[keep_px]
            labels = remap[labels]
            n_lab = kept.size + 1
        lab = labels[ys, xs]
        proj = opponent(work[ys, xs]) @ dirs.T  # (P, C) chroma along each class direction
        bid, bcls = blobs(lab, np.argmax(proj, axis=1), proj, xs, ys, n_lab,
                           config.split_class_mass * m_obj, config.min_ring_mass * m_ring)
    n_blob = bcls.size
    pm, wgt, mass = blob_weights(proj, bid, bcls)
    is_ring = bcls >= _N_CLASSES
    ring_ok = is_ring & (mass >= config.min_ring_mass * m_ring)
    small = is_ring & ~ring_ok
    if small.any():
        # Too small for a ring: an object whose hue drifted towards a ring colour.
        obj_sum = np.stack([np.bincount(bid, weights=proj[:, c], minlength=n_blob)
                            for c in range(_N_CLASSES)], axis=1)
        bcls = bcls.copy()
        bcls[small] = np.argmax(obj_sum[small], axis=1)
        pm, wgt, mass = blob_weights(proj, bid, bcls)

    # 4. robots: heaviest blob of each ring colour ---------------------------------------------
    n_out = n_ring
    ring_blob: dict[int, int] = {}
    for b in np.flatnonzero(ring_ok):
        rid = int(bcls[b]) - _N_CLASSES
        if rid not in ring_blob or mass[ring_blob[rid]] < mass[b]:
            ring_blob[rid] = int(b)
    if n_robots is None:
        n_out = max(ring_blob) + 1 if ring_blob else 0
    r_uv = np.full((n_out, 2), np.nan)
    r_head = np.full(n_out, np.nan)
    found = np.zeros(n_out, bool)
    rot = camera._rotation()
    rings: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for rid, b in ring_blob.items():
        idx = np.flatnonzero(bid == b)
        x = np.stack([xs[idx] + 0.5, ys[idx] + 0.5], axis=1).astype(np.float64)
        centre, heading, d_unit = _robot_pose(x, wgt[idx], r_in, r_tick, rot)
        if not (np.all(np.isfinite(centre)) and np.isfinite(heading)):
            continue  # no measurable heading tick (not a rendered robot): not found
        r_uv[rid], r_head[rid] = centre, heading
        found[rid] = True
        rings.append((x, wgt[idx], r_uv[rid], d_unit))
    centres = r_uv[found]

    # 5. objects: coverage weights, count per blob, k-means split -------------------------------
    keep = bcls[bid] < _N_CLASSES
    px = xs + 0.5
    py = ys + 0.5
    if centres.shape[0] and keep.any():
        # Objects never lie under robots: drop pixels inside a robot body.
        d2 = ((px[:, None] - centres[None, :, 0]) ** 2
              + (py[:, None] - centres[None, :, 1]) ** 2).min(1)
        keep &= d2 >= (r_rob - 1.0) ** 2
    sel_pix = np.flatnonzero(keep)
    oid = bid[sel_pix]
    pm_o = pm[sel_pix]
    scale_o = np.maximum(group_scale(pm_o, oid, n_blob), 1e-6)
    w_o = np.clip(pm_o / scale_o[oid], 0.0, 1.5)
    x_o, y_o = px[sel_pix], py[sel_pix]
    m = np.bincount(oid, weights=w_o, minlength=n_blob)
    msafe = np.maximum(m, 1e-12)
    cx = np.bincount(oid, weights=w_o * x_o, minlength=n_blob) / msafe
    cy = np.bincount(oid, weights=w_o * y_o, minlength=n_blob) / msafe
    dx, dy = x_o - cx[oid], y_o - cy[oid]
    sxx = np.bincount(oid, weights=w_o * dx * dx, minlength=n_blob) / msafe
    syy = np.bincount(oid, weights=w_o * dy * dy, minlength=n_blob) / msafe
    sxy = np.bincount(oid, weights=w_o * dx * dy, minlength=n_blob) / msafe
    lam = 0.5 * (sxx + syy) + np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
    valid = (bcls < _N_CLASSES) & (m > 0) & (m >= config.min_object_mass * m_obj)
    # Image blur (px^2), measured on the ID rings (radial spread of a known annulus) and on the
    # single discs (spatial trace = r^2/2 + 1/6 when sharp).
    ring_bv = np.array([_ring_blur_var(x, wr, c, d, r_in, r_out, ROBOT_TICK_HALF_WIDTH_FRAC * r_rob)
                        for x, wr, c, d in rings])
    ring_blur = _robust_blur(ring_bv, r_obj)
    # Unit mass of one object: the median over blobs that are clearly single discs (largest
    # spatial variance below that of two touching discs, given the blur); absorbs blur, which
    # spreads a disc's chroma so that its interior value (the coverage scale) is low.
    singles = valid & (lam < 2.5 * r_obj**2 / 4 + ring_blur)
    unit = float(np.median(m[singles])) if singles.sum() >= 3 else m_obj
    unit = float(np.clip(unit, 0.8 * m_obj, 2.5 * m_obj))
    k_blob = np.where(valid, np.maximum(np.rint(m / unit), 1), 0).astype(np.int64)
    # Blobs heavier than any scene's objects are not split (bounded cost); they are blocked.
    # So is everything when the blobs hold more objects than any scene: not a scene image.
    huge = k_blob > config.max_blob_objects
    if int(k_blob[~huge].sum()) > config.max_objects:
        huge = valid.copy()
    k_blob[huge] = 0

    one = np.flatnonzero(k_blob == 1)
    obj_uv = [np.stack([cx[one], cy[one]], axis=1)]
    obj_cls = [bcls[one]]
    obj_mass = [m[one]]
    blob_to_obj = np.full(n_blob, -1, np.int64)
    blob_to_obj[one] = np.arange(one.size)
    pobj = blob_to_obj[oid]
    n_obj = one.size
    iters = int(config.kmeans_iters)
    single_bv = ((sxx + syy)[singles] - r_obj**2 / 2 - 1.0 / 6.0) / 2
    blur_var = _robust_blur(np.concatenate([single_bv, ring_bv]), r_obj)
    lam1 = r_obj**2 / 4 + blur_var
    to_split = np.flatnonzero((k_blob > 1) | ((k_blob == 1) & (lam > 2.0 * lam1)))
    blob_pixels = members_of(oid, n_blob, to_split.size)
    for b in to_split:
        loc = blob_pixels(b)
        x = np.stack([x_o[loc], y_o[loc]], axis=1)
        wl = w_o[loc]
        assign = split_blob(x, wl, pm_o[loc], int(k_blob[b]), r_obj, blur_var, iters)
        k = int(assign.max()) + 1
        mj = np.bincount(assign, weights=wl, minlength=k)
        sx = np.bincount(assign, weights=wl * x[:, 0], minlength=k)
        sy = np.bincount(assign, weights=wl * x[:, 1], minlength=k)
        ok = (mj > 0) & (mj >= config.min_object_mass * unit)
        new_ids = np.full(k, -1, np.int64)
        new_ids[ok] = n_obj + np.arange(int(ok.sum()))
        n_obj += int(ok.sum())
        pobj[loc] = new_ids[assign]
        obj_uv.append(np.stack([sx[ok] / mj[ok], sy[ok] / mj[ok]], axis=1))
        obj_cls.append(np.full(int(ok.sum()), bcls[b]))
        obj_mass.append(mj[ok])
    uv = np.concatenate(obj_uv).reshape(-1, 2)
    colors = np.concatenate(obj_cls).astype(np.int64)
    masses = np.concatenate(obj_mass) * (m_obj / unit)

    # 6. obstacles, labels, occupancy ---------------------------------------------------------
    robot_mask = np.zeros((h, w), np.uint8)
    for c in centres:
        cv2.circle(robot_mask, (int(round((c[0] - 0.5) * 16)), int(round((c[1] - 0.5) * 16))),
                   int(round((r_rob + 0.5) * 16)), 1, -1, cv2.LINE_8, 4)
    robot_mask_b = robot_mask.view(bool)
    floor, floor_med = _floor_level(vmax, chroma)
    dark_thr = 0.5 * (floor + float(max(OBSTACLE_RGB)) * floor / max(floor_med, 1.0))
    if isinstance(dark_thr, np.ndarray):
        dark = vmax.astype(np.float32) < dark_thr
    else:
        dark = vmax < dark_thr
    obstacle = dark & (chroma <= thr)
    if centres.shape[0]:
        obstacle &= ~robot_mask_b

    labels_out = np.zeros((h, w), np.int32)
    blocked = obstacle.copy()
    on = pobj >= 0
    labels_out[ys[sel_pix[on]], xs[sel_pix[on]]] = (pobj[on] + 1).astype(np.int32)
    full = sel_pix[(on | huge[oid]) & (w_o >= 0.5)]
    blocked[ys[full], xs[full]] = True

    return SceneEstimate(
        object_positions=camera.pixel_to_world(uv) if uv.size else np.zeros((0, 2)),
        object_colors=colors,
        object_pixels=uv,
        object_mass=masses,
        object_labels=labels_out,
        robot_positions=camera.pixel_to_world(r_uv) if n_out else np.zeros((0, 2)),
        robot_headings=r_head,
        robot_pixels=r_uv,
        robot_found=found,
        robot_mask=robot_mask_b,
        obstacle_mask=obstacle,
        blocked=blocked,
        floor_gray=floor_med,
        noise_std=noise,
        camera=camera,
    )


def perceive_target(
    image: np.ndarray,
    camera: Camera,
    *,
    robot: RobotSpec = DEFAULT_ROBOT,
    config: PerceptionConfig = DEFAULT_PERCEPTION,
) -> SceneEstimate:
    """Perceive the target image ``Z_T``: the objects found are the targets.

    Same as :func:`perceive` with ``n_robots=0`` (the target image has no robots), so every
    saturated blob is an object: ``object_positions`` / ``object_colors`` of the result are the
    target positions and colours.
    """
    return perceive(image, camera, n_robots=0, robot=robot, config=config)
