"""Pinhole cameras in OpenCV's convention and the study's views.

A camera maps world points (frame {0}, metres, origin at the pivot O, z up) to pixels:
``x_cam = R x_world + t`` (camera x right, y down, z forward), ``u = fx x/z + cx``,
``v = fy y/z + cy``. Pixel centres sit at integer coordinates (OpenCV's convention), so the
principal point of a ``W x H`` image is ``((W - 1)/2, (H - 1)/2)``. There is no lens distortion
(``dist`` is five zeros), so :func:`project_points` equals ``cv2.projectPoints``.

Views follow MATLAB's ``view(az, el)``, which the study's animation used: the azimuth turns the
viewpoint counter-clockwise about z0 from the -y0 side, the elevation lifts it above the floor.

    view    azimuth  elevation   looks at
    top        0        90       straight down z0; x0 right, y0 up in the image
    front      0         0       horizontally along +y0; x0 right, z0 up
    iso      -37.5      30       MATLAB's default 3-D view (``view(3)``)
    custom   --azimuth, --elevation, --distance, --focal
"""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np
from jaxtyping import Float

from .._errors import InputError

VIEW_NAMES = ("top", "front", "iso", "custom")
MAX_IMAGE_SIDE = 8192

# Default framing per view, for the study's toy: (azimuth deg, elevation deg, distance in units of
# the toy's height h_rod, height of the aim point in units of h_rod). The focal length defaults to
# DEFAULT_FOCAL_PER_WIDTH * image width, so a bigger image shows the same scene, only sharper.
_VIEW_POSES = {
    "top": (0.0, 90.0, 2.4, 0.9),
    "front": (0.0, 0.0, 4.5, 0.12),
    "iso": (-37.5, 30.0, 4.2, 0.22),
}
DEFAULT_FOCAL_PER_WIDTH = 1.5


