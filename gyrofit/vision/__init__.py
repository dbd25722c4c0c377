"""Measure the gyroscope's angles in a video: markers, camera shake, calibration, geometry.

Quick use::

    import gyrofit.vision as gv
    obs = gv.extract("data/videos/ccw_top.mp4")      # the sidecar ccw_top.json gives the camera
    obs.to_csv("ccw_top_obs.csv")                    # t, alpha, beta, gamma, valid, tip_x, ...
    gv.write_overlay("ccw_top_overlay.png", "data/videos/ccw_top.mp4", obs)

Angles are the study's (z-x-z Euler angles of the frame, the axis (sin a sin b, -cos a sin b,
cos b) in {0}), in radians, unwrapped in time; a frame where a marker is not found or not trusted
is invalid (NaN), never filled in. The result is a :class:`gyrofit.observations.Observations`.
Nothing here needs the renderer: cameras, markers and sidecars are the core's
(:mod:`gyrofit.camera`, :mod:`gyrofit.markers`, :mod:`gyrofit.recording`).
"""

from ..observations import Observations
from ._calibration import Calibration, file_calibration, sidecar_calibration, video_calibration
from ._colors import (
    MarkerColor,
    auto_marker_colors,
    default_marker_colors,
    marker_color_from_bgr,
    parse_marker_hsv,
)
from ._degrade import degrade_video, hide_markers
from ._extract import extract
from ._geometry import (
    body_point,
    choose_branches,
    fit_circle,
    ray_sphere,
    ring_gamma,
    unwrap_valid,
)
from ._overlay import check_overlay_path, write_overlay
from ._self_calibration import self_calibrate
from ._stabilize import BackgroundRegistration, Stabilization
from ._tracking import Blob, MarkerTrack, MarkerTracker, find_blobs, reject_jumps
from ._video_reader import VideoInfo, VideoReader, probe_video

__all__ = [
    "BackgroundRegistration",
    "Blob",
    "Calibration",
    "MarkerColor",
    "MarkerTrack",
    "MarkerTracker",
    "Observations",
    "Stabilization",
    "VideoInfo",
    "VideoReader",
    "auto_marker_colors",
    "body_point",
    "check_overlay_path",
    "choose_branches",
    "default_marker_colors",
    "degrade_video",
    "extract",
    "file_calibration",
    "find_blobs",
    "fit_circle",
    "hide_markers",
    "marker_color_from_bgr",
    "parse_marker_hsv",
    "probe_video",
    "ray_sphere",
    "reject_jumps",
    "ring_gamma",
    "sidecar_calibration",
    "self_calibrate",
    "unwrap_valid",
    "video_calibration",
    "write_overlay",
]
