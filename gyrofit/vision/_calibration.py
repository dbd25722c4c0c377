"""The camera and the marker layout a recording is measured with.

Three sources, in this order:

* the recording's **sidecar** ``NAME.json`` (written by ``gyrofit render``): ``camera`` (``K``,
  ``R``, ``t``, ``dist``; ``x_cam = R x_world + t``), ``markers`` (body-frame positions, colours),
  ``params`` and ``fps``;
* a **camera file** (``--camera FILE``): JSON with the sidecar's ``camera`` keys, or a whole
  sidecar; the markers then follow :func:`gyrofit.render.default_markers` for the parameters;
* **automatic** calibration of a top view (a camera looking straight down, image right = x0,
  image up = y0): the pivot is the centre of the least-squares circle the tip traces (or
  ``--pivot-px``); the scale at the tip's height comes from ``--scale-px-per-mm``, else from the
  geometry seen in the image: the horizontal ring's marker circles the axis at the known radius
  ``hypot(r_x, r_y)``, which fixes the scale at the ring's height, and the ring circle's centre
  (the image of G) sits between the pivot and the tip at a ratio that fixes the scale at the
  tip's height -- two scales at two known heights give the pinhole camera's focal length and
  distance (the perspective the top view needs: the tip is ~20% nearer the camera than the ring).
  Without a ring marker the tip ball's apparent size gives the scale.

The tip marker must lie on the axis (its body position's x, y about zero); ``ell_tip`` is the
norm of its body position (the knob's height, h_rod for the study's toy).
"""

from __future__ import annotations

import json
import math
import os
import pathlib

import equinox as eqx
import numpy as np
from jaxtyping import Float

from .._errors import InputError
from .._params import GyroParams, load_params
from ..render import Camera, default_markers, sidecar_path
from ._geometry import (
    axis_angles,
    body_point,
    choose_branches,
    pixel_rays,
    project,
    ray_sphere,
    ring_gamma,
)

VIEWS = ("top", "front", "iso", "custom")
AXIS_TOLERANCE = 1e-3  # the tip marker's distance from the axis, relative to its height
MIN_ARC_RAD = math.radians(200.0)  # the tip must trace this much of its circle to fit a pivot


class MarkerLayout(eqx.Module):
    """Where a marker sits on the toy and what colour it is.

    Attributes:
        name: the marker's name.
        body: ``frame`` ({3}) or ``rotor`` ({4}).
        position_m: its centre in the body frame, m.
        bgr: its colour.
        radius_m: its ball's radius, m.
    """

    name: str = eqx.field(static=True)
    body: str = eqx.field(static=True)
    position_m: Float[np.ndarray, 3]
    bgr: tuple = eqx.field(static=True)
    radius_m: float = eqx.field(static=True)


class Calibration(eqx.Module):
    """A camera plus the marker geometry: everything that turns pixels into angles.

    Attributes:
        camera: the pinhole camera (``gyrofit.render.Camera``).
        markers: marker layout by name (``tip`` required; ``ring`` for gamma).
        ell_tip: the tip marker's distance from the pivot O along the axis, m.
        view: ``top``, ``front``, ``iso`` or ``custom``.
        source: ``sidecar``, ``camera file`` or ``automatic``.
        details: how it was obtained (pivot pixel, scales, fit residuals), for the record.
    """

    camera: Camera
    markers: dict
    ell_tip: float = eqx.field(static=True)
    view: str = eqx.field(static=True)
    source: str = eqx.field(static=True)
    details: dict = eqx.field(static=True, default_factory=dict)

    @property
    def pivot_px(self) -> Float[np.ndarray, 2]:
        """The pivot O's pixel."""
        from ._geometry import project

        return project(self.camera, np.zeros((1, 3)))[0]


def read_json(path: str | os.PathLike, what: str) -> dict:
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"cannot read {what} {str(path)!r}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(
            f"cannot read {what} {str(path)!r}: {getattr(err, 'strerror', None) or err}"
        ) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(
            f"{what} {str(path)!r} is not valid JSON ({err.msg} at line {err.lineno})"
        ) from None
    if not isinstance(doc, dict):
        raise InputError(f"{what} {str(path)!r} must hold a JSON object")
    return doc


