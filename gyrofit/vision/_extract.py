"""``extract``: a recording in, the study's angles per frame out.

Two passes over the video (decoding is cheap next to the rest):

1. markers: every frame's tip and ring blobs are tracked (``_markers``), and where the picture
   changes is noted (the toy's region, to keep it out of the background); every few frames the
   static scene's features are followed, to see whether the camera moved (``_camera_path``);
2. a camera that stood still: camera shake, every frame registered to the mean frame on the
   static background (``_stabilize``), the marker pixels moved to the mean camera. A camera that
   moved (measured, never assumed: the toy's region moved by more than a registration of shake
   follows, and than the measurement's noise): the static scene followed through every frame,
   and a pose for each frame (``_camera_path``).

Then the calibration (sidecar, camera file or the video itself, ``_calibration``; a moving
camera's is a reference camera and its path, each frame seen through its own camera), the tip's
rays on the sphere of radius ell_tip -> (alpha, beta) with the front/back choice, gamma from the
ring, unwrapping in time (``_geometry``).
"""

from __future__ import annotations

import math
import os
import pathlib
from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from tqdm.auto import tqdm

from .._constants import DEFAULT_TABLE_HEIGHT_M
from .._errors import InputError
from .._runtime.io import plain
from ..camera import Camera, camera_from_dict, camera_of_frame, frame_axis, frame_cameras_from_dict
from ..markers import tip_length
from ..model._params import GyroParams, load_params
from ..model._rotation import axis_angles
from ..observations import Observations
from ..recording import Sidecar, find_sidecar
from ._calibration import (
    VIEWS,
    Calibration,
    centring_offset,
    file_calibration,
    layout_from_params,
    sidecar_calibration,
    tip_points,
    video_calibration,
)
from ._camera_path import (
    scene_motion,
    solve_path,
    steady_by_homography,
    table_normal,
    toy_region,
    track_scene,
)
from ._colors import (
    MIN_AREA_PX,
    MarkerColor,
    auto_marker_colors,
    marker_color_from_bgr,
    parse_marker_hsv,
)
from ._geometry import ring_gamma, unwrap_valid
from ._stabilize import (
    BackgroundRegistration,
    MeanFrame,
    MotionMask,
    no_stabilization,
    relative_to_mean,
)
from ._tracking import MarkerTrack, MarkerTracker
from ._video_reader import VideoReader, probe_video

AUTO_SAMPLE_FRAMES = 8
AUTO_BUFFER_FRAMES = 24
MARKER_MASK_RADII = (
    2.5  # the registration ignores this many blob radii (plus a margin) about markers
)
MIN_STATIC_FRACTION = 0.05
SIDE_VIEW_DEG = 70.0
KEEP_GRAY_BYTES = 256 * 2**20  # a recording's grey frames up to this are kept between passes
SPIN_NAMES = {"ccw": 1, "cw": -1, "auto": None, None: None, 1: 1, -1: -1}
MOTION_SAMPLE_STEP = 6  # every this many frames, the first pass follows the static scene
# A moving camera's calibration and path are solved again from the last calibration until the
# table's normal (the path's) and the calibration's vertical agree within this, at most
# PATH_ROUNDS times.
PATH_NORMAL_DEG = 0.1
PATH_FOCAL = 0.002
PATH_ROUNDS = 3


def _marker_colors(marker_hsv, layout) -> tuple[dict[str, MarkerColor], bool]:
    """Colours to track: the layout's tip and ring colours, overridden or extended by
    ``marker_hsv``; ``(colors, automatic)``."""
    if isinstance(marker_hsv, str) and marker_hsv.strip().lower() == "auto":
        return {}, True
    colors = {}
    for name in ("tip", "ring"):
        if name in layout:
            colors[name] = marker_color_from_bgr(name, layout[name].bgr)
    if marker_hsv is None:
        return colors, False
    items = (
        marker_hsv.items()
        if isinstance(marker_hsv, Mapping)
        else enumerate([marker_hsv] if isinstance(marker_hsv, (str, MarkerColor)) else marker_hsv)
    )
    for key, spec in items:
        if isinstance(spec, MarkerColor):
            color = spec
        elif isinstance(key, str) and not (isinstance(spec, str) and "=" in spec):
            color = parse_marker_hsv(
                f"{key}={spec if isinstance(spec, str) else ','.join(map(str, spec))}"
            )
        else:
            if isinstance(spec, str) and spec.strip().lower() == "auto":
                raise InputError("'auto' replaces all marker colours; give it alone")
            color = parse_marker_hsv(spec)
        colors[color.name] = color
    return colors, False


