"""Network inputs of Φ_pick, Φ_feas and Φ_qual at the network resolution (paper III-B).

One code path for inference and training: the policy feeds a perception estimate
(:class:`~maner_agents.perception.SceneEstimate`), data generation feeds the ground truth through
:func:`scene_view`, and both go through the same functions below, so the networks see the same
kind of input in both cases.

Geometry (:class:`NetGeometry`)
-------------------------------
* *Image pixels* ``(u, v)``: the observed ``S x S`` images (``S = camera.image_size``), pixel
  ``(c, r)`` covering ``[c, c + 1) x [r, r + 1)`` (see :mod:`maner_env.camera`).
* *Net pixels*: the network input of side ``H = net_size``; a net pixel covers
  ``S / H`` image pixels along each axis: ``uv_net = uv_img * H / S``.
* *Patches*: patch ``(i, j)`` (row ``i``, column ``j``, ``0 <= i, j < H_l = H / p``) covers net
  pixels ``[j p, (j + 1) p) x [i p, (i + 1) p)``, i.e. image pixels
  ``[j p S / H, (j + 1) p S / H) x [i p S / H, (i + 1) p S / H)``. Its centre is net pixel
  ``((j + .5) p, (i + .5) p)`` and world point ``camera.pixel_to_world(centre * S / H)``.
  Heatmaps ``Q[i, j]`` and labels are indexed the same way.

Channels (stored as in :mod:`maner_agents.maner.dataset`: images uint8, maps int8 via
:func:`~maner_agents.maner.networks.encode_map`)
---------------------------------------------------------------------------------------------
* **pick** (7): ``Z_t`` RGB, ``Z_T`` RGB (area-downsampled), ``M_r``: ``+1`` on the disc of the
  robot the input is for, ``-1`` on the discs of the other robots (discs of the robot radius),
  ``0`` elsewhere. Robots whose position is NaN (not found by perception) are left out.
* **feas** (2): ``B_t`` = fraction of blocked image pixels in each net pixel (obstacles and
  objects, robots not included -- the perception convention), and ``M_f``: ``+1`` on the disc
  of the object this robot picks, ``-1`` on the discs of the objects the other robots pick.
* **qual** (9): ``Z_t`` RGB, ``Z_T`` RGB, ``M_seg``: the picked object's segmentation mask as
  a *colour one-hot*: channel ``k`` holds the mask when the object's colour class is ``k``
  (index into :data:`maner_env.palette.COLOR_NAMES`), the other two channels are 0. The mask is
  area-downsampled and rescaled so that its peak is 1, so a 0.1 m object stays visible at low
  resolution.
  With ``NetConfig.class_channels`` (the ``cpu`` preset) the network itself appends two more,
  not stored: the colour filter of ``Z_T`` and of ``Z_t`` for ``M_seg``'s class
  (:func:`~maner_agents.maner.networks.class_filter`); not in the paper's input set.

Object discs in ``M_f`` are drawn with radius ``max(object_radius, MIN_MARKER_RADIUS_PX)`` (net
pixels) so that they never vanish at the ``cpu`` preset's 96 x 96 resolution. A net pixel is in
a disc when its centre is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
import torch

from maner_env.camera import Camera
from maner_env.palette import COLOR_NAMES
from maner_env.robot import DEFAULT_ROBOT, RobotSpec
from maner_env.scene import Scene

from .config import NetConfig
from .networks import encode_map, normalize_input

__all__ = [
    "MIN_MARKER_RADIUS_PX",
    "GroundTruthView",
    "NetGeometry",
    "NetInput",
    "SceneView",
    "disc_map",
    "downsample_image",
    "downsample_mask",
    "feas_input",
    "feas_qual_inputs_for_view",
    "net_images",
    "object_disc_mask",
    "pick_input",
    "pick_inputs_for_view",
    "qual_input",
    "scene_blocked_image",
    "scene_view",
]

#: Smallest radius (net pixels) of an object marker disc in ``M_f``.
MIN_MARKER_RADIUS_PX: float = 1.5


# ============================================================================ geometry
@dataclass(frozen=True)
class NetGeometry:
    """Mapping between world metres, image pixels, net pixels and heatmap patches.

    Parameters
    ----------
    camera : Camera
        Calibration of the observed images (``camera.image_size`` = image side ``S``).
    net_size : int
        Side ``H`` of the network input (``NetConfig.image_size``).
    patch_size : int
        Patch side ``p`` in net pixels (``NetConfig.patch_size``); must divide ``net_size``.

    Raises
    ------
    ValueError
        If ``net_size`` or ``patch_size`` is not a positive int or ``p`` does not divide ``H``.
    """

    camera: Camera
    net_size: int
    patch_size: int

    def __post_init__(self) -> None:
        if not isinstance(self.camera, Camera):
            raise ValueError(f"camera must be a Camera, got {type(self.camera).__name__}")
        for name in ("net_size", "patch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if self.net_size % self.patch_size:
            raise ValueError(
                f"patch_size ({self.patch_size}) must divide net_size ({self.net_size})"
            )

    @classmethod
    def from_config(cls, camera: Camera, net: NetConfig) -> NetGeometry:
        """Geometry of a network with config ``net`` looking at images from ``camera``."""
        return cls(camera, int(net.image_size), int(net.patch_size))

    @property
    def grid_size(self) -> int:
        """Heatmap side ``H_l = H / p``."""
        return self.net_size // self.patch_size

    @property
    def net_per_image(self) -> float:
        """Net pixels per image pixel (``H / S``)."""
        return self.net_size / self.camera.image_size

    @property
    def net_pixels_per_meter(self) -> float:
        """Net pixels per metre."""
        return self.camera.pixels_per_meter * self.net_per_image

    # -- points -------------------------------------------------------------------------------
    def world_to_net(self, xy: np.ndarray) -> np.ndarray:
        """World points ``(..., 2)`` -> continuous net-pixel coordinates ``(u, v)``."""
        return self.camera.world_to_pixel(xy) * self.net_per_image

    def net_to_world(self, uv: np.ndarray) -> np.ndarray:
        """Continuous net-pixel coordinates ``(..., 2)`` -> world metres."""
        return self.camera.pixel_to_world(np.asarray(uv, dtype=np.float64) / self.net_per_image)

    def pixel_to_net(self, uv: np.ndarray) -> np.ndarray:
        """Image-pixel coordinates -> net-pixel coordinates."""
        return np.asarray(uv, dtype=np.float64) * self.net_per_image

    def net_to_pixel(self, uv: np.ndarray) -> np.ndarray:
        """Net-pixel coordinates -> image-pixel coordinates."""
        return np.asarray(uv, dtype=np.float64) / self.net_per_image

    # -- patches ------------------------------------------------------------------------------
    def patch_of_pixel(self, uv: np.ndarray) -> np.ndarray:
        """Patch ``(i, j)`` (row, column; int64, clipped) holding image pixels ``uv``."""
        uvn = self.pixel_to_net(uv)
        ij = np.floor(uvn[..., ::-1] / self.patch_size).astype(np.int64)
        return np.clip(ij, 0, self.grid_size - 1)

    def patch_of_world(self, xy: np.ndarray) -> np.ndarray:
        """Patch ``(i, j)`` (int64, clipped) holding world points ``xy`` ``(..., 2)``."""
        return self.patch_of_pixel(self.camera.world_to_pixel(xy))

    def patch_center_pixel(self, ij: np.ndarray) -> np.ndarray:
        """Image-pixel ``(u, v)`` centres of patches ``ij`` ``(..., 2)`` (row, column)."""
        ij = np.asarray(ij, dtype=np.float64)
        uvn = (ij[..., ::-1] + 0.5) * self.patch_size
        return self.net_to_pixel(uvn)

    def patch_center_world(self, ij: np.ndarray) -> np.ndarray:
        """World ``(x, y)`` centres of patches ``ij`` ``(..., 2)`` (row, column)."""
        return self.camera.pixel_to_world(self.patch_center_pixel(ij))

    def patch_centers_world(self) -> np.ndarray:
        """``(H_l, W_l, 2)`` world centres of every patch."""
        g = self.grid_size
        ii, jj = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
        return self.patch_center_world(np.stack([ii, jj], axis=-1))

    def patch_pixel_bounds(self, i: int, j: int) -> tuple[float, float, float, float]:
        """Image-pixel box ``(u0, v0, u1, v1)`` covered by patch ``(i, j)``."""
        g = self.grid_size
        if not (0 <= i < g and 0 <= j < g):
            raise ValueError(f"patch (i, j) must lie in [0, {g - 1}]^2, got ({i}, {j})")
        s = self.patch_size / self.net_per_image
        return (j * s, i * s, (j + 1) * s, (i + 1) * s)


# ============================================================================ scene views
class SceneView(Protocol):
    """What the encoders read from a scene estimate (perception's ``SceneEstimate`` fits).

    Attributes: ``object_positions`` (N, 2) m, ``object_colors`` (N,), ``robot_positions``
    (M, 2) m (NaN rows = not found), ``blocked`` (S, S) bool image ``B_t``; method
    ``object_mask(i)`` -> (S, S) bool.
    """

    object_positions: np.ndarray
    object_colors: np.ndarray
    robot_positions: np.ndarray
    blocked: np.ndarray

    def object_mask(self, i: int) -> np.ndarray:  # pragma: no cover - protocol
        """``(S, S)`` bool mask of object ``i``."""
        ...


@dataclass(frozen=True)
class GroundTruthView:
    """A :class:`SceneView` built from the ground truth (see :func:`scene_view`)."""

    object_positions: np.ndarray
    object_colors: np.ndarray
    robot_positions: np.ndarray
    blocked: np.ndarray
    camera: Camera
    object_radius: float

    def object_mask(self, i: int) -> np.ndarray:
        """``(S, S)`` bool image pixels touched by object ``i``'s disc (perception's rule)."""
        n = len(self.object_positions)
        if not (0 <= i < n):
            raise ValueError(f"i must be in [0, {n - 1}], got {i}")
        return object_disc_mask(self.object_positions[i], self.camera, self.object_radius)


def _pixel_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    c = np.arange(size, dtype=np.float64) + 0.5
    return c[None, :], c[:, None]  # u (columns), v (rows)


def object_disc_mask(xy: Sequence[float] | np.ndarray, camera: Camera, radius: float) -> np.ndarray:
    """``(S, S)`` bool image pixels whose square the disc of ``radius`` m at ``xy`` touches.

    Approximated by "pixel centre within ``radius_px + 0.5``", which matches perception's
    ``object_labels`` (every pixel of any coverage).
    """
    s = camera.image_size
    uv = camera.world_to_pixel(np.asarray(xy, dtype=np.float64).reshape(2))
    r = radius * camera.pixels_per_meter + 0.5
    u, v = _pixel_grid(s)
    return (u - uv[0]) ** 2 + (v - uv[1]) ** 2 <= r * r


def scene_blocked_image(scene: Scene, camera: Camera) -> np.ndarray:
    """Ground-truth ``B_t`` image: ``(S, S)`` bool, obstacles | objects (robots not included).

    Pixels whose centre lies inside an obstacle polygon or within ``object_radius`` of an
    object centre (i.e. coverage >= about 1/2, perception's rule).
    """
    s = camera.image_size
    img = np.zeros((s, s), dtype=np.uint8)
    for obstacle in scene.obstacles:
        for part in obstacle.parts:
            pts = camera.world_to_pixel(np.asarray(part, dtype=np.float64)) - 0.5
            cv2.fillPoly(img, [np.rint(pts * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    blocked = img.astype(bool)
    if scene.n_objects:
        uv = camera.world_to_pixel(scene.object_positions)
        r = scene.robot.object_radius * camera.pixels_per_meter
        u, v = _pixel_grid(s)
        for cu, cv_ in uv:
            lo_u, hi_u = max(0, int(cu - r - 1)), min(s, int(cu + r + 2))
            lo_v, hi_v = max(0, int(cv_ - r - 1)), min(s, int(cv_ + r + 2))
            du = u[:, lo_u:hi_u] - cu
            dv = v[lo_v:hi_v, :] - cv_
            blocked[lo_v:hi_v, lo_u:hi_u] |= du**2 + dv**2 <= r * r
    return blocked


def scene_view(scene: Scene, camera: Camera) -> GroundTruthView:
    """The ground truth as a :class:`SceneView` (what perception would ideally report)."""
    return GroundTruthView(
        object_positions=np.asarray(scene.object_positions, dtype=np.float64).reshape(-1, 2),
        object_colors=np.asarray(scene.object_colors, dtype=np.int64),
        robot_positions=np.asarray(scene.robot_poses, dtype=np.float64)[:, :2].copy(),
        blocked=scene_blocked_image(scene, camera),
        camera=camera,
        object_radius=float(scene.robot.object_radius),
    )


# ============================================================================ primitives
def downsample_image(image: np.ndarray, size: int) -> np.ndarray:
    """``(S, S, 3)`` uint8 RGB -> ``(3, size, size)`` uint8 (area averaging; no-op resize if
    ``S == size``)."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be an (S, S, 3) uint8 array, got {img.dtype} {img.shape}")
    if img.shape[0] != size or img.shape[1] != size:
        img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img.transpose(2, 0, 1))


