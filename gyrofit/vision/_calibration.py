"""The camera and the marker layout a recording is measured with.

Three sources, in this order:

* a **camera file** (``--camera FILE``, :func:`gyrofit.camera.read_camera`): ``K``, ``R``, ``t``
  and optionally ``dist``, or a whole sidecar; the markers come from the sidecar if there is one,
  else the toy's default layout (:func:`gyrofit.markers.default_markers`);
* the recording's **sidecar** ``NAME.json`` (written by ``gyrofit render``, read by
  :mod:`gyrofit.recording`): camera and markers;
* **self-calibration** from the video alone, for any view (:mod:`._self_calibration`): the
  focal length, the camera's position and its tilt from the vertical, from the tip's and the ring
  marker's tracks and the toy's geometry. A pivot pixel or an image scale, when given, are fixed.

The tip marker must lie on the axis; ``ell_tip`` is its distance from O.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from .._constants import VIEW_NAMES
from .._runtime.io import plain
from ..camera import Camera, pixel_rays, read_camera, read_frame_cameras
from ..markers import Marker, default_markers, tip_length
from ..model._params import GyroParams, load_params
from ..recording import Sidecar
from ._geometry import choose_branches, fit_circle, ray_sphere
from ._least_squares import least_squares
from ._self_calibration import self_calibrate

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float

VIEWS = VIEW_NAMES


class Calibration(Module):
    """A camera plus the marker geometry: everything that turns pixels into angles.

    Attributes:
        camera: the pinhole camera.
        markers: marker layout by name (``tip`` required; ``ring`` for gamma).
        ell_tip: the tip marker's distance from the pivot O along the axis, m.
        view: ``top``, ``front``, ``iso`` or ``custom``.
        source: ``sidecar``, ``camera file``, ``camera`` or ``self-calibrated``.
        details: how it was obtained (residuals, uncertainties), for the record.
        frame_cameras: a camera that moved while it filmed: a camera per frame (arrays with a
            leading frame axis), ``camera`` the reference frame's; None: ``camera`` stood still.
    """

    camera: Camera
    markers: dict
    ell_tip: float = field(static=True)
    view: str = field(static=True)
    source: str = field(static=True)
    details: dict = field(static=True, default_factory=dict)
    frame_cameras: Camera | None = None

    @property
    def pivot_px(self) -> Float[np.ndarray, "2"]:
        """The pivot O's pixel."""
        return self.camera.pivot_px

    def replace(self, **changes) -> Calibration:
        import dataclasses

        return dataclasses.replace(self, **changes)

    def camera_document(self) -> dict:
        """The camera file to write (reusable as ``--camera``), with how it was obtained."""
        return {**self.camera.as_dict(), "source": self.source, "details": self.details}


def sidecar_calibration(sidecar: Sidecar) -> Calibration:
    """The calibration a recording's sidecar describes (camera and markers, and a camera per
    frame where the camera moved)."""
    return Calibration(
        camera=sidecar.camera,
        markers=sidecar.markers,
        ell_tip=tip_length(sidecar.markers),
        view=sidecar.view,
        source="sidecar",
        details={},
        frame_cameras=sidecar.frame_cameras,
    )


def file_calibration(
    path, width: int, height: int, markers: dict[str, Marker], view: str | None
) -> Calibration:
    """A calibration from a camera file and the toy's markers (and the file's camera per frame,
    where it holds one: ``frame_cameras``)."""
    camera = read_camera(path, width, height, view=view)
    return Calibration(
        camera=camera,
        markers=markers,
        ell_tip=tip_length(markers),
        view=view or camera.view,
        source="camera file",
        details={"camera_file": str(path)},
        frame_cameras=read_frame_cameras(path, width, height),
    )


def layout_from_params(params: GyroParams | None) -> dict[str, Marker]:
    """The default marker layout (tip, ring, rim) for a toy."""
    return default_markers(params if params is not None else load_params())


def video_calibration(
    times,
    tip_uv,
    ring_uv,
    markers: dict[str, Marker],
    width: int,
    height: int,
    *,
    view: str | None = None,
    pivot_px=None,
    scale_px_per_mm: float | None = None,
    spin=None,
    with_k1: bool = False,
    path=None,
    table_height: float | None = None,
    start=None,
) -> Calibration:
    """The calibration from the video alone (:func:`._self_calibration.self_calibrate`).

    Arguments:
        times: the frame times, s.
        tip_uv, ring_uv: the markers' steadied pixels per frame (NaN where not found).
        markers: the toy's markers.
        width, height: the image size.
        view: a label for the view (a hint; any view calibrates itself).
        pivot_px: the pivot's pixel, if known: held fixed.
        scale_px_per_mm: the image scale at the pivot's distance, if known: held fixed.
        spin: the rotor's spin (+1 / -1 / None to infer).
        with_k1: also estimate the lens's radial distortion k1.
        path, table_height, start: a moving camera's path, the start of the table's height
            below O, and a start (see :func:`._self_calibration.self_calibrate`).
    """
    camera, details = self_calibrate(
        times,
        tip_uv,
        ring_uv,
        markers,
        width,
        height,
        pivot_px=pivot_px,
        scale_px_per_mm=scale_px_per_mm,
        spin=spin,
        with_k1=with_k1,
        path=path,
        table_height=table_height,
        start=start,
    )
    return Calibration(
        camera=camera.replace(view=view or "custom"),
        markers=markers,
        ell_tip=tip_length(markers),
        view=view or "custom",
        source="self-calibrated",
        details=plain(details),
    )