def _name_auto_tracks(tracks: dict[str, MarkerTrack]):
    """Name automatically found colours: the least-moving track is the tip (it circles nearest
    the axis), the next the ring; others ``marker3``... Returns the renamed tracks and which
    colour each new name had."""
    spread = {}
    for key, tr in tracks.items():
        pts = tr.xy[tr.valid]
        spread[key] = float(np.sqrt(np.sum(np.var(pts, axis=0)))) if len(pts) >= 3 else math.inf
    order = sorted((k for k in tracks if np.isfinite(spread[k])), key=lambda k: spread[k])
    names = ["tip", "ring"] + [f"marker{i}" for i in range(3, 3 + len(order))]
    renamed = {
        names[i]: MarkerTrack(
            name=names[i], xy=tracks[k].xy, area=tracks[k].area, valid=tracks[k].valid
        )
        for i, k in enumerate(order)
    }
    return renamed, {names[i]: k for i, k in enumerate(order)}


def _static_mask(
    motion: MotionMask, tracks: dict[str, MarkerTrack], width: int, height: int
) -> np.ndarray:
    moving = motion.moving().astype(np.uint8)
    for tr in tracks.values():
        if not tr.valid.any():
            continue
        r = int(math.ceil(MARKER_MASK_RADII * math.sqrt(np.nanmedian(tr.area) / math.pi) + 6))
        for u, v in tr.xy[tr.valid][:: max(1, int(tr.valid.sum() // 400))]:
            cv2.circle(moving, (int(round(u)), int(round(v))), r, 1, -1)
    return moving == 0


def _apply_pivot(camera: Camera, pivot_px) -> Camera:
    """The camera moved sideways so that O projects to ``pivot_px`` (R and K kept)."""
    pivot = np.asarray(pivot_px, float)
    if pivot.shape != (2,) or not np.all(np.isfinite(pivot)):
        raise InputError(f"pivot pixel must be two numbers X,Y, got {pivot_px!r}")
    t = np.asarray(camera.t, float)
    ray = np.linalg.solve(np.asarray(camera.K, float), np.array([pivot[0], pivot[1], 1.0]))
    return Camera(
        K=camera.K,
        R=camera.R,
        t=ray * t[2],
        dist=camera.dist,
        width=camera.width,
        height=camera.height,
        view=camera.view,
    )


def _outline_pivot(calibration: Calibration | None):
    """The pivot's pixel when the tip should be located by its outline, else None.

    Seen from the side (the camera's axis more than ``SIDE_VIEW_DEG`` from the vertical), the rod
    leaves the tip ball sideways in the image and may merge with it; the ball's outline away from
    the rod then locates it better than its colour's moments (and in brightness, which codecs keep
    at full resolution). From above, the ball hides the rod and the moments are best.
    """
    if calibration is None:
        return None
    axis = np.asarray(calibration.camera.R, float)[2]  # the optical axis in {0}
    tilt = math.degrees(math.acos(min(1.0, abs(axis[2]))))
    return calibration.pivot_px if tilt > SIDE_VIEW_DEG else None


def _resolve_spin(spin):
    if spin not in SPIN_NAMES:
        raise InputError(f"spin must be 'ccw', 'cw' or 'auto', got {spin!r}")
    return SPIN_NAMES[spin]


def extract(
    video_path: str | os.PathLike,
    *,
    view: str | None = None,
    camera: str | os.PathLike | Mapping | Camera | None = None,
    marker_hsv: str | Sequence[str] | Mapping[str, str] | None = None,
    pivot_px: Sequence[float] | None = None,
    scale_px_per_mm: float | None = None,
    params: GyroParams | None = None,
    progress: bool = True,
    use_sidecar: bool = True,
    fps: float | None = None,
    spin: str | int | None = "auto",
    stabilize: bool = True,
    lens_k1: bool = False,
) -> Observations:
    """Measure alpha, beta and gamma in every frame of a recording.

    The camera comes from ``camera``, else the recording's sidecar, else the video itself
    (:func:`gyrofit.vision.self_calibrate`, for any view).

    Arguments:
        video_path: any video OpenCV reads, or a folder of frames.
        view: ``top``, ``front``, ``iso`` or ``custom``: a label (default the sidecar's or the
            camera file's); any view calibrates itself.
        camera: a camera file (JSON with the camera's keys, a sidecar, or the ``NAME.camera.json``
            an extraction wrote), its dict, or a :class:`gyrofit.camera.Camera`; overrides the
            sidecar's camera.
        marker_hsv: marker colours as ``NAME=h1,s1,v1,h2,s2,v2`` (one or a list, or a dict
            name -> ``"h1,s1,v1,h2,s2,v2"``) overriding the defaults; ``"auto"`` finds the
            dominant saturated blobs instead (the least-moving becomes the tip, the next the ring).
        pivot_px: the pivot O's pixel ``(x, y)``: held in self-calibration, or moves a given
            camera sideways so that O projects there.
        scale_px_per_mm: the image scale at the pivot's distance (focal length over the pivot's
            depth), px/mm: held in self-calibration.
        params: the toy (marker layout when there is no sidecar); default the study's toy.
        progress: show a progress bar.
        use_sidecar: False ignores a sidecar (the camera then comes from ``camera`` or the
            video).
        fps: frame rate to use instead of the container's (needed for a frame folder).
        spin: the rotor's spin seen from above: ``ccw`` (alpha increases), ``cw``, or ``auto``
            (inferred from the tip's motion; see :func:`gyrofit.vision.choose_branches`).
        stabilize: remove camera shake measured on the static background.
        lens_k1: self-calibration also estimates the lens's radial distortion k1.

    Returns:
        :class:`Observations` (radians; NaN and ``valid`` False where not measured).

    Raises:
        InputError: a bad or unreadable video, a bad calibration input, or no markers found.
    """
    path = pathlib.Path(video_path)
    if view is not None and view not in VIEWS:
        raise InputError(f"unknown view {view!r} (choose from {', '.join(VIEWS)})")
    spin_sign = _resolve_spin(spin)
    if not path.exists():
        raise InputError(f"cannot read video {str(path)!r}: no such file")
    sidecar = find_sidecar(path) if use_sidecar else None
    if fps is None and sidecar is not None and path.is_dir():
        fps = sidecar.fps
    info = probe_video(path, fps)
    width, height = info.width, info.height
    params = params if params is not None else load_params()
    # Calibration sources other than the automatic one are known before the markers.
    calibration = _given_calibration(sidecar, camera, view, params, width, height)
    if calibration is not None and scale_px_per_mm is not None:
        raise InputError(
            "--scale-px-per-mm applies to self-calibration only (the camera already fixes the "
            "scale)"
        )
    if calibration is not None and pivot_px is not None:
        calibration = calibration.replace(
            camera=_apply_pivot(calibration.camera, pivot_px),
            details={**calibration.details, "pivot_given": True},
        )
    layout = calibration.markers if calibration is not None else layout_from_params(params)
    colors, automatic = _marker_colors(marker_hsv, layout)
    if not automatic and "tip" not in colors:
        raise InputError("no colour for the tip marker (give --marker-hsv tip=h1,s1,v1,h2,s2,v2)")

    reader = VideoReader(path, info.fps if (fps is not None or info.kind == "frames") else None)
    n_expected = info.n_frames if info.n_frames > 0 else None
    bar = tqdm(
        total=None if n_expected is None else 2 * n_expected,
        unit="frame",
        desc="extract",
        disable=None if progress else True,
        leave=False,
    )
    try:
        outlined = _outline_pivot(calibration) is not None
        tracks, tracked_colors, motion, mean_frame, grays, samples = _track_markers(
            reader, colors, automatic, bar, _outline_pivot(calibration)
        )
        n = len(reader.times)
        if automatic:
            tracks, names = _name_auto_tracks(tracks)
            tracked_colors = {new: tracked_colors[old] for new, old in names.items()}
        tip = tracks.get("tip")
        if tip is None or not tip.valid.any():
            spec = colors["tip"].spec() if "tip" in colors else "automatic colours"
            raise InputError(
                f"no markers found: the tip marker ({spec}) is in none of the {n} frames "
                f"(check --marker-hsv, and that the sticker shows: at least {MIN_AREA_PX} px of "
                "its colour, not hidden by the toy)"
            )
        stab = no_stabilization(n, width, height)
        scene, moved = None, {}
        if stabilize and (calibration is None or calibration.frame_cameras is None):
            toy = toy_region(tracks, width, height)
            moved = scene_motion(track_scene(sorted(samples.items()), toy, n))
            moved["frames_sampled"] = len(samples)
            if moved["moving"]:
                scene = _scene_tracks(reader, toy, n, bar, grays)
                _check_scene(scene, moved)
            else:
                stab = _stabilization(
                    reader, mean_frame, _static_mask(motion, tracks, width, height), n, bar, grays
                )
        grays = samples = None  # (freed)
        steady = {name: stab.steady(tr.xy) for name, tr in tracks.items()}
        if scene is not None:  # the toy as if it lay on the table: a first calibration's input
            steady = {name: steady_by_homography(scene, tr.xy) for name, tr in tracks.items()}
        if calibration is None:

            def calibrate():
                def once(tip_uv, ring_uv, path=None, table=None, start=None):
                    return video_calibration(
                        reader.times,
                        tip_uv,
                        ring_uv,
                        layout,
                        width,
                        height,
                        view=view,
                        pivot_px=pivot_px,
                        scale_px_per_mm=scale_px_per_mm,
                        spin=spin_sign,
                        with_k1=lens_k1,
                        path=path,
                        table_height=table,
                        start=start,
                    )

                if scene is None:
                    return once(steady["tip"], steady.get("ring"))
                try:
                    first = once(steady["tip"], steady.get("ring"))
                    return _moving_calibration(once, first, scene, tracks)
                except InputError as error:  # said with how the camera moved
                    raise InputError(f"{_motion_words(moved, scene)}: {error}") from error

            calibration = calibrate()
            # Seen from the side, the tip is found by its outline (see _outline_pivot): with the
            # view now known, track it again that way and calibrate on the better positions.
            side_pivot = _outline_pivot(calibration)
            if side_pivot is not None and not outlined:
                bar.total = (bar.total or 0) + n
                tracks["tip"] = _track_tip_outline(reader, tracked_colors["tip"], side_pivot, bar)
                steady["tip"] = stab.steady(tracks["tip"].xy)
                if scene is not None:
                    steady["tip"] = steady_by_homography(scene, tracks["tip"].xy)
                spin_sign = 1 if calibration.details["spin"] == "ccw" else -1
                calibration = calibrate()
        elif scene is not None:  # a given camera, taken as the reference frame's
            path = solve_path(scene, calibration.camera)
            table = DEFAULT_TABLE_HEIGHT_M
            calibration = calibration.replace(
                frame_cameras=path.cameras(calibration.camera, table),
                details={
                    **calibration.details,
                    "camera_path": _path_record(path, calibration.camera, table, None),
                },
            )
    finally:
        bar.close()
    exposure_s = None if sidecar is None else sidecar.exposure_s
    if scene is not None or moved:
        details = {**calibration.details, "camera_motion": plain(moved)}
        # (a renderer's sidecar without frame cameras says that its camera stood still)
        unchecked = None if calibration.source == "sidecar" else _unchecked_motion(moved)
        if unchecked:
            details["warning"] = "; ".join(filter(None, (details.get("warning"), unchecked)))
        calibration = calibration.replace(details=details)
    if calibration.frame_cameras is not None:
        steady = {name: tr.xy for name, tr in tracks.items()}  # each frame through its camera
    return _angles(
        reader.times,
        tracks,
        steady,
        calibration,
        stab,
        spin_sign,
        info,
        automatic,
        colors,
        exposure_s,
    )


def _given_calibration(
    sidecar: Sidecar | None, camera, view: str | None, params, width: int, height: int
) -> Calibration | None:
    """The calibration from a camera (file, dict or object) or the sidecar; None if neither."""
    if sidecar is not None and view is not None and camera is None:
        if sidecar.view in VIEWS and sidecar.view != view:
            raise InputError(
                f"--view {view} contradicts the recording's sidecar, which says view "
                f"{sidecar.view} (use --no-sidecar to ignore it)"
            )
    markers = sidecar.markers if sidecar is not None else layout_from_params(params)
    if camera is None:
        if sidecar is None:
            return None
        calibration = sidecar_calibration(sidecar)
        return calibration if view is None else calibration.replace(view=view)
    frames = None
    if isinstance(camera, Camera):
        cam, source = camera, "camera"
        if frame_axis(cam) is not None:  # a camera per frame: the first is the reference
            frames, cam = cam, camera_of_frame(cam, 0)
    elif isinstance(camera, Mapping):
        doc = dict(camera.get("camera", camera))
        cam, source = camera_from_dict(doc, width, height, view=view), "camera"
        if doc.get("frame_cameras") is not None:
            frames = frame_cameras_from_dict(
                doc["frame_cameras"], None, width, height, view or "custom"
            )
    else:
        return file_calibration(camera, width, height, markers, view)
    return Calibration(
        camera=cam,
        markers=markers,
        ell_tip=tip_length(markers),
        view=view or cam.view,
        source=source,
        details={},
        frame_cameras=frames,
    )


def _scene_tracks(reader: VideoReader, toy, n: int, bar, grays=None):
    """The static scene followed through every frame: the first pass's grey frames where it kept
    them all, else the video decoded again."""
    frames = (
        enumerate(grays)
        if grays is not None and len(grays) == n
        else ((k, cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)) for k, _, frame in reader.frames())
    )
    return track_scene(frames, toy, n, bar)


MIN_TRACKED_FRACTION = 0.8
# A still camera is taken on the first pass's word only where it followed the static scene in
# at least this fraction of its sampled frames.
MIN_CHECKED_FRACTION = 0.5


def _unchecked_motion(moved: dict) -> str | None:
    """What to warn of where the first pass could not tell whether the camera moved (the static
    scene followed in too few of its sampled frames), else None."""
    sampled = moved.get("frames_sampled", 0)
    if moved.get("moving", True) or moved["frames_tracked"] >= MIN_CHECKED_FRACTION * sampled:
        return None
    return (
        f"the static scene was followed in only {moved['frames_tracked']} of {sampled} sampled "
        "frames, so a moving camera could not be seen; the camera is taken as still (hand-held: "
        "film more of a textured table around the stand)"
    )


def _check_scene(scene, moved: dict) -> None:
    """A moving camera must be followed in most frames, on enough points.

    Raises:
        InputError: the static scene was followed in too few frames (naming how far the camera
            turned and how many points it could be followed on).
    """
    if scene.tracked.sum() >= MIN_TRACKED_FRACTION * len(scene.tracked):
        return
    raise InputError(
        f"{_motion_words(moved, scene)}, too few (need {100 * MIN_TRACKED_FRACTION:.0f}% of "
        "the frames): film a textured table with the stand in view, or give a camera per frame "
        "(--camera FILE with frame_cameras)"
    )


def _motion_words(moved: dict, scene) -> str:
    """How far a moving camera moved and on how many background points it was followed."""
    tracked = scene.tracked
    points = int(np.median(scene.points[tracked])) if tracked.any() else 0
    return (
        f"the camera moved (it turned {moved['turn_deg']:.1f} deg, the picture by up to "
        f"{moved['peak_px']:.0f} px) and was followed on {points} background points in "
        f"{int(tracked.sum())} of {len(tracked)} frames"
    )


def _moving_calibration(calibrate, first: Calibration, scene, tracks) -> Calibration:
    """A moving camera's calibration: from ``first`` (the toy as if it lay on the table), the
    path posed with its camera and the calibration made again through each frame's camera (the
    table's height with it), again while the calibration's vertical or focal length moved from
    those the path was posed with (``calibrate(tip, ring, path, table, start)``: one
    calibration). The frames' cameras are those of the path the last calibration used."""
    calibration, path, posed_with, table = first, None, None, None
    tip, ring = tracks["tip"].xy, tracks["ring"].xy if "ring" in tracks else None
    for _ in range(PATH_ROUNDS):
        if path is not None:
            camera = calibration.camera
            cosine = float(path.normal @ table_normal(camera))
            off = math.degrees(math.acos(min(1.0, cosine)))
            focal = camera.focal_px / posed_with.focal_px - 1.0
            if off < PATH_NORMAL_DEG and abs(focal) < PATH_FOCAL:
                break
        path, posed_with = solve_path(scene, calibration.camera), calibration.camera
        start = (calibration.camera, np.asarray(calibration.details["smooth_motion"]))
        calibration = calibrate(tip, ring, path=path, table=table, start=start)
        table = calibration.details["table_height_m"]
    stderr = calibration.details.get("table_height_stderr_m")
    return calibration.replace(
        frame_cameras=path.cameras(calibration.camera, table),
        details={
            **calibration.details,
            "camera_path": _path_record(path, calibration.camera, table, stderr),
        },
    )


def _path_record(path, camera: Camera, table: float, table_stderr) -> dict:
    """What the metadata keep of a camera path: the reference frame, the table (its height
    below O, its normal in the reference camera's coordinates), how far the camera turned and
    moved, and how well each frame was posed."""
    turn = np.degrees(
        np.arccos(np.clip((np.trace(path.rotations, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    )
    shift = np.linalg.norm(path.translations(camera, table), axis=1)
    posed = path.posed
    return {
        "reference_frame": int(path.reference),
        "table_height_m": float(table),
        "table_height_stderr_m": None if table_stderr is None else float(table_stderr),
        "table_normal": np.asarray(path.normal).tolist(),
        "frames_posed": int(posed.sum()),
        "turn_max_deg": float(turn[posed].max()) if posed.any() else 0.0,
        "shift_max_mm": float(1000 * shift[posed].max()) if posed.any() else 0.0,
        "points_median": int(np.median(path.points[posed])) if posed.any() else 0,
        "residual_px_median": float(np.nanmedian(path.residual_px[posed])) if posed.any() else None,
    }


def _track_markers(reader: VideoReader, colors, automatic: bool, bar, outline_pivot=None):
    size = (reader.info.width, reader.info.height)
    motion = MotionMask(*size)
    trackers: dict[str, MarkerTracker] = {}
    buffer = []
    mean_frame = MeanFrame()
    # the grey frames, kept for the registration's pass (no second decoding) where they fit
    grays: list | None = []
    samples = {}  # every MOTION_SAMPLE_STEP-th grey frame: did the camera move?

    def feed(k, frame, gray):
        hsv = None
        if any(tr.needs_full_frame(k) for tr in trackers.values()):
            hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        for tr in trackers.values():
            tr.update(k, frame, hsv, gray)

    if not automatic:
        trackers = {
            name: MarkerTracker(c, size, outline_away_from=outline_pivot if name == "tip" else None)
            for name, c in colors.items()
        }
    for k, _, frame in reader.frames():
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if k % MOTION_SAMPLE_STEP == 0:
            samples[k] = gray
        if grays is not None:
            grays.append(gray)
            if len(grays) * gray.size > KEEP_GRAY_BYTES:  # too many: the registration decodes
                grays = None
        if motion.update(gray):  # a blank or flashed frame stays out of the mean
            mean_frame.update(gray)
        if automatic and not trackers:
            buffer.append((k, frame.copy()))
            if len(buffer) < AUTO_BUFFER_FRAMES:
                bar.update()
                continue
            trackers = _auto_trackers(buffer, size, outline_pivot)
            for kb, fb in buffer:
                feed(kb, fb, None)
            buffer = []
        else:
            feed(k, frame, gray)
        bar.update()
    if automatic and not trackers:
        if not buffer:
            raise InputError(f"cannot read video {reader.path!r}: no frame decodes")
        trackers = _auto_trackers(buffer, size, outline_pivot)
        for kb, fb in buffer:
            feed(kb, fb, None)
    tracks = {name: tr.track() for name, tr in trackers.items()}
    colors = {name: tr.color for name, tr in trackers.items()}
    return tracks, colors, motion, mean_frame.image, grays, samples


def _track_tip_outline(reader: VideoReader, color: MarkerColor, pivot_px, bar) -> MarkerTrack:
    """The tip marker tracked again, located by its outline away from the pivot (side views)."""
    size = (reader.info.width, reader.info.height)
    tracker = MarkerTracker(color, size, outline_away_from=pivot_px)
    for k, _, frame in reader.frames():
        tracker.update(k, frame)
        bar.update()
    return tracker.track()


def _auto_trackers(buffer, size, outline_pivot):
    step = max(1, len(buffer) // AUTO_SAMPLE_FRAMES)
    found = auto_marker_colors([f for _, f in buffer[::step]])
    # Which colour is the tip is known only afterwards: every candidate gets the same estimator.
    return {c.name: MarkerTracker(c, size, outline_away_from=outline_pivot) for c in found}


def _stabilization(reader: VideoReader, reference, static, n: int, bar, grays=None):
    """Every frame registered to ``reference`` on the ``static`` background: the grey frames
    of the first pass (``grays``, when it kept them all), else the video decoded again."""
    width, height = reader.info.width, reader.info.height
    if static.mean() < MIN_STATIC_FRACTION:
        bar.update(n)
        return no_stabilization(n, width, height)
    reg = BackgroundRegistration(reference, static)
    if not reg.ok:
        bar.update(n)
        return no_stabilization(n, width, height)
    raw = np.full((n, 3), np.nan)
    resid = np.full(n, np.nan)
    prev = None
    frames = (
        enumerate(grays)
        if grays is not None and len(grays) == n
        else ((k, frame) for k, _, frame in reader.frames())
    )
    for k, frame in frames:
        q, r = reg.register(frame, prev)
        raw[k], resid[k] = q, r
        if np.all(np.isfinite(q)):
            prev = q
        bar.update()
    ok = np.all(np.isfinite(raw), axis=1)
    if ok.sum() < max(2, 0.5 * n):
        return no_stabilization(n, width, height)
    return relative_to_mean(raw, ok, reg.center, float(np.nanmedian(resid)), reg.unit_std)


def _angles(
    times,
    tracks,
    steady,
    calibration: Calibration,
    stab,
    spin_sign,
    info,
    automatic,
    colors,
    exposure_s=None,
) -> Observations:
    n = len(times)
    frames = calibration.frame_cameras
    if frames is not None and frame_axis(frames) != n:
        raise InputError(
            f"the camera per frame holds {frame_axis(frames)} cameras, the video {n} frames"
        )
    cam = calibration.camera if frames is None else frames  # what each frame is seen through
    tip_ok = tracks["tip"].valid.copy()
    tip_uv = steady["tip"]
    centring = {"centred": False, "why": "the pivot pixel was given"}
    if calibration.source == "self-calibrated":
        centring = {"centred": False, "why": "self-calibrated: the tip's cone is centred"}
    elif frames is not None:
        centring = {"centred": False, "why": "a camera per frame: each frame's pose is its own"}
    elif not calibration.details.get("pivot_given"):
        offset, centring = centring_offset(cam, calibration.ell_tip, tip_uv, tip_ok, spin_sign)
        tip_uv = tip_uv - offset
    points, hit, spin_used = tip_points(cam, calibration.ell_tip, tip_uv, tip_ok, spin_sign)
    alpha_raw, beta = axis_angles(np.where(hit[:, None], points, np.array([0.0, 0.0, 1.0])))
    beta = np.where(hit, beta, np.nan)
    alpha = unwrap_valid(alpha_raw, hit)

    gamma = np.full(n, np.nan)
    gamma_ok = np.zeros(n, bool)
    ring_resid = np.full(n, np.nan)
    ring = tracks.get("ring")
    if ring is not None and "ring" in calibration.markers:
        ok = ring.valid & hit
        g, ring_resid, gamma_ok = ring_gamma(
            cam,
            np.where(ok[:, None], steady["ring"], 0.0),
            np.where(hit, alpha_raw, 0.0),
            np.where(hit, beta, 0.0),
            calibration.markers["ring"],
            ok,
        )
        gamma = g  # unwrapped by ring_gamma, across gaps by the frame's spin rate

    metadata = {
        "video": info.path,
        "fps": info.fps,
        "calibration": calibration.source,
        "calibration_details": calibration.details,
        "ell_tip_m": calibration.ell_tip,
        "pivot_px": calibration.pivot_px.tolist(),
        "spin": "ccw" if spin_used > 0 else "cw",
        "centring": centring,
        "marker_colors": "auto" if automatic else {n: c.spec() for n, c in colors.items()},
        "stabilized": bool(stab.enabled) or frames is not None,
        "stabilization_precision_px": stab.precision_px,
        "camera_per_frame": frames is not None,
        "frames_tip": int(tracks["tip"].valid.sum()),
        "frames_ring": int(ring.valid.sum()) if ring is not None else 0,
        "ring_residual_px_median": float(np.nanmedian(ring_resid))
        if np.any(np.isfinite(ring_resid))
        else None,
    }
    return Observations(
        t=np.asarray(times, float),
        alpha=alpha,
        beta=beta,
        gamma=gamma,
        valid_alpha=hit.copy(),
        valid_beta=hit.copy(),
        valid_gamma=gamma_ok,
        pixels={name: tr.xy for name, tr in tracks.items()},
        shake=stab.shake.copy(),
        image_size=(info.width, info.height),
        camera=calibration.camera,
        frame_cameras=frames,
        markers=dict(calibration.markers),
        view=calibration.view,
        # Each frame's markers are averaged over the shutter time: the fit models that when known.
        exposure_s=exposure_s,
        source=str(info.path),
        metadata=plain(metadata),
    )
