"""The pinhole camera of a case (OpenCV's convention) and what of the toy it sees.

Camera convention (OpenCV): ``x_cam = R x_world + t`` (x right, y down, z forward),
``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``, square pixels, pixel centres at integers. The MJCF
camera is given by ``focalpixel``, ``resolution``, ``sensorsize`` and a zero ``principalpixel``:
MuJoCo then renders a symmetric frustum whose axis meets the image at its geometric centre, which
in OpenCV's pixel coordinates is (cx, cy) = ((W - 1) / 2, (H - 1) / 2). ``--check`` verifies it:
the stickers' silhouettes (segmentation render) land on the truth camera's projections to ~0.1 px.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from .rotations import frame_rotations
from .scene import PIVOT_HEIGHT_M

if TYPE_CHECKING:
    from .camera_paths import Pose
    from .cases import Case


@dataclasses.dataclass
class Camera:
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    def sphere_outline_centre(self, centre, radius):
        """Pixel centre of the ellipse a ball's outline projects to (exact, perspective)."""
        C = self.R @ np.asarray(centre, float) + self.t
        M = np.outer(C, C) - (C @ C - radius**2) * np.eye(3)
        xy = -np.linalg.solve(M[:2, :2], M[:2, 2])
        return xy * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]

    def project(self, pts):
        cam = np.asarray(pts) @ self.R.T + self.t
        uv = cam[..., :2] / cam[..., 2:3]
        return uv * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]], cam[..., 2]


def camera_at(case: Case, pose: Pose) -> Camera:
    """The case's pinhole camera at ``pose``."""
    W, H = case.size
    R = pose.rotation()
    t = -R @ pose.centre()
    f = float(case.focal_px)
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    return Camera(K, R, t, W, H)


def camera_for(case: Case) -> tuple[Camera, dict]:
    """The case's camera at its path's pose at t = 0, and that pose as the truth file keeps it."""
    W, H = case.size
    at = case.camera_path(0.0)
    pos, look = at.centre(), np.asarray(at.look_at, float)
    cam = camera_at(case, at)
    z = cam.R[2]
    f = float(case.focal_px)
    pivot_px, _ = cam.project(np.zeros(3))
    pose = {
        "position_m": pos.tolist(),
        "look_at_m": look.tolist(),
        "roll_deg": at.roll_deg,
        "focal_px": f,
        "fovy_deg": math.degrees(2 * math.atan(H / 2 / f)),
        "tilt_from_vertical_deg": math.degrees(math.acos(np.clip(-z[2], -1, 1))),
        "elevation_deg": math.degrees(math.asin(np.clip(-z[2], -1, 1))),
        "pivot_px": pivot_px.tolist(),
        "distance_to_pivot_m": float(np.linalg.norm(pos)),
        "height_above_table_m": float(pos[2] + PIVOT_HEIGHT_M),
        "view": case.view,
    }
    if case.turn_deg is not None:
        pose["turn_deg"] = case.turn_deg
    return cam, pose


def path_cameras(case: Case, times) -> tuple[list[Camera], list[Pose]]:
    """The case's camera and pose at each of ``times`` (s) along its path."""
    poses = [case.camera_path(float(t)) for t in times]
    return [camera_at(case, p) for p in poses], poses


def visibility(case, toy, camera, states):
    """Smallest distance (px) of the toy's outline to the image border, and the nearest depth.

    ``camera`` is one Camera for every state, or a list of them, one per state.
    """
    pts = toy.outline_points()
    R = frame_rotations(states)
    world = np.einsum("nij,pj->npi", R, pts)
    if isinstance(camera, Camera):
        uv, depth = camera.project(world)
    else:
        both = [cam.project(w) for cam, w in zip(camera, world)]
        uv, depth = np.stack([b[0] for b in both]), np.stack([b[1] for b in both])
    W, H = case.size
    margin = np.min(np.stack([uv[..., 0], W - 1 - uv[..., 0], uv[..., 1], H - 1 - uv[..., 1]]))
    return float(margin), float(depth.min())
