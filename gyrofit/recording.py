"""The recording sidecar: what a video file does not say about itself, beside it as ``NAME.json``.

``gyrofit render`` writes one beside every clip; ``gyrofit extract`` reads the camera, the markers
and the shutter time from it when it is there (a real recording has none). Keys:

    fps, n_frames, width, height   the clip (frame k shows t = k / fps, or t[k] where timing
                                   says the frames come at a phone's variable rate)
    view                           top, front, iso or custom
    camera                         K (3x3), R (3x3), t (3), dist (5): x_cam = R x_world + t,
                                   world = {0} in metres, origin at O (see gyrofit.camera);
                                   for a moving camera, the camera at the first frame
    frame_cameras                  optional, a moving camera: the camera at every frame's time
                                   t[k], K (n x 3x3), R (n x 3x3), t (n x 3), dist (n x 5), one
                                   entry per frame; absent for a still camera
    camera_path                    optional, a moving camera: how it moved (kind, seed, turn and
                                   shift RMS, walk; see gyrofit.render)
    timing                         optional, a phone's frame clock: the nominal rate, the slots
                                   kept and dropped, the video's time stamps (see gyrofit.render)
    markers                        name -> body ("frame" | "rotor"), position_m in that body's
                                   frame ({3} or {4}), bgr, radius_m (see gyrofit.markers)
    params                         the toy's parameters, SI
    state_names, t, truth          the study's 8-state X at every frame time, SI (ground truth)
    source                         where the motion came from
    recording                      null for plain frames, else settings (exposure: the fraction
                                   of the frame interval the shutter is open, ...), seed,
                                   subframes and shake: one [dx, dy, angle_deg] per frame (each
                                   pixel p of the sharp image moved to A (p - c) + c + (dx, dy),
                                   A the rotation of cv2.getRotationMatrix2D(c, angle_deg, 1),
                                   c the image centre)
    degraded                       optional: what gyrofit.vision.degrade_video did to the copy
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from equinox import Module, field

from ._constants import VIEW_NAMES
from ._errors import InputError
from ._runtime.io import read_json, write_json
from .camera import Camera, camera_from_dict, stack_cameras
from .markers import Marker, marker_from_dict

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float

SIDECAR_SUFFIX = ".json"


def sidecar_path(video: str | os.PathLike) -> pathlib.Path:
    """``NAME.json`` beside the video ``NAME.mp4`` (or beside the frame folder ``NAME``)."""
    path = pathlib.Path(video)
    if path.suffix:
        return path.with_suffix(SIDECAR_SUFFIX)
    return path.parent / (path.name + SIDECAR_SUFFIX)


class Sidecar(Module):
    """A recording's sidecar, validated (see the module docstring for the keys).

    Attributes:
        fps: frames per second.
        n_frames: frames in the clip.
        width, height: image size, pixels.
        view: the view's name.
        camera: the camera that filmed it.
        markers: the markers on the toy, by name.
        exposure_s: the shutter time, s (None where the sidecar does not say).
        truth: the study's state per frame (n, 8), or None.
        document: the whole document as read (other keys: params, source, recording, ...).
        frame_cameras: for a moving camera, the camera at each frame's time, stacked
            (``K`` ``(n, 3, 3)``, ``R`` ``(n, 3, 3)``, ``t`` ``(n, 3)``, ``dist`` ``(n, 5)``);
            None for a still one.
    """

    fps: float = field(static=True)
    n_frames: int = field(static=True)
    width: int = field(static=True)
    height: int = field(static=True)
    view: str = field(static=True)
    camera: Camera
    markers: dict
    exposure_s: float | None = field(static=True)
    truth: Float[np.ndarray, "n 8"] | None
    document: dict = field(static=True)
    frame_cameras: Camera | None = None

    @property
    def shake(self) -> Float[np.ndarray, "n 3"] | None:
        """The camera shake the renderer applied, ``[dx, dy, angle_deg]`` per frame, or None."""
        shake = (self.document.get("recording") or {}).get("shake")
        return None if shake is None else np.asarray(shake, float)


def _positive(doc: Mapping, key: str, where: str, integer: bool = False):
    value = doc.get(key)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
    if ok and integer:
        ok = float(value).is_integer()
    if not ok:
        kind = "a positive integer" if integer else "a positive number"
        raise InputError(f"{where}: {key} must be {kind}, got {value!r}")
    return int(value) if integer else float(value)


FRAME_CAMERA_KEYS = ("K", "R", "t", "dist")


def frame_cameras_document(cameras: Camera) -> dict:
    """The sidecar's ``frame_cameras``: stacked cameras' ``K``, ``R``, ``t`` and ``dist`` as
    lists, one entry per frame."""
    return {key: np.asarray(getattr(cameras, key), float).tolist() for key in FRAME_CAMERA_KEYS}


def frame_cameras_from_dict(
    doc, n_frames: int, width: int, height: int, view: str, where: str = "sidecar"
) -> Camera:
    """The stacked cameras of a sidecar's ``frame_cameras``, each checked as a camera file is
    (:func:`gyrofit.camera.camera_from_dict`: shapes, finite numbers, ``K``'s form, ``R`` a
    rotation).

    Raises:
        InputError: not an object of ``K``, ``R``, ``t`` (``dist`` optional) lists of
            ``n_frames`` entries, or an entry that is not a camera (the message names it).
    """
    if not isinstance(doc, Mapping):
        raise InputError(f"{where}: frame_cameras must be an object with K, R, t, dist lists")
    columns = {}
    for key in FRAME_CAMERA_KEYS:
        value = doc.get(key)
        if value is None and key == "dist":
            continue
        if not isinstance(value, list) or len(value) != n_frames:
            got = f"{len(value)} entries" if isinstance(value, list) else repr(type(value).__name__)
            raise InputError(
                f"{where}: frame_cameras {key} must be a list of one entry per frame "
                f"({n_frames}), got {got}"
            )
        columns[key] = value
    cameras = [
        camera_from_dict(
            {key: column[k] for key, column in columns.items()},
            width,
            height,
            view=view,
            where=f"{where}: frame_cameras[{k}]",
        )
        for k in range(n_frames)
    ]
    return stack_cameras(cameras)


def sidecar_from_dict(doc: Mapping[str, Any], where: str = "sidecar") -> Sidecar:
    """Validate a sidecar document.

    Raises:
        InputError: a missing or malformed key (the message names it).
    """
    if not isinstance(doc, Mapping):
        raise InputError(f"{where} must hold a JSON object")
    fps = _positive(doc, "fps", where)
    n_frames = _positive(doc, "n_frames", where, integer=True)
    width = _positive(doc, "width", where, integer=True)
    height = _positive(doc, "height", where, integer=True)
    view = doc.get("view") if doc.get("view") in VIEW_NAMES else "custom"
    if "camera" not in doc:
        raise InputError(f"{where}: no 'camera' (K, R, t)")
    camera = camera_from_dict(doc["camera"], width, height, view=view, where=where)
    markers_doc = doc.get("markers")
    if not isinstance(markers_doc, Mapping) or not markers_doc:
        raise InputError(f"{where}: no 'markers' (name -> body, position_m, bgr)")
    markers = {name: marker_from_dict(name, m, where) for name, m in markers_doc.items()}
    exposure = None
    settings = (doc.get("recording") or {}).get("settings") or {}
    fraction = settings.get("exposure")
    if doc.get("recording") is None:
        exposure = 0.0  # plain frames: instants
    elif isinstance(fraction, (int, float)) and 0 <= fraction <= 1:
        exposure = float(fraction) / fps
    truth = doc.get("truth")
    if truth is not None:
        truth = np.asarray(truth, float)
        if truth.ndim != 2 or truth.shape[1] != 8:
            raise InputError(f"{where}: truth must hold 8 state values per frame")
    frame_cameras = doc.get("frame_cameras")
    if frame_cameras is not None:
        frame_cameras = frame_cameras_from_dict(frame_cameras, n_frames, width, height, view, where)
    return Sidecar(
        fps=fps,
        n_frames=n_frames,
        width=width,
        height=height,
        view=view,
        camera=camera,
        markers=markers,
        exposure_s=exposure,
        truth=truth,
        document=dict(doc),
        frame_cameras=frame_cameras,
    )


def read_sidecar(path: str | os.PathLike) -> Sidecar:
    """Read and validate the sidecar file ``path`` (a ``NAME.json``)."""
    return sidecar_from_dict(read_json(path, "sidecar"), where=f"sidecar {str(path)!r}")


def find_sidecar(video: str | os.PathLike) -> Sidecar | None:
    """The sidecar beside ``video``, validated, or None when there is none."""
    path = sidecar_path(video)
    return read_sidecar(path) if path.is_file() else None


def sidecar_document(
    *,
    fps: float,
    camera: Camera,
    markers: Mapping[str, Marker],
    params: dict,
    frame_times,
    truth,
    source: dict,
    recording: dict | None,
    state_names,
    frame_cameras: Camera | None = None,
) -> dict:
    """The sidecar's document for a rendered clip (see the module docstring); ``frame_cameras``
    (stacked, one per frame) for a moving camera."""
    document = {
        "fps": float(fps),
        "n_frames": int(len(frame_times)),
        "width": camera.width,
        "height": camera.height,
        "view": camera.view,
        "camera": camera.as_dict(),
        "markers": {name: m.as_dict() for name, m in markers.items()},
        "params": params,
        "state_names": list(state_names),
        "t": np.asarray(frame_times, float).tolist(),
        "truth": np.asarray(truth, float).tolist(),
        "source": source,
        "recording": recording,
    }
    if frame_cameras is not None:
        document["frame_cameras"] = frame_cameras_document(frame_cameras)
    return document


def write_sidecar(path: str | os.PathLike, document: Mapping[str, Any]) -> None:
    """Validate ``document`` and write it atomically."""
    sidecar_from_dict(document, where="the sidecar being written")
    write_json(path, dict(document))
