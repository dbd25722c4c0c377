"""A shot: the gyroscope posed from a trajectory and filmed by one camera, frame k at t = k / fps
(or at a phone's times, :mod:`._timing`).

:func:`make_shot` does all the physics up front (one simulation over every frame and sub-frame
time, or one interpolation of a trajectory CSV); :meth:`Shot.frames` then only draws.

The camera follows a camera path (:mod:`._paths`; still by default). A moving camera is placed
anew for every sub-frame of the exposure, so its motion blurs the picture: the toy is drawn
through each sub-frame's camera, on the frame camera's floor and backdrop moved as the floor
moves between the two (:meth:`Rasterizer.render_near`). A moving camera replaces the recording
preset's whole-image shake (off for it).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

import cv2
import numpy as np
from equinox import Module
from tqdm.auto import tqdm

from .._errors import InputError
from ..camera import Camera, project_points, to_camera
from ..markers import Marker, default_markers
from ..model._params import GyroParams, load_params
from ..quantities import STATE_NAMES
from ..recording import sidecar_document
from ._camera import preset_camera, view_camera
from ._lighting import Lighting, lighting_preset
from ._markers import marker_part
from ._mesh import gyroscope_parts, support_height
from ._motion import frame_count, interpolated_motion, read_trajectory, simulated_motion
from ._paths import CameraPath, camera_path
from ._raster import NEAR_PLANE_M, Rasterizer, build_scene
from ._recording import PLAIN, CameraEffects, RecordingSettings, subframe_count, subframe_offsets
from ._timing import FrameClock, frame_clock
from ._video import write_clip

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float

DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 30.0
DEFAULT_T_END = 7.0
DEFAULT_SUPERSAMPLE = 2


class Shot(Module):
    """Everything needed to draw a clip.

    Attributes:
        rasterizer: the scene (toy and markers) and the camera (at the first frame).
        markers: the markers drawn, by name.
        params: the gyroscope.
        fps: frames per second (the nominal rate).
        frame_times: t_k = t_0 + k / fps (or the clock's times), s.
        truth: the study's state X at each frame time (SI).
        frame_poses: body orientations (world, frame, rotor) at each frame time.
        poses: body orientations (world, frame, rotor) at each frame's sub-frame times.
        recording: the camera realism settings.
        seed: the seed of the recording's random draws.
        source: where the motion came from (for the sidecar).
        camera_path: the camera at any time (still: the rasterizer's camera).
        subframe_offsets: the sub-frames' times from their frame's time, s.
        clock: when the frames are exposed (slots, drops, jitter).
    """

    rasterizer: Rasterizer
    markers: dict
    params: GyroParams
    fps: float
    frame_times: Float[np.ndarray, " n"]
    truth: Float[np.ndarray, "n 8"]
    frame_poses: Float[np.ndarray, "n 3 3 3"]
    poses: Float[np.ndarray, "n s 3 3 3"]
    recording: RecordingSettings
    seed: int
    source: dict
    camera_path: CameraPath
    subframe_offsets: Float[np.ndarray, " s"]
    clock: FrameClock

    @property
    def camera(self) -> Camera:
        """The camera (at the first frame, for a moving one)."""
        return self.rasterizer.camera

    @property
    def moving(self) -> bool:
        """True for a camera path other than still."""
        return self.camera_path.moving

    @property
    def frame_cameras(self) -> Camera | None:
        """For a moving camera, the camera at each frame time, stacked (``K`` ``(n, 3, 3)``,
        ``R`` ``(n, 3, 3)``, ``t`` ``(n, 3)``, ``dist`` ``(n, 5)``); None for a still one."""
        return self.camera_path(self.frame_times) if self.moving else None

    @property
    def n_frames(self) -> int:
        return int(self.frame_times.shape[0])

    @property
    def n_subframes(self) -> int:
        return int(self.poses.shape[1])

    def effects(self) -> CameraEffects:
        """The recording's random draws (the same for every call: seeded)."""
        return CameraEffects(
            self.recording,
            self.n_frames,
            self.fps,
            self.camera.width,
            self.camera.height,
            self.seed,
            times=self.frame_times if self.clock.variable else None,
        )

    def frame_rasterizer(self, k: int) -> Rasterizer:
        """The rasteriser through frame ``k``'s camera (the shot's own for a still camera)."""
        if not self.moving or k == 0:
            return self.rasterizer
        return self.rasterizer.moved(self.camera_path(self.frame_times[k]))

    def plain_frame(self, k: int, labels: bool = False):
        """Frame ``k`` without any recording effect, at t_k exactly: ``(image, labels or None)``."""
        return self.frame_rasterizer(k).render(self.frame_poses[k], labels=labels)

    def subframe_images(self, k: int) -> Iterator[np.ndarray]:
        """Frame ``k``'s sub-frames (BGR ``uint8``, no recording effect), each drawn at its time
        through the camera then."""
        if not self.moving:
            for pose in self.poses[k]:
                yield self.rasterizer.render(pose)[0]
            return
        frame = self.frame_rasterizer(k)
        if self.n_subframes == 1:  # the sub-frame is the frame's own time
            yield frame.render(self.poses[k, 0])[0]
            return
        for t, pose in zip(self.frame_times[k] + self.subframe_offsets, self.poses[k]):
            yield frame.render_near(self.camera_path(t), pose)

    def frames(self, progress: bool = False) -> Iterator[np.ndarray]:
        """The clip's frames (BGR ``uint8``), rendered one at a time.

        Arguments:
            progress: show a tqdm progress bar.
        """
        bar = tqdm(
            total=self.n_frames,
            unit="frame",
            desc="render",
            disable=None if progress else True,
            leave=False,
        )
        try:
            if self.recording.is_plain:
                for k in range(self.n_frames):
                    yield next(self.subframe_images(k))  # one sub-frame, at the frame's time
                    bar.update()
                return
            effects = self.effects()
            acc = np.empty((self.camera.height, self.camera.width, 3), np.float32)
            for k in range(self.n_frames):
                acc[:] = 0.0
                for image in self.subframe_images(k):
                    cv2.accumulate(image, acc)
                yield effects.apply(k, acc / self.n_subframes)
                bar.update()
        finally:
            bar.close()

    def marker_pixels(self) -> dict[str, Float[np.ndarray, "n 2"]]:
        """Each marker centre's projection ``(u, v)`` at every frame time, through the camera
        then (no camera shake)."""
        if not self.moving:
            return {
                name: project_points(self.camera, self.marker_world(name)) for name in self.markers
            }
        cameras, n = self.frame_cameras, self.n_frames
        # every frame camera projects every frame's point; frame k's own is entry (k, k)
        return {
            name: project_points(cameras, self.marker_world(name))[np.arange(n), np.arange(n)]
            for name in self.markers
        }

    def marker_world(self, name: str) -> Float[np.ndarray, "n 3"]:
        """A marker centre's position in {0} at every frame time, metres."""
        marker = self.markers[name]
        rot = self.frame_poses[:, 2 if marker.body == "rotor" else 1]
        return rot @ np.asarray(marker.position_m, dtype=float)

    def sidecar(self) -> dict:
        """The sidecar document (see :mod:`gyrofit.render` for its keys)."""
        recording = None
        if not self.recording.is_plain:
            recording = {
                "settings": self.recording.as_dict(),
                "seed": int(self.seed),
                "subframes": self.n_subframes,
                "shake": np.round(self.effects().jitter, 6).tolist(),
            }
        document = sidecar_document(
            fps=self.fps,
            camera=self.camera,
            markers=self.markers,
            params=self.params.as_dict(),
            frame_times=self.frame_times,
            truth=self.truth,
            source=self.source,
            recording=recording,
            state_names=STATE_NAMES,
            frame_cameras=self.frame_cameras,
        )
        document["lighting"] = self.rasterizer.lighting.as_dict()
        if self.moving:
            document["camera_path"] = self.camera_path.describe()
        if self.clock.variable:
            document["timing"] = self.clock.describe()
        return document

    def write(self, path: str | os.PathLike, progress: bool = False):
        """Write the clip (``.mp4``, ``.gif``, ``.png`` strip or a folder) and its sidecar
        ``NAME.json``, atomically. Returns the sidecar's path."""
        return write_clip(
            path,
            self.frames(progress),
            fps=self.fps,
            width=self.camera.width,
            height=self.camera.height,
            n_frames=self.n_frames,
            sidecar=self.sidecar(),
            stamps=self.clock.stamps() if self.clock.variable else None,
        )


def _check_camera_clearance(camera: Camera, scene, params: GyroParams) -> None:
    # Everything on the frame and rotor stays within a sphere about O; the support is fixed.
    (w0, w1), (m0, m1) = (
        scene.vertex_ranges[0],
        (scene.vertex_ranges[1][0], scene.vertex_ranges[2][1]),
    )
    reach = float(np.max(np.linalg.norm(scene.vertices[m0:m1], axis=1)))
    nearest = min(
        float(to_camera(camera, np.zeros(3))[2]) - reach,
        float(np.min(to_camera(camera, scene.vertices[w0:w1])[:, 2])),
    )
    if nearest <= NEAR_PLANE_M:
        raise InputError(
            "the camera is too close to the gyroscope (part of it would be behind the camera); "
            "increase the distance"
        )


def make_shot(
    x0=None,
    *,
    traj: str | os.PathLike | Mapping[str, np.ndarray] | None = None,
    params: GyroParams | None = None,
    view: str = "iso",
    size: tuple[int, int] = DEFAULT_SIZE,
    fps: float = DEFAULT_FPS,
    t_end: float | None = None,
    recording: RecordingSettings | None = None,
    seed: int = 0,
    markers: Mapping[str, Marker] | None = None,
    camera: Camera | None = None,
    azimuth_deg: float | None = None,
    elevation_deg: float | None = None,
    distance_m: float | None = None,
    focal_px: float | None = None,
    roll_deg: float = 0.0,
    camera_pos_m=None,
    look_at_m=None,
    camera_preset: str | None = None,
    lighting: str | Lighting = "studio",
    glossy_markers: bool = False,
    supersample: int = DEFAULT_SUPERSAMPLE,
    source: dict | None = None,
    camera_path: str | CameraPath = "still",
    path_seed: int | None = None,
    walk_deg: float | None = None,
    drop_frames: float = 0.0,
    frame_jitter_s: float = 0.0,
) -> Shot:
    """Pose the gyroscope from a simulation or a trajectory and set up the camera.

    Arguments:
        x0: initial state (the study's X at t = 0), or None when ``traj`` is given.
        traj: a trajectory CSV path (as written by ``gyrofit simulate``) or its columns.
        params: the gyroscope; default the study's toy.
        view: ``top``, ``front``, ``iso`` or ``custom`` (needs ``azimuth_deg``, ``elevation_deg``).
        size: ``(width, height)``, pixels, both even.
        fps: frames per second (> 0).
        t_end: clip length, s; ``floor(t_end * fps)`` frames; default 7 s (the whole trajectory
            for ``traj``).
        recording: realism settings (``RECORDING`` for the preset); default none (plain frames).
        seed: seed of the recording's noise, shake and flicker.
        markers: markers by name; default :func:`default_markers` (tip, ring, rim).
        camera: use this camera instead of a view.
        azimuth_deg, elevation_deg, distance_m, focal_px: override the view's camera.
        roll_deg: turn the camera about its optical axis (the picture turns clockwise).
        camera_pos_m, look_at_m: put the camera anywhere (world metres), aimed at a point.
        camera_preset: a camera placed as people film (see
            :data:`gyrofit.render.CAMERA_PRESET_NAMES`), instead of the view's.
        lighting: a lighting preset's name (``studio``, ``window``, ``warm``, ``dim``) or a
            :class:`Lighting`.
        glossy_markers: stickers with a specular highlight instead of matte ones.
        supersample: anti-aliasing factor (1..4).
        source: a description of the motion's origin for the sidecar.
        camera_path: how the camera moves over the clip (:mod:`._paths`): ``still``,
            ``elbows``, ``free-hand`` or ``walk-around`` about the camera the other arguments
            place, or a :class:`CameraPath` (which then places the camera itself).
        path_seed: seed of the path's hand (default ``seed``).
        walk_deg: the walk-around's turn round z0, degrees (default 20).
        drop_frames: the fraction of frame slots a phone drops (:mod:`._timing`; the clip then
            has fewer frames and is written as an ``.mp4`` with each frame's time stamp).
        frame_jitter_s: the standard deviation of each frame's time about its slot, s.

    Returns:
        A :class:`Shot`.
    """
    if (x0 is None) == (traj is None):
        raise InputError("give exactly one of an initial state x0 or a trajectory traj")
    params = load_params() if params is None else params
    recording = PLAIN if recording is None else recording
    if not isinstance(recording, RecordingSettings):
        raise InputError(f"recording must be RecordingSettings, got {type(recording).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float))
        or not math.isfinite(fps)
        or fps <= 0
    ):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise InputError(f"size must be (width, height), got {size!r}")
    width, height = size
    h_rod = float(params.geometry.h_rod)
    lighting = lighting_preset(lighting) if isinstance(lighting, str) else lighting
    if not isinstance(lighting, Lighting):
        raise InputError(f"lighting must be a preset's name or a Lighting, got {lighting!r}")
    if isinstance(camera_path, CameraPath):
        if camera is not None:
            raise InputError("give the camera either as camera or as camera_path, not both")
        camera = camera_path.camera
    if camera is None and camera_preset is not None:
        camera = preset_camera(camera_preset, width, height, h_rod)
    if camera is None:
        camera = view_camera(
            view,
            width,
            height,
            h_rod,
            azimuth_deg=azimuth_deg,
            elevation_deg=elevation_deg,
            distance_m=distance_m,
            focal_px=focal_px,
            roll_deg=roll_deg,
            camera_pos_m=camera_pos_m,
            look_at_m=look_at_m,
        )
    markers = default_markers(params) if markers is None else dict(markers)
    for name, marker in markers.items():
        if not isinstance(marker, Marker) or marker.name != name:
            raise InputError(f"markers[{name!r}] must be a Marker named {name!r}")
    # Marker balls on the rod's axis (the tip's, on the top knob) end the rod at their surface.
    on_axis = [
        (float(m.position_m[2]), m.radius_m)
        for m in markers.values()
        if m.body == "frame" and math.hypot(m.position_m[0], m.position_m[1]) < 1e-9
    ]
    parts = gyroscope_parts(params, balls=on_axis) + [
        marker_part(m, glossy=glossy_markers) for m in markers.values()
    ]
    scene = build_scene(parts, -support_height(params))
    _check_camera_clearance(camera, scene, params)

    table = None
    if traj is not None:
        table = (
            read_trajectory(traj)
            if isinstance(traj, (str, os.PathLike))
            else {k: np.asarray(v, float) for k, v in traj.items()}
        )
        t0, t_last = float(table["t"][0]), float(table["t"][-1])
        span = t_last - t0
        t_end = span if t_end is None else t_end
        n = frame_count(t_end, fps)
        if t0 + (n - 1) / fps > t_last + 1e-9:
            raise InputError(
                f"the trajectory covers {span:g} s, shorter than the {t_end:g} s asked for"
            )
        max_rate = float(np.max(np.abs(np.stack([table[s] for s in STATE_NAMES[4:]])).sum(axis=0)))
        source = source or {"traj": str(traj) if isinstance(traj, (str, os.PathLike)) else "table"}
    else:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (8,) or not np.all(np.isfinite(x0)):
            raise InputError(f"x0 must be 8 finite numbers (the study's state), got {x0!r}")
        t0 = 0.0
        n = frame_count(DEFAULT_T_END if t_end is None else t_end, fps)
        max_rate = float(np.abs(x0[4:]).sum())
        source = source or {"x0": x0.tolist()}

    clock = frame_clock(n, fps, drop_frames, frame_jitter_s, int(seed))
    frame_times = t0 + clock.offsets
    n = clock.slots.size
    path = camera_path
    if not isinstance(path, CameraPath):
        path_seed = seed if path_seed is None else path_seed
        path = _path(path, camera, frame_times, path_seed, walk_deg)
    if path.moving:
        for t in frame_times:
            _check_camera_clearance(path(t), scene, params)
        recording = recording.replace(jitter_px=0.0, jitter_deg=0.0)  # the path moves it
    n_sub = subframe_count(recording, fps, max_rate)
    offsets = subframe_offsets(recording, fps, n_sub)
    sub_times = frame_times[:, None] + offsets[None, :]
    times = np.concatenate([frame_times, sub_times.ravel()])
    motion = (
        interpolated_motion(table, times, params)
        if table is not None
        else simulated_motion(x0, times, params)
    )
    rotations = motion.body_rotations()
    poses = rotations[n:].reshape(n, n_sub, 3, 3, 3)
    rasterizer = Rasterizer(
        scene, path(frame_times[0]), supersample, shadow_radius_m=0.4 * h_rod, lighting=lighting
    )
    return Shot(
        rasterizer=rasterizer,
        markers=markers,
        params=params,
        fps=float(fps),
        frame_times=frame_times,
        truth=motion.states[:n],
        frame_poses=rotations[:n],
        poses=poses,
        recording=recording,
        seed=int(seed),
        source=source,
        camera_path=path,
        subframe_offsets=offsets,
        clock=clock,
    )


def _path(kind, camera: Camera, frame_times, seed, walk_deg) -> CameraPath:
    if not isinstance(kind, str):
        raise InputError(
            f"camera_path must be a path's name or a CameraPath, got {type(kind).__name__}"
        )
    return camera_path(
        kind, camera, float(frame_times[0]), float(frame_times[-1]), seed=seed, walk_deg=walk_deg
    )


def render_video(path: str | os.PathLike, x0=None, *, progress: bool = False, **kwargs) -> dict:
    """Render a clip straight to a file: :func:`make_shot` then :meth:`Shot.write`.

    Arguments:
        path: ``.mp4``, ``.gif``, ``.png`` (strip) or a folder name; the sidecar is ``NAME.json``.
        x0: initial state (or pass ``traj=...``).
        progress: show a progress bar.
        **kwargs: :func:`make_shot`'s keywords.

    Returns:
        The sidecar document.
    """
    from ._video import check_output, check_stamped_output

    check_output(path)  # before the simulation: a bad path fails fast and writes nothing
    if kwargs.get("drop_frames") or kwargs.get("frame_jitter_s"):
        check_stamped_output(path)
    shot = make_shot(x0, **kwargs)
    shot.write(path, progress=progress)
    return shot.sidecar()
