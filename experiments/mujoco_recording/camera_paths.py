"""Where the camera stands, how it is turned, and how it moves over a recording.

A camera's place at one time is a ``Pose`` (a look-at camera); a camera path (``CameraPath``) is a
function of time (s, the recording's clock: frame k at k / fps) returning the pose then. Every
case's path is ``Still``, and the model's camera is placed once, at the path's pose at t = 0
(``camera.camera_for``). ``image_shake`` is the smooth whole-image shift that stands for a hand's
shake; it moves the picture, not the pose.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .scene import PIVOT_HEIGHT_M


def camera_rotation(pos, look, up_hint_deg, roll_deg):
    """World-to-camera rotation (rows: camera x right, y down, z forward) of a look-at camera.

    The image's up direction is the world's z (``up_hint_deg`` None) or, for cameras looking
    (nearly) straight down, the horizontal direction at azimuth ``up_hint_deg``; then the camera
    rolls by ``roll_deg`` about its optical axis (positive: clockwise as seen from behind it, so
    the scene turns counter-clockwise in the image).
    """
    pos, look = np.asarray(pos, float), np.asarray(look, float)
    z = look - pos
    z /= np.linalg.norm(z)
    if up_hint_deg is not None:
        a = math.radians(up_hint_deg)
        up = np.array([math.cos(a), math.sin(a), 0.0])
    else:
        up = np.array([0.0, 0.0, 1.0])
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    r = math.radians(roll_deg)
    x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
    return np.stack([x, y, z])


@dataclasses.dataclass(frozen=True)
class Pose:
    """A look-at camera: where it is, the point it looks at, and which way is up in its image."""

    position: tuple  # m, world
    look_at: tuple  # m, world
    roll_deg: float = 0.0
    up_hint_deg: float | None = None  # cameras looking down: world azimuth towards the image top

    def rotation(self) -> np.ndarray:
        """World-to-camera rotation (rows: camera x right, y down, z forward)."""
        return camera_rotation(self.position, self.look_at, self.up_hint_deg, self.roll_deg)


CameraPath = Callable[[float], Pose]  # the camera's pose at time t (s)


@dataclasses.dataclass(frozen=True)
class Still:
    """A camera path that stays at one pose (a camera on a tripod)."""

    pose: Pose

    def __call__(self, t: float) -> Pose:
        return self.pose


def top_camera(height_above_table, off_vertical_deg, tilt_azimuth_deg, look_at):
    """A camera position that far above the table, seen from look_at tilted off the vertical."""
    la = np.asarray(look_at, float)
    dz = height_above_table - PIVOT_HEIGHT_M - la[2]
    th, ph = math.radians(off_vertical_deg), math.radians(tilt_azimuth_deg)
    d = dz / math.cos(th)
    off = d * np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    return tuple(float(v) for v in la + off)


def aim_top(
    height_above_table,
    off_vertical_deg,
    tilt_azimuth_deg,
    turn_deg,
    focal_px,
    size,
    pivot_offset_px,
    look_z=0.0,
):
    """The pose of a top-like camera whose image shows O at ``pivot_offset_px``.

    The camera is ``off_vertical_deg`` off straight down (displaced towards ``tilt_azimuth_deg``),
    turned by ``turn_deg`` about the vertical (the image's top towards the world azimuth
    90 deg + ``turn_deg``), not rolled; the look-at point (at height ``look_z`` above O) is
    slid horizontally until the pivot lands on the requested offset from the image centre.
    """
    look = np.array([0.0, 0.0, look_z])
    target = np.asarray(pivot_offset_px, float)
    for _ in range(100):
        pos = np.asarray(top_camera(height_above_table, off_vertical_deg, tilt_azimuth_deg, look))
        R = camera_rotation(pos, look, 90.0 + turn_deg, 0.0)
        c = R @ (-pos)
        err = target - focal_px * c[:2] / c[2]
        if np.max(np.abs(err)) < 1e-6:
            break
        step = -R.T @ np.array([err[0] * c[2] / focal_px, err[1] * c[2] / focal_px, 0.0])
        look[:2] += step[:2]
    return Pose(
        tuple(float(v) for v in pos), tuple(float(v) for v in look), up_hint_deg=90.0 + turn_deg
    )


def orbit(distance, elevation_deg, azimuth_deg, look_at, roll_deg=0.0) -> Pose:
    """The pose of a camera ``distance`` from look_at, its axis ``elevation_deg`` below horizontal.

    The camera stands at world azimuth ``azimuth_deg`` from look_at; the image's up is the world's
    z, then the camera rolls by ``roll_deg``.
    """
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    la = np.asarray(look_at, float)
    off = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), 0])
    off[2] = distance * math.sin(el)
    return Pose(tuple(float(v) for v in la + off), look_at, roll_deg)


def image_shake(rng, n, fps, amplitude):
    """A smooth random whole-image shift (n, 2) px per frame, max |component| = amplitude.

    None where ``amplitude`` is 0 (and then nothing is drawn from ``rng``).
    """
    if amplitude <= 0:
        return None
    t = np.arange(n) / fps
    out = np.zeros((n, 2))
    for axis in range(2):
        for _ in range(4):
            f = rng.uniform(0.3, 2.5)
            out[:, axis] += rng.uniform(0.4, 1.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 7))
    return out * (amplitude / np.max(np.abs(out)))
