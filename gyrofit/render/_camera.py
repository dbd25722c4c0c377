"""The study's views, and cameras placed anywhere, framed for the toy (see :mod:`gyrofit.camera`).

Views follow MATLAB's ``view(az, el)``, which the study's animation used:

    view    azimuth  elevation   looks at
    top        0        90       straight down z0; x0 right, y0 up in the image
    front      0         0       horizontally along +y0; x0 right, z0 up
    iso      -37.5      30       MATLAB's default 3-D view (``view(3)``)
    custom   --azimuth, --elevation, --distance, --focal

Any view can be turned about its optical axis (``roll``), and a camera can instead stand at any
position aimed at any point (``camera_pos``, ``look_at``), as a person filming would hold it.
Camera presets place it so (positions in units of the toy's height h_rod, world {0}):

    preset             position (x, y, z)    looks at          roll  focal/width  like
    tilted-top         (0.25, -0.3, 3.2)     (0.3, 0.1, 0.3)    25    1.5          a phone held
                                                                                   over the toy
    rolled-iso         the iso view                             12    1.5          iso, crooked
    handheld-oblique   (2.0, -2.4, 2.2)      (0.4, 0.25, 0.4)   -6    1.1          from a chair
    low-front          (0.35, -4.0, 0.5)     (0.1, 0.0, 0.35)    3    2.0          on the table
    wide-close         (-1.1, -1.4, 2.0)     (-0.2, 0.2, 0.4)    8    0.8          close, wide
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._constants import CAMERA_PRESET_NAMES, VIEW_NAMES
from .._errors import InputError
from ..camera import Camera, check_image_size, look_at, orbit_camera

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float

# Default framing per view, for the study's toy: (azimuth deg, elevation deg, distance in units of
# the toy's height h_rod, height of the aim point in units of h_rod). The focal length defaults to
# DEFAULT_FOCAL_PER_WIDTH * image width, so a bigger image shows the same scene, only sharper.
_VIEW_POSES = {
    "top": (0.0, 90.0, 2.4, 0.9),
    "front": (0.0, 0.0, 4.5, 0.12),
    "iso": (-37.5, 30.0, 4.2, 0.22),
}
DEFAULT_FOCAL_PER_WIDTH = 1.5
# name -> (position / h_rod, look-at point / h_rod, roll deg, focal / width); see the docstring.
CAMERA_PRESETS = {
    "tilted-top": ((0.25, -0.3, 3.2), (0.3, 0.1, 0.3), 25.0, 1.5),
    "handheld-oblique": ((2.0, -2.4, 2.2), (0.4, 0.25, 0.4), -6.0, 1.1),
    "low-front": ((0.35, -4.0, 0.5), (0.1, 0.0, 0.35), 3.0, 2.0),
    "wide-close": ((-1.1, -1.4, 2.0), (-0.2, 0.2, 0.4), 8.0, 0.8),
}
ROLLED_ISO_DEG = 12.0
assert set(CAMERA_PRESET_NAMES) == set(CAMERA_PRESETS) | {"rolled-iso"}


def preset_camera(name: str, width: int, height: int, toy_height_m: float) -> Camera:
    """A camera preset (see the module docstring), framed for a toy of height ``toy_height_m``."""
    if name == "rolled-iso":
        return view_camera("iso", width, height, toy_height_m, roll_deg=ROLLED_ISO_DEG)
    if name not in CAMERA_PRESETS:
        raise InputError(
            f"unknown camera preset {name!r} (choose from {', '.join(CAMERA_PRESET_NAMES)})"
        )
    position, target, roll, focal = CAMERA_PRESETS[name]
    check_image_size(width, height)
    h = float(toy_height_m)
    return look_at(
        np.asarray(position) * h,
        np.asarray(target) * h,
        focal * width,
        width,
        height,
        roll,
        "custom",
    )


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
    roll_deg: float = 0.0,
    camera_pos_m: Float[np.ndarray, "3"] | None = None,
    look_at_m: Float[np.ndarray, "3"] | None = None,
) -> Camera:
    """The camera of one of the study's views, or one placed anywhere, for a toy of height
    ``toy_height_m``.

    Arguments:
        view: ``top``, ``front``, ``iso`` or ``custom`` (the name recorded in the camera).
        width, height: image size, pixels.
        toy_height_m: the frame rod's height ``h_rod`` (sets the default distance and aim point).
        azimuth_deg, elevation_deg, distance_m, focal_px: override the view's defaults; ``custom``
            requires azimuth and elevation unless ``camera_pos_m`` is given (distance and focal
            length default to the iso view's).
        roll_deg: turn the camera about its optical axis (the picture turns clockwise).
        camera_pos_m: put the camera here (world metres) instead of on the view's orbit; it
            looks at ``look_at_m`` (default the view's aim point on the z0 axis).
        look_at_m: the world point at the image centre (default the view's aim point).

    Returns:
        A :class:`gyrofit.camera.Camera`.
    """
    if view not in VIEW_NAMES:
        raise InputError(f"unknown view {view!r} (choose from {', '.join(VIEW_NAMES)})")
    check_image_size(width, height)
    focal = DEFAULT_FOCAL_PER_WIDTH * width if focal_px is None else focal_px
    placed = camera_pos_m is not None
    if placed and (azimuth_deg is not None or elevation_deg is not None or distance_m is not None):
        raise InputError(
            "give the camera either a position (and look-at point) or an azimuth, elevation and "
            "distance, not both"
        )
    if view == "custom" and not placed:
        if azimuth_deg is None or elevation_deg is None:
            raise InputError("the custom view needs an azimuth and an elevation (degrees)")
    az0, el0, dist0, aim0 = _VIEW_POSES["iso" if view == "custom" else view]
    target = np.array([0.0, 0.0, aim0 * toy_height_m]) if look_at_m is None else look_at_m
    if placed:
        return look_at(camera_pos_m, target, focal, width, height, roll_deg, view)
    return orbit_camera(
        az0 if azimuth_deg is None else azimuth_deg,
        el0 if elevation_deg is None else elevation_deg,
        dist0 * toy_height_m if distance_m is None else distance_m,
        focal,
        width,
        height,
        target=target,
        roll_deg=roll_deg,
        view=view,
    )
