"""Top-down renderer: the bird's-eye RGB images ``Z_t`` (current) and ``Z_T`` (target).

The image format is shared with the classical perception in :mod:`maner_agents.perception`,
which reads these images back; the colours live in :mod:`maner_env.palette` and the robot
drawing geometry in the ``ROBOT_*_FRAC`` constants below.

What is drawn (RGB, uint8, ``S x S x 3``, C-contiguous):

* the floor, uniform grey ``scene.floor_gray``;
* the static obstacles, polygons of :data:`~maner_env.palette.OBSTACLE_RGB` (rendered once per
  episode with ``supersample``-times supersampling and area downsampling);
* the objects, anti-aliased discs of radius ``scene.robot.object_radius``: in ``Z_t`` at
  ``scene.object_positions`` in their noisy colour ``scene.object_rgb``, in ``Z_T`` at
  ``scene.target_positions`` in the nominal class colour of ``scene.target_colors``;
* the robots (``Z_t`` only): a disc of :data:`~maner_env.palette.ROBOT_BODY_RGB` of radius
  ``scene.robot.radius``, inside it an identification ring of
  :data:`~maner_env.palette.ROBOT_ID_RGB` ``[i]`` (radii :data:`ROBOT_RING_INNER_FRAC` to
  :data:`ROBOT_RING_OUTER_FRAC` of the robot radius, so a rim of body colour always separates
  the ring from neighbouring objects), and a heading tick of the ring colour from the centre to
  the ring along the robot's heading.

Discs are drawn with ``cv2.LINE_AA`` at 1/16-pixel precision (``shift=4``) and with radius
``r - 0.5`` px, which makes both the drawn area (sum of coverage) and the coverage-weighted
centroid match the true disc to within a few hundredths of a pixel.

The image-side sim-to-real knobs (pixel noise, blur, lighting) are applied afterwards by
:func:`apply_image_noise`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from maner_env.camera import Camera
from maner_env.config import NOISE_RANGES
from maner_env.palette import (
    OBJECT_CLASS_RGB,
    OBSTACLE_RGB,
    ROBOT_BODY_RGB,
    ROBOT_ID_RGB,
)
from maner_env.scene import Scene

#: Sub-pixel precision bits used for every OpenCV drawing call (1/16 px).
DRAW_SHIFT: int = 4
_SCALE: int = 1 << DRAW_SHIFT

#: Inner radius of the robot identification ring, as a fraction of the robot radius.
ROBOT_RING_INNER_FRAC: float = 0.60
#: Outer radius of the robot identification ring, as a fraction of the robot radius.
ROBOT_RING_OUTER_FRAC: float = 0.84
#: Half-width of the heading tick, as a fraction of the robot radius.
ROBOT_TICK_HALF_WIDTH_FRAC: float = 0.09

#: Width in pixels of the separator column in :meth:`SceneRenderer.side_by_side`.
SEPARATOR_WIDTH: int = 4
#: Colour of the separator column.
SEPARATOR_RGB: tuple[int, int, int] = (255, 255, 255)


def _fixed(values: np.ndarray) -> np.ndarray:
    """Continuous pixel coordinates (pixel centre at ``c + 0.5``) -> OpenCV fixed point."""
    return np.rint((np.asarray(values, dtype=np.float64) - 0.5) * _SCALE).astype(np.int32)


def _check_scene_camera(scene: Scene, camera: Camera) -> None:
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a maner_env.camera.Camera, got {type(camera).__name__}")
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a maner_env.scene.Scene, got {type(scene).__name__}")
    if not (0 <= int(scene.floor_gray) <= 255):
        raise ValueError(f"scene.floor_gray must be in [0, 255], got {scene.floor_gray!r}")
    if camera.image_size < 8:
        raise ValueError(f"camera.image_size must be >= 8, got {camera.image_size}")
    if len(ROBOT_ID_RGB) < scene.n_robots:
        raise ValueError(
            f"scene.n_robots must be <= {len(ROBOT_ID_RGB)} (one ID ring colour per robot), "
            f"got {scene.n_robots}"
        )


class SceneRenderer:
    """Renderer of one episode's current and target images, with the static parts cached.

    Build one per episode (after the scene is generated): the floor+obstacle layer and the
    target image ``Z_T`` are rendered in the constructor; :meth:`current` then only copies the
    static layer and draws the objects and robots (well under a millisecond at 480 x 480).

    Parameters
    ----------
    scene : Scene
        The episode's ground truth. Only the static parts (arena, obstacles, floor grey,
        targets, robot/object radii) are read here; :meth:`current` reads the moving parts of
        whatever scene it is given.
    camera : Camera
        The exact camera of the arena (``camera.image_size`` is the image side ``S``).
    supersample : int, optional
        Supersampling factor for the cached obstacle layer (1..8, default 4): obstacles are
        filled at ``supersample`` times the resolution and area-averaged down, giving exact
        partial-coverage edges. Discs need no supersampling (see the module docstring).

    Raises
    ------
    ValueError
        If ``supersample`` is not an int in ``[1, 8]``, ``camera`` is not a :class:`Camera`,
        or the scene has more robots than :data:`~maner_env.palette.ROBOT_ID_RGB` colours.
    """

    def __init__(self, scene: Scene, camera: Camera, supersample: int = 4) -> None:
        if isinstance(supersample, bool) or int(supersample) != supersample or not (
            1 <= int(supersample) <= 8
        ):
            raise ValueError(f"supersample must be an int in [1, 8], got {supersample!r}")
        _check_scene_camera(scene, camera)
        self.camera: Camera = camera
        self.supersample: int = int(supersample)
        self.size: int = int(camera.image_size)
        self.object_radius_px: float = float(scene.robot.object_radius * camera.pixels_per_meter)
        self.robot_radius_px: float = float(scene.robot.radius * camera.pixels_per_meter)
        self._static = self._render_static(scene)
        self._static.setflags(write=False)
        target = self._static.copy()
        colors = np.asarray(scene.target_colors, dtype=np.int64)
        if colors.size and (colors.min() < 0 or colors.max() >= len(OBJECT_CLASS_RGB)):
            raise ValueError(
                f"scene.target_colors must be in [0, {len(OBJECT_CLASS_RGB) - 1}], "
                f"got range [{colors.min()}, {colors.max()}]"
            )
        rgb = np.asarray(OBJECT_CLASS_RGB, dtype=np.uint8)[colors]
        self._draw_discs(target, scene.target_positions, rgb, self.object_radius_px)
        target.setflags(write=False)
        self._target = target

    # ------------------------------------------------------------------ static layer
    def _render_static(self, scene: Scene) -> np.ndarray:
        k = self.supersample
        big = self.size * k
        floor = int(scene.floor_gray)
        layer = np.full((big, big, 3), floor, dtype=np.uint8)
        polys = []
        for obstacle in scene.obstacles:
            for part in obstacle.parts:
                # Continuous coordinates of the k-times image; _fixed applies the half pixel.
                uv = self.camera.world_to_pixel(np.asarray(part, dtype=np.float64)) * k
                polys.append(_fixed(uv).reshape(-1, 1, 2))
        for poly in polys:
            cv2.fillPoly(layer, [poly], OBSTACLE_RGB, cv2.LINE_AA, DRAW_SHIFT)
        if k > 1:
            layer = cv2.resize(layer, (self.size, self.size), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(layer)

    # ------------------------------------------------------------------ drawing helpers
    def _draw_discs(
        self, image: np.ndarray, positions: np.ndarray, rgb: np.ndarray, radius_px: float
    ) -> None:
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        if positions.shape[0] == 0:
            return
        centres = _fixed(self.camera.world_to_pixel(positions))
        r = max(int(round((radius_px - 0.5) * _SCALE)), 1)
        for (cx, cy), colour in zip(centres.tolist(), np.asarray(rgb).tolist(), strict=True):
            cv2.circle(image, (cx, cy), r, colour, -1, cv2.LINE_AA, DRAW_SHIFT)

    def _draw_robots(self, image: np.ndarray, poses: np.ndarray) -> None:
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if poses.shape[0] == 0:
            return
        cam = self.camera
        rr = self.robot_radius_px
        centres_uv = cam.world_to_pixel(poses[:, :2])
        centres = _fixed(centres_uv)
        # Heading as an image-plane direction (the camera may rotate the world axes).
        head = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)
        rot = cam._rotation()
        head_uv = head @ rot.T
        r_body = max(int(round((rr - 0.5) * _SCALE)), 1)
        r_out = max(int(round((rr * ROBOT_RING_OUTER_FRAC - 0.5) * _SCALE)), 1)
        r_in = max(int(round((rr * ROBOT_RING_INNER_FRAC - 0.5) * _SCALE)), 1)
        hw = rr * ROBOT_TICK_HALF_WIDTH_FRAC
        tick_len = rr * (ROBOT_RING_INNER_FRAC + ROBOT_RING_OUTER_FRAC) / 2
        for i in range(poses.shape[0]):
            c = (int(centres[i, 0]), int(centres[i, 1]))
            ring = ROBOT_ID_RGB[i]
            cv2.circle(image, c, r_body, ROBOT_BODY_RGB, -1, cv2.LINE_AA, DRAW_SHIFT)
            cv2.circle(image, c, r_out, ring, -1, cv2.LINE_AA, DRAW_SHIFT)
            cv2.circle(image, c, r_in, ROBOT_BODY_RGB, -1, cv2.LINE_AA, DRAW_SHIFT)
            d = head_uv[i]
            n = np.array([-d[1], d[0]])
            p0 = centres_uv[i]
            p1 = p0 + d * tick_len
            quad = np.array([p0 + n * hw, p1 + n * hw, p1 - n * hw, p0 - n * hw])
            cv2.fillConvexPoly(image, _fixed(quad), ring, cv2.LINE_AA, DRAW_SHIFT)

    # ------------------------------------------------------------------ public API
    def current(self, scene: Scene, hidden: np.ndarray | None = None) -> np.ndarray:
        """Render the current image ``Z_t`` of ``scene``.

        Parameters
        ----------
        scene : Scene
            Current ground truth (same episode as the constructor's scene: the static layer is
            reused, the object positions/colours and robot poses are read from here).
        hidden : np.ndarray, optional
            ``(N,)`` bool mask of objects not to draw on the floor (e.g. objects carried by a
            robot). ``None`` draws every object.

        Returns
        -------
        np.ndarray
            ``(S, S, 3)`` uint8 RGB, C-contiguous, a fresh writable array.

        Raises
        ------
        ValueError
            If ``hidden`` does not have shape ``(N,)``.
        """
        image = self._static.copy()
        positions = np.asarray(scene.object_positions, dtype=np.float64).reshape(-1, 2)
        rgb = np.asarray(scene.object_rgb).reshape(-1, 3)
        if hidden is not None:
            hidden = np.asarray(hidden, dtype=bool)
            if hidden.shape != (positions.shape[0],):
                raise ValueError(
                    f"hidden must have shape ({positions.shape[0]},) (one flag per object), "
                    f"got {hidden.shape}"
                )
            positions = positions[~hidden]
            rgb = rgb[~hidden]
        self._draw_discs(image, positions, rgb, self.object_radius_px)
        if scene.n_robots > len(ROBOT_ID_RGB):
            raise ValueError(
                f"scene.n_robots must be <= {len(ROBOT_ID_RGB)}, got {scene.n_robots}"
            )
        self._draw_robots(image, scene.robot_poses)
        return image

    def target(self) -> np.ndarray:
        """The cached target image ``Z_T`` (objects at their targets, no robots).

        Returns
        -------
        np.ndarray
            ``(S, S, 3)`` uint8 RGB, C-contiguous and **read-only** (the same array on every
            call; ``.copy()`` it before drawing on it).
        """
        return self._target

    def static_layer(self) -> np.ndarray:
        """The cached floor + obstacles layer (read-only ``(S, S, 3)`` uint8)."""
        return self._static

    def side_by_side(self, scene: Scene, hidden: np.ndarray | None = None) -> np.ndarray:
        """``Z_t | Z_T`` with a :data:`SEPARATOR_WIDTH`-pixel separator, ``(S, 2S + w, 3)``."""
        cur = self.current(scene, hidden)
        sep = np.empty((self.size, SEPARATOR_WIDTH, 3), dtype=np.uint8)
        sep[...] = SEPARATOR_RGB
        return np.ascontiguousarray(np.concatenate([cur, sep, self._target], axis=1))


# ====================================================================== image-side noise
@dataclass(frozen=True)
class ImageNoise:
    """Image-side sim-to-real knobs, all off (0) by default.

    Attributes
    ----------
    noise_std : float
        Standard deviation of additive i.i.d. Gaussian pixel noise, in grey levels of the
        0..255 scale, drawn per pixel and channel (the env config's ``image_noise``), in
        [0, 255].
    blur : float
        Sigma in pixels of an isotropic Gaussian blur (defocus / motion smear), in [0, 10]
        (:data:`maner_env.config.NOISE_RANGES`: a larger kernel only costs time).
    lighting : float
        Strength of the lighting variation, in [0, 1] (the env config's ``lighting``). With
        strength ``a`` the image is multiplied by ``g * (1 + a/2 * ramp) * (1 - a/2 * vignette)``
        where ``g`` is a global gain drawn uniformly in ``[1 - a/2, 1 + a/2]``, ``ramp`` a
        linear brightness gradient of unit amplitude (-1 at one side of the image, +1 at the
        opposite side) in a uniformly random direction, and ``vignette`` the squared distance
        from a random centre near the image centre, normalised to 1 at the farthest image
        corner. Gain and gradient together change brightness by up to ``+-a``; the vignette
        darkens corners by up to a further ``a/2``. ``a = 0.2`` can darken a 128 floor to ~95,
        beyond the training floor range [128, 255].
    """

    noise_std: float = 0.0
    blur: float = 0.0
    lighting: float = 0.0

    def __post_init__(self) -> None:
        for name, knob in (("noise_std", "image_noise"), ("blur", "blur"),
                           ("lighting", "lighting")):
            v = getattr(self, name)
            lo, hi = NOISE_RANGES[knob]
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(
                    f"ImageNoise.{name} must be a finite number in [{lo:g}, {hi:g}], got {v!r}"
                )

    @property
    def active(self) -> bool:
        """Whether any knob is non-zero."""
        return self.noise_std > 0 or self.blur > 0 or self.lighting > 0


def lighting_field(shape: tuple[int, int], lighting: float, rng: np.random.Generator) -> np.ndarray:
    """Draw a multiplicative lighting field (see :class:`ImageNoise` ``lighting``).

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)``.
    lighting : float
        Strength in [0, 1].
    rng : np.random.Generator
        Source of the random gain, gradient direction and vignette centre.

    Returns
    -------
    np.ndarray
        ``(H, W)`` float32 field of positive gains (all ones when ``lighting == 0``).
    """
    if not (0 <= lighting <= 1):
        raise ValueError(f"lighting must be in [0, 1], got {lighting!r}")
    h, w = int(shape[0]), int(shape[1])
    if lighting == 0:
        return np.ones((h, w), dtype=np.float32)
    a = float(lighting)
    gain = rng.uniform(1 - a / 2, 1 + a / 2)
    ang = rng.uniform(0, 2 * np.pi)
    centre = rng.uniform(0.35, 0.65, size=2) * np.array([w, h])
    ys = (np.arange(h, dtype=np.float32) + 0.5)[:, None]
    xs = (np.arange(w, dtype=np.float32) + 0.5)[None, :]
    # Linear ramp through the image centre, +-1 at the extreme corners along its direction.
    cx, cy = w / 2, h / 2
    half_extent = abs(np.cos(ang)) * w / 2 + abs(np.sin(ang)) * h / 2
    ramp = ((xs - cx) * np.cos(ang) + (ys - cy) * np.sin(ang)) / half_extent
    corner = max(np.hypot(centre[0], centre[1]), np.hypot(w - centre[0], centre[1]),
                 np.hypot(centre[0], h - centre[1]), np.hypot(w - centre[0], h - centre[1]))
    vignette = ((xs - centre[0]) ** 2 + (ys - centre[1]) ** 2) / corner**2
    field = gain * (1 + a / 2 * ramp) * (1 - a / 2 * vignette)
    return np.ascontiguousarray(field, dtype=np.float32)


def apply_image_noise(
    image: np.ndarray,
    noise: ImageNoise | Any | None = None,
    rng: np.random.Generator | None = None,
    *,
    noise_std: float | None = None,
    blur: float | None = None,
    lighting: float | None = None,
    field: np.ndarray | None = None,
) -> np.ndarray:
    """Apply the image-side sim-to-real knobs: lighting, then blur, then pixel noise.

    Knobs come from ``noise`` (an :class:`ImageNoise`, or any object with attributes
    ``image_noise``/``noise_std``, ``blur`` and ``lighting`` such as the env's ``EnvConfig``),
    overridden by the keyword arguments. See :class:`ImageNoise` for each knob's unit.

    Parameters
    ----------
    image : np.ndarray
        ``(H, W, 3)`` uint8 RGB image. Not modified.
    noise : ImageNoise or config-like, optional
        The knobs; ``None`` means all zero unless given by keyword.
    rng : np.random.Generator, optional
        Source of all randomness; required when lighting or pixel noise is on.
    noise_std, blur, lighting : float, optional
        Override the corresponding knob.
    field : np.ndarray, optional
        A precomputed ``(H, W)`` lighting field from :func:`lighting_field` (e.g. drawn once per
        episode so that the lighting does not flicker between frames); replaces the ``lighting``
        knob.

    Returns
    -------
    np.ndarray
        A new ``(H, W, 3)`` uint8 C-contiguous image; an unmodified copy when every knob is 0.

    Raises
    ------
    ValueError
        If ``image`` is not ``(H, W, 3)`` uint8, a knob is out of range, ``field`` has the wrong
        shape, or ``rng`` is missing while a random knob is on.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or (
        image.shape[2] != 3
    ):
        desc = (f"{image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
                else type(image).__name__)
        raise ValueError(f"image must be an (H, W, 3) uint8 array, got {desc}")
    if noise is None:
        base = ImageNoise()
    elif isinstance(noise, ImageNoise):
        base = noise
    else:
        std = getattr(noise, "image_noise", getattr(noise, "noise_std", 0.0))
        base = ImageNoise(float(std), float(getattr(noise, "blur", 0.0)),
                          float(getattr(noise, "lighting", 0.0)))
    knobs = ImageNoise(
        base.noise_std if noise_std is None else float(noise_std),
        base.blur if blur is None else float(blur),
        base.lighting if lighting is None else float(lighting),
    )
    h, w = image.shape[:2]
    if field is not None:
        field = np.asarray(field, dtype=np.float32)
        if field.shape != (h, w):
            raise ValueError(f"field must have shape {(h, w)}, got {field.shape}")
    needs_rng = knobs.noise_std > 0 or (knobs.lighting > 0 and field is None)
    if needs_rng and not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a np.random.Generator when noise_std or lighting is > 0")
    if not knobs.active and field is None:
        return np.ascontiguousarray(image.copy())
    out = image.astype(np.float32)
    if field is None and knobs.lighting > 0:
        field = lighting_field((h, w), knobs.lighting, rng)
    if field is not None:
        out *= field[:, :, None]
    if knobs.blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=knobs.blur, sigmaY=knobs.blur,
                               borderType=cv2.BORDER_REFLECT)
    if knobs.noise_std > 0:
        out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(knobs.noise_std)
    np.clip(out, 0, 255, out=out)
    return np.ascontiguousarray(np.rint(out).astype(np.uint8))
