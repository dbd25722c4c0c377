"""Pinhole cameras in OpenCV's convention: projection, viewing rays, poses, the camera file.

A camera maps world points (frame {0}, metres, origin at the pivot O, z up) to pixels:
``x_cam = R x_world + t`` (camera x right, y down, z forward), then OpenCV's lens model with
coefficients ``dist = (k1, k2, p1, p2, k3)`` on the normalised coordinates ``(x/z, y/z)``, then
``u = fx x' + cx``, ``v = fy y' + cy``. Pixel centres sit at integer coordinates, so the principal
point of a ``W x H`` image is ``((W - 1)/2, (H - 1)/2)``. :func:`project_points` equals
``cv2.projectPoints``; like the rotations it works on NumPy and on JAX arrays (the pixel-space
fit differentiates through it), and on cameras stacked along leading axes
(:func:`stack_cameras`), each projecting every point, or, with ``broadcast=True``, each its own
points (a camera per frame, :func:`along_path`: the leading axes broadcast by NumPy's rules).

Poses follow MATLAB's ``view(az, el)``, which the study's animation used: the azimuth turns the
viewpoint counter-clockwise about z0 from the -y0 side, the elevation lifts it above the floor;
image right stays horizontal, and ``roll`` then turns the camera about its optical axis.
:func:`look_at` places a camera anywhere, aimed at any point.

The camera file (``--camera FILE``, written by ``gyrofit extract`` as ``NAME.camera.json`` and
held in a rendered recording's sidecar under ``camera``) is JSON with ``K`` (3x3), ``R`` (3x3),
``t`` (3) and optionally ``dist`` (4, 5, 8, 12 or 14 OpenCV coefficients; only the first five,
the radial and tangential terms, are modelled), ``width``, ``height`` and ``view``.

A camera's unknowns, as the fits and the self-calibration move it (:func:`moved_camera`): the
focal length (fx and fy scaled together), the world's tilt about x0 and y0 (its turn about z0
only offsets alpha), O's position in camera coordinates, and the lens's k1.

A camera that moves while it films (held in the hand) is a camera per frame: one
:class:`Camera` whose arrays carry a leading frame axis, and which the camera file holds under
``frame_cameras`` (:func:`frame_cameras_document`, :func:`frame_cameras_from_dict`). Its frames
are a reference camera moved along a path of relative motions (:func:`along_path`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING

import jax
import numpy as np
from equinox import Module, field

from ._constants import VIEW_NAMES
from ._errors import InputError
from ._runtime.io import read_json
from .model._rotation import array_namespace, rot_x, rot_y, rot_z
from .quantities import CAMERA_NAMES  # noqa: F401  (moved_camera's unknowns, by name)

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float

MAX_IMAGE_SIDE = 8192
ROTATION_TOLERANCE = 1e-4
# The unknowns of :func:`moved_camera` by the names a fit gives them (gyrofit.quantities): the
# logarithm of the zoom, the tilt about x0 and y0, and the shift of O in camera coordinates.
_FOCAL_ENTRIES = np.diag([1.0, 1.0, 0.0])  # the entries of K a zoom scales: fx, fy


class Camera(Module):
    """A pinhole camera: intrinsics ``K``, pose ``R``, ``t`` (``x_cam = R x_world + t``), lens.

    The arrays may have leading axes ``*cameras`` (:func:`stack_cameras`; an array without them is
    every camera's): several cameras of one image size, which :func:`project_points` and
    :func:`to_camera` take together; the properties and the camera file are a single camera's.

    Attributes:
        K: intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
        R: rotation from world {0} to camera coordinates.
        t: translation, metres (the world origin O in camera coordinates).
        dist: OpenCV distortion coefficients ``(k1, k2, p1, p2, k3)``.
        width, height: image size, pixels.
        view: a name for the view (``top``, ``front``, ``iso`` or ``custom``).
    """

    K: Float[np.ndarray, "*cameras 3 3"]
    R: Float[np.ndarray, "*cameras 3 3"]
    t: Float[np.ndarray, "*cameras 3"]
    dist: Float[np.ndarray, "*cameras 5"]
    width: int = field(static=True)
    height: int = field(static=True)
    view: str = field(static=True, default="custom")

    @property
    def center(self) -> Float[np.ndarray, "3"]:
        """The camera's optical centre in world coordinates, ``-R^T t``."""
        return -np.asarray(self.R).T @ np.asarray(self.t)

    @property
    def focal_px(self) -> float:
        """The focal length, pixels (the mean of fx and fy)."""
        return 0.5 * float(self.K[0, 0] + self.K[1, 1])

    @property
    def optical_axis(self) -> Float[np.ndarray, "3"]:
        """The direction the camera looks along, in world coordinates."""
        return np.asarray(self.R)[2]

    @property
    def tilt_from_vertical_deg(self) -> float:
        """The angle between the optical axis and straight down, degrees."""
        return math.degrees(math.acos(float(np.clip(-self.optical_axis[2], -1.0, 1.0))))

    @property
    def pivot_px(self) -> Float[np.ndarray, "2"]:
        """The pivot O's pixel."""
        return np.asarray(project_points(self, np.zeros(3)))

    def replace(self, **changes) -> Camera:
        import dataclasses

        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """The camera file's keys: K, R, t, dist, width, height and view."""
        return {
            "K": np.asarray(self.K).tolist(),
            "R": np.asarray(self.R).tolist(),
            "t": np.asarray(self.t).tolist(),
            "dist": np.asarray(self.dist).tolist(),
            "width": int(self.width),
            "height": int(self.height),
            "view": self.view,
        }


def _matrix(doc: dict, key: str, shape, where: str) -> np.ndarray:
    if key not in doc:
        raise InputError(f"{where}: missing camera key {key!r} (needs K, R, t; dist optional)")
    try:
        arr = np.asarray(doc[key], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: camera {key} is not numeric") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise InputError(
            f"{where}: camera {key} must be {'x'.join(map(str, shape))} finite numbers, "
            f"got shape {arr.shape}"
        )
    return arr


def camera_from_dict(
    doc: dict,
    width: int | None = None,
    height: int | None = None,
    view: str | None = None,
    where: str = "camera",
) -> Camera:
    """A :class:`Camera` from the camera file's keys, validated.

    Arguments:
        doc: the keys ``K``, ``R``, ``t`` and optionally ``dist``, ``width``, ``height``, ``view``.
        width, height: the image size of the video it is used with; must agree with the
            document's own when it has one.
        view: the view's name (default the document's, else ``custom``).
        where: what the document is, for error messages.

    Raises:
        InputError: a missing key, a wrong shape, a non-rotation ``R``, a bad ``K``, a size that
            does not match.
    """
    if not isinstance(doc, dict):
        raise InputError(f"{where}: the camera must be a JSON object with K, R, t")
    K = _matrix(doc, "K", (3, 3), where)
    R = _matrix(doc, "R", (3, 3), where)
    t = _matrix(doc, "t", (3,), where)
    dist = np.zeros(5)
    if doc.get("dist") is not None:
        d = np.asarray(doc["dist"], dtype=float).ravel()
        if d.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise InputError(f"{where}: camera dist must be 4, 5, 8, 12 or 14 OpenCV coefficients")
        if np.any(d[5:] != 0):
            raise InputError(
                f"{where}: camera dist has rational or thin-prism terms; only (k1, k2, p1, p2, k3) "
                "are modelled"
            )
        dist[: min(5, d.size)] = d[:5]
    if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != (0, 0, 1)) or K[1, 0] != 0:
        raise InputError(
            f"{where}: camera K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
        )
    if np.max(np.abs(R @ R.T - np.eye(3))) > ROTATION_TOLERANCE or np.linalg.det(R) < 0:
        raise InputError(f"{where}: camera R is not a rotation matrix")
    sizes = {}
    for key, given in (("width", width), ("height", height)):
        own = doc.get(key)
        if own is not None and (isinstance(own, bool) or not float(own).is_integer() or own <= 0):
            raise InputError(f"{where}: camera {key} must be a positive integer, got {own!r}")
        if own is not None and given is not None and int(own) != int(given):
            raise InputError(
                f"{where}: the camera is for a {doc.get('width')}x{doc.get('height')} image, "
                f"the video is {width}x{height}"
            )
        value = given if given is not None else own
        if value is None:
            raise InputError(f"{where}: the camera's image {key} is unknown")
        sizes[key] = int(value)
    name = view or doc.get("view") or "custom"
    if name not in VIEW_NAMES:
        name = "custom"
    return Camera(K=K, R=R, t=t, dist=dist, view=name, **sizes)


