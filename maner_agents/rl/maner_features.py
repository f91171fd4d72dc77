"""MANER network inputs built from the centralized observation of ``RearrangeCentral-v0``.

The central observation (:mod:`maner_env.central`) carries the downsampled current and target
images, the robots' odometry positions in observation pixels (``robot_uv``) and the image scale
(``pixels_per_meter``). This module turns one such observation into the inputs of Φ_pick,
Φ_feas and Φ_qual through :mod:`maner_agents.maner.encoding` (the same encoders MANER itself
uses), with a light image-only estimate of what MANER's perception would provide:

* the camera of the observation image is the similarity with the observation's scale and no
  offset, so "world" points here are ``robot_uv / pixels_per_meter`` (a consistent frame; only
  distances and pixel positions matter to the encoders);
* ``B_t``: dark (obstacle) pixels plus saturated (object) pixels that are not under a robot;
* the picked object of a pick patch: the chroma-weighted centroid of the object pixels in the
  patch (one pixel of margin), its colour class the palette hue nearest its mean opponent colour,
  its mask the object disc at that centroid; an empty patch falls back to the patch centre.

All functions are pure numpy (no torch); batching and the networks live in
:mod:`maner_agents.rl.maner_sb3`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maner_agents.maner.encoding import (
    NetGeometry,
    NetInput,
    feas_input,
    object_disc_mask,
    pick_input,
    qual_input,
)
from maner_agents.perception import opponent
from maner_env.camera import Camera
from maner_env.palette import OBJECT_CLASS_RGB
from maner_env.robot import DEFAULT_ROBOT, RobotSpec

__all__ = [
    "CHROMA_THRESHOLD",
    "DARK_THRESHOLD",
    "CentralFrame",
    "central_frame",
    "feas_qual_for_pick",
    "pick_inputs",
]

#: Opponent-colour length above which a pixel counts as an object (or robot ring) pixel.
CHROMA_THRESHOLD: float = 45.0
#: Max RGB value below which a pixel counts as a static obstacle (obstacles are (25, 25, 25),
#: robot bodies (80, 80, 80), the floor 128-255).
DARK_THRESHOLD: float = 55.0

_CLASS_AB = opponent(np.asarray(OBJECT_CLASS_RGB, dtype=np.float32))
_CLASS_ANGLE = np.arctan2(_CLASS_AB[:, 1], _CLASS_AB[:, 0])


@dataclass(frozen=True)
class CentralFrame:
    """One central observation prepared for the encoders.

    Attributes
    ----------
    current, target : np.ndarray
        ``(o, o, 3)`` uint8 images (channels last).
    robot_xy : np.ndarray
        ``(M, 2)`` robot positions in the frame's metres (``robot_uv / pixels_per_meter``).
    geometry : NetGeometry
        Observation camera -> network geometry.
    object_px : np.ndarray
        ``(o, o)`` bool object pixels (saturated, not under a robot).
    blocked : np.ndarray
        ``(o, o)`` bool ``B_t`` estimate (obstacles | objects).
    ab : np.ndarray
        ``(o, o, 2)`` float32 opponent colour of ``current``.
    """

    current: np.ndarray
    target: np.ndarray
    robot_xy: np.ndarray
    geometry: NetGeometry
    object_px: np.ndarray
    blocked: np.ndarray
    ab: np.ndarray


def central_frame(current: np.ndarray, target: np.ndarray, robot_uv: np.ndarray,
                  pixels_per_meter: float, net_size: int, patch_size: int,
                  robot: RobotSpec = DEFAULT_ROBOT) -> CentralFrame:
    """Prepare one central observation (images channels last, uint8).

    Raises
    ------
    ValueError
        If the images are not square ``(o, o, 3)`` uint8 or ``pixels_per_meter <= 0``.
    """
    cur = np.asarray(current)
    if cur.ndim != 3 or cur.shape[2] != 3 or cur.shape[0] != cur.shape[1] or cur.dtype != np.uint8:
        raise ValueError(f"current must be an (o, o, 3) uint8 image, got {cur.dtype} {cur.shape}")
    if not (pixels_per_meter > 0):
        raise ValueError(f"pixels_per_meter must be > 0, got {pixels_per_meter!r}")
    o = cur.shape[0]
    camera = Camera(o, float(pixels_per_meter))
    geometry = NetGeometry(camera, int(net_size), int(patch_size))
    uv = np.asarray(robot_uv, dtype=np.float64).reshape(-1, 2)
    ab = opponent(cur)
    chroma = np.hypot(ab[..., 0], ab[..., 1]) > CHROMA_THRESHOLD
    dark = cur.max(axis=2) < DARK_THRESHOLD
    c = np.arange(o) + 0.5
    under = np.zeros((o, o), dtype=bool)
    r_px = 1.15 * robot.radius * pixels_per_meter
    for u, v in uv:
        under |= (c[None, :] - u) ** 2 + (c[:, None] - v) ** 2 <= r_px * r_px
    obj = chroma & ~under
    return CentralFrame(cur, np.asarray(target), uv / pixels_per_meter, geometry, obj,
                        obj | dark, ab)


def pick_inputs(frame: CentralFrame, robot: RobotSpec = DEFAULT_ROBOT) -> list[NetInput]:
    """Φ_pick input of every robot of ``frame`` (via ``encoding.pick_input``)."""
    pos = frame.robot_xy
    return [pick_input(frame.current, frame.target, pos[r], np.delete(pos, r, axis=0),
                       frame.geometry, robot) for r in range(len(pos))]


def _picked_object(frame: CentralFrame, patch: int, patches: int) -> tuple[np.ndarray, int]:
    """World centre and colour class of the object in pick patch ``patch``."""
    o = frame.current.shape[0]
    s = o / patches
    i, j = divmod(int(patch), patches)
    u0, u1 = max(0, int(np.floor(j * s)) - 1), min(o, int(np.ceil((j + 1) * s)) + 1)
    v0, v1 = max(0, int(np.floor(i * s)) - 1), min(o, int(np.ceil((i + 1) * s)) + 1)
    win = frame.object_px[v0:v1, u0:u1]
    cam = frame.geometry.camera
    if not win.any():
        centre = np.array([(j + 0.5) * s, (i + 0.5) * s])
        return cam.pixel_to_world(centre), 0
    ab = frame.ab[v0:v1, u0:u1][win]
    w = np.hypot(ab[:, 0], ab[:, 1])
    vv, uu = np.nonzero(win)
    uv = np.array([np.average(uu + u0 + 0.5, weights=w), np.average(vv + v0 + 0.5, weights=w)])
    mean = ab.mean(axis=0)
    ang = np.arctan2(mean[1], mean[0])
    diff = np.abs(np.angle(np.exp(1j * (_CLASS_ANGLE - ang))))
    return cam.pixel_to_world(uv), int(np.argmin(diff))


def feas_qual_for_pick(frame: CentralFrame, picks: np.ndarray, patches: int,
                       robot: RobotSpec = DEFAULT_ROBOT) -> list[tuple[NetInput, NetInput] | None]:
    """``(feas, qual)`` inputs for each robot's pick patch (``None`` where the robot waits).

    Parameters
    ----------
    frame : CentralFrame
    picks : (M,) int
        Pick patch of each robot; ``patches**2`` (or more) = wait.
    patches : int
        Patch grid side of the action space.
    robot : RobotSpec
        Object radius of the markers and masks.
    """
    n_p = patches * patches
    picks = np.asarray(picks, dtype=np.int64).reshape(-1)
    found = {a: _picked_object(frame, int(p), patches) for a, p in enumerate(picks) if p < n_p}
    out: list[tuple[NetInput, NetInput] | None] = []
    for a in range(len(picks)):
        if a not in found:
            out.append(None)
            continue
        xy, colour = found[a]
        others = np.array([found[b][0] for b in found if b != a]).reshape(-1, 2)
        f = feas_input(frame.blocked, xy, others, frame.geometry, robot)
        mask = object_disc_mask(xy, frame.geometry.camera, robot.object_radius)
        q = qual_input(frame.current, frame.target, mask, colour, frame.geometry)
        out.append((f, q))
    return out
