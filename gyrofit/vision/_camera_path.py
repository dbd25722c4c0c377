"""The camera's path while it films: a pose for every frame, from the static scene.

A phone held in the hand turns by a fraction of a degree to a degree or two and moves by
millimetres while it films; at 25 cm a degree moves the picture by about 13 px, against a tip
circle of about 30 px. The toy's angles then need each frame's own camera.

1. **The static scene's features** (:class:`SceneTracker`): Shi-Tomasi corners
   (``cv2.goodFeaturesToTrack``) of a keyframe, outside the toy's region (:func:`toy_region`, a
   disc about the markers' tracks that holds the tip's circle and the frame), followed into
   every later frame by pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``) from the keyframe
   itself, so that nothing drifts, started where the previous frame's homography puts them.
   ``cv2.findHomography`` by RANSAC keeps the points that move as one plane, the table: the
   toy's shadow and whatever else moves fall out. A new keyframe is taken where the picture has
   turned or scaled beyond what Lucas-Kanade's window follows, or too few points remain.
2. **Whether the camera moved** (:func:`scene_motion`): how far the static scene's points
   moved, against their own noise. A camera that stood still (or shook by a pixel or two, which
   the 2-D registration of ``_stabilize`` removes) has no path.
3. **A pose per frame** (:func:`solve_path`): with the intrinsics K and the table's normal
   ``n`` (the vertical, in the reference camera's coordinates), frame k sees the table through
   the plane-induced homography ``K (R_k + tau_k n^T) K^-1``: ``R_k`` the frame's rotation from
   the reference camera, ``tau_k`` its translation over the table's distance. Both are fitted to
   the points by Gauss-Newton (6 unknowns a frame, from the homography's algebraic
   decomposition), in normalised coordinates with the lens undone. Frames tracked from a later
   keyframe are posed through that keyframe's pose. Nothing is smoothed: a hand's tremor
   (8-12 Hz) lies near a 30 fps recording's Nyquist frequency, and each pose rests on hundreds of
   points.
4. **Parallax**: the toy stands above the table, so a translation moves it against the table.
   The translation in metres is ``tau_k`` times the table's distance from the reference camera,
   ``d = n . t + h`` (``t``: the pivot O in camera coordinates, ``h``: the table's height below
   O), and ``h`` is what the table cannot tell: the self-calibration and the fit find it from
   the toy, whose size they know (:meth:`CameraPath.translations`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np
from equinox import Module, field

from ..camera import Camera, along_path, normalized_coordinates
from ..model._rotation import rotation_vector_matrix, skew
from ._geometry import fit_circle
from ._least_squares import least_squares

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Bool, Float, Int

MAX_FEATURES = 300
FEATURE_QUALITY = 0.001  # of the strongest corner: a table's grain has weak ones
FEATURE_BLOCK = 7
BORDER_PX = 12  # features nearer the picture's edge than this are not taken
LK_WINDOW = 21
LK_LEVELS = 2
LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)
RANSAC_PX = 1.5
MIN_POINTS = 40  # fewer inliers than this: the frame is not posed
# A keyframe is renewed when fewer of its points than this fraction of those its first frame
# matched remain; a frame becomes one only with this fraction of MAX_FEATURES or of the current
# keyframe's features (a blurred frame has few corners: it waits for a sharper one).
KEEP_FRACTION = 0.5
NEW_KEY_FRACTION = 0.6
MAX_DEFORMATION = 0.06  # ... or the picture turned or scaled this much since it (rad, relative)
# The toy's region: its markers' farthest reach from the ring's centre, times this, plus a margin.
TOY_REACH = 1.2
TOY_MARGIN_PX = 16
FULL_ARC = 1.5 * math.pi  # the ring seen over less of a turn: its circle fitted for the centre
# The camera moved when the scene's points moved farther than this (95th percentile over the
# frames), which a 2-D registration of a still camera's shake would not follow, and than
# MOVING_NOISE times the measurement's noise.
MOVING_PX = 3.0
MOVING_NOISE = 8.0
PATH_ITERATIONS = 8


def toy_region(tracks, width: int, height: int) -> Bool[np.ndarray, "h w"]:
    """Where the toy may be in any frame: a disc about the ring marker's mean position (near the
    pivot's image) that holds every tip and ring position, widened by ``TOY_REACH`` for the
    frame and the rotor round them and below the pivot.

    Arguments:
        tracks: marker name -> :class:`~gyrofit.vision.MarkerTrack`.
        width, height: the picture's size.
    """
    seen = [tr.xy[tr.valid] for tr in tracks.values() if tr.valid.any()]
    region = np.zeros((height, width), bool)
    if not seen:
        return region
    ring = tracks.get("ring")
    least_reach = 0.0
    if ring is not None and ring.valid.sum() >= 3:
        centre = np.median(ring.xy[ring.valid], axis=0)
        # Seen over part of a turn (a short clip), the ring's positions gather on one side of
        # the pivot: its circle's centre, and the whole circle, are the toy's.
        circle_centre, circle_radius, _, arc = fit_circle(ring.xy[ring.valid])
        if arc < FULL_ARC and np.all(np.isfinite(circle_centre)):
            centre, least_reach = circle_centre, float(circle_radius)
    else:
        centre = np.median(np.concatenate(seen), axis=0)
    points = np.concatenate(seen)
    reach = float(np.percentile(np.linalg.norm(points - centre, axis=1), 99.5))
    reach = max(reach, least_reach)
    areas = np.concatenate([tr.area[tr.valid] for tr in tracks.values() if tr.valid.any()])
    blob = math.sqrt(float(np.nanmax(areas)) / math.pi) if areas.size else 0.0
    radius = TOY_REACH * reach + blob + TOY_MARGIN_PX
    disc = np.zeros((height, width), np.uint8)
    cv2.circle(disc, (int(round(centre[0])), int(round(centre[1]))), int(math.ceil(radius)), 1, -1)
    return disc.astype(bool)


class SceneTracks(Module):
    """The static scene's points, matched between every frame and its keyframe.

    Attributes:
        keyframe: each frame's keyframe (-1: not tracked).
        source: ``(n, m, 2)`` the keyframe's pixels of the points matched in the frame.
        target: ``(n, m, 2)`` the frame's pixels of them.
        matched: ``(n, m)`` which entries are points (RANSAC's inliers).
        homography: ``(n, 3, 3)`` the table's image from the reference frame to each frame
            (NaN where not tracked).
        residual_px: each frame's RMS distance of its points from the homography's.
        reference: the reference frame (the first keyframe).
        width, height: the picture's size.
    """

    keyframe: Int[np.ndarray, " n"]
    source: Float[np.ndarray, "n m 2"]
    target: Float[np.ndarray, "n m 2"]
    matched: Bool[np.ndarray, "n m"]
    homography: Float[np.ndarray, "n 3 3"]
    residual_px: Float[np.ndarray, " n"]
    reference: int = field(static=True)
    width: int = field(static=True)
    height: int = field(static=True)

    @property
    def tracked(self) -> Bool[np.ndarray, " n"]:
        """Frames whose table was followed."""
        return self.keyframe >= 0

    @property
    def points(self) -> Int[np.ndarray, " n"]:
        """Each frame's number of matched points."""
        return self.matched.sum(axis=1)


class SceneTracker:
    """Follows the static scene's features frame by frame (see the module docstring).

    Arguments:
        toy: True where the toy may be (:func:`toy_region`): no features there.
        max_features: features taken in a keyframe.

    Call :meth:`update` with each frame's grey image in order, then :meth:`tracks`.
    """

    def __init__(self, toy: Bool[np.ndarray, "h w"], max_features: int = MAX_FEATURES):
        h, w = toy.shape
        self.width, self.height = w, h
        usable = ~toy
        usable[:BORDER_PX], usable[-BORDER_PX:] = False, False
        usable[:, :BORDER_PX], usable[:, -BORDER_PX:] = False, False
        self.usable = usable.astype(np.uint8) * 255
        self.max_features = max_features
        self.min_distance = max(6.0, 0.5 * math.sqrt(usable.sum() / max(max_features, 1)))
        self.frames: dict[int, tuple] = {}  # k -> (keyframe, source, target, H key->k, rms)
        self.key = None  # (k, grey image, its features, H ref->key)
        self.matched_first = None
        self.last = np.eye(3)  # H key->previous frame: the next frame's start
        self.reference = None

    def _new_keyframe(self, k: int, gray, from_reference, at_least: int = MIN_POINTS) -> bool:
        features = cv2.goodFeaturesToTrack(
            gray,
            self.max_features,
            FEATURE_QUALITY,
            self.min_distance,
            mask=self.usable,
            blockSize=FEATURE_BLOCK,
        )
        if features is None or len(features) < max(at_least, MIN_POINTS):
            return False
        self.key = (k, gray, features.astype(np.float32), from_reference)
        self.last = np.eye(3)
        self.matched_first = None  # how many its first tracked frame matched
        return True

    def update(self, k: int, gray: np.ndarray) -> None:
        """Follow the scene into frame ``k`` (a grey uint8 image)."""
        if self.key is None:
            if self._new_keyframe(k, gray, np.eye(3)):
                self.reference = k
                n = len(self.key[2])
                self.frames[k] = (k, self.key[2][:, 0], self.key[2][:, 0], np.eye(3), 0.0, n)
            return
        key_k, key_gray, features, key_from_ref = self.key
        start = cv2.perspectiveTransform(features, self.last).astype(np.float32)
        moved, status, _ = cv2.calcOpticalFlowPyrLK(
            key_gray,
            gray,
            features,
            start,
            winSize=(LK_WINDOW, LK_WINDOW),
            maxLevel=LK_LEVELS,
            criteria=LK_CRITERIA,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
        ok = status[:, 0] == 1
        ok &= np.all(np.isfinite(moved[:, 0]), axis=1)
        if ok.sum() < MIN_POINTS:
            return
        H, inliers = cv2.findHomography(
            features[ok], moved[ok], cv2.RANSAC, RANSAC_PX, maxIters=500, confidence=0.995
        )
        if H is None or inliers is None or inliers.sum() < MIN_POINTS:
            return
        inliers = inliers[:, 0].astype(bool)
        src, dst = features[ok][inliers, 0], moved[ok][inliers, 0]
        rms = float(
            np.sqrt(
                np.mean(np.sum((cv2.perspectiveTransform(src[:, None], H)[:, 0] - dst) ** 2, 1))
            )
        )
        self.frames[k] = (key_k, src, dst, H, rms, len(features))
        self.last = H
        affine = H[:2, :2] / H[2, 2]
        deformation = float(np.max(np.abs(affine - np.eye(2))))
        if self.matched_first is None:
            self.matched_first = int(inliers.sum())
        if inliers.sum() < KEEP_FRACTION * self.matched_first or deformation > MAX_DEFORMATION:
            enough = NEW_KEY_FRACTION * min(self.max_features, len(features))
            self._new_keyframe(k, gray, H @ key_from_ref, at_least=int(enough))

    def tracks(self, n: int) -> SceneTracks:
        """What was followed in the ``n`` frames."""
        m = max((len(f[1]) for f in self.frames.values()), default=1)
        keyframe = np.full(n, -1)
        source, target = np.zeros((n, m, 2)), np.zeros((n, m, 2))
        matched = np.zeros((n, m), bool)
        homography = np.full((n, 3, 3), np.nan)
        residual = np.full(n, np.nan)
        from_reference = {}
        for k in sorted(self.frames):
            key_k, src, dst, H, rms, _ = self.frames[k]
            chained = H @ from_reference.get(key_k, np.eye(3))
            from_reference[k] = chained
            keyframe[k], residual[k] = key_k, rms
            source[k, : len(src)], target[k, : len(dst)] = src, dst
            matched[k, : len(src)] = True
            homography[k] = chained / chained[2, 2]
        return SceneTracks(
            keyframe=keyframe,
            source=source,
            target=target,
            matched=matched,
            homography=homography,
            residual_px=residual,
            reference=-1 if self.reference is None else int(self.reference),
            width=self.width,
            height=self.height,
        )


def track_scene(frames, toy: Bool[np.ndarray, "h w"], n: int, bar=None) -> SceneTracks:
    """The static scene followed through ``frames`` (``(k, grey)`` pairs, in order)."""
    tracker = SceneTracker(toy)
    for k, gray in frames:
        tracker.update(k, gray)
        if bar is not None:
            bar.update()
    return tracker.tracks(n)


def scene_motion(tracks: SceneTracks) -> dict:
    """How far the static scene moved, and whether that is the camera's motion.

    Each frame's move is the median distance its points moved from their keyframe (measured,
    not a homography's extrapolation: a plain floor's few points, all near one edge, leave the
    homography's perspective far off elsewhere); the noise is Lucas-Kanade's, the points'
    scatter about their homography, per frame over the root of their number.

    Returns:
        ``moving`` (bool), ``peak_px`` (the 95th percentile of the frames' moves),
        ``noise_px``, ``frames_tracked``, ``min_points``, ``median_points``, ``turn_deg`` (the
        picture's largest turn about its centre, from the homographies).
    """
    ok = tracks.tracked
    result = {
        "frames_tracked": int(ok.sum()),
        "min_points": int(tracks.points[ok].min()) if ok.any() else 0,
        "median_points": int(np.median(tracks.points[ok])) if ok.any() else 0,
    }
    if ok.sum() < 2:
        return {**result, "moving": False, "peak_px": 0.0, "noise_px": math.inf, "turn_deg": 0.0}
    step = np.linalg.norm(tracks.target[ok] - tracks.source[ok], axis=2)
    moved = np.array([np.median(d[m]) for d, m in zip(step, tracks.matched[ok])])
    peak = float(np.percentile(moved, 95))
    noise = float(np.median(tracks.residual_px[ok] / np.sqrt(np.maximum(tracks.points[ok], 1))))
    H = tracks.homography[ok]
    turn = np.degrees(np.arctan2(H[:, 1, 0] - H[:, 0, 1], H[:, 0, 0] + H[:, 1, 1]))
    moving = peak > max(MOVING_PX, MOVING_NOISE * noise)
    return {
        **result,
        "moving": bool(moving),
        "peak_px": peak,
        "noise_px": noise,
        "turn_deg": float(np.max(np.abs(turn))),
    }


class CameraPath(Module):
    """Each frame's motion against the reference frame's camera, from the table.

    Frame k's camera coordinates are the reference camera's turned by ``rotations[k]`` and moved
    by ``directions[k]`` times the table's distance from the reference camera (see the module
    docstring): ``x_k = R_k x_ref + d tau_k``.

    Attributes:
        rotations: ``(n, 3, 3)`` each frame's rotation (the identity where not posed).
        directions: ``(n, 3)`` each frame's translation over the table's distance (zero where not
            posed).
        normal: the table's unit normal in the reference camera's coordinates, from the camera
            towards the table (world down).
        posed: frames with a pose.
        residual_px: each posed frame's RMS point residual, px (NaN elsewhere).
        points: each frame's number of points.
        reference: the reference frame.
    """

    rotations: Float[np.ndarray, "n 3 3"]
    directions: Float[np.ndarray, "n 3"]
    normal: Float[np.ndarray, "3"]
    posed: Bool[np.ndarray, " n"]
    residual_px: Float[np.ndarray, " n"]
    points: Int[np.ndarray, " n"]
    reference: int = field(static=True)

    def subset(self, frames) -> CameraPath:
        """The path of the frames ``frames`` (indices or a mask), in their order."""
        import dataclasses

        return dataclasses.replace(
            self,
            rotations=self.rotations[frames],
            directions=self.directions[frames],
            posed=self.posed[frames],
            residual_px=self.residual_px[frames],
            points=self.points[frames],
        )

    def distance(self, camera: Camera, table_height: float) -> float:
        """The table's distance from ``camera`` (the reference frame's) along its normal, m:
        O's distance ``n . t`` plus the table's height below O."""
        return float(self.normal @ np.asarray(camera.t, float)) + float(table_height)

    def translations(self, camera: Camera, table_height: float) -> Float[np.ndarray, "n 3"]:
        """Each frame's translation, m, for the reference ``camera`` and the table's height."""
        return self.directions * self.distance(camera, table_height)

    def cameras(self, camera: Camera, table_height: float) -> Camera:
        """A camera per frame (:func:`~gyrofit.camera.along_path`) of the reference ``camera``."""
        return along_path(camera, self.rotations, self.translations(camera, table_height))


def table_normal(camera: Camera) -> Float[np.ndarray, "3"]:
    """The world's down (the table's normal, away from the camera) in ``camera``'s
    coordinates."""
    return -np.asarray(camera.R, float)[:, 2]


def _algebraic_pose(H, K, normal):
    """``(R, tau)`` of a homography ``K (R + tau n^T) K^-1`` (up to scale), least squares: the
    rotation from the homography's action on the plane's two directions (where ``tau n^T``
    vanishes), the translation from its action on the normal."""
    M = np.linalg.solve(K, H @ K)
    a = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 0.1:
        a = np.cross(normal, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    Ma, Mb = M @ a, M @ b
    scale = 0.5 * (np.linalg.norm(Ma) + np.linalg.norm(Mb))
    source = np.stack([a, b, normal], 1)
    image = np.stack([Ma / scale, Mb / scale, np.cross(Ma, Mb) / scale**2], 1)
    u, _, vt = np.linalg.svd(image @ source.T)
    R = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return R, M @ normal / scale - R @ normal


def solve_path(tracks: SceneTracks, camera: Camera, normal=None) -> CameraPath:
    """Each tracked frame's pose against the reference frame, from its table points.

    Arguments:
        tracks: the static scene's points (:func:`track_scene`).
        camera: the reference frame's camera (its intrinsics and lens).
        normal: the table's normal in that camera's coordinates (default the camera's world
            down, :func:`table_normal`).

    Returns:
        The :class:`CameraPath`.
    """
    n = len(tracks.keyframe)
    normal = table_normal(camera) if normal is None else np.asarray(normal, float)
    normal = normal / np.linalg.norm(normal)
    K = np.asarray(camera.K, float)
    focal = float(K[0, 0])
    rotations = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    directions = np.zeros((n, 3))
    posed = np.zeros(n, bool)
    residual = np.full(n, np.nan)
    m = tracks.source.shape[1]

    def normalised(uv, rows):
        flat = normalized_coordinates(camera, uv[rows].reshape(-1, 2)).reshape(len(rows), m, 2)
        return np.concatenate([flat, np.ones((len(rows), m, 1))], axis=2)

    for key in np.unique(tracks.keyframe[tracks.keyframe >= 0]):
        rows = np.flatnonzero(tracks.keyframe == key)
        rows = rows[rows != key] if key != tracks.reference else rows
        if key != tracks.reference and not posed[key]:
            continue  # its keyframe was not posed: neither are they
        if rows.size == 0:
            continue
        key_R, key_tau = rotations[key], directions[key]
        key_normal = key_R @ normal
        key_distance = 1.0 + key_normal @ key_tau
        x = normalised(tracks.source, rows)  # (r, m, 3)
        target = normalised(tracks.target, rows)[..., :2]
        weight = tracks.matched[rows].astype(float)
        s = (x @ key_normal) / key_distance  # (r, m)
        w = (x - s[..., None] * key_tau) @ key_R  # R_key^T (x - tau_key s), row-wise
        base, start = [], []
        for k in rows:
            R0, tau0 = _algebraic_pose(tracks.homography[k], K, normal)
            base.append(R0)
            start.append(np.concatenate([np.zeros(3), tau0]))
        base = np.array(base)
        fitted = _pose_segment(w, s, target, weight, base, np.array(start), focal)
        v = fitted.x
        rotations[rows] = rotation_vector_matrix(v[:, :3]) @ base
        directions[rows] = v[:, 3:]
        counts = np.maximum(weight.sum(axis=1), 1)
        residual[rows] = np.sqrt(np.sum(fitted.residuals**2, axis=1) / (2 * counts))
        posed[rows] = np.all(np.isfinite(v), axis=1)
    if 0 <= tracks.reference < n:
        posed[tracks.reference] = True
        residual[tracks.reference] = 0.0
    return CameraPath(
        rotations=rotations,
        directions=directions,
        normal=normal,
        posed=posed,
        residual_px=residual,
        points=tracks.points,
        reference=int(tracks.reference),
    )


def _pose_segment(w, s, target, weight, base, start, focal: float):
    """Gauss-Newton on the poses of the frames tracked from one keyframe: each frame's point is
    ``exp([v]x) base w + s tau`` in its normalised coordinates (``w``: the keyframe's point
    turned back to the reference camera, ``s``: its share of the translation; see
    :func:`solve_path`), its residual in pixels (``focal`` times the normalised one).

    Returns:
        The :func:`~._least_squares.least_squares` result over ``v = (rotation vector, tau)``.
    """
    rows = len(base)
    z = np.einsum("rij,rmj->rmi", base, w)

    def project(v):
        turned = np.einsum("rij,rmj->rmi", rotation_vector_matrix(v[:, :3]), z)
        return turned + s[..., None] * v[:, None, 3:], turned

    def residuals(v):
        p, _ = project(v)
        r = (p[..., :2] / p[..., 2:3] - target) * weight[..., None] * focal
        return r.reshape(rows, -1)

    def jacobian(v):
        p, turned = project(v)
        inv = 1.0 / p[..., 2]
        d_proj = np.zeros((*p.shape[:2], 2, 3))
        d_proj[..., 0, 0] = inv
        d_proj[..., 1, 1] = inv
        d_proj[..., :, 2] = -p[..., :2] * inv[..., None] ** 2
        d_rot = -skew(turned)  # d(exp([v]x) z)/dv, to first order about v
        d_tau = s[..., None, None] * np.eye(3)
        J = d_proj @ np.concatenate([d_rot, d_tau], axis=-1)  # (r, m, 2, 6)
        J *= (weight * focal)[..., None, None]
        return J.reshape(rows, -1, 6)

    return least_squares(residuals, start, jacobian_fn=jacobian, max_iterations=PATH_ITERATIONS)


def steady_by_homography(tracks: SceneTracks, uv: Float[np.ndarray, "n 2"]):
    """Pixels moved from each frame to the reference frame by the table's homography (NaN where
    the frame was not tracked): the toy as if it lay on the table, a first guess whose parallax
    the path's poses remove."""
    uv = np.asarray(uv, float)
    out = np.full_like(uv, np.nan)
    ok = tracks.tracked & np.all(np.isfinite(uv), axis=1)
    if not ok.any():
        return out
    inverse = np.linalg.inv(tracks.homography[ok])
    p = np.einsum("nij,nj->ni", inverse, np.concatenate([uv[ok], np.ones((ok.sum(), 1))], 1))
    out[ok] = p[:, :2] / p[:, 2:3]
    return out