def read_camera(
    path: str | os.PathLike, width: int | None = None, height: int | None = None, view=None
) -> Camera:
    """A camera from a JSON file: the camera's keys at top level, or a sidecar with ``camera``."""
    doc = read_json(path, "camera file")
    camera = doc if "K" in doc else doc.get("camera", doc)
    if isinstance(camera, dict) and "K" not in doc:
        camera = {**{k: doc[k] for k in ("width", "height", "view") if k in doc}, **camera}
    return camera_from_dict(camera, width, height, view, where=f"camera file {str(path)!r}")


def read_frame_cameras(
    path: str | os.PathLike, width: int | None = None, height: int | None = None
) -> Camera | None:
    """A camera file's camera per frame (its ``frame_cameras``, or a sidecar's), None where it
    holds none."""
    doc = read_json(path, "camera file")
    frames = doc.get("frame_cameras")
    if frames is None and isinstance(doc.get("camera"), dict):
        frames = doc["camera"].get("frame_cameras")
    if frames is None:
        return None
    width = doc.get("width", width) if width is None else width
    height = doc.get("height", height) if height is None else height
    if width is None or height is None:
        raise InputError(f"camera file {str(path)!r}: the camera's image size is unknown")
    where = f"camera file {str(path)!r}"
    return frame_cameras_from_dict(frames, None, int(width), int(height), where=where)


