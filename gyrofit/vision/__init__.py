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

from .._runtime.lazy import lazy_names

# Public name -> the module that defines it (loaded on first use).
_NAMES = {
    "auto_marker_colors": "._colors",
    "BackgroundRegistration": "._stabilize",
    "Blob": "._tracking",
    "Calibration": "._calibration",
    "check_overlay_path": "._overlay",
    "choose_branches": "._geometry",
    "default_marker_colors": "._colors",
    "degrade_video": "._degrade",
    "extract": "._extract",
    "extract_reusing": "._reuse",
    "extraction_key": "._reuse",
    "file_calibration": "._calibration",
    "find_blobs": "._tracking",
    "fit_circle": "._geometry",
    "hide_markers": "._degrade",
    "marker_color_from_bgr": "._colors",
    "MarkerColor": "._colors",
    "MarkerTrack": "._tracking",
    "MarkerTracker": "._tracking",
    "Observations": "..observations",
    "parse_marker_hsv": "._colors",
    "probe_video": "._video_reader",
    "ray_sphere": "._geometry",
    "reject_jumps": "._tracking",
    "ring_gamma": "._geometry",
    "self_calibrate": "._self_calibration",
    "sidecar_calibration": "._calibration",
    "Stabilization": "._stabilize",
    "unwrap_valid": "._geometry",
    "video_calibration": "._calibration",
    "VideoInfo": "._video_reader",
    "VideoReader": "._video_reader",
    "write_overlay": "._overlay",
}
__getattr__, __dir__ = lazy_names(__name__, _NAMES)
__all__ = sorted(_NAMES)
