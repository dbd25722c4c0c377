"""Measure the gyroscope's angles in a video: markers, camera shake, calibration, geometry.

Quick use::

    import gyrofit.vision as gv
    obs = gv.extract("data/videos/ccw_top.mp4")      # the sidecar ccw_top.json gives the camera
    obs.to_csv("ccw_top_obs.csv")                    # t, alpha, beta, gamma, valid, tip_x, ...
    gv.write_overlay("ccw_top_overlay.png", "data/videos/ccw_top.mp4", obs)

Angles are the study's (z-x-z Euler angles of the frame, the axis (sin a sin b, -cos a sin b,
cos b) in {0}), in radians, unwrapped in time; a frame where a marker is not found or not trusted
is invalid (NaN), never filled in.
"""

from ._calibration import (
    Calibration,
    MarkerLayout,
    automatic_top_calibration,
    camera_from_dict,
    fit_circle,
    fit_ellipse,
    read_camera_file,
    top_camera,
)
from ._extract import extract
from ._geometry import (
    axis_angles,
    choose_branches,
    pixel_rays,
    project,
    ray_sphere,
    ring_gamma,
    unwrap_valid,
    wrap,
)
from ._markers import (
    Blob,
    MarkerColor,
    MarkerTrack,
    MarkerTracker,
    auto_marker_colors,
    default_marker_colors,
    find_blobs,
    marker_color_from_bgr,
    parse_marker_hsv,
    reject_jumps,
)
from ._observations import Observations
from ._overlay import check_overlay_path, write_overlay
from ._stabilize import BackgroundRegistration, Stabilization
from ._video_reader import VideoInfo, VideoReader, probe_video

__all__ = [
    "BackgroundRegistration",
    "Blob",
    "Calibration",
    "MarkerColor",
    "MarkerLayout",
    "MarkerTrack",
    "MarkerTracker",
    "Observations",
    "Stabilization",
    "VideoInfo",
    "VideoReader",
    "auto_marker_colors",
    "automatic_top_calibration",
    "check_overlay_path",
    "axis_angles",
    "camera_from_dict",
    "choose_branches",
    "default_marker_colors",
    "extract",
    "find_blobs",
    "fit_circle",
    "fit_ellipse",
    "marker_color_from_bgr",
    "parse_marker_hsv",
    "pixel_rays",
    "probe_video",
    "project",
    "ray_sphere",
    "read_camera_file",
    "reject_jumps",
    "ring_gamma",
    "top_camera",
    "unwrap_valid",
    "wrap",
    "write_overlay",
]