def find_sidecar(video: str | os.PathLike) -> pathlib.Path | None:
    """The sidecar ``NAME.json`` beside ``NAME.mp4`` (or beside a frame folder), if present."""
    path = sidecar_path(video)
    return path if path.is_file() else None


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
    doc: dict, width: int, height: int, view: str = "custom", where: str = "camera"
) -> Camera:
    """A :class:`gyrofit.render.Camera` from the sidecar's ``camera`` keys (validated).

    Raises:
        InputError: a missing key, a wrong shape, a non-rotation ``R``, a bad ``K``.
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
        dist = d
    if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != (0, 0, 1)) or K[1, 0] != 0:
        raise InputError(
            f"{where}: camera K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
        )
    if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-4 or np.linalg.det(R) < 0:
        raise InputError(f"{where}: camera R is not a rotation matrix")
    return Camera(K=K, R=R, t=t, dist=dist, width=int(width), height=int(height), view=view)


def read_camera_file(
    path: str | os.PathLike, width: int, height: int, view: str = "custom"
) -> Camera:
    """A camera from a JSON file: the sidecar's ``camera`` keys at top level, or a whole sidecar."""
    doc = read_json(path, "camera file")
    cam = doc if "K" in doc else doc.get("camera", doc)
    if doc.get("view") in VIEWS and view == "custom":
        view = doc["view"]
    return camera_from_dict(cam, width, height, view=view, where=f"camera file {str(path)!r}")


def layout_from_sidecar(doc: dict, where: str) -> dict[str, MarkerLayout]:
    markers = doc.get("markers")
    if not isinstance(markers, dict) or not markers:
        raise InputError(f"{where}: no 'markers' (name -> body, position_m, bgr)")
    out = {}
    for name, m in markers.items():
        try:
            pos = np.asarray(m["position_m"], float)
            body = str(m.get("body", "frame"))
            bgr = tuple(int(c) for c in m["bgr"])
            radius = float(m.get("radius_m", 0.0))
        except (KeyError, TypeError, ValueError):
            raise InputError(
                f"{where}: marker {name!r} needs body, position_m (3 numbers) and bgr"
            ) from None
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InputError(f"{where}: marker {name!r} position_m must be three numbers")
        out[name] = MarkerLayout(name=name, body=body, position_m=pos, bgr=bgr, radius_m=radius)
    return out


def layout_from_params(params: GyroParams) -> dict[str, MarkerLayout]:
    """The render's default marker layout for a toy (tip, ring, rim)."""
    return {
        name: MarkerLayout(
            name=name,
            body=m.body,
            position_m=np.asarray(m.position_m, float),
            bgr=tuple(m.bgr),
            radius_m=float(m.radius_m),
        )
        for name, m in default_markers(params).items()
    }


def tip_length(markers: dict[str, MarkerLayout]) -> float:
    """``ell_tip``: the tip marker's distance from O (it must sit on the axis, on the frame)."""
    if "tip" not in markers:
        raise InputError(
            "no 'tip' marker: the tip's colour and position are needed to measure the axis"
        )
    tip = markers["tip"]
    pos = np.asarray(tip.position_m, float)
    ell = float(np.linalg.norm(pos))
    if (
        tip.body != "frame"
        or ell <= 0
        or math.hypot(pos[0], pos[1]) > AXIS_TOLERANCE * ell
        or pos[2] <= 0
    ):
        raise InputError(
            f"the tip marker must sit on the frame's axis above the pivot, got {tip.body} {pos.tolist()}"
        )
    return ell