class Camera(eqx.Module):
    """A pinhole camera: intrinsics ``K``, pose ``R``, ``t`` (``x_cam = R x_world + t``).

    Attributes:
        K: 3x3 intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
        R: 3x3 rotation from world {0} to camera coordinates.
        t: translation, metres (the world origin O in camera coordinates).
        dist: OpenCV distortion coefficients (k1, k2, p1, p2, k3); always zero here.
        width, height: image size, pixels.
        view: the view's name (``top``, ``front``, ``iso``, ``custom``).
    """

    K: Float[np.ndarray, "3 3"]
    R: Float[np.ndarray, "3 3"]
    t: Float[np.ndarray, 3]
    dist: Float[np.ndarray, 5]
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)
    view: str = eqx.field(static=True, default="custom")

    @property
    def center(self) -> Float[np.ndarray, 3]:
        """The camera's optical centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    def as_dict(self) -> dict:
        """``K``, ``R``, ``t``, ``dist`` as nested lists (the sidecar's ``camera``)."""
        return {
            "K": np.asarray(self.K).tolist(),
            "R": np.asarray(self.R).tolist(),
            "t": np.asarray(self.t).tolist(),
            "dist": np.asarray(self.dist).tolist(),
        }


def to_camera(camera: Camera, points: Float[np.ndarray, "*n 3"]) -> Float[np.ndarray, "*n 3"]:
    """World points in camera coordinates, ``R x + t``."""
    return np.asarray(points, dtype=float) @ camera.R.T + camera.t


def project_points(camera: Camera, points: Float[np.ndarray, "*n 3"]) -> Float[np.ndarray, "*n 2"]:
    """Pixel coordinates ``(u, v)`` of world points (identical to ``cv2.projectPoints``).

    Arguments:
        camera: the camera.
        points: world points, metres, in front of the camera.

    Returns:
        ``(u, v)`` per point, pixels (integer values at pixel centres).
    """
    cam = to_camera(camera, points)
    z = cam[..., 2:3]
    uv1 = (cam / z) @ camera.K.T
    return uv1[..., :2]


def intrinsics(focal_px: float, width: int, height: int) -> Float[np.ndarray, "3 3"]:
    """Square-pixel intrinsics with the principal point at the image centre."""
    return np.array(
        [[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def view_rotation(azimuth_deg: float, elevation_deg: float) -> Float[np.ndarray, "3 3"]:
    """World-to-camera rotation for MATLAB's ``view(az, el)``; image right stays horizontal.

    The viewpoint lies in the direction ``(sin az cos el, -cos az cos el, sin el)`` from the aim
    point; the camera looks back along it, with image right ``(cos az, sin az, 0)``.
    """
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    towards_viewer = np.array(
        [math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)]
    )
    forward = -towards_viewer
    right = np.array([math.cos(az), math.sin(az), 0.0])
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def look_at_camera(
    azimuth_deg: float,
    elevation_deg: float,
    distance_m: float,
    focal_px: float,
    width: int,
    height: int,
    target: Float[np.ndarray, 3] = (0.0, 0.0, 0.0),
    view: str = "custom",
) -> Camera:
    """A camera ``distance_m`` from ``target``, seen from MATLAB's ``view(az, el)`` direction.

    Arguments:
        azimuth_deg: rotation of the viewpoint about z0, counter-clockwise from the -y0 side.
        elevation_deg: angle of the viewpoint above the x0-y0 plane, -90..90.
        distance_m: distance from the camera centre to ``target``, metres (> 0).
        focal_px: focal length, pixels (> 0).
        width, height: image size, pixels (even, positive).
        target: the world point at the image centre, metres.
        view: the name recorded in the camera.

    Returns:
        A :class:`Camera`.
    """
    check_image_size(width, height)
    for name, value in (("distance", distance_m), ("focal length", focal_px)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"camera {name} must be a positive number, got {value!r}")
    for name, value in (("azimuth", azimuth_deg), ("elevation", elevation_deg)):
        if not math.isfinite(value):
            raise InputError(f"camera {name} must be a finite number of degrees, got {value!r}")
    if abs(elevation_deg) > 90:
        raise InputError(f"camera elevation must lie in -90..90 degrees, got {elevation_deg!r}")
    R = view_rotation(azimuth_deg, elevation_deg)
    target = np.asarray(target, dtype=float)
    center = target - distance_m * R[2]
    return Camera(
        K=intrinsics(focal_px, width, height),
        R=R,
        t=-R @ center,
        dist=np.zeros(5),
        width=int(width),
        height=int(height),
        view=view,
    )


def check_image_size(width, height) -> None:
    """Image sides must be positive even integers (video codecs need even sizes)."""
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise InputError(f"image {name} must be an integer, got {value!r}")
        if value <= 0:
            raise InputError(f"image {name} must be positive, got {value}")
        if value % 2:
            raise InputError(
                f"image {name} must be even (video codecs need even sizes), got {value}"
            )
        if value > MAX_IMAGE_SIDE:
            raise InputError(f"image {name} {value} exceeds the maximum {MAX_IMAGE_SIDE}")


def view_camera(
    view: str,
    width: int,
    height: int,
    toy_height_m: float,
    *,
    azimuth_deg: float | None = None,
    elevation_deg: float | None = None,
    distance_m: float | None = None,
    focal_px: float | None = None,
) -> Camera:
    """The camera of one of the study's views, framed for a toy of height ``toy_height_m``.

    Arguments:
        view: ``top``, ``front``, ``iso`` or ``custom``.
        width, height: image size, pixels.
        toy_height_m: the frame rod's height ``h_rod`` (sets the default distance and aim point).
        azimuth_deg, elevation_deg, distance_m, focal_px: override the view's defaults; ``custom``
            requires azimuth and elevation (distance and focal length default to the iso view's).

    Returns:
        A :class:`Camera` aimed at a point on the z0 axis.
    """
    if view not in VIEW_NAMES:
        raise InputError(f"unknown view {view!r} (choose from {', '.join(VIEW_NAMES)})")
    if view == "custom":
        if azimuth_deg is None or elevation_deg is None:
            raise InputError("the custom view needs an azimuth and an elevation (degrees)")
        az0, el0, dist0, aim0 = azimuth_deg, elevation_deg, *_VIEW_POSES["iso"][2:]
    else:
        az0, el0, dist0, aim0 = _VIEW_POSES[view]
    azimuth = az0 if azimuth_deg is None else azimuth_deg
    elevation = el0 if elevation_deg is None else elevation_deg
    distance = dist0 * toy_height_m if distance_m is None else distance_m
    check_image_size(width, height)
    focal = DEFAULT_FOCAL_PER_WIDTH * width if focal_px is None else focal_px
    return look_at_camera(
        azimuth,
        elevation,
        distance,
        focal,
        width,
        height,
        target=(0.0, 0.0, aim0 * toy_height_m),
        view=view,
    )
