"""Pinhole-free top-down camera model: the pixel <-> world mapping of the bird's-eye images.

World frame: metres, origin at the arena's corner, ``x`` along image columns, ``y`` along image
rows (the planner's convention). Pixel frame: ``(u, v)`` = (column, row) with pixel ``(c, r)``
covering ``[c, c + 1) x [r, r + 1)``, so a pixel's centre is at ``(c + 0.5, r + 0.5)``.

The mapping is a 2-D similarity ``p = s * R(theta) @ w + t``. The simulator renders with the
exact camera of the arena; the sim-to-real ``camera_error`` knob hands policies a perturbed
estimate instead, as a real calibration would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Top-down camera: similarity transform between world metres and image pixels.

    Every field is validated on construction (``ValueError`` naming it): a positive int
    ``image_size``, a finite ``pixels_per_meter > 0``, a finite 2-number ``offset`` and a
    finite ``theta``.

    Attributes
    ----------
    image_size : int
        Side of the square image in pixels.
    pixels_per_meter : float
        Scale ``s``.
    offset : tuple[float, float]
        Translation ``t`` in pixels (the pixel position of the world origin).
    theta : float
        Rotation of the world axes in the image, radians (0 for the ideal camera).
    """

    image_size: int
    pixels_per_meter: float
    offset: tuple[float, float] = (0.0, 0.0)
    theta: float = 0.0

    def __post_init__(self) -> None:
        size = self.image_size
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
            raise ValueError(f"Camera.image_size must be a positive int, got {size!r}")
        ppm = self.pixels_per_meter
        if isinstance(ppm, bool) or not isinstance(ppm, (int, float, np.number)) or not (
            np.isfinite(ppm) and ppm > 0
        ):
            raise ValueError(f"Camera.pixels_per_meter must be a finite number > 0, got {ppm!r}")
        try:
            offset = tuple(float(v) for v in self.offset)
        except (TypeError, ValueError):
            offset = ()
        if len(offset) != 2 or not all(np.isfinite(offset)):
            raise ValueError(f"Camera.offset must be 2 finite numbers, got {self.offset!r}")
        theta = self.theta
        if isinstance(theta, bool) or not isinstance(theta, (int, float, np.number)) or not (
            np.isfinite(theta)
        ):
            raise ValueError(f"Camera.theta must be finite, got {self.theta!r}")
        object.__setattr__(self, "image_size", int(size))
        object.__setattr__(self, "pixels_per_meter", float(ppm))
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "theta", float(self.theta))

    @classmethod
    def for_arena(cls, arena_size: float, image_size: int) -> Camera:
        """The ideal camera that maps the square arena ``[0, arena_size]^2`` onto the image."""
        if not (arena_size > 0):
            raise ValueError(f"arena_size must be > 0, got {arena_size!r}")
        if int(image_size) != image_size or image_size <= 0:
            raise ValueError(f"image_size must be a positive int, got {image_size!r}")
        return cls(int(image_size), float(image_size) / float(arena_size))

    @property
    def meters_per_pixel(self) -> float:
        """Size of one pixel in metres."""
        return 1.0 / self.pixels_per_meter

    def _rotation(self) -> np.ndarray:
        c, s = np.cos(self.theta), np.sin(self.theta)
        return np.array([[c, -s], [s, c]])

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Map world points ``(..., 2)`` in metres to continuous pixel coordinates ``(u, v)``."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.shape[-1] != 2:
            raise ValueError(f"xy must have a last axis of size 2, got shape {xy.shape}")
        return self.pixels_per_meter * xy @ self._rotation().T + np.asarray(self.offset)

    def pixel_to_world(self, uv: np.ndarray) -> np.ndarray:
        """Map continuous pixel coordinates ``(..., 2)`` back to world metres."""
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape[-1] != 2:
            raise ValueError(f"uv must have a last axis of size 2, got shape {uv.shape}")
        return (uv - np.asarray(self.offset)) @ self._rotation() / self.pixels_per_meter

    def to_dict(self) -> dict:
        """Plain-Python form (JSON-safe) for logs and results files."""
        return {
            "image_size": self.image_size,
            "pixels_per_meter": self.pixels_per_meter,
            "offset": list(self.offset),
            "theta": self.theta,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """Inverse of :meth:`to_dict`."""
        return cls(int(d["image_size"]), float(d["pixels_per_meter"]),
                   tuple(float(v) for v in d["offset"]), float(d.get("theta", 0.0)))