def top_camera(width: int, height: int, pivot_px, focal_px: float, distance_m: float) -> Camera:
    """A camera looking straight down at O from ``distance_m``, image right = x0, image up = y0,
    the principal point at the image centre and O at ``pivot_px``."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    K = np.array([[focal_px, 0.0, cx], [0.0, focal_px, cy], [0.0, 0.0, 1.0]])
    R = np.diag([1.0, -1.0, -1.0])
    t = np.array(
        [
            (pivot_px[0] - cx) * distance_m / focal_px,
            (pivot_px[1] - cy) * distance_m / focal_px,
            distance_m,
        ]
    )
    return Camera(K=K, R=R, t=t, dist=np.zeros(5), width=int(width), height=int(height), view="top")


def fit_circle(points: Float[np.ndarray, "n 2"]):
    """Least-squares circle through points: algebraic (Kasa) start, geometric Gauss-Newton.

    Returns:
        ``(centre, radius, rms_residual, arc)``: ``arc`` is the angle the points span about the
        centre (2 pi for a full turn), rad.
    """
    p = np.asarray(points, float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 3:
        raise InputError("too few tip positions to fit the circle it traces (need 3 or more)")
    A = np.column_stack([2 * p, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(A, np.sum(p * p, axis=1), rcond=None)
    c = sol[:2]
    r = math.sqrt(max(sol[2] + c @ c, 1e-12))
    for _ in range(20):
        d = p - c
        dist = np.linalg.norm(d, axis=1)
        dist = np.maximum(dist, 1e-12)
        J = np.column_stack([-d / dist[:, None], -np.ones(len(p))])
        res = dist - r
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c, r = c + step[:2], r + step[2]
        if np.max(np.abs(step)) < 1e-9:
            break
    res = np.linalg.norm(p - c, axis=1) - r
    ang = np.sort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    arc = 2 * np.pi - float(np.max(gaps))
    return c, float(r), float(np.sqrt(np.mean(res * res))), arc


def fit_ellipse(points: Float[np.ndarray, "n 2"]):
    """Least-squares ellipse (Fitzgibbon's direct fit, Halir-Flusser form) through points.

    Returns:
        ``(centre, (a, b), angle_rad)``: centre, semi-axes (a >= b), orientation of the a axis.

    Raises:
        InputError: the points do not determine an ellipse.
    """
    p = np.asarray(points, float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 6:
        raise InputError("too few points to fit an ellipse (need 6 or more)")
    mean, scale = p.mean(axis=0), p.std() or 1.0
    x, y = ((p - mean) / scale).T
    D1 = np.column_stack([x * x, x * y, y * y])
    D2 = np.column_stack([x, y, np.ones_like(x)])
    S1, S2, S3 = D1.T @ D1, D1.T @ D2, D2.T @ D2
    try:
        T = -np.linalg.solve(S3, S2.T)
    except np.linalg.LinAlgError:
        raise InputError("the points do not determine an ellipse") from None
    M = S1 + S2 @ T
    M = np.array([M[2] / 2, -M[1], M[0] / 2])
    w, v = np.linalg.eig(M)
    v = np.real(v)
    cond = 4 * v[0] * v[2] - v[1] ** 2
    good = np.flatnonzero(cond > 0)
    if good.size == 0:
        raise InputError("the points do not determine an ellipse")
    a1 = v[:, good[0]]
    A, B, C = a1
    Dd, Ee, Ff = T @ a1
    den = B * B - 4 * A * C
    x0 = (2 * C * Dd - B * Ee) / den
    y0 = (2 * A * Ee - B * Dd) / den
    num = 2 * (A * Ee * Ee + C * Dd * Dd - B * Dd * Ee + den * Ff)
    root = math.sqrt((A - C) ** 2 + B * B)
    ax1 = -math.sqrt(abs(num * (A + C + root))) / den
    ax2 = -math.sqrt(abs(num * (A + C - root))) / den
    angle = 0.5 * math.atan2(-B, C - A)
    a, b = abs(ax1), abs(ax2)
    if b > a:
        a, b = b, a
        angle += math.pi / 2
    centre = np.array([x0, y0]) * scale + mean
    return centre, (a * scale, b * scale), angle


def ring_circle_ratio(ring_xy, tip_xy, pivot):
    """Fit ``|ring - pivot - k (tip - pivot)| = rho``: the ring marker circles the image of G,
    which lies on the pivot-tip line at the fraction ``k``. Returns ``(k, rho, rms)``."""
    ok = np.all(np.isfinite(ring_xy), axis=1) & np.all(np.isfinite(tip_xy), axis=1)
    if ok.sum() < 10:
        raise InputError(
            "the ring marker was found in too few frames to calibrate the scale "
            "(give --scale-px-per-mm)"
        )
    d = tip_xy[ok] - pivot
    w0 = ring_xy[ok] - pivot
    k, rho = 0.5, float(np.mean(np.linalg.norm(w0, axis=1)))
    for _ in range(30):
        w = w0 - k * d
        dist = np.maximum(np.linalg.norm(w, axis=1), 1e-9)
        J = np.column_stack([-np.sum(w * d, axis=1) / dist, -np.ones(len(d))])
        res = dist - rho
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        k, rho = k + step[0], rho + step[1]
        if np.max(np.abs(step)) < 1e-10:
            break
    res = np.linalg.norm(w0 - k * d, axis=1) - rho
    return float(k), float(rho), float(np.sqrt(np.mean(res * res)))


def _focal_distance(s_tip: float, s_ring: float, ell: float, z_ring: float):
    """``f / (D - z) = s`` at two heights: the focal length and the camera's height over O."""
    if not (s_tip > s_ring * (1 + 1e-3) and ell > z_ring):
        return None, None
    focal = (ell - z_ring) / (1.0 / s_ring - 1.0 / s_tip)
    return focal, focal / s_tip + ell


def _ring_residuals(camera, ell, tip_xy, ring_xy, ring_body, frames):
    """Signed pixel residuals of the ring marker against the circle the tip's (alpha, beta) predict."""
    origin, dirs = pixel_rays(camera, tip_xy[frames])
    near, far, hit = ray_sphere(origin, dirs, ell)
    pts, _ = choose_branches(near, far, hit, 1)
    pts = np.where(hit[:, None], pts, np.array([0.0, 0.0, ell]))
    a, b = axis_angles(pts)
    g, _, ok = ring_gamma(
        camera, ring_xy[frames], a, b, ring_body, np.ones(len(a), bool), max_residual_px=np.inf
    )
    pred = project(camera, body_point(a, b, np.where(ok, g, 0.0), ring_body))
    return (ring_xy[frames] - pred).ravel()


def _refine_scales(
    tip_xy, ring_xy, markers, width, height, pivot, s_tip, s_ring, fixed_tip, iterations=8
):
    """Gauss-Newton on the scales at the tip's and the ring's heights (px/m)."""
    ell = tip_length(markers)
    ring_body = np.asarray(markers["ring"].position_m, float)
    z_ring = float(ring_body[2])
    frames = np.flatnonzero(
        np.all(np.isfinite(tip_xy), axis=1) & np.all(np.isfinite(ring_xy), axis=1)
    )
    theta = np.array([s_tip, s_ring], float)
    free = [1] if fixed_tip else [0, 1]

    def residuals(th):
        focal, distance = _focal_distance(th[0], th[1], ell, z_ring)
        if focal is None:
            return None
        return _ring_residuals(
            top_camera(width, height, pivot, focal, distance),
            ell,
            tip_xy,
            ring_xy,
            ring_body,
            frames,
        )

    r = residuals(theta)
    for _ in range(iterations):
        J = []
        for i in free:
            h = np.zeros(2)
            h[i] = 1e-5 * theta[i]
            rh = residuals(theta + h)
            if rh is None:
                return s_tip, s_ring, float("nan")
            J.append((rh - r) / h[i])
        J = np.stack(J, axis=1)
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        trial = theta.copy()
        trial[free] += np.clip(step, -0.2 * theta[free], 0.2 * theta[free])
        rt = residuals(trial)
        if rt is None or np.sum(rt * rt) > np.sum(r * r):
            break
        theta, r = trial, rt
        if np.max(np.abs(step / theta[free])) < 1e-7:
            break
    return float(theta[0]), float(theta[1]), float(np.sqrt(np.mean(r * r) * 2))


def automatic_top_calibration(
    tip_xy: Float[np.ndarray, "n 2"],
    ring_xy: Float[np.ndarray, "n 2"] | None,
    markers: dict[str, MarkerLayout],
    width: int,
    height: int,
    *,
    pivot_px=None,
    scale_px_per_mm: float | None = None,
    tip_radius_px: float | None = None,
) -> Calibration:
    """Calibrate a top view from the marker tracks alone (see the module docstring).

    Arguments:
        tip_xy: the tip's steadied pixels per frame (NaN where not found).
        ring_xy: the ring marker's steadied pixels, or None.
        markers: the marker layout (tip required; ring used when tracked).
        width, height: the image size.
        pivot_px: the pivot's pixel, instead of the circle fit.
        scale_px_per_mm: the image scale at the tip's height, px/mm, instead of the ring's.
        tip_radius_px: the tip ball's apparent radius (the last resort for the scale).

    Returns:
        A :class:`Calibration` with a straight-down pinhole camera.
    """
    ell = tip_length(markers)
    details: dict = {}
    ok_tip = np.all(np.isfinite(tip_xy), axis=1)
    if ok_tip.sum() < 3:
        raise InputError("the tip marker was found in too few frames to calibrate the top view")
    if pivot_px is None:
        centre, radius, rms, arc = fit_circle(tip_xy[ok_tip])
        if arc < MIN_ARC_RAD:
            raise InputError(
                f"the tip traced only {math.degrees(arc):.0f} degrees of its circle, too little to locate "
                "the pivot; give --pivot-px X,Y"
            )
        pivot = centre
        details.update(
            pivot_from="tip circle fit",
            tip_circle_radius_px=radius,
            tip_circle_rms_px=rms,
            tip_circle_arc_deg=math.degrees(arc),
        )
    else:
        pivot = np.asarray(pivot_px, float)
        if pivot.shape != (2,) or not np.all(np.isfinite(pivot)):
            raise InputError(f"pivot pixel must be two numbers X,Y, got {pivot_px!r}")
        details.update(pivot_from="given", pivot_given=True)
    details["pivot_px"] = pivot.tolist()
    ring = markers.get("ring")
    have_ring = (
        ring is not None
        and ring_xy is not None
        and np.sum(np.all(np.isfinite(ring_xy), axis=1)) >= 10
    )
    s_tip = None if scale_px_per_mm is None else 1000.0 * float(scale_px_per_mm)  # px per metre
    if s_tip is not None and not (math.isfinite(s_tip) and s_tip > 0):
        raise InputError(f"--scale-px-per-mm must be a positive number, got {scale_px_per_mm!r}")
    if have_ring:
        r_ring = np.asarray(ring.position_m, float)
        rho_m, z_ring = math.hypot(r_ring[0], r_ring[1]), float(r_ring[2])
        k, rho_px, rms = ring_circle_ratio(ring_xy, tip_xy, pivot)
        s_ring = rho_px / rho_m
        details.update(ring_circle_radius_px=rho_px, ring_circle_rms_px=rms, ring_centre_ratio=k)
        if s_tip is None:
            # G's image sits at k of the way to the tip: k = (z_ring s_ring) / (ell s_tip).
            if not (0.05 < k < 1.0):
                raise InputError(
                    f"the ring marker's circle gives an implausible geometry (centre ratio {k:.3f}); "
                    "give --scale-px-per-mm"
                )
            s_tip = z_ring * s_ring / (k * ell)
            details["scale_from"] = "ring circle (radius and centre)"
        else:
            details["scale_from"] = "given"
        focal, distance = _focal_distance(s_tip, s_ring, ell, z_ring)
        if focal is not None:
            # The simple ratio ignores perspective across the tilted ring (its low side looks
            # smaller): refine both scales on the ring's reprojection through the full camera.
            fixed_tip = details["scale_from"] == "given"
            s_tip, s_ring, rms_px = _refine_scales(
                tip_xy, ring_xy, markers, width, height, pivot, s_tip, s_ring, fixed_tip
            )
            focal, distance = _focal_distance(s_tip, s_ring, ell, z_ring)
            details.update(ring_reprojection_rms_px=rms_px, scale_px_per_mm_at_ring=s_ring / 1000.0)
    else:
        if s_tip is None:
            tip = markers["tip"]
            if tip_radius_px is None or not tip.radius_m:
                raise InputError(
                    "the top view without a sidecar needs a scale: give --scale-px-per-mm "
                    "(or track the ring marker)"
                )
            s_tip = tip_radius_px / tip.radius_m
            details["scale_from"] = "tip ball size"
        else:
            details["scale_from"] = "given"
        focal, distance = None, None
    if focal is None:
        # No perspective information: a long lens (nearly orthographic) with the tip's scale.
        distance = 100.0 * ell
        focal = s_tip * (distance - ell)
    details.update(scale_px_per_mm_at_tip=s_tip / 1000.0, focal_px=focal, camera_height_m=distance)
    camera = top_camera(width, height, pivot, focal, distance)
    return Calibration(
        camera=camera, markers=markers, ell_tip=ell, view="top", source="automatic", details=details
    )


def sidecar_calibration(doc: dict, where: str, width: int, height: int) -> Calibration:
    """The calibration a sidecar describes (camera and markers)."""
    if "camera" not in doc:
        raise InputError(f"{where}: no 'camera' (K, R, t)")
    view = doc.get("view") if doc.get("view") in VIEWS else "custom"
    for key, value in (("width", width), ("height", height)):
        if key in doc and int(doc[key]) != value:
            raise InputError(
                f"{where}: it describes a {doc.get('width')}x{doc.get('height')} video, "
                f"the video is {width}x{height}"
            )
    camera = camera_from_dict(doc["camera"], width, height, view=view, where=where)
    markers = layout_from_sidecar(doc, where)
    return Calibration(
        camera=camera,
        markers=markers,
        ell_tip=tip_length(markers),
        view=view,
        source="sidecar",
        details={"sidecar": where},
    )


def file_calibration(
    path, width: int, height: int, params: GyroParams | None, view: str | None
) -> Calibration:
    """A calibration from a camera file; markers from the file (a whole sidecar) or the params."""
    doc = read_json(path, "camera file")
    camera = read_camera_file(path, width, height, view=view or "custom")
    where = f"camera file {str(path)!r}"
    if isinstance(doc.get("markers"), dict):
        markers = layout_from_sidecar(doc, where)
    else:
        markers = layout_from_params(params if params is not None else load_params())
    return Calibration(
        camera=camera,
        markers=markers,
        ell_tip=tip_length(markers),
        view=view or camera.view,
        source="camera file",
        details={"camera_file": str(path)},
    )


CENTRING_MIN_ARC_RAD = math.radians(300.0)
CENTRING_MIN_FRAMES = 30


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
    finds the pixel offset that puts it back (Newton's method on the offset). Needs the tip to
    trace most of its circle (``CENTRING_MIN_ARC_RAD``).

    Returns:
        ``(offset_px, details)``; offset zeros (and ``details["centred"]`` False) when the tip's
        arc is too short or the fit would move the tip implausibly far.
    """
    pts, hit, spin = tip_points(camera, ell, tip_uv, valid, spin)
    if hit.sum() < CENTRING_MIN_FRAMES:
        return np.zeros(2), {"centred": False, "why": f"only {int(hit.sum())} frames"}
    centre, radius, _, arc0 = fit_circle(pts[hit, :2])

    def centre_of(offset):
        p, h, _ = tip_points(camera, ell, tip_uv - offset, valid & hit, spin)
        if h.sum() < max(CENTRING_MIN_FRAMES, 0.8 * hit.sum()):
            return None  # the offset pushes rays off the sphere
        return fit_circle(p[h, :2])[0]

    failed = np.zeros(2), {"centred": False, "why": "the centring did not converge"}
    offset = np.zeros(2)
    c = centre
    for _ in range(12):
        eps = 1e-2
        cols = [centre_of(offset + d) for d in (np.array([eps, 0.0]), np.array([0.0, eps]))]
        if any(col is None for col in cols):
            return failed
        J = np.stack([(col - c) / eps for col in cols], axis=1)
        try:
            step = np.linalg.solve(J, -c)
        except np.linalg.LinAlgError:
            return failed
        step *= min(1.0, 1.0 / max(np.linalg.norm(step), 1e-12))  # at most 1 px at a time
        for _ in range(5):  # backtrack while the centre does not come closer to the axis
            c_new = centre_of(offset + step)
            if c_new is not None and np.linalg.norm(c_new) < np.linalg.norm(c):
                break
            step *= 0.5
        else:
            break
        offset, c = offset + step, c_new
        if np.max(np.abs(step)) < 1e-4:
            break
    # The arc is judged after centring: a constant error can crowd the points to one side.
    p, h, _ = tip_points(camera, ell, tip_uv - offset, valid & hit, spin)
    arc = fit_circle(p[h, :2])[3] if h.sum() >= 3 else 0.0
    if arc < CENTRING_MIN_ARC_RAD:
        return np.zeros(2), {
            "centred": False,
            "why": f"the tip traced {math.degrees(max(arc, arc0)):.0f} deg of its "
            "circle, too little to centre it",
        }
    tip_px = np.nanmedian(
        np.linalg.norm(tip_uv[hit] - project(camera, np.zeros((1, 3)))[0], axis=1)
    )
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