def downsample_mask(mask: np.ndarray, size: int) -> np.ndarray:
    """``(S, S)`` bool/float mask -> ``(size, size)`` float32 coverage in [0, 1] (area mean)."""
    m = np.asarray(mask, dtype=np.float32)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {m.shape}")
    if m.shape != (size, size):
        m = cv2.resize(m, (size, size), interpolation=cv2.INTER_AREA)
    return np.clip(m, 0.0, 1.0)


def disc_map(
    geometry: NetGeometry,
    centers_xy: np.ndarray,
    radius: float,
    values: np.ndarray | float,
    min_radius_px: float = 0.0,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Paint discs on a ``(H, H)`` float32 net-resolution map (later discs overwrite earlier).

    Parameters
    ----------
    geometry : NetGeometry
    centers_xy : (K, 2) world centres in metres; NaN rows are skipped.
    radius : disc radius in metres.
    values : value of each disc (scalar or ``(K,)``).
    min_radius_px : lower bound of the radius in net pixels.
    out : map to paint into (default: a new zero map).
    """
    h = geometry.net_size
    m = np.zeros((h, h), dtype=np.float32) if out is None else out
    pts = np.asarray(centers_xy, dtype=np.float64).reshape(-1, 2)
    vals = np.broadcast_to(np.asarray(values, dtype=np.float32), (len(pts),))
    r = max(radius * geometry.net_pixels_per_meter, min_radius_px)
    u, v = _pixel_grid(h)
    for p, val in zip(pts, vals, strict=True):
        if not np.all(np.isfinite(p)):
            continue
        uv = geometry.world_to_net(p)
        m[(u - uv[0]) ** 2 + (v - uv[1]) ** 2 <= r * r] = val
    return m


# ============================================================================ inputs
@dataclass(frozen=True)
class NetInput:
    """One network input in storage form.

    Attributes
    ----------
    img : np.ndarray or None
        ``(Ci, H, W)`` uint8 image channels (``None`` for Φ_feas).
    map : np.ndarray
        ``(Cm, H, W)`` int8 map channels (values in [-1, 1] times 127).
    """

    img: np.ndarray | None
    map: np.ndarray

    @property
    def channels(self) -> int:
        """Total channel count (7, 2 or 9)."""
        return (0 if self.img is None else self.img.shape[0]) + self.map.shape[0]

    def as_array(self) -> np.ndarray:
        """``(C, H, W)`` float32 normalised input (images in [0, 1], maps in [-1, 1])."""
        return self.tensor().numpy()

    def tensor(self, device: torch.device | str | None = None) -> torch.Tensor:
        """``(C, H, W)`` float32 tensor via :func:`~.networks.normalize_input`."""
        return normalize_input(self.img, self.map, device=device)


def net_images(current: np.ndarray, target: np.ndarray | None, geometry: NetGeometry,
               target_down: np.ndarray | None = None) -> np.ndarray:
    """The image channels Φ_pick and Φ_qual share: ``Z_t`` and ``Z_T`` RGB area-downsampled,
    ``(6, H, W)`` uint8.

    Computed once per decision, they can be handed to :func:`pick_input` and
    :func:`qual_input` (``images=``) for every robot instead of being downsampled again.

    Parameters
    ----------
    current, target : (S, S, 3) uint8
        ``Z_t`` and ``Z_T`` (``target`` may be ``None`` when ``target_down`` is given).
    geometry : NetGeometry
    target_down : (3, H, W) uint8, optional
        ``downsample_image(target, H)`` computed before (``Z_T`` is fixed for an episode).
    """
    h = geometry.net_size
    if target_down is None:
        if target is None:
            raise ValueError("net_images needs target or target_down")
        target_down = downsample_image(target, h)
    elif np.shape(target_down) != (3, h, h) or np.asarray(target_down).dtype != np.uint8:
        raise ValueError(f"target_down must be (3, {h}, {h}) uint8, got "
                         f"{np.asarray(target_down).dtype} {np.shape(target_down)}")
    return np.concatenate([downsample_image(current, h), target_down], axis=0)


def _images(current: np.ndarray, target: np.ndarray, geometry: NetGeometry,
            images: np.ndarray | None = None) -> np.ndarray:
    if images is None:
        return net_images(current, target, geometry)
    h = geometry.net_size
    if np.shape(images) != (6, h, h) or np.asarray(images).dtype != np.uint8:
        raise ValueError(f"images must be (6, {h}, {h}) uint8 (net_images), got "
                         f"{np.asarray(images).dtype} {np.shape(images)}")
    return images


def _points(name: str, value: np.ndarray | Sequence[Sequence[float]] | None) -> np.ndarray:
    if value is None:
        return np.zeros((0, 2))
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return arr.reshape(0, 2)
    arr = arr.reshape(-1, arr.shape[-1]) if arr.ndim >= 1 else arr
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must be (K, 2) points in metres, got shape {np.shape(value)}")
    return arr


def pick_input(
    current: np.ndarray,
    target: np.ndarray,
    robot_xy: Sequence[float] | np.ndarray,
    other_robots_xy: np.ndarray | Sequence[Sequence[float]] | None,
    geometry: NetGeometry,
    robot: RobotSpec = DEFAULT_ROBOT,
    images: np.ndarray | None = None,
) -> NetInput:
    """Input ``M_pick`` (7 x H x W) of Φ_pick for one robot.

    Parameters
    ----------
    current, target : (S, S, 3) uint8
        ``Z_t`` and ``Z_T`` (any size; area-downsampled to ``geometry.net_size``).
    robot_xy : (2,)
        World position of the robot the input is for (``+1`` disc in ``M_r``).
    other_robots_xy : (K, 2) or None
        World positions of the other robots (``-1`` discs); NaN rows are skipped.
    geometry : NetGeometry
    robot : RobotSpec
        Gives the robot radius of the discs.
    images : (6, H, W) uint8, optional
        :func:`net_images` of ``current`` and ``target`` computed before (shared by the
        robots of a decision); ``None`` downsamples them here.

    Returns
    -------
    NetInput
        ``img`` (6, H, W) uint8 and ``map`` (1, H, W) int8.
    """
    own = _points("robot_xy", robot_xy)
    if own.shape[0] != 1:
        raise ValueError(f"robot_xy must be one (x, y) point, got shape {np.shape(robot_xy)}")
    others = _points("other_robots_xy", other_robots_xy)
    m = disc_map(geometry, others, robot.radius, -1.0)
    disc_map(geometry, own, robot.radius, 1.0, out=m)
    return NetInput(_images(current, target, geometry, images), encode_map(m[None]))


def feas_input(
    blocked: np.ndarray,
    picked_xy: Sequence[float] | np.ndarray,
    other_picked_xy: np.ndarray | Sequence[Sequence[float]] | None,
    geometry: NetGeometry,
    robot: RobotSpec = DEFAULT_ROBOT,
) -> NetInput:
    """Input ``M_feas`` (2 x H x W) of Φ_feas: ``B_t`` coverage and ``M_f``.

    Parameters
    ----------
    blocked : (S, S) bool
        ``B_t`` at image resolution (perception's ``blocked`` or :func:`scene_blocked_image`).
    picked_xy : (2,)
        World position of the object this robot picks (``+1`` disc).
    other_picked_xy : (K, 2) or None
        Objects the other robots pick (``-1`` discs).
    geometry : NetGeometry
    robot : RobotSpec
        Gives the object radius of the discs.

    Returns
    -------
    NetInput
        ``img`` None and ``map`` (2, H, W) int8.
    """
    own = _points("picked_xy", picked_xy)
    if own.shape[0] != 1:
        raise ValueError(f"picked_xy must be one (x, y) point, got shape {np.shape(picked_xy)}")
    b = downsample_mask(blocked, geometry.net_size)
    others = _points("other_picked_xy", other_picked_xy)
    m = disc_map(geometry, others, robot.object_radius, -1.0, MIN_MARKER_RADIUS_PX)
    disc_map(geometry, own, robot.object_radius, 1.0, MIN_MARKER_RADIUS_PX, out=m)
    return NetInput(None, encode_map(np.stack([b, m])))


def qual_input(
    current: np.ndarray,
    target: np.ndarray,
    object_mask: np.ndarray,
    object_color: int,
    geometry: NetGeometry,
    images: np.ndarray | None = None,
) -> NetInput:
    """Input ``M_qual`` (9 x H x W) of Φ_qual: ``Z_t``, ``Z_T`` and the colour one-hot ``M_seg``.

    Parameters
    ----------
    current, target : (S, S, 3) uint8
    object_mask : (S, S) bool
        Segmentation mask of the picked object (perception's ``object_mask(i)`` or
        :meth:`GroundTruthView.object_mask`).
    object_color : int
        Colour class of the picked object, in ``[0, len(COLOR_NAMES))``.
    geometry : NetGeometry
    images : (6, H, W) uint8, optional
        :func:`net_images` of ``current`` and ``target`` computed before.

    Returns
    -------
    NetInput
        ``img`` (6, H, W) uint8 and ``map`` (3, H, W) int8.
    """
    k = len(COLOR_NAMES)
    if isinstance(object_color, bool) or not (0 <= int(object_color) < k) or (
        int(object_color) != object_color
    ):
        raise ValueError(f"object_color must be an int in [0, {k - 1}], got {object_color!r}")
    cov = downsample_mask(object_mask, geometry.net_size)
    peak = float(cov.max())
    if peak > 0:
        cov = cov / peak
    seg = np.zeros((k, geometry.net_size, geometry.net_size), dtype=np.float32)
    seg[int(object_color)] = cov
    return NetInput(_images(current, target, geometry, images), encode_map(seg))


# ============================================================================ per-view helpers
def pick_inputs_for_view(
    view: SceneView,
    current: np.ndarray,
    target: np.ndarray,
    geometry: NetGeometry,
    robot: RobotSpec = DEFAULT_ROBOT,
) -> list[NetInput]:
    """Φ_pick inputs of every robot of ``view`` (robots not found get a NaN ``+1`` disc, i.e.
    none)."""
    pos = np.asarray(view.robot_positions, dtype=np.float64).reshape(-1, 2)
    out = []
    for r in range(len(pos)):
        out.append(pick_input(current, target, pos[r], np.delete(pos, r, axis=0), geometry, robot))
    return out


def feas_qual_inputs_for_view(
    view: SceneView,
    current: np.ndarray,
    target: np.ndarray,
    picked: Sequence[int],
    geometry: NetGeometry,
    robot: RobotSpec = DEFAULT_ROBOT,
) -> list[tuple[NetInput, NetInput]]:
    """``(feas, qual)`` inputs for each picked object index of ``picked`` (one per robot)."""
    picked = [int(p) for p in picked]
    n = len(view.object_positions)
    for p in picked:
        if not (0 <= p < n):
            raise ValueError(f"picked object indices must be in [0, {n - 1}], got {p}")
    pos = np.asarray(view.object_positions, dtype=np.float64).reshape(-1, 2)
    out = []
    for a, p in enumerate(picked):
        others = [q for b, q in enumerate(picked) if b != a]
        f = feas_input(view.blocked, pos[p], pos[others], geometry, robot)
        q = qual_input(current, target, view.object_mask(p), int(view.object_colors[p]), geometry)
        out.append((f, q))
    return out

