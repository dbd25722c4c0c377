"""The camera from the recording alone: focal length, pose and tilt, for any view and placement.

What is known: the pivot O is fixed; the tip marker sits on the axis at ``ell_tip`` from O and the
ring marker at its body position on the frame; the toy precesses about the vertical (gravity).
What is assumed: square pixels, the principal point at the image centre, and optionally one
radial distortion term k1.

1. **A first camera from the tracks' shapes** (:func:`initial_cameras`). The tip circles the
   vertical through O, so its track is an ellipse (``cv2.fitEllipseDirect``): the axis ratio
   gives the angle between the line of sight and the vertical, the minor axis the image direction
   of the vertical. The ring marker's mean position lies between O and the tip circle's centre at
   the fraction of its height, which places the pivot, and the tip-to-ring distance (known on the
   toy) the scale. The focal length is not seen in these shapes; a few candidates are tried.
2. **A precessing top seen by that camera** (:func:`fit_precession`): the camera (focal length,
   position, tilt) together with a smooth motion -- alpha and gamma turning at slowly changing
   rates, beta drifting slowly -- fitted to every frame's tip and ring pixels. A smooth motion
   has no per-frame branches (the tip in front of or behind its sphere's centre, the ring's mirror
   solutions, which edge-on views leave open), so it is robust from a rough start; both senses
   of precession are tried.
3. **Bundle adjustment** (:func:`bundle_adjust`): every frame's attitude (a rotation, free in all
   three angles, started from the smooth motion) and the camera's focal length, position and k1
   are refined together on the tip and ring pixels, by variable projection: the outer least
   squares moves the camera, and for each camera every frame's attitude is solved by a batched
   inner least squares. The nutation the smooth motion left out is now in the attitudes.
4. **The vertical from the cone** (:func:`level`). With free attitudes, any rotation of the camera
   is absorbed by the attitudes, so the pixels cannot tell the camera's tilt. The physics can: the
   axis precesses about the vertical, so its directions over the recording lie on a cone about
   it; the plane that best fits them (their smallest principal direction) is horizontal. The
   nutation is symmetric about the cone and averages out over whole turns; a short arc leaves the
   vertical undetermined, which is reported.
5. **The turn about the vertical** is not observable and only offsets alpha: the world x0 is
   taken as the horizontal direction of image right (with the study's top, front and iso views
   this is their own x0).

A video that cannot determine the camera (too short an arc, too few frames with both markers)
raises one clear error naming the override.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .._constants import DEFAULT_TABLE_HEIGHT_M
from .._errors import InputError
from ..camera import (
    Camera,
    along_path,
    intrinsics,
    moved_camera,
    project_points,
    to_camera,
)
from ..markers import Marker, tip_length
from ..model._rotation import (
    axis_angles,
    frame_matrix,
    rotation_vector_matrix,
    skew,
)
from ._geometry import unwrap_valid
from ._least_squares import least_squares

FOCAL_CANDIDATES = (0.8, 1.2, 1.8, 2.7)  # times the image width
MIN_FRAMES = 30  # frames with both markers
MIN_ARC_DEG = 270.0  # of precession, to find the vertical
MAX_TILT_STDERR_DEG = 1.0
OUTLIER_PX = 4.0  # a frame whose reprojection is this much worse than typical is left out
ATTITUDE_PRIOR = 1e-4  # keeps an unobserved spin (no ring marker in a frame) where it is
SUBSAMPLE_FRAMES = 70  # frames used to choose between the starts
PRECESSION_STEP = 1e-7  # the smooth motion's forward-difference step, relative (at least that)
CAMERA_STEP = 1e-6  # the bundle adjustment's, in the camera's unknowns
TABLE_STEP_M = 0.01  # a cap on the table height's change per step


def project_jacobian(camera: Camera, points, broadcast: bool = False):
    """``d pixel / d world point`` (``(..., 2, 3)``) for square pixels (``fx = fy``, no skew, as
    the calibration's cameras have), the lens distortion left out; with ``broadcast``, a camera
    per point (a camera per frame, each frame's point)."""
    R, f = camera.R, camera.K[..., 0, 0]
    if broadcast:
        f = np.asarray(f)[..., None, None]
    cam = to_camera(camera, points, broadcast=broadcast)
    x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
    inv = 1.0 / np.where(np.abs(z) > 1e-9, z, np.nan)
    zero = np.zeros_like(x)
    d_cam = f * np.stack(
        [np.stack([inv, zero, -x * inv * inv], -1), np.stack([zero, inv, -y * inv * inv], -1)], -2
    )
    return d_cam @ R


class CameraModel:
    """The camera's unknowns (:func:`~gyrofit.camera.moved_camera`'s) as a vector, about a fixed
    rotation ``R0``.

    Free: ``(log f, t_x, t_y, t_z[, k1][, a, b])``: ``a``, ``b`` tilt the world about its x0 and
    y0 axes (``R = R0 Rx(a) Ry(b)``; the turn about z0 only offsets alpha and is not a
    parameter). In the bundle adjustment there is no tilt: the attitudes absorb any rotation. A
    given pivot pixel puts O on its ray (``t`` its depth along it); a given scale ties the focal
    length to O's depth (``f = scale t_z``). The focal length and ``t`` are the zoom and shift of
    the camera with focal length 1 px at O (:attr:`origin`). A camera that moved while it filmed
    (``table_height``: the start of the table's height below O, m) has that height as a last
    unknown: it scales the camera path's translations (:meth:`Tracks.seen_through`).
    """

    def __init__(
        self,
        camera: Camera,
        with_k1: bool,
        pivot_px=None,
        scale_px_per_m=None,
        with_tilt=False,
        table_height=None,
    ):
        self.R0, self.width, self.height = np.asarray(camera.R, float), camera.width, camera.height
        self.origin = camera.replace(
            K=intrinsics(1.0, self.width, self.height),
            R=self.R0,
            t=np.zeros(3),
            dist=np.zeros(5),
            view="custom",
        )
        self.with_k1, self.with_tilt, self.scale = with_k1, with_tilt, scale_px_per_m
        self.table_height = table_height
        self.ray = None
        if pivot_px is not None:
            K = np.asarray(camera.K, float)
            ray = np.linalg.solve(K, np.array([pivot_px[0], pivot_px[1], 1.0]))
            self.ray = ray / ray[2]  # t = t_z * ray puts O on the pivot's pixel

    def vector(self, camera: Camera) -> np.ndarray:
        t = np.asarray(camera.t, float)
        v = [] if self.scale is not None else [math.log(camera.focal_px)]
        v += [math.log(t[2])] if self.ray is not None else [t[0], t[1], t[2]]
        v += [float(camera.dist[0])] if self.with_k1 else []
        v += [0.0, 0.0] if self.with_tilt else []
        v += [] if self.table_height is None else [float(self.table_height)]
        return np.array(v)

    @property
    def size(self) -> int:
        """The number of unknowns."""
        free_f = 1 if self.scale is None else 0
        table = 0 if self.table_height is None else 1
        return (
            free_f + (1 if self.ray is not None else 3) + self.with_k1 + 2 * self.with_tilt + table
        )

    def steps(self, c) -> np.ndarray:
        """A cap on each unknown's change per step."""
        caps = [0.2] if self.scale is None else []
        if self.ray is not None:
            caps += [0.2]
        else:
            caps += list(0.2 * np.abs(c[len(caps) : len(caps) + 3]) + 0.01)
        caps += [0.05] if self.with_k1 else []
        caps += [0.1, 0.1] if self.with_tilt else []
        caps += [] if self.table_height is None else [TABLE_STEP_M]
        return np.array(caps)

    def camera(self, c) -> Camera:
        """The camera of the vector ``c``; of a matrix ``(k, size)``, the cameras of its rows,
        stacked (:func:`~gyrofit.camera.stack_cameras`)."""
        columns = list(np.asarray(c, float).T)  # each unknown: a value, or one for each row
        log_f = None if self.scale is not None else columns.pop(0)
        if self.ray is not None:
            t = _exp(columns.pop(0))[..., None] * self.ray
        else:
            t = np.stack(columns[:3], axis=-1)
            del columns[:3]
        f = _exp(log_f) if log_f is not None else self.scale * t[..., 2]
        k1 = columns.pop(0) if self.with_k1 else None
        tilt = (columns.pop(0), columns.pop(0)) if self.with_tilt else None
        return moved_camera(self.origin, zoom=f[..., None, None], tilt=tilt, shift=t, k1=k1)

    def table(self, c):
        """The table's height below O of the vector ``c`` (of a matrix's rows, one each), or None
        for a camera that stood still."""
        if self.table_height is None:
            return None
        return np.asarray(c, float)[..., -1]


def _exp(values) -> np.ndarray:
    """``math.exp`` of each value: the same numbers for a camera alone as in a stack (NumPy's
    exponential of an array can differ from it in the last bit)."""
    return np.array([math.exp(v) for v in np.ravel(values)]).reshape(np.shape(values))


class Tracks:
    """The marker pixels a calibration works on, their times and body positions: steadied to one
    camera, or, with a camera ``path`` (:class:`~._camera_path.CameraPath`), as each frame saw
    them, projected through each frame's camera."""

    def __init__(
        self, times, tip_uv, ring_uv, markers: dict[str, Marker], width, height, path=None
    ):
        self.t = np.asarray(times, float) - float(times[0])
        self.tip = np.asarray(tip_uv, float)
        n = len(self.tip)
        self.ring = np.full((n, 2), np.nan) if ring_uv is None else np.asarray(ring_uv, float)
        self.path = path
        if path is not None:  # a frame without a pose has no camera to see it through
            self.tip = np.where(path.posed[:, None], self.tip, np.nan)
            self.ring = np.where(path.posed[:, None], self.ring, np.nan)
        self.ell = tip_length(markers)
        self.p_tip = np.array([0.0, 0.0, self.ell])
        self.p_ring = None if "ring" not in markers else np.asarray(markers["ring"].position_m)
        # the pixels where seen, zeros elsewhere (each residual's weight is zero there)
        self.tip_seen, self.ring_seen = np.nan_to_num(self.tip), np.nan_to_num(self.ring)
        self.has_tip = np.all(np.isfinite(self.tip), axis=1)
        self.has_ring = np.all(np.isfinite(self.ring), axis=1) & self.has_tip
        if self.p_ring is None:
            self.has_ring[:] = False
        self.width, self.height = int(width), int(height)

    def subset(self, frames) -> Tracks:
        out = object.__new__(Tracks)
        out.__dict__.update(self.__dict__)
        out.t, out.tip, out.ring = self.t[frames], self.tip[frames], self.ring[frames]
        out.tip_seen, out.ring_seen = self.tip_seen[frames], self.ring_seen[frames]
        out.has_tip, out.has_ring = self.has_tip[frames], self.has_ring[frames]
        if self.path is not None:
            out.path = self.path.subset(frames)
        return out

    def seen_through(self, camera: Camera, table=None) -> Camera:
        """The camera of each frame: ``camera`` itself, or, along the path, a camera per frame
        for the table's height ``table`` below O (stacked cameras and heights, one each, give
        ``(cameras, n)``)."""
        if self.path is None:
            return camera
        path = self.path
        distance = np.asarray(camera.t) @ path.normal + np.asarray(table, float)
        translations = path.directions * np.asarray(distance)[..., None, None]
        return along_path(camera, path.rotations, translations)

    def residuals(self, camera: Camera, attitudes, used, table=None):
        """``(..., n, 4)``: tip and ring reprojection errors, px (zero where not used or not
        seen), for attitudes ``(..., n, 3, 3)``; stacked cameras (:meth:`CameraModel.camera`) give
        them for each camera, ``(cameras, ..., n, 4)``. Along a path, ``table`` is the table's
        height below O (one per stacked camera) and each frame is seen by its own camera."""
        if self.path is None:
            tip = project_points(camera, attitudes @ self.p_tip) - self.tip_seen
            ring = project_points(camera, attitudes @ self.p_ring) - self.ring_seen
        else:
            frames = self.seen_through(camera, table)
            if np.ndim(attitudes) == 4 and np.ndim(frames.R) == 4:  # (cameras, n) and (b, n)
                raise ValueError("stacked cameras and stacked attitudes do not broadcast")
            tip = project_points(frames, attitudes @ self.p_tip, broadcast=True) - self.tip_seen
            ring = project_points(frames, attitudes @ self.p_ring, broadcast=True)
            ring = ring - self.ring_seen
        weights = np.stack([used, used, used & self.has_ring, used & self.has_ring], 1)
        r = np.concatenate([tip, ring], axis=-1) * weights
        return np.where(np.isfinite(r), r, 1e3)

    def camera_differences(self, model: CameraModel, c, attitudes, used, step, r):
        """``(n, 4, k)``: forward differences of :meth:`residuals` in each of the camera vector
        ``c``'s ``k`` unknowns (by ``step``), the attitudes held; ``r``: the residuals at ``c``.
        The ``k`` moved cameras are projected together, stacked."""
        shifted = np.asarray(c, float) + np.diag(step)  # row j: the unknown j moved
        moved = self.residuals(model.camera(shifted), attitudes, used, model.table(shifted))
        return np.moveaxis((moved - r) / np.reshape(step, (-1, 1, 1)), 0, -1)


def _tip_ellipse(tracks: Tracks):
    pts = tracks.tip[tracks.has_tip].astype(np.float32)
    (cx, cy), (w, h), angle = cv2.fitEllipseDirect(pts)
    if not (np.isfinite(w) and np.isfinite(h)) or max(w, h) <= 0:
        raise InputError("the tip's track does not trace an ellipse")
    theta = math.radians(angle)
    axis_w = np.array([math.cos(theta), math.sin(theta)])  # the direction of the axis of size w
    axis_h = np.array([-math.sin(theta), math.cos(theta)])
    if w >= h:
        return np.array([cx, cy]), 0.5 * w, 0.5 * h, axis_w, axis_h
    return np.array([cx, cy]), 0.5 * h, 0.5 * w, axis_h, axis_w


def initial_cameras(tracks: Tracks, focal_px=None, pivot_px=None, scale_px_per_m=None):
    """First cameras and motions from the tracks' shapes (see the module docstring): one per
    focal length and, from the side, for a camera above and one below the tip's circle.

    The motion comes from the pictures too: world x0 is the horizontal of image right, the
    ellipse's major axis, so the tip's offset along it from the ellipse's centre is
    ``a sin(alpha)`` and along the vertical's image ``-+ b cos(alpha)`` (far is up in the picture
    for a camera looking down, down for one looking up); the ring marker circles the axis at the
    angle ``alpha + gamma + phi_ring`` the same way.

    Returns:
        ``(starts, details)``: ``(camera, precession parameters)`` pairs, cameras in the world of
        the estimated vertical; and what the shapes gave (for the record).
    """
    centre, a, b, major, minor = _tip_ellipse(tracks)
    ell, p_ring = tracks.ell, tracks.p_ring
    ratio = min(1.0, b / a)
    psi = math.acos(ratio)  # angle between the line of sight and the vertical
    ring_mean = np.nanmean(tracks.ring[tracks.has_ring], axis=0)
    z_ring = float(p_ring[2])
    # World x0 is image right's horizontal: its image is the major axis, turned to the right.
    # For an upright camera the vertical's image is the major axis turned a quarter turn
    # towards image up; from the side, the ring's mean (nearer O than the tip circle's centre)
    # says whether the camera is held upside down instead.
    major = major if major[0] >= 0 else -major
    quarter = np.array([major[1], -major[0]])
    up = quarter
    if psi > math.radians(45.0) and (centre - ring_mean) @ quarter < 0:
        up = -quarter
    # Scale: the tip-to-ring segment has a known length and turns on a cone about the axis; its
    # longest image is that length times sin(min(90 deg, psi + its cone angle)).
    segment = p_ring - tracks.p_tip
    d_rt = float(np.linalg.norm(segment))
    cone = math.atan2(math.hypot(segment[0], segment[1]), abs(segment[2]))
    lengths = np.linalg.norm(tracks.ring - tracks.tip, axis=1)[tracks.has_ring]
    if scale_px_per_m is None:
        longest = d_rt * math.sin(min(math.pi / 2, psi + cone))
        scale_px_per_m = float(np.percentile(lengths, 98)) / longest
    beta = math.asin(min(1.0, a / (scale_px_per_m * ell)))
    if pivot_px is None:
        # The ring's mean lies on the pivot-to-centre line at z_ring / (ell cos beta) of the way.
        along = z_ring / (ell * math.cos(beta))
        from_ring = (ring_mean - along * centre) / (1.0 - along)
        from_shape = centre - up * scale_px_per_m * ell * math.cos(beta) * math.sin(psi)
        # O lies on the image of the vertical through the tip circle's centre; where along it
        # the ring's mean says (its sideways offset is the ring's visibility, not the pivot's).
        if np.all(np.isfinite(from_ring)):
            pivot_px = centre + ((from_ring - centre) @ up) * up
        else:
            pivot_px = from_shape
    pivot_px = np.asarray(pivot_px, float)
    details = {
        "tip_ellipse_px": [*centre.tolist(), a, b],
        "sight_to_vertical_deg": math.degrees(psi),
        "initial_scale_px_per_mm": scale_px_per_m / 1000.0,
        "initial_beta_deg": math.degrees(beta),
        "initial_pivot_px": pivot_px.tolist(),
    }
    focals = [focal_px] if focal_px is not None else [k * tracks.width for k in FOCAL_CANDIDATES]
    starts = []
    for f in focals:
        K = intrinsics(f, tracks.width, tracks.height)
        to_centre = np.linalg.solve(K, np.array([*centre, 1.0]))
        to_centre /= np.linalg.norm(to_centre)
        lifted = np.array([up[0], up[1], 0.0])
        lifted -= (lifted @ to_centre) * to_centre
        lifted /= max(np.linalg.norm(lifted), 1e-12)
        # The ellipse does not say whether the camera looks down on the tip's circle or up at
        # it (from beside the toy, below the knob): from the side, both are tried.
        for angle in (psi, math.pi - psi) if psi > math.radians(45.0) else (psi,):
            vertical = math.cos(angle) * (-to_centre) + math.sin(angle) * lifted
            depth = f / scale_px_per_m
            pivot_ray = np.linalg.solve(K, np.array([*pivot_px, 1.0]))
            # O sits below the tip circle's centre by ell cos(beta) along the vertical.
            o_cam = depth * to_centre - ell * math.cos(beta) * vertical
            o_cam = pivot_ray * (o_cam[2] / pivot_ray[2])  # on the pivot's ray
            camera = leveled_camera(K, vertical, o_cam, tracks.width, tracks.height)
            # The image of y0 (away from the camera, horizontal): the quarter turn for a camera
            # looking down on the circle, the other way for one looking up at it.
            towards_y0 = quarter if angle < math.pi / 2 else -quarter
            motions = image_motion(
                tracks, centre, a, b, major, towards_y0, pivot_px, scale_px_per_m, beta
            )
            starts.append((camera, best_motion(camera, motions, tracks)))
    return starts, details


def sinusoid(t, values, rates):
    """The best ``cos(phase + rate t)`` through ``values`` over a grid of ``rates`` (a
    least-squares periodogram, gaps allowed): ``(rate, phase)`` for each sign of the rate."""
    ok = np.isfinite(values)
    t, v = t[ok], values[ok]
    c, s = np.cos(np.outer(rates, t)), np.sin(np.outer(rates, t))
    cc, ss, cs = np.sum(c * c, 1), np.sum(s * s, 1), np.sum(c * s, 1)
    cv, sv = c @ v, s @ v
    det = np.maximum(cc * ss - cs * cs, 1e-300)
    A, B = (ss * cv - cs * sv) / det, (cc * sv - cs * cv) / det
    explained = A * cv + B * sv
    i = int(np.argmax(explained))
    # cos(p + w t) = cos p cos wt - sin p sin wt; cos(p - w t) = cos p cos wt + sin p sin wt.
    return (rates[i], math.atan2(-B[i], A[i])), (-rates[i], math.atan2(B[i], A[i]))


SPIN_RATES = np.linspace(0.3, 40.0, 800)  # rad/s searched for the frame's spin


def image_motion(tracks: Tracks, centre, a, b, major, towards_y0, pivot_px, scale, beta):
    """Smooth motions read off the pictures (see :func:`initial_cameras`): ``major`` and
    ``towards_y0`` are the images of x0 and y0, ``a``, ``b`` the tip ellipse's half axes.

    Returns:
        Two motions, for either sense of the frame's spin (the ring's sideways motion, which is
        what a view from the side sees well, has the spin's rate but not its sense).
    """
    offset = tracks.tip - centre
    # The tip at (l sin(b) sin(a), -l sin(b) cos(a)) from its circle's centre, x0 and y0.
    alpha = np.arctan2(offset @ major / a, -(offset @ towards_y0) / max(b, 1e-9))
    ok = tracks.has_tip
    alpha = unwrap_valid(alpha, ok)
    a0, rate = _line(tracks.t, alpha)
    ell, p_ring = tracks.ell, tracks.p_ring
    fraction = float(p_ring[2]) / ell
    on_axis = pivot_px + fraction * (tracks.tip - pivot_px)  # the axis's point at the ring's height
    # The ring marker circles it at (cos, sin)(alpha + gamma + its phase) in x0, y0: sideways in
    # the picture, cos(alpha + gamma + phase) at the rate of the frame's axial spin.
    rho = math.hypot(p_ring[0], p_ring[1]) * scale
    sideways = np.where(tracks.has_ring, (tracks.ring - on_axis) @ major / max(rho, 1e-9), np.nan)
    phase = math.atan2(p_ring[1], p_ring[0])
    motions = []
    for axial_rate, turn0 in sinusoid(tracks.t, sideways, SPIN_RATES):
        gamma0 = turn0 - a0 - phase
        motions.append(np.array([a0, rate, 0.0, beta, 0.0, gamma0, axial_rate - rate, 0.0]))
    return motions


def best_motion(camera: Camera, motions, tracks: Tracks, table=None):
    """Of several smooth motions, the one whose pixels fit best as they are."""

    def cost(p):
        attitudes = frame_matrix(*precession_angles(p, tracks.t))
        r = tracks.residuals(camera, attitudes, tracks.has_ring, table)
        return float(np.sum(r**2))

    return min(motions, key=cost)


def leveled_camera(K, vertical_cam, origin_cam, width: int, height: int, dist=None) -> Camera:
    """The camera whose world has z0 along ``vertical_cam`` (camera coordinates), x0 the horizontal
    direction of image right, and O at ``origin_cam``."""
    z0 = np.asarray(vertical_cam, float) / np.linalg.norm(vertical_cam)
    right = np.array([1.0, 0.0, 0.0])
    x0 = right - (right @ z0) * z0
    if np.linalg.norm(x0) < 1e-6:  # image right vertical (a camera on its side): use image down
        down = np.array([0.0, 1.0, 0.0])
        x0 = down - (down @ z0) * z0
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z0, x0)
    R = np.stack([x0, y0, z0], axis=1)  # columns: the world's axes in camera coordinates
    return Camera(
        K=np.asarray(K, float),
        R=R,
        t=np.asarray(origin_cam, float),
        dist=np.zeros(5) if dist is None else np.asarray(dist, float),
        width=int(width),
        height=int(height),
        view="custom",
    )


def precession_angles(p, t):
    """Smooth motion: alpha, beta, gamma at times ``t`` from the parameters ``p`` = (alpha0,
    Omega, Omega_dot, beta0, beta_dot, gamma0, omega, omega_dot): alpha and gamma turning at
    steadily changing rates, beta drifting steadily."""
    alpha = p[0] + p[1] * t + 0.5 * p[2] * t * t
    beta = p[3] + p[4] * t
    gamma = p[5] + p[6] * t + 0.5 * p[7] * t * t
    return alpha, beta, gamma


def _line(t, values):
    ok = np.isfinite(values)
    if ok.sum() < 2:
        return 0.0, 0.0
    slope, intercept = np.polyfit(t[ok], values[ok], 1)
    return float(intercept), float(slope)


def fit_precession(camera: Camera, motion, tracks: Tracks, model: CameraModel, iterations=40):
    """The camera and a smooth motion fitted together to the pixels (see the module docstring).

    Arguments:
        camera: the start.
        motion: the start of the motion's parameters (see :func:`precession_angles`).
        tracks: the pixels.
        model: the camera's unknowns (with tilt).
        iterations: the least squares' budget.

    Returns:
        ``(camera, precession parameters, rms px, the table's height below O)`` (the height
        None for a camera that stood still).
    """
    used = tracks.has_ring
    m = model.size

    def residuals(x):
        attitudes = frame_matrix(*precession_angles(x[m:], tracks.t))
        r = tracks.residuals(model.camera(x[:m]), attitudes, used, model.table(x[:m]))
        return r.ravel()

    def jacobian(x):
        # Forward differences, as least_squares takes them, in fewer calls: a camera unknown
        # moves no attitude, and the motion's unknowns move no camera (all of them in one batch).
        attitudes = frame_matrix(*precession_angles(x[m:], tracks.t))
        camera, table = model.camera(x[:m]), model.table(x[:m])
        r = tracks.residuals(camera, attitudes, used, table)
        step = PRECESSION_STEP * np.maximum(np.abs(x), 1.0)
        held = tracks.camera_differences(model, x[:m], attitudes, used, step[:m], r)
        motions = x[m:] + np.diag(step[m:])  # row i: the motion with its unknown i moved
        angles = precession_angles(motions.T[:, :, None], tracks.t)  # each (motions, frames)
        moved = tracks.residuals(camera, frame_matrix(*angles), used, table)  # (motions, n, 4)
        in_motion = (moved - r) / step[m:, None, None]
        return np.concatenate([held.reshape(-1, m), in_motion.reshape(len(motions), -1).T], 1)

    x0 = np.concatenate([model.vector(camera), motion])
    caps = np.concatenate([model.steps(x0[:m]), [0.5, 0.5, 0.2, 0.05, 0.02, 1.0, 1.0, 0.5]])
    fitted = least_squares(
        residuals, x0, jacobian_fn=jacobian, max_iterations=iterations, max_step=caps, xtol=1e-8
    )
    rms = float(np.sqrt(np.sum(fitted.residuals**2) / max(1, 4 * used.sum())))
    return leveled(model.camera(fitted.x[:m])), fitted.x[m:], rms, model.table(fitted.x[:m])


def leveled(camera: Camera) -> Camera:
    """The same camera with its world turned about z0 so that x0 is image right's horizontal."""
    return leveled_camera(
        camera.K, camera.R[:, 2], camera.t, camera.width, camera.height, camera.dist
    )


class Adjustment:
    """Variable projection: for a camera vector, every frame's attitude by batched least squares
    (the Jacobian of each frame's pixels in its attitude analytic, on small rotations).

    The outer least squares moves the camera alone; its Jacobian is Kaufman's: the pixels'
    derivatives in the camera with the attitudes held, less their part that the attitudes'
    own re-solution would take up (projected out frame by frame). That is the derivative of the
    re-solved residuals to first order, at the cost of one projection per camera unknown,
    instead of one whole re-solution of every attitude per unknown that forward differences of
    the re-solved residuals would take.
    """

    def __init__(self, model: CameraModel, tracks: Tracks, attitudes, used):
        self.model, self.tracks = model, tracks
        self.base = np.asarray(attitudes, float)  # the best attitudes found so far
        self.best_cost = np.inf
        self.used = np.asarray(used, bool)
        self.weights = np.stack(
            [self.used, self.used, self.used & tracks.has_ring, self.used & tracks.has_ring], 1
        ).astype(float)
        self._last = None  # (camera vector, attitudes solved for it, their pixels' residuals)

    def attitude_jacobian(self, camera: Camera, attitudes, table=None):
        """``(n, 7, 3)``: each frame's residuals (4 pixels, 3 prior) in a small rotation of its
        attitude, ``exp([dv]x) attitudes``, at ``dv = 0`` (``table``: the table's height below O,
        along a camera path)."""
        tr = self.tracks
        frames = tr.seen_through(camera, table)
        blocks = []
        for p, w in ((tr.p_tip, self.weights[:, 0]), (tr.p_ring, self.weights[:, 2])):
            X = attitudes @ p  # d(exp([dv]x) X)/d dv = -[X]x
            cross = -skew(X)
            d_pixel = project_jacobian(frames, X, broadcast=tr.path is not None)
            blocks.append(np.nan_to_num(d_pixel @ cross) * w[:, None, None])
        prior = ATTITUDE_PRIOR * np.broadcast_to(np.eye(3), (len(attitudes), 3, 3))
        return np.concatenate(blocks + [prior], axis=1)

    def solve_attitudes(self, camera: Camera, table=None):
        base, tr = self.base, self.tracks

        def residuals(v):
            r = tr.residuals(camera, rotation_vector_matrix(v) @ base, self.used, table)
            return np.concatenate([r, ATTITUDE_PRIOR * v], axis=1)

        def jacobian(v):
            return self.attitude_jacobian(camera, rotation_vector_matrix(v) @ base, table)

        fitted = least_squares(
            residuals, np.zeros((len(base), 3)), jacobian_fn=jacobian, max_iterations=10, xtol=1e-12
        )
        return rotation_vector_matrix(fitted.x) @ base, fitted.residuals

    def __call__(self, c):
        camera = self.model.camera(c)
        attitudes, r = self.solve_attitudes(camera, self.model.table(c))
        self._last = (np.array(c, float), attitudes, r[:, :4])
        cost = float(np.sum(r * r))
        if cost < self.best_cost:
            self.best_cost, self.base = cost, attitudes
        return r.ravel()

    def jacobian(self, c):
        """Kaufman's Jacobian of :meth:`__call__` at ``c`` (see the class docstring)."""
        c = np.array(c, float)
        if self._last is None or not np.array_equal(self._last[0], c):
            self(c)
        _, attitudes, r = self._last
        step = CAMERA_STEP * np.maximum(np.abs(c), 1.0)
        held = self.tracks.camera_differences(self.model, c, attitudes, self.used, step, r)
        held = np.concatenate([held, np.zeros((len(held), 3, len(c)))], axis=1)  # the prior's
        blocks = self.attitude_jacobian(self.model.camera(c), attitudes, self.model.table(c))
        normal = np.einsum("nri,nrj->nij", blocks, blocks)
        coupling = np.einsum("nri,nrk->nik", blocks, held)
        projected = held - blocks @ np.linalg.solve(normal, coupling)
        return projected.reshape(-1, len(c))


def bundle_adjust(
    camera: Camera,
    attitudes,
    tracks: Tracks,
    used,
    model: CameraModel,
    max_iterations: int = 25,
):
    """Refine the camera's unknowns (``model``, no tilt) and every frame's attitude together.

    Returns:
        ``(camera, attitudes, per_frame_rms_px, covariance, table, converged)``: ``covariance``
        of the camera vector from the Gauss-Newton approximation; ``table`` the table's height
        below O along a camera path (None for a camera that stood still).
    """
    adjustment = Adjustment(model, tracks, attitudes, used)
    c0 = model.vector(camera)
    fitted = least_squares(
        adjustment,
        c0,
        jacobian_fn=adjustment.jacobian,
        max_iterations=max_iterations,
        max_step=model.steps(c0),
        xtol=1e-9,
        ftol=1e-12,
    )
    final = model.camera(fitted.x)
    attitudes, r = adjustment.solve_attitudes(final, model.table(fitted.x))
    per_frame = np.sqrt(np.sum(r[:, :4] ** 2, axis=1) / np.maximum(adjustment.weights.sum(1), 1))
    J = fitted.jacobian
    dof = max(int(adjustment.weights.sum()) - J.shape[1] - 3 * int(used.sum()), 1)
    s2 = float(np.sum(r[:, :4] ** 2)) / dof
    try:
        covariance = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        covariance = np.full((J.shape[1], J.shape[1]), np.inf)
    table = model.table(fitted.x)
    table = None if table is None else float(table)
    return final, attitudes, per_frame, covariance, table, bool(fitted.converged)


def level(camera: Camera, attitudes, used):
    """Turn the world so that the axis's cone is about z0 (see the module docstring).

    Returns:
        ``(camera, attitudes, tilt_stderr_deg, arc_deg)``.
    """
    axes = attitudes[used][:, :, 2]  # the axis of each used frame, world
    mean = axes.mean(axis=0)
    spread = (axes - mean).T @ (axes - mean) / len(axes)
    values, vectors = np.linalg.eigh(spread)
    vertical = vectors[:, 0] * (1.0 if vectors[2, 0] >= 0 else -1.0)
    # The vertical in camera coordinates, and the world rebuilt around it.
    leveled = leveled_camera(
        camera.K, camera.R @ vertical, camera.t, camera.width, camera.height, camera.dist
    )
    attitudes = (leveled.R.T @ camera.R) @ attitudes  # old world -> new world
    # The normal's uncertainty: the cone's thickness against its width, over the frames that are
    # independent (nutation and noise decorrelate within a few frames; count every fourth).
    n_eff = max(len(axes) / 4.0, 1.0)
    tilt_stderr = math.degrees(math.sqrt(values[0] / max(values[1], 1e-300) / n_eff))
    alpha, _ = axis_angles(attitudes[used][:, :, 2])
    unwrapped = unwrap_valid(alpha, np.ones(len(alpha), bool))
    arc = math.degrees(min(2 * math.pi, float(np.ptp(unwrapped))))
    return leveled, attitudes, tilt_stderr, arc


def self_calibrate(
    times,
    tip_uv,
    ring_uv,
    markers: dict[str, Marker],
    width: int,
    height: int,
    *,
    pivot_px=None,
    scale_px_per_mm: float | None = None,
    focal_px: float | None = None,
    with_k1: bool = False,
    spin=None,
    path=None,
    table_height: float | None = None,
    start=None,
):
    """Estimate the camera from the marker tracks (see the module docstring).

    A camera that moved while it filmed is a reference camera moved along ``path``: each frame's
    pixels are projected through that frame's camera, and the table's height below O, which
    scales the path's translations, is estimated with the camera.

    Arguments:
        times: the frame times, s.
        tip_uv, ring_uv: the tip's and the ring marker's pixels per frame (NaN where not found):
            steadied to one camera, or, with a ``path``, as each frame saw them.
        markers: the toy's markers (tip and ring needed).
        width, height: the image size.
        pivot_px: the pivot's pixel, if known: held fixed.
        scale_px_per_mm: the image scale at the pivot's distance (focal length over the pivot's
            depth), if known: held fixed.
        focal_px: the focal length, if known: a start (instead of trying several).
        with_k1: also estimate the radial distortion k1.
        spin: +1 (alpha increasing) / -1 when known (it decides between a camera above and one
            below the tip's circle, whose precessions turn opposite ways), or None.
        path: the camera's path (:class:`~._camera_path.CameraPath`), for a camera that moved.
        table_height: the start of the table's height below O, m (with ``path``).
        start: ``(camera, precession parameters)`` to start from (an earlier calibration's camera
            and its ``details["smooth_motion"]``) instead of the tracks' shapes.

    Returns:
        ``(camera, details)``: the camera (world z0 up, x0 the horizontal of image right; along
        a path, the reference frame's) and the record: residuals, uncertainties, the arc, the
        spin, the first guesses, the table's height (``table_height_m``) along a path.

    Raises:
        InputError: too few frames with both markers, an arc too short to find the vertical
            (each naming the override to give).
    """
    tracks = Tracks(times, tip_uv, ring_uv, markers, width, height, path=path)
    if path is not None and table_height is None:
        table_height = DEFAULT_TABLE_HEIGHT_M
    if tracks.p_ring is None or tracks.has_ring.sum() < MIN_FRAMES:
        raise InputError(
            f"the ring marker was found in {int(tracks.has_ring.sum())} frames with the tip, too "
            f"few (need {MIN_FRAMES}) to calibrate the camera from the video; give the camera "
            "(--camera FILE)"
        )
    scale = None if scale_px_per_mm is None else 1000.0 * float(scale_px_per_mm)

    table = table_height

    def model_of(camera, tilt):
        return CameraModel(camera, with_k1, pivot_px, scale, with_tilt=tilt, table_height=table)

    if start is None:
        starts, details = initial_cameras(tracks, focal_px, pivot_px, scale)
        # The start: each focal length (and, from the side, above and below), on a subsample.
        both = np.flatnonzero(tracks.has_ring)
        pick = np.unique(
            np.linspace(0, len(both) - 1, min(SUBSAMPLE_FRAMES, len(both))).astype(int)
        )
        sub = tracks.subset(both[pick])
        if spin in (1, -1):  # the sense of precession is known: only starts that agree
            starts = [st for st in starts if np.sign(st[1][1]) == spin] or starts
        trials = []
        for camera, motion in starts:
            cam, p, rms, h = fit_precession(camera, motion, sub, model_of(camera, True), 25)
            trials.append((rms if np.isfinite(rms) else np.inf, cam, p, h))
        _, camera, p, table = min(trials, key=lambda trial: trial[0])
    else:
        (camera, p), details = start, {}
    camera, p, smooth_rms, table = fit_precession(camera, p, tracks, model_of(camera, True))
    sense = 1 if p[1] >= 0 else -1
    used = tracks.has_ring.copy()
    attitudes = frame_matrix(*precession_angles(p, tracks.t))
    camera, attitudes, per_frame, covariance, table, converged = bundle_adjust(
        camera, attitudes, tracks, used, model_of(camera, False)
    )
    # Frames far worse than the typical one (a wrong blob, a merged marker) are left out.
    typical = float(np.median(per_frame[used]))
    outliers = used & (per_frame > typical + OUTLIER_PX)
    if outliers.any():
        used &= ~outliers
        camera, attitudes, per_frame, covariance, table, converged = bundle_adjust(
            camera, attitudes, tracks, used, model_of(camera, False)
        )
    camera, attitudes, tilt_stderr, arc = level(camera, attitudes, used)
    if arc < MIN_ARC_DEG:
        raise InputError(
            f"the tip traced {arc:.0f} degrees of precession, too little to find the vertical "
            f"from the video (film at least {MIN_ARC_DEG:.0f} degrees); give the camera "
            "(--camera FILE)"
        )
    if tilt_stderr > MAX_TILT_STDERR_DEG:
        raise InputError(
            f"the vertical is uncertain by {tilt_stderr:.1f} deg (at most "
            f"{MAX_TILT_STDERR_DEG:.1f} deg is used) although the tip traced {arc:.0f} degrees "
            "of precession: its track does not fix the camera's tilt; give the camera "
            "(--camera FILE)"
        )
    stderr = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    f = camera.focal_px
    details.update(
        {
            "frames_used": int(used.sum()),
            "frames_left_out": int(outliers.sum()),
            "smooth_motion_rms_px": smooth_rms,
            "reprojection_rms_px": float(np.sqrt(np.mean(per_frame[used] ** 2))),
            "focal_px": f,
            "focal_px_stderr": None if scale is not None else f * float(stderr[0]),
            "pivot_px": camera.pivot_px.tolist(),
            "camera_distance_m": float(np.linalg.norm(camera.t)),
            "camera_vector_stderr": stderr.tolist(),
            "k1": float(camera.dist[0]),
            "tilt_from_vertical_deg": camera.tilt_from_vertical_deg,
            "tilt_stderr_deg": tilt_stderr,
            "precession_arc_deg": arc,
            "converged": converged,
            "spin": "ccw" if sense > 0 else "cw",
            "pivot_given": pivot_px is not None,
            "scale_given": scale_px_per_mm is not None,
            "smooth_motion": np.asarray(p).tolist(),
        }
    )
    if path is not None:
        details.update(
            {
                "table_height_m": table,
                "table_height_stderr_m": float(stderr[-1]),
                "table_normal_off_vertical_deg": math.degrees(
                    math.acos(float(np.clip(path.normal @ -camera.R[:, 2], -1.0, 1.0)))
                ),
            }
        )
    if not converged:
        details["warning"] = (
            f"the camera's self-calibration did not converge (its focal length, {f:.0f} px, may "
            "be far off: seen from the side, focal length and distance trade off along a nearly "
            "flat valley); give the camera (--camera FILE), or fit in pixels (gyrofit fit's "
            "default for a self-calibrated video), which refines it with the motion"
        )
    return camera, details