CENTRING_MIN_ARC_RAD = math.radians(300.0)
CENTRING_MIN_FRAMES = 30
CENTRING_TOLERANCE_MM = 0.05  # the centre on the axis: well inside the tip marker's size


def tip_points(camera, ell: float, tip_uv, valid, spin=None):
    """The tip's points on its sphere per frame (NaN where not hit) and the spin used."""
    uv = np.where(valid[:, None], tip_uv, 0.0)
    origin, dirs = pixel_rays(camera, uv)
    near, far, hit = ray_sphere(origin, dirs, ell)
    hit &= valid
    pts, spin = choose_branches(near, far, hit, spin)
    return pts, hit, spin


def centring_offset(
    camera, ell: float, tip_uv, valid, spin=None, max_offset_px: float | None = None
):
    """The image offset of the tip marker that centres the circle it traces on the vertical axis.

    The tip circles the vertical through O (gravity is symmetric about it), so the centre of the
    least-squares circle through its points' horizontal positions is O's vertical. A constant
    error of the tip's pixels -- the shake the extractor could not see (its mean over the
    recording), a marker partly hidden the same way in every frame -- shifts that centre; this
    finds the pixel offset that puts it back (least squares on the centre, at most 1 px a step).
    Needs the tip to trace most of its circle (``CENTRING_MIN_ARC_RAD``).

    Returns:
        ``(offset_px, details)``; offset zeros (and ``details["centred"]`` False) when the tip's
        arc is too short or the fit would move the tip implausibly far.
    """
    pts, hit, spin = tip_points(camera, ell, tip_uv, valid, spin)
    if hit.sum() < CENTRING_MIN_FRAMES:
        return np.zeros(2), {"centred": False, "why": f"only {int(hit.sum())} frames"}
    centre, _, _, arc0 = fit_circle(pts[hit, :2])

    def centre_of(offset):
        p, h, _ = tip_points(camera, ell, tip_uv - offset, valid & hit, spin)
        if h.sum() < max(CENTRING_MIN_FRAMES, 0.8 * hit.sum()):
            return np.full(2, np.nan)  # the offset pushes rays off the sphere
        return fit_circle(p[h, :2])[0] * 1000.0  # mm: O(1) residuals

    fitted = least_squares(
        centre_of, np.zeros(2), max_iterations=12, max_step=1.0, relative_step=1e-2, xtol=1e-4
    )
    offset = fitted.x
    # The centre moves in small jumps as frames enter and leave the sphere, so the stopping test
    # may stall just short of the axis; what counts is that the centre came onto it (within
    # CENTRING_TOLERANCE_MM, or to a fifth of where it started).
    before_mm = float(np.linalg.norm(1000.0 * centre))
    after_mm = float(np.linalg.norm(fitted.residuals))
    if not (np.isfinite(after_mm) and after_mm <= max(CENTRING_TOLERANCE_MM, 0.2 * before_mm)):
        return np.zeros(2), {"centred": False, "why": "the centring did not converge"}
    # The arc is judged after centring: a constant error can crowd the points to one side.
    p, h, _ = tip_points(camera, ell, tip_uv - offset, valid & hit, spin)
    arc = fit_circle(p[h, :2])[3] if h.sum() >= 3 else 0.0
    if arc < CENTRING_MIN_ARC_RAD:
        return np.zeros(2), {
            "centred": False,
            "why": f"the tip traced {math.degrees(max(arc, arc0)):.0f} deg of its "
            "circle, too little to centre it",
        }
    tip_px = np.nanmedian(np.linalg.norm(tip_uv[hit] - camera.pivot_px, axis=1))
    limit = max_offset_px if max_offset_px is not None else max(2.0, 0.2 * float(tip_px))
    if not np.all(np.isfinite(offset)) or np.linalg.norm(offset) > limit:
        return np.zeros(2), {
            "centred": False,
            "why": f"the centring offset {offset.round(2).tolist()} px is implausible",
        }
    return offset, {
        "centred": True,
        "offset_px": offset.tolist(),
        "tip_arc_deg": math.degrees(arc),
        "centre_before_mm": (1000 * centre).tolist(),
    }
