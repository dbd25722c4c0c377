"""Render the gyroscope: the study's animation and realistic synthetic recordings with ground truth.

The toy is built from ``params.geometry`` (rotor torus with its web, the frame's horizontal and
vertical tori, rod and knobs, a support under O, a tiled floor and a backdrop), posed from a
simulation or a trajectory CSV, and drawn by a pinhole camera with OpenCV only (depth-sorted,
culled quads, Phong shading). Frame k shows t = k / fps.

The camera may move as a phone held by a person does (:func:`camera_path`, ``camera_path=`` of
:func:`make_shot`): ``still`` (the default), ``elbows`` (resting on the elbows: 0.22 deg turn
RMS, 0.6 mm shift RMS), ``free-hand`` (0.9 deg, 2.4 mm) or ``walk-around`` (a turn of
``walk_deg`` round the toy in a free hand), each seeded; it is placed anew for every sub-frame,
so its motion blurs the picture. A phone's variable frame rate (``drop_frames``,
``frame_jitter_s``: :func:`frame_clock`) is written as an MP4 with each frame's time stamp.

Quick use::

    import gyrofit, gyrofit.render as gr
    shot = gr.make_shot(gyrofit.preset("ccw_top"), view="top", recording=gr.RECORDING, seed=1)
    shot.write("ccw_top.mp4")          # and ccw_top.json beside it

The sidecar ``NAME.json`` (:mod:`gyrofit.recording`) holds the camera (:mod:`gyrofit.camera`),
the markers (:mod:`gyrofit.markers`), the parameters, the true state per frame and what the
recording preset did (shutter, noise, shake); for a moving camera also the camera at every frame
(``frame_cameras``) and the path (``camera_path``), for a phone's clock its ``timing``. The
markers are matte balls of the default colours (magenta tip, green ring, yellow rim); the body is
grey steel, the rotor blue, the support dark grey, the floor neutral.
"""

from .._runtime.lazy import lazy_names

# Public name -> the module that defines it (loaded on first use).
_NAMES = {
    "build_scene": "._raster",
    "camera_path": "._paths",
    "CAMERA_PATH_NAMES": "._paths",
    "CAMERA_PRESET_NAMES": "._camera",
    "CameraEffects": "._recording",
    "CameraPath": "._paths",
    "draw_hand": "._paths",
    "frame_clock": "._timing",
    "FrameClock": "._timing",
    "gyroscope_parts": "._mesh",
    "Hand": "._paths",
    "interpolated_motion": "._motion",
    "Lighting": "._lighting",
    "LIGHTING_NAMES": "._lighting",
    "lighting_preset": "._lighting",
    "LIGHTINGS": "._lighting",
    "make_shot": "._shot",
    "marker_part": "._markers",
    "Motion": "._motion",
    "output_kind": "._video",
    "Part": "._mesh",
    "PLAIN": "._recording",
    "preset_camera": "._camera",
    "Rasterizer": "._raster",
    "read_trajectory": "._motion",
    "RECORDING": "._recording",
    "RecordingSettings": "._recording",
    "render_background": "._raster",
    "render_video": "._shot",
    "Scene": "._raster",
    "Shot": "._shot",
    "simulated_motion": "._motion",
    "support_height": "._mesh",
    "view_camera": "._camera",
    "VIEW_NAMES": "._camera",
    "write_clip": "._video",
}
__getattr__, __dir__ = lazy_names(__name__, _NAMES)
__all__ = sorted(_NAMES)
