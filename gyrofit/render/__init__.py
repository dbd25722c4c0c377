"""Render the gyroscope: the study's animation and realistic synthetic recordings with ground truth.

The toy is built from ``params.geometry`` (rotor torus with its web, the frame's horizontal and
vertical tori, rod and knobs, a support under O, a tiled floor and a backdrop), posed from a
simulation or a trajectory CSV, and drawn by a pinhole camera with OpenCV only (depth-sorted,
culled quads, Phong shading). Frame k shows t = k / fps.

Quick use::

    import gyrofit, gyrofit.render as gr
    shot = gr.make_shot(gyrofit.preset("ccw_top"), view="top", recording=gr.RECORDING, seed=1)
    shot.write("ccw_top.mp4")          # and ccw_top.json beside it

The sidecar ``NAME.json`` (:mod:`gyrofit.recording`) holds the camera (:mod:`gyrofit.camera`),
the markers (:mod:`gyrofit.markers`), the parameters, the true state per frame and what the
recording preset did (shutter, noise, shake). The markers are matte balls of the default colours
(magenta tip, green ring, yellow rim); the body is grey steel, the rotor blue, the support dark
grey, the floor neutral.
"""

from ._camera import CAMERA_PRESET_NAMES, VIEW_NAMES, preset_camera, view_camera
from ._lighting import LIGHTING_NAMES, LIGHTINGS, Lighting, lighting_preset
from ._markers import marker_part
from ._mesh import Part, gyroscope_parts, support_height
from ._motion import Motion, interpolated_motion, read_trajectory, simulated_motion
from ._raster import Rasterizer, Scene, build_scene, render_background
from ._recording import PLAIN, RECORDING, CameraEffects, RecordingSettings
from ._shot import Shot, make_shot, render_video
from ._video import output_kind, write_clip

__all__ = [
    "CAMERA_PRESET_NAMES",
    "LIGHTINGS",
    "LIGHTING_NAMES",
    "Lighting",
    "lighting_preset",
    "preset_camera",
    "CameraEffects",
    "Motion",
    "PLAIN",
    "Part",
    "RECORDING",
    "Rasterizer",
    "RecordingSettings",
    "Scene",
    "Shot",
    "VIEW_NAMES",
    "build_scene",
    "gyroscope_parts",
    "interpolated_motion",
    "make_shot",
    "marker_part",
    "output_kind",
    "read_trajectory",
    "render_background",
    "render_video",
    "simulated_motion",
    "support_height",
    "view_camera",
    "write_clip",
]
