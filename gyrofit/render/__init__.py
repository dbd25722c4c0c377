"""Render the gyroscope: the study's animation and realistic synthetic recordings with ground truth.

The toy is built from ``params.geometry`` (rotor torus with its web, the frame's horizontal and
vertical tori, rod and knobs, a support under O, a tiled floor and a backdrop), posed from a
simulation or a trajectory CSV, and drawn by a pinhole camera with OpenCV only (depth-sorted,
culled quads, Phong shading). Frame k shows t = k / fps.

Quick use::

    import gyrofit, gyrofit.render as gr
    shot = gr.make_shot(gyrofit.preset("ccw_top"), view="top", recording=gr.RECORDING, seed=1)
    shot.write("ccw_top.mp4")          # and ccw_top.json beside it

The sidecar ``NAME.json`` holds ``fps``, ``n_frames``, ``width``, ``height``, ``view``, ``camera``
(``K`` 3x3, ``R`` 3x3, ``t`` 3, ``dist`` 5; ``x_cam = R x_world + t``, world = {0} in metres,
origin at O), ``markers`` (name -> ``body`` "frame" or "rotor", ``position_m`` in that body's frame
{3} or {4}, ``bgr``, ``radius_m``), ``params`` (SI), ``truth`` (the study's 8-state X per frame,
SI), and also ``t`` (frame times), ``state_names``, ``source`` and ``recording``: null for plain
frames, else ``settings``, ``seed``, ``subframes`` and ``shake``, one ``[dx, dy, angle_deg]`` per
frame: the camera shake moved each pixel p of the sharp image to ``A (p - c) + c + (dx, dy)``, with
A the rotation of ``cv2.getRotationMatrix2D(c, angle_deg, 1)`` and c the image centre.

Default markers (see :mod:`gyrofit.render._markers`): ``tip`` magenta (255, 0, 255) on the top
knob, ``ring`` green (0, 255, 0) on the horizontal ring, ``rim`` yellow (0, 255, 255) on the rotor;
colours in BGR. The body is grey steel, the rotor blue, the support dark grey, the floor neutral.
"""

from ._camera import (
    VIEW_NAMES,
    Camera,
    look_at_camera,
    project_points,
    to_camera,
    view_camera,
)
from ._markers import MARKER_COLORS, Marker, default_markers, marker_part
from ._mesh import Part, gyroscope_parts, support_height
from ._motion import Motion, interpolated_motion, read_trajectory, simulated_motion
from ._raster import Rasterizer, Scene, build_scene, render_background
from ._recording import PLAIN, RECORDING, CameraEffects, RecordingSettings
from ._shot import Shot, make_shot, render_video
from ._video import output_kind, sidecar_path, write_clip

__all__ = [
    "Camera",
    "CameraEffects",
    "MARKER_COLORS",
    "Marker",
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
    "default_markers",
    "gyroscope_parts",
    "interpolated_motion",
    "look_at_camera",
    "make_shot",
    "marker_part",
    "output_kind",
    "project_points",
    "read_trajectory",
    "render_background",
    "render_video",
    "sidecar_path",
    "simulated_motion",
    "support_height",
    "to_camera",
    "view_camera",
    "write_clip",
]
