"""From marker pixels to the study's angles: viewing rays, the tip's sphere, the ring's circle.

The tip marker sits on the axis at ``ell_tip`` from the pivot O, so it always lies on the sphere
of radius ``ell_tip`` about O. Its pixel defines a viewing ray (the full pinhole model, lens
distortion undone); the ray meets the sphere at a near and a far point, and the axis is
``n = P / ell_tip = (sin a sin b, -cos a sin b, cos b)``, i.e. ``alpha = atan2(n_x, -n_y)``,
``beta = acos(n_z)``. A ray that misses the sphere by a hair (noise at the limb) takes the point
closest to it.

**Front/back ambiguity.** Which of the two points is the tip is decided for the whole recording
at once (:func:`choose_branches`, a Viterbi path over pairs of consecutive choices): the path must
not jump (each step, in units of the typical step), must not bend (each point against the
constant-velocity prediction of the two before it: the tip passes smoothly through the limb where
the two points meet, the other point turns back there), must keep beta slowly varying, the first
frame prefers the more upright point, and the precession must run the way the rotor's spin drives
it: a rotor spinning counter-clockwise seen from above (``delta_dot > 0``) makes the axis precess
counter-clockwise, alpha increasing (gravity's torque ``L e_n x (-m g e_z)`` turns the spin's
angular momentum that way). The spin direction is given (``spin=+1`` or ``-1``) or inferred: the
direction whose best path costs less. Views where the two points are far apart (the study's top,
front and iso cameras, for tilts below the camera's elevation) are decided by continuity alone;
the spin matters where a camera looks across the tip's circle edge-on.

**Gamma.** The ring marker at ``r`` in {3} moves, for given alpha and beta, on the circle
``Rz(a) Rx(b) Rz(g) r`` (centre ``r_z n``, radius ``hypot(r_x, r_y)``); gamma is the point of that
circle whose projection is nearest the ring's pixel (a grid search refined by least squares; where
the view leaves two minima, the one whose frame spin keeps a steady rate, chosen for the whole
recording; the same rate unwraps gamma across frames where the ring was not seen).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .._errors import InputError
from ..camera import frame_axis, project_points, with_arrays
from ..markers import Marker, marker_position
from ..model._rotation import axis_angles, unwrap_by_steps
from ..model._rotation import wrap_angle as wrap  # angles to (-pi, pi]
from ._least_squares import least_squares

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Bool, Float

# A ray missing the sphere by less than this fraction of its radius is taken at its closest point.
LIMB_TOLERANCE = 0.02
GAMMA_GRID = 96
RING_MAX_RESIDUAL_PX = 3.0


def ray_sphere(
    origin,
    directions: Float[np.ndarray, "n 3"],
    radius: float,
    limb_tolerance: float = LIMB_TOLERANCE,
):
    """Where rays from ``origin`` meet the sphere of ``radius`` about the world origin.

    Arguments:
        origin: the rays' common origin (the camera centre), or each ray's own (n, 3) (a camera
            per frame).
        directions: unit directions.
        radius: the sphere's radius.
        limb_tolerance: a ray missing the sphere by less than this fraction of the radius takes
            the closest point (``inf``: every ray in front of the camera does).

    Returns:
        ``(near, far, hit)``: the two points (n, 3) each (equal at the limb) and whether the ray
        meets the sphere (or misses it within the tolerance).
    """
    o = np.asarray(origin, float)
    if o.ndim == 2:
        b = np.sum(directions * o, axis=1)
        c = np.sum(o * o, axis=1) - radius * radius
    else:
        b = directions @ o
        c = o @ o - radius * radius
    disc = b * b - c
    closest = -b  # the ray's closest approach to O
    miss = np.sqrt(np.maximum(0.0, -disc))
    hit = (disc >= 0) | (miss <= limb_tolerance * radius)
    root = np.sqrt(np.maximum(disc, 0.0))
    s_near, s_far = closest - root, closest + root
    near = o + s_near[:, None] * directions
    far = o + s_far[:, None] * directions
    # At a grazing miss both points are the closest approach, pushed onto the sphere.
    for pts in (near, far):
        pts /= np.linalg.norm(pts, axis=1, keepdims=True)
        pts *= radius
    hit &= np.minimum(s_near, s_far) > 0
    return near, far, hit


def _branch_path(cands, valid, spin: int, spin_weight: float = 1.0, upright_deg: float = 10.0):
    """Viterbi over two candidates per frame; returns (choice per valid frame, total cost).

    The state is the pair of choices in two consecutive frames, so that the cost can be the
    path's *bend*: the distance of each point from the constant-velocity prediction of the two
    before it, in units of the typical bend. The true tip moves smoothly through the limb where
    the two points meet, while the other point turns back there like a reflection. Added to it:
    the step itself in units of the typical step (a jump between the two points, which are far
    apart, costs far more than following either), the precession against ``spin`` in the same
    units, the change of beta in units of four typical changes (the tilt varies slowly next to the
    precession), and, in the first frame, a preference for the more upright point.
    """
    idx = np.flatnonzero(valid)
    m = len(idx)
    choice = np.zeros(m, int)
    if m == 0:
        return choice, 0.0
    c = cands[idx]  # (m, 2, 3)
    alpha, beta = axis_angles(c)
    t = idx.astype(float)
    first = (beta[0] / np.radians(upright_deg)) ** 2  # (2,)
    if m == 1:
        choice[0] = int(np.argmin(first))
        return choice, float(first[choice[0]])
    dt = np.diff(t)
    steps = np.linalg.norm(c[1:, None, :, :] - c[:-1, :, None, :], axis=3)  # (m-1, from, to)
    step_unit = max(float(np.median(steps.reshape(m - 1, 4).min(axis=1) / dt)), 1e-4)
    d_alpha = wrap(alpha[1:, None, :] - alpha[:-1, :, None])  # (m-1, from, to)
    chord = np.sin(0.5 * (beta[1:, None, :] + beta[:-1, :, None])) * d_alpha
    against = np.where(spin * d_alpha < 0, chord, 0.0)
    # Tilt changes slowly next to the precession (the other point's beta swings after the limb).
    d_beta = np.abs(beta[1:, None, :] - beta[:-1, :, None])
    beta_unit = max(float(np.median(d_beta.reshape(m - 1, 4).min(axis=1) / dt)), 1e-4)
    per = dt[:, None, None]
    pair = (
        (steps / (step_unit * per)) ** 2
        + spin_weight * (against / (step_unit * per)) ** 2
        + (d_beta / (beta_unit * per)) ** 2 / 16.0
    )
    if m >= 3:
        ratio = (dt[1:] / dt[:-1])[:, None, None, None, None]
        pred = (
            c[1:-1, None, :, None, :]
            + (c[1:-1, None, :, None, :] - c[:-2, :, None, None, :]) * ratio
        )
        bend = np.linalg.norm(c[2:, None, None, :, :] - pred, axis=4)  # (m-2, i, j, l)
        bend_unit = max(float(np.median(bend.reshape(m - 2, 8).min(axis=1) / dt[1:] ** 2)), 1e-5)
        bend_cost = (bend / (bend_unit * dt[1:, None, None, None] ** 2)) ** 2
    # cost[i, j]: best path ending with choice i at frame k-1 and j at frame k.
    cost = first[:, None] + pair[0]
    backs = []
    for k in range(2, m):
        total = cost[:, :, None] + pair[k - 1][None, :, :] + bend_cost[k - 2]  # (i, j, l)
        # Two choices of i: a comparison picks as argmin does (a tie takes 0) and np.minimum is
        # its value, without argmin's and take_along_axis's overhead in every frame.
        back = (total[1] < total[0]).astype(int)  # best i for each (j, l)
        cost = np.minimum(total[0], total[1])
        backs.append(back)
    j, last = np.unravel_index(int(np.argmin(cost)), cost.shape)
    best = float(cost[j, last])
    choice[-1], choice[-2] = last, j
    for k in range(m - 1, 1, -1):
        i = backs[k - 2][choice[k - 1], choice[k]]
        choice[k - 2] = i
    return choice, best


def choose_branches(near, far, hit: Bool[np.ndarray, " n"], spin: int | None = None):
    """Pick near or far per frame (see the module docstring).

    Arguments:
        near, far: the ray-sphere points per frame (n, 3).
        hit: frames where the ray meets the sphere.
        spin: +1 (rotor counter-clockwise seen from above, alpha increasing), -1, or None to infer.

    Returns:
        ``(points, spin)``: the chosen point per frame (NaN where not hit) and the spin used.
    """
    cands = np.stack([near, far], axis=1)
    if spin is None:
        paths = {s: _branch_path(cands, hit, s) for s in (1, -1)}
        spin = min(paths, key=lambda s: paths[s][1])
        choice = paths[spin][0]
    else:
        choice = _branch_path(cands, hit, spin)[0]
    out = np.full(near.shape, np.nan)
    idx = np.flatnonzero(hit)
    out[idx] = cands[idx, choice]
    return out, int(spin)


def fit_circle(points: Float[np.ndarray, "n 2"]):
    """Least-squares circle through points: the algebraic (Kasa) fit, refined geometrically.

    Returns:
        ``(centre, radius, rms_residual, arc)``: ``arc`` is the angle the points span about the
        centre (2 pi for a full turn), rad.

    Raises:
        InputError: fewer than three finite points.
    """
    p = np.asarray(points, float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 3:
        raise InputError("too few tip positions to fit the circle it traces (need 3 or more)")
    A = np.column_stack([2 * p, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(A, np.sum(p * p, axis=1), rcond=None)
    start = np.array([sol[0], sol[1], math.sqrt(max(sol[2] + sol[:2] @ sol[:2], 1e-12))])

    def residuals(x):
        return np.linalg.norm(p - x[:2], axis=1) - x[2]

    def jacobian(x):
        d = p - x[:2]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        return np.column_stack([-d / dist[:, None], -np.ones(len(p))])

    fitted = least_squares(residuals, start, jacobian_fn=jacobian, max_iterations=20)
    c, r = fitted.x[:2], float(fitted.x[2])
    ang = np.sort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    arc = 2 * np.pi - float(np.max(gaps))
    return c, abs(r), float(np.sqrt(np.mean(fitted.residuals**2))), arc


def unwrap_valid(
    angle: Float[np.ndarray, " n"], valid: Bool[np.ndarray, " n"]
) -> Float[np.ndarray, " n"]:
    """Unwrap an angle in time over the valid frames (NaN elsewhere); the first in (-pi, pi]."""
    out = np.full(len(angle), np.nan)
    idx = np.flatnonzero(valid)
    if idx.size:
        out[idx] = np.unwrap(wrap(angle[idx]))
    return out


def ring_gamma(
    camera,
    uv: Float[np.ndarray, "n 2"],
    alpha,
    beta,
    ring: Marker,
    valid: Bool[np.ndarray, " n"],
    max_residual_px: float = RING_MAX_RESIDUAL_PX,
):
    """Gamma per frame from the ring marker's pixel, given alpha and beta.

    Arguments:
        camera: the camera, or a camera per frame.
        uv: the ring marker's pixels (n, 2).
        alpha, beta: the frame's angles (n,).
        ring: the ring marker (on the frame).
        valid: frames with a trusted ring pixel and valid alpha, beta.
        max_residual_px: a frame whose pixel lies farther than this from the predicted circle is
            dropped (the ring marker is not where the tip says the frame is).

    Returns:
        ``(gamma, residual_px, ok)``: gamma unwrapped in time, the first kept frame's in
        (-pi, pi] (NaN where not ok); the distance from the pixel to the projected circle; the
        frames kept.
    """
    n = len(uv)
    gamma = np.full(n, np.nan)
    resid = np.full(n, np.nan)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return gamma, resid, np.zeros(n, bool)
    grid = np.linspace(-np.pi, np.pi, GAMMA_GRID, endpoint=False)
    a, b = np.asarray(alpha)[idx], np.asarray(beta)[idx]
    pts = marker_position(ring, a[:, None], b[:, None], grid[None, :])  # (m, G, 3)
    seen, each = _frames_of(camera, idx, extra_axes=1)
    projected = project_points(seen, pts, broadcast=each)
    err = np.sum((projected - uv[idx][:, None, :]) ** 2, axis=2)  # (m, G)
    # The two deepest local minima on the circular grid.
    is_min = (err <= np.roll(err, 1, axis=1)) & (err <= np.roll(err, -1, axis=1))
    ranked = np.argsort(np.where(is_min, err, np.inf), axis=1)[:, :2]
    cands = grid[ranked]  # (m, 2)
    cands, cand_res = _refine_gamma(
        _frames_of(camera, np.repeat(idx, 2))[0], uv[idx], a, b, cands, ring
    )
    cand_res = np.where(
        np.isfinite(np.take_along_axis(np.where(is_min, err, np.inf), ranked, axis=1)),
        cand_res,
        np.inf,
    )
    # Each frame's two minima: the reprojection residual and a steady rate in time pick one, over
    # the whole recording at once. What runs at a steady rate is not gamma itself, which nutates
    # with alpha, but gamma + integral(cos(beta) d alpha), whose rate is the frame's axial spin
    # (constant without friction). In near edge-on views the two minima are mirror images running
    # at about -+ gamma_dot.
    a_unwrapped = np.unwrap(a)
    axial = np.concatenate(
        [[0.0], np.cumsum(np.diff(a_unwrapped) * np.cos(0.5 * (b[1:] + b[:-1])))]
    )
    choice, rate = _constant_rate_path(cands + axial[:, None], cand_res, idx.astype(float))
    chosen = cands[np.arange(len(idx)), choice]
    res = cand_res[np.arange(len(idx)), choice]
    ok_local = res <= max_residual_px
    keep = np.flatnonzero(ok_local)
    if keep.size:
        # Unwrap gamma + axial, which advances at the local rate: across a gap (hidden frames) the
        # whole turns are those that rate predicts, not the smallest step (at 7 rad/s, a half
        # second's gap is more than half a turn).
        axis_spin = wrap(chosen[keep] + axial[keep])
        advance = np.concatenate([[0.0], np.cumsum(rate * np.diff(idx))])[keep]
        gamma[idx[keep]] = unwrap_by_steps(axis_spin, np.diff(advance)) - axial[keep]
    resid[idx] = res
    ok = np.zeros(n, bool)
    ok[idx[ok_local]] = True
    return gamma, resid, ok


RATE_BIN = 0.004  # rad per frame, the histogram bin of candidate increments (0.12 rad/s at 30 fps)
RATE_WINDOW_FRAMES = 45  # half-width of the window the local rate is taken over
MIN_STEP_SPREAD = np.radians(0.5)


def _constant_rate_path(cands, resid_px, t, resid_unit_px: float = 0.7):
    """Viterbi over two angle candidates per frame, for an angle that runs at a steady rate.

    The rate is found first and robustly: of the four increments between consecutive frames'
    candidates, the true one agrees with its neighbours' and the others scatter, so the mode of
    their histogram over a sliding window (``RATE_WINDOW_FRAMES`` either side) is the local rate.
    Then each path pays its reprojection residuals plus, per step, the squared deviation of its
    increment from that rate in units of the increments' own spread (growing with the gap where
    frames are missing). A first-order model on purpose: predicting each angle from the two
    before it fails where the candidates cross and the angle is ill-determined (a noisy pair
    there extrapolates onto the other branch).

    Arguments:
        cands: ``(m, 2)`` candidate angles per frame (radians, any branch).
        resid_px: ``(m, 2)`` their reprojection residuals (inf: no such candidate).
        t: ``(m,)`` frame indices, increasing.

    Returns:
        ``(choice, rate)``: the chosen candidate (0 or 1) per frame, and the local rate per step
        between consecutive frames (``(m - 1,)``, radians per unit of ``t``).
    """
    m = len(t)
    usable = np.isfinite(resid_px)
    unary = np.where(usable, (resid_px / resid_unit_px) ** 2, 1e12)
    if m < 2:
        return np.argmin(unary, axis=1), np.zeros(0)
    dt = np.diff(np.asarray(t, float))
    step = wrap(
        cands[1:, None, :] - cands[:-1, :, None]
    )  # (m-1, i, j): candidate i at k-1 to j at k
    ok = usable[:-1, :, None] & usable[1:, None, :]
    rates = step / dt[:, None, None]
    # Sliding-window histograms of the per-frame rates, from cumulative counts over the pairs.
    lo = float(np.min(rates[ok])) if ok.any() else 0.0
    n_bins = int(np.ceil((float(np.max(rates[ok])) - lo) / RATE_BIN)) + 1 if ok.any() else 1
    bins = np.clip(((rates - lo) / RATE_BIN).round().astype(int), 0, n_bins - 1)
    counts = np.zeros((m - 1, n_bins))
    pair = np.broadcast_to(np.arange(m - 1)[:, None, None], rates.shape)
    np.add.at(counts, (pair[ok], bins[ok]), 1.0)
    counts = cv2.GaussianBlur(counts, (9, 1), 2.0) if n_bins >= 9 else counts  # along the rate axis
    cum = np.concatenate([np.zeros((1, n_bins)), np.cumsum(counts, axis=0)])
    mid = 0.5 * (t[1:] + t[:-1])
    first = np.searchsorted(mid, mid - RATE_WINDOW_FRAMES)
    last = np.searchsorted(mid, mid + RATE_WINDOW_FRAMES, side="right")
    rate = lo + RATE_BIN * np.argmax(cum[last] - cum[first], axis=1)  # per frame, for each pair
    deviation = np.abs(wrap(step - (rate * dt)[:, None, None]))
    closest = np.where(ok, deviation, np.inf).min(axis=(1, 2))
    closest = closest[np.isfinite(closest)]
    spread = max(1.4826 * float(np.median(closest)) if closest.size else 0.0, MIN_STEP_SPREAD)
    pair_cost = (deviation / (spread * np.sqrt(np.maximum(dt, 1.0)))[:, None, None]) ** 2 / 9.0
    cost = unary[0].copy()
    backs = []
    for k in range(1, m):
        total = cost[:, None] + pair_cost[k - 1] + unary[k][None, :]
        back = np.argmin(total, axis=0)
        cost = total[back, np.arange(2)]
        backs.append(back)
    choice = np.zeros(m, int)
    choice[-1] = int(np.argmin(cost))
    for k in range(m - 1, 0, -1):
        choice[k - 1] = backs[k - 1][choice[k]]
    return choice, rate


def _frames_of(camera, idx, extra_axes: int = 0):
    """The cameras of frames ``idx`` of a camera per frame, with ``extra_axes`` unit axes after
    the frame axis (to broadcast against more points per frame), and whether there are such;
    one camera is returned as it is."""
    if frame_axis(camera) is None:
        return camera, False
    arrays = []
    for a in (camera.K, camera.R, camera.t, camera.dist):
        a = np.asarray(a)[idx]
        arrays.append(a.reshape(a.shape[0], *(1,) * extra_axes, *a.shape[1:]))
    return with_arrays(camera, *arrays), True


def _refine_gamma(camera, uv, a, b, cands, ring: Marker):
    """Each candidate gamma refined on the ring's reprojection: ``(gammas, pixel residuals)``;
    ``camera``: one, or one per candidate (each frame's, twice)."""
    m = len(uv)
    aa, bb = np.repeat(a, 2), np.repeat(b, 2)
    target = np.repeat(uv, 2, axis=0)
    each = frame_axis(camera) is not None

    def residuals(g):
        points = marker_position(ring, aa, bb, g[:, 0])
        return project_points(camera, points, broadcast=each) - target

    fitted = least_squares(residuals, cands.reshape(-1, 1), max_iterations=6, max_step=0.3)
    return fitted.x.reshape(m, 2), np.linalg.norm(fitted.residuals, axis=1).reshape(m, 2)