def intrinsics(focal_px: float, width: int, height: int) -> Float[np.ndarray, "3 3"]:
    """Square-pixel intrinsics with the principal point at the image centre."""
    return np.array(
        [[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def with_arrays(camera: Camera, K, R, t, dist) -> Camera:
    """``camera``'s image size and view with other arrays, unchecked: rebuilt as a pytree of new
    leaves, without a constructor's call (cheap enough for a least squares' every step)."""
    return jax.tree_util.tree_structure(camera).unflatten((K, R, t, dist))


def moved_camera(camera: Camera, zoom=None, tilt=None, shift=None, k1=None) -> Camera:
    """The camera of its unknowns (see the module docstring), moved from ``camera``; NumPy or JAX.

    Arguments:
        camera: the start; its image size and view are kept.
        zoom: ``fx`` and ``fy`` times this (the exponential of ``camera_log_focal``).
        tilt: ``(a, b)``: the world turned about x0 by ``a``, then about y0 by ``b``:
            ``R Rx(a) Ry(b)``.
        shift: added to ``t``: O's move in camera coordinates, metres.
        k1: the lens's first radial coefficient, in place of the start's.

    Each left out (None) leaves its part of the camera as it is. Unknowns with leading axes
    ``*cameras`` (``zoom`` ``(*cameras, 1, 1)``, ``shift`` ``(*cameras, 3)``) give stacked
    cameras.
    """
    K, R, t, dist = camera.K, camera.R, camera.t, camera.dist
    if zoom is not None:
        K = K * (1.0 + (zoom - 1.0) * _FOCAL_ENTRIES)
    if tilt is not None:
        R = R @ rot_x(tilt[0]) @ rot_y(tilt[1])
    if shift is not None:
        t = t + shift
    if k1 is not None:
        xp = array_namespace(dist, k1)
        k1 = xp.asarray(k1, dtype=float)
        rest = xp.broadcast_to(xp.asarray(dist)[..., 1:], (*k1.shape, 4))
        dist = xp.concatenate([k1[..., None], rest], axis=-1)
    return with_arrays(camera, K, R, t, dist)


def stack_cameras(cameras) -> Camera:
    """Cameras of one image size and view as one, their arrays stacked along a first axis.

    Arguments:
        cameras: a sequence of ``c`` cameras.

    Returns:
        A camera with ``K``, ``R`` ``(c, 3, 3)``, ``t`` ``(c, 3)``, ``dist`` ``(c, 5)``.
    """
    arrays = [(c.K, c.R, c.t, c.dist) for c in cameras]
    xp = array_namespace(*arrays[0])
    return with_arrays(cameras[0], *(xp.stack(column) for column in zip(*arrays)))


def _against_points(value, trailing: int, points_ndim: int):
    """A camera array ``(*cameras, *own)`` (``own``: its last ``trailing`` axes) with a unit axis
    for each of the points' ``points_ndim`` leading axes: each camera against every point. One
    without leading axes is returned as it is (it broadcasts)."""
    lead = value.ndim - trailing
    if lead <= 0:
        return value
    return value.reshape(*value.shape[:lead], *(1,) * points_ndim, *value.shape[lead:])


def _to_camera(R, t, points):
    """:func:`to_camera` of arrays: ``R`` ``(*cameras, 3, 3)``, ``t`` ``(*cameras, 3)``, each
    camera against every point."""
    R = _against_points(R, 2, max(points.ndim - 2, 0))
    t = _against_points(t, 1, points.ndim - 1)
    return points @ R.mT + t


def _to_camera_broadcast(R, t, points):
    """``R x + t`` of arrays whose leading axes broadcast (each camera its own points)."""
    return (R @ points[..., None])[..., 0] + t


def to_camera(
    camera: Camera, points: Float[Array, "*n 3"], broadcast: bool = False
) -> Float[Array, "*cameras *n 3"]:
    """World points in camera coordinates, ``R x + t``, for each of the camera's stacked cameras
    (none: ``(*n, 3)``); with ``broadcast``, each camera's own points (the cameras' leading axes
    broadcast against the points')."""
    R, t = camera.R, camera.t
    xp = array_namespace(points, R, t)
    convert = _to_camera_broadcast if broadcast else _to_camera
    return convert(xp.asarray(R), xp.asarray(t), xp.asarray(points))


def distort(dist: Float[Array, "*cameras 5"], xy: Float[Array, "*n 2"]) -> Float[Array, "*n 2"]:
    """OpenCV's lens model ``(k1, k2, p1, p2, k3)`` on normalised image coordinates (the
    coefficients' leading axes broadcast against the points')."""
    xp = array_namespace(dist, xy)
    k1, k2, p1, p2, k3 = (dist[..., i] for i in range(5))
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xp.stack([xd, yd], axis=-1)


def project_points(
    camera: Camera, points: Float[Array, "*n 3"], broadcast: bool = False
) -> Float[Array, "*cameras *n 2"]:
    """Pixel coordinates ``(u, v)`` of world points (as ``cv2.projectPoints``).

    Arguments:
        camera: the camera (its arrays may be JAX arrays: the projection is differentiable), or
            cameras stacked along leading axes (:func:`stack_cameras`).
        points: world points, metres, in front of the camera.
        broadcast: each stacked camera projects its own points: the cameras' leading axes
            broadcast against the points' (NumPy's rules), as a camera per frame projects that
            frame's points. False: each camera projects every point.

    Returns:
        ``(u, v)`` per point, pixels (integer values at pixel centres), for each stacked camera
        (``(*cameras, *n, 2)``; with ``broadcast``, the broadcast shape); NaN for a point behind
        the camera.
    """
    K, R, t, dist = camera.K, camera.R, camera.t, camera.dist
    xp = array_namespace(points, K, R, t, dist)
    K, R, t, dist, points = (xp.asarray(a) for a in (K, R, t, dist, points))
    if broadcast:
        cam = _to_camera_broadcast(R, t, points)
    else:
        cam = _to_camera(R, t, points)
        K = _against_points(K, 2, points.ndim - 1)
        dist = _against_points(dist, 1, points.ndim - 1)
    z = cam[..., 2:3]
    xy = cam[..., :2] / xp.where(z > 0, z, xp.nan)  # behind the camera: no pixel (NaN)
    if xp is not np or np.any(dist != 0):  # JAX: always, so that the lens can be fitted
        xy = distort(dist, xy)
    u = K[..., 0, 0] * xy[..., 0] + K[..., 0, 1] * xy[..., 1] + K[..., 0, 2]
    v = K[..., 1, 1] * xy[..., 1] + K[..., 1, 2]
    return xp.stack([u, v], axis=-1)


def normalized_coordinates(
    camera: Camera, uv: Float[np.ndarray, "n 2"]
) -> Float[np.ndarray, "n 2"]:
    """Normalised image coordinates ``(x/z, y/z)`` of pixels, the lens distortion undone
    (OpenCV's fixed-point iteration, which converges for the mild distortion of real lenses).
    A camera per frame (arrays with a leading axis of ``n``) undoes each row with its own."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    K = np.asarray(camera.K, float)
    y = (uv[:, 1] - K[..., 1, 2]) / K[..., 1, 1]
    x = (uv[:, 0] - K[..., 0, 2] - K[..., 0, 1] * y) / K[..., 0, 0]
    distorted = np.stack([x, y], axis=1)
    dist = np.asarray(camera.dist, float)
    if not np.any(dist != 0):
        return distorted
    k1, k2, p1, p2, k3 = np.moveaxis(dist, -1, 0)
    xy = distorted.copy()
    for _ in range(20):
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        xy = np.stack([(distorted[:, 0] - dx) / radial, (distorted[:, 1] - dy) / radial], axis=1)
    return xy


def pixel_rays(camera: Camera, uv: Float[np.ndarray, "n 2"]):
    """Viewing rays of pixels in world coordinates.

    Arguments:
        camera: the camera, or a camera per pixel (arrays with a leading axis of ``n``: a camera
            per frame, each frame's pixel its own).
        uv: pixels.

    Returns:
        ``(origin, directions)``: the camera centre (3,) (a camera per pixel: ``(n, 3)``) and unit
        directions (n, 3).
    """
    xy = normalized_coordinates(camera, uv)
    d_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    R = np.asarray(camera.R, float)
    d = (d_cam[:, None, :] @ R)[:, 0] if R.ndim == 3 else d_cam @ R  # R^T d_cam for each row
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if R.ndim == 3:
        return -(np.swapaxes(R, -1, -2) @ np.asarray(camera.t, float)[..., None])[..., 0], d
    return camera.center, d


def frame_axis(camera: Camera) -> int | None:
    """The number of a camera per frame's frames (its arrays' leading axis), None for one
    camera."""
    return None if np.ndim(camera.R) == 2 else int(np.shape(camera.R)[0])


def camera_of_frame(camera: Camera, k) -> Camera:
    """Frame ``k``'s camera of a camera per frame (``k`` an index, a slice or a mask: the frames
    it picks); one camera is every frame's and is returned as it is."""
    if frame_axis(camera) is None:
        return camera
    return with_arrays(
        camera, *(np.asarray(a)[k] for a in (camera.K, camera.R, camera.t, camera.dist))
    )


def along_path(
    reference: Camera,
    rotations: Float[np.ndarray, "n 3 3"],
    translations: Float[np.ndarray, "n 3"],
) -> Camera:
    """A camera per frame: ``reference`` moved by each frame's relative motion.

    A frame's camera coordinates are the reference camera's turned by its rotation and moved by
    its translation, ``x_k = R_k x_ref + T_k``: the camera ``(K, R_k R, R_k t + T_k)``. NumPy
    or JAX; a stacked reference (leading axes ``*c``) gives ``(*c, n)`` cameras.

    Arguments:
        reference: the reference camera (its intrinsics and lens are every frame's).
        rotations: each frame's rotation from the reference camera's coordinates.
        translations: each frame's translation, metres, in its own camera coordinates.
    """
    xp = array_namespace(reference.R, reference.t, rotations, translations)
    K, R0, t0, dist = (
        xp.asarray(a) for a in (reference.K, reference.R, reference.t, reference.dist)
    )
    # (a stacked camera's arrays without leading axes are every camera's)
    lead = np.broadcast_shapes(K.shape[:-2], R0.shape[:-2], t0.shape[:-1], dist.shape[:-1])
    n = rotations.shape[-3]

    def per_frame(a, trailing: int):
        own = a.shape[a.ndim - trailing :]
        a = xp.broadcast_to(a, (*lead, *own))[..., None, *(slice(None),) * trailing]
        return xp.broadcast_to(a, (*lead, n, *own))

    R = rotations @ per_frame(R0, 2)
    t = (rotations @ per_frame(t0, 1)[..., None])[..., 0] + translations
    return with_arrays(reference, per_frame(K, 2), R, t, per_frame(dist, 1))


def relative_path(reference: Camera, cameras: Camera):
    """The relative motions that take ``reference`` to each frame's camera (the inverse of
    :func:`along_path`, the intrinsics aside): ``(rotations (n, 3, 3), translations (n, 3))``."""
    R0, t0 = np.asarray(reference.R, float), np.asarray(reference.t, float)
    rotations = np.asarray(cameras.R, float) @ R0.T
    translations = np.asarray(cameras.t, float) - rotations @ t0
    return rotations, translations


FRAME_CAMERA_KEYS = ("K", "R", "t", "dist")


def frame_cameras_document(cameras: Camera) -> dict:
    """The sidecar's ``frame_cameras``: stacked cameras' ``K``, ``R``, ``t`` and ``dist`` as
    lists, one entry per frame."""
    return {key: np.asarray(getattr(cameras, key), float).tolist() for key in FRAME_CAMERA_KEYS}


def frame_cameras_from_dict(
    doc,
    n_frames: int | None,
    width: int,
    height: int,
    view: str = "custom",
    where: str = "sidecar",
) -> Camera:
    """The stacked cameras of a sidecar's or camera file's ``frame_cameras``, each checked as a
    camera file is (:func:`camera_from_dict`: shapes, finite numbers, ``K``'s form, ``R`` a
    rotation).

    Arguments:
        doc: the ``frame_cameras`` object.
        n_frames: the frames' count the lists must hold (None: as many as ``R`` holds).
        width, height, view: the cameras' picture and view name.
        where: what the messages name.

    Returns:
        One :class:`Camera` with a leading frame axis.

    Raises:
        InputError: not an object of ``K``, ``R``, ``t`` (``dist`` optional) lists of
            ``n_frames`` entries, or an entry that is not a camera (the message names it).
    """
    if not isinstance(doc, Mapping):
        raise InputError(f"{where}: frame_cameras must be an object with K, R, t, dist lists")
    if n_frames is None and isinstance(doc.get("R"), list):
        n_frames = len(doc["R"])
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


def view_rotation(azimuth_deg: float, elevation_deg: float, roll_deg: float = 0.0):
    """World-to-camera rotation for MATLAB's ``view(az, el)``, turned by ``roll`` about the
    optical axis.

    The viewpoint lies in the direction ``(sin az cos el, -cos az cos el, sin el)`` from the aim
    point; the camera looks back along it, with image right ``(cos az, sin az, 0)`` before the
    roll. A positive roll turns the picture clockwise on screen (the camera counter-clockwise, as
    seen by the person holding it). The elevation may pass 90 degrees (looking down past the
    vertical).
    """
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    towards_viewer = np.array(
        [math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)]
    )
    forward = -towards_viewer
    right = np.array([math.cos(az), math.sin(az), 0.0])
    down = np.cross(forward, right)
    return np.asarray(rot_z(math.radians(roll_deg))) @ np.stack([right, down, forward])


def check_image_size(width, height) -> None:
    """Image sides must be positive even integers (video codecs need even sizes)."""
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise InputError(f"image {name} must be an integer, got {value!r}")
        if value <= 0:
            raise InputError(f"image {name} must be positive, got {value}")
        if value % 2:
            raise InputError(
                f"image {name} must be even (video codecs need even sizes), got {value}"
            )
        if value > MAX_IMAGE_SIDE:
            raise InputError(f"image {name} {value} exceeds the maximum {MAX_IMAGE_SIDE}")


def _finite(name: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"camera {name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or (positive and value <= 0):
        kind = "a positive number" if positive else "a finite number"
        raise InputError(f"camera {name} must be {kind}, got {value!r}")
    return value


def orbit_camera(
    azimuth_deg: float,
    elevation_deg: float,
    distance_m: float,
    focal_px: float,
    width: int,
    height: int,
    target: Float[np.ndarray, "3"] = (0.0, 0.0, 0.0),
    roll_deg: float = 0.0,
    view: str = "custom",
) -> Camera:
    """A camera ``distance_m`` from ``target``, seen from MATLAB's ``view(az, el)`` direction.

    Arguments:
        azimuth_deg: rotation of the viewpoint about z0, counter-clockwise from the -y0 side.
        elevation_deg: angle of the viewpoint above the x0-y0 plane, -90..90.
        distance_m: distance from the camera centre to ``target``, metres (> 0).
        focal_px: focal length, pixels (> 0).
        width, height: image size, pixels (even, positive).
        target: the world point at the image centre, metres.
        roll_deg: turn about the optical axis (see :func:`view_rotation`).
        view: the name recorded in the camera.

    Returns:
        A :class:`Camera`.
    """
    check_image_size(width, height)
    distance_m = _finite("distance", distance_m, positive=True)
    focal_px = _finite("focal length", focal_px, positive=True)
    for name, value in (("azimuth", azimuth_deg), ("elevation", elevation_deg), ("roll", roll_deg)):
        _finite(name, value)
    if abs(elevation_deg) > 90:
        raise InputError(f"camera elevation must lie in -90..90 degrees, got {elevation_deg!r}")
    R = view_rotation(azimuth_deg, elevation_deg, roll_deg)
    target = np.asarray(target, dtype=float)
    center = target - distance_m * R[2]
    return Camera(
        K=intrinsics(focal_px, width, height),
        R=R,
        t=-R @ center,
        dist=np.zeros(5),
        width=int(width),
        height=int(height),
        view=view,
    )


def look_at(
    position_m: Float[np.ndarray, "3"],
    target_m: Float[np.ndarray, "3"],
    focal_px: float,
    width: int,
    height: int,
    roll_deg: float = 0.0,
    view: str = "custom",
) -> Camera:
    """A camera at ``position_m`` aimed at ``target_m`` (world metres), image right horizontal
    before the ``roll``; looking straight down, image right is x0 and image up y0.

    Raises:
        InputError: non-finite values, the two points equal, a bad focal length or image size.
    """
    position = np.asarray(position_m, float)
    target = np.asarray(target_m, float)
    for name, point in (("position", position), ("look-at point", target)):
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise InputError(f"camera {name} must be three finite numbers (metres), got {point!r}")
    offset = position - target
    distance = float(np.linalg.norm(offset))
    if distance < 1e-6:
        raise InputError("the camera position and its look-at point must differ")
    horizontal = math.hypot(offset[0], offset[1])
    elevation = math.degrees(math.atan2(offset[2], horizontal))
    azimuth = math.degrees(math.atan2(offset[0], -offset[1])) if horizontal > 1e-12 else 0.0
    return orbit_camera(
        azimuth, elevation, distance, focal_px, width, height, target, roll_deg, view
    )
