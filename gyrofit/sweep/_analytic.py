"""The heavy symmetric top in closed form: turning points of the tilt, time to fall, Maxwell–Klein.

For an axisymmetric toy (``I_frame`` and ``I_rotor`` with xx = yy) without friction the motion has
three constants besides the rotor's own spin: the energy, the angular momentum ``p_alpha`` about
the vertical and the axial angular momentum ``p_gamma`` (here ``L3 = I_frame_zz w3 +
I_rotor_zz (w3 + delta_dot)``, frame and rotor together). With ``u = cos(beta)`` and ``I1`` the
transverse moment about O (``I_frame_xx + I_rotor_xx + m L^2``), Goldstein's reduction gives

    u_dot^2 = f(u) = (1 - u^2)(alpha_E - beta_c u) - (b - a u)^2,

``alpha_E = 2 E' / I1`` (E' the energy less the axial spin's), ``beta_c = 2 m g L / I1``,
``a = L3 / I1``, ``b = p_alpha / I1``: a cubic whose roots ``e1 <= e2 <= 1 <= e3`` bound the tilt,
``e1 <= cos(beta) <= e2``. The top falls past a fall angle iff the lower turning point
``arccos(e1)`` exceeds it, and the time to get there is an incomplete elliptic integral of the
first kind. At beta0 -> 0 (a sleeping top) the cubic has a double root at u = 1 and the third at
``a^2 / beta_c - 1``: the top stays up iff ``L3^2 > 4 I1 m g L`` (Maxwell–Klein; for one spinning
body ``omega3^2 > 4 I1 m g L / I3^2``).

The cubic is written about ``u0 = cos(beta0)`` so that its constant term is exactly
``sin(beta0)^2 beta_dot0^2`` (no cancellation when the top starts at a turning point). Everything
here is NumPy and broadcasts over leading axes of the state and of the parameters' leaves.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model._params import GyroParams


class HeavyTop(NamedTuple):
    """Closed-form tilt motion of the axisymmetric, frictionless toy (arrays broadcast together).

    Attributes:
        u_low, u_high, u_third: the cubic's roots ``e1 <= e2 <= e3`` (cosines of the lower and
            upper turning points, and the root above 1).
        beta_max, beta_min: the tilt's turning points, rad.
        nutation_amplitude: half their difference, rad.
        falls: whether the lower turning point lies beyond the fall angle (it falls eventually).
        t_fall: time to reach the fall angle, s (inf when it never does; 0 when it starts there).
        fell: whether it falls within ``t_end``.
    """

    u_low: np.ndarray
    u_high: np.ndarray
    u_third: np.ndarray
    beta_max: np.ndarray
    beta_min: np.ndarray
    nutation_amplitude: np.ndarray
    falls: np.ndarray
    t_fall: np.ndarray
    fell: np.ndarray


def _leaf(params: GyroParams, name: str) -> np.ndarray:
    return np.asarray(getattr(params, name), dtype=np.float64)


def transverse_inertia(params: GyroParams) -> np.ndarray:
    """``I1``: the toy's moment about a horizontal axis through O (xx and yy averaged), kg m^2."""
    I_frame, I_rotor = _leaf(params, "I_frame"), _leaf(params, "I_rotor")
    m, L = _leaf(params, "m_frame") + _leaf(params, "m_rotor"), _leaf(params, "L")
    return 0.5 * (I_frame[..., 0] + I_frame[..., 1] + I_rotor[..., 0] + I_rotor[..., 1]) + m * L**2


def axisymmetry_defect(params: GyroParams) -> float:
    """How far the toy is from a symmetric top: ``(|dI_frame| + |dI_rotor|) / I1``, dI = xx - yy.

    The relative spread of the transverse moment about O (the rotor's share turns with it); 0 for
    an axisymmetric toy, about 0.045 for the study's frame (its vertical torus stands in x3-z3).
    """
    I_frame, I_rotor = _leaf(params, "I_frame"), _leaf(params, "I_rotor")
    spread = np.abs(I_frame[..., 0] - I_frame[..., 1]) + np.abs(I_rotor[..., 0] - I_rotor[..., 1])
    return float(np.max(spread / transverse_inertia(params)))


def is_frictionless(params: GyroParams) -> bool:
    return bool(
        np.all(_leaf(params, "bearing_damping") == 0)
        and np.all(_leaf(params, "pivot_damping") == 0)
    )


def axial_momentum(x0, params: GyroParams) -> np.ndarray:
    """``L3 = p_gamma``: frame and rotor angular momentum along the axis, kg m^2/s."""
    x0 = np.asarray(x0, dtype=np.float64)
    beta, alpha_dot, gamma_dot, delta_dot = x0[..., 1], x0[..., 4], x0[..., 6], x0[..., 7]
    w3 = alpha_dot * np.cos(beta) + gamma_dot
    I_frame, I_rotor = _leaf(params, "I_frame"), _leaf(params, "I_rotor")
    return I_frame[..., 2] * w3 + I_rotor[..., 2] * (w3 + delta_dot)


def sleeping_top_margin(x0, params: GyroParams) -> np.ndarray:
    """``L3^2 - 4 I1 m g L``: positive where a sleeping (vertical) top is stable (Maxwell–Klein)."""
    m = _leaf(params, "m_frame") + _leaf(params, "m_rotor")
    mgL = m * _leaf(params, "g") * _leaf(params, "L")
    return axial_momentum(x0, params) ** 2 - 4.0 * transverse_inertia(params) * mgL


def maxwell_klein_rotor_spin(params: GyroParams, frame_axial_rate=0.0) -> np.ndarray:
    """The least rotor spin ``delta_dot`` (rad/s, > 0) that keeps a sleeping top up.

    ``L3^2 > 4 I1 m g L`` with ``L3 = (I_frame_zz + I_rotor_zz) w3 + I_rotor_zz delta_dot``; with
    the frame not turning about its axis (``w3 = 0``) this is
    ``delta_dot^2 > 4 I1 m g L / I_rotor_zz^2``.

    Arguments:
        params: the gyroscope.
        frame_axial_rate: the frame's spin about its axis ``w3 = alpha_dot cos(beta) + gamma_dot``.
    """
    m = _leaf(params, "m_frame") + _leaf(params, "m_rotor")
    critical_L3 = np.sqrt(
        4.0 * transverse_inertia(params) * m * _leaf(params, "g") * _leaf(params, "L")
    )
    I_frame, I_rotor = _leaf(params, "I_frame"), _leaf(params, "I_rotor")
    return (critical_L3 - (I_frame[..., 2] + I_rotor[..., 2]) * frame_axial_rate) / I_rotor[..., 2]


def carlson_rf(x, y, z, iterations: int = 40) -> np.ndarray:
    """Carlson's symmetric elliptic integral R_F(x, y, z) (duplication; at most one argument 0)."""
    x, y, z = (np.asarray(v, dtype=np.float64) for v in np.broadcast_arrays(x, y, z))
    for _ in range(iterations):
        sx, sy, sz = np.sqrt(x), np.sqrt(y), np.sqrt(z)
        lam = sx * sy + sx * sz + sy * sz
        x, y, z = 0.25 * (x + lam), 0.25 * (y + lam), 0.25 * (z + lam)
    mean = (x + y + z) / 3.0
    X, Y = 1.0 - x / mean, 1.0 - y / mean
    Z = -(X + Y)
    E2, E3 = X * Y - Z * Z, X * Y * Z
    return (1.0 - E2 / 10.0 + E3 / 14.0 + E2 * E2 / 24.0 - 3.0 * E2 * E3 / 44.0) / np.sqrt(mean)


def elliptic_f(phi, m) -> np.ndarray:
    """Incomplete elliptic integral of the first kind F(phi | m), 0 <= phi <= pi/2, m = k^2 <= 1."""
    phi, m = np.broadcast_arrays(np.asarray(phi, dtype=np.float64), np.asarray(m, dtype=np.float64))
    s, c = np.sin(phi), np.cos(phi)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = s * carlson_rf(c * c, 1.0 - m * s * s, 1.0)
    # F(pi/2 | 1) diverges (the separatrix: a sleeping top's fall takes forever).
    return np.where((1.0 - m * s * s) <= 0.0, np.inf, value)


def _cubic_roots(c3, c2, c1, c0) -> np.ndarray:
    """Real parts of the roots of c3 w^3 + c2 w^2 + c1 w + c0 (c3 > 0), sorted, Newton-polished."""
    c3, c2, c1, c0 = np.broadcast_arrays(c3, c2, c1, c0)
    shape = c3.shape
    c3, c2, c1, c0 = (v.reshape(-1) for v in (c3, c2, c1, c0))
    companion = np.zeros((c3.size, 3, 3))
    with np.errstate(divide="ignore", invalid="ignore"):  # c3 = 0 (no gravity): no cubic, NaN
        companion[:, 0, :] = -np.stack([c2, c1, c0], axis=1) / c3[:, None]
    companion[:, 1, 0] = 1.0
    companion[:, 2, 1] = 1.0
    finite = np.all(np.isfinite(companion), axis=(1, 2))
    companion[~finite] = 0.0
    roots = np.sort(np.linalg.eigvals(companion).real, axis=1)
    for _ in range(3):  # polish: eigenvalues lose digits near double roots
        w = roots
        value = ((c3[:, None] * w + c2[:, None]) * w + c1[:, None]) * w + c0[:, None]
        slope = (3 * c3[:, None] * w + 2 * c2[:, None]) * w + c1[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(np.abs(slope) > 1e-300, value / slope, 0.0)
        step = np.where(np.isfinite(step) & (np.abs(step) < 1e-3 * (1 + np.abs(w))), step, 0.0)
        roots = np.sort(w - step, axis=1)
    roots[~finite] = np.nan
    return roots.reshape(shape + (3,))


def heavy_top(x0, params: GyroParams, fall_angle: float, t_end: float = np.inf) -> HeavyTop:
    """Turning points and fall time of the tilt, from the initial state (xx and yy moments
    averaged).

    Exact for an axisymmetric, frictionless toy (see :func:`axisymmetry_defect`); for others it is
    the symmetric top with the mean transverse moment.

    Arguments:
        x0: initial state(s) (..., 8), SI (radians).
        params: the gyroscope; leaves may carry the same leading axes as ``x0``.
        fall_angle: the fall angle, rad.
        t_end: the simulated span, s (``fell`` means ``t_fall <= t_end``).

    Returns:
        A :class:`HeavyTop` (arrays of the broadcast leading shape).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    beta = x0[..., 1]
    alpha_dot, beta_dot = (
        x0[..., 4],
        x0[..., 5],
    )  # gamma and gamma_dot enter through the axial momentum
    I1 = transverse_inertia(params)
    m = _leaf(params, "m_frame") + _leaf(params, "m_rotor")
    beta_c = 2.0 * m * _leaf(params, "g") * _leaf(params, "L") / I1
    a = axial_momentum(x0, params) / I1
    sin2 = np.sin(beta) ** 2
    u0 = np.cos(beta)
    T2 = beta_dot**2 + alpha_dot**2 * sin2  # wx^2 + wy^2
    P = alpha_dot * sin2  # b - a u0
    c0 = sin2 * beta_dot**2
    c1 = -sin2 * beta_c - 2.0 * u0 * T2 + 2.0 * a * P
    c2 = 2.0 * u0 * beta_c - T2 - a * a
    c3 = beta_c * np.ones_like(c2)
    roots = _cubic_roots(c3, c2, c1, c0)
    e1 = np.clip(u0 + roots[..., 0], -1.0, 1.0)
    e2 = np.clip(u0 + roots[..., 1], -1.0, 1.0)
    e3 = u0 + roots[..., 2]
    # The top moves within [e1, e2], which holds u0 (rounding aside).
    e1, e2 = np.minimum(e1, u0), np.maximum(e2, u0)
    cos_fall = np.cos(fall_angle)
    starts_fallen = u0 <= cos_fall
    falls = starts_fallen | (e1 < cos_fall)

    with np.errstate(divide="ignore", invalid="ignore"):
        span = np.where(e2 - e1 > 0, e2 - e1, 1.0)
        m_param = np.clip((e2 - e1) / (e3 - e1), 0.0, 1.0)
        scale = 2.0 / np.sqrt(beta_c * (e3 - e1))

        def time_from_top(u):  # time to go from e2 down to u (0 at e2 itself, even if K = inf)
            sin2_psi = np.clip((u - e1) / span, 0.0, 1.0)
            psi = np.arcsin(np.sqrt(sin2_psi))
            elapsed = scale * (elliptic_f(np.pi / 2, m_param) - elliptic_f(psi, m_param))
            return np.where(sin2_psi >= 1.0, 0.0, elapsed)

        # Moving down (beta_dot > 0) the top is already T(u0) past e2; moving up it first climbs
        # to e2 and comes back.
        head_start = np.where(beta_dot == 0, 0.0, np.sign(beta_dot) * time_from_top(u0))
        t_down = time_from_top(np.maximum(cos_fall, e1)) - head_start
    t_fall = np.where(starts_fallen, 0.0, np.where(falls, np.maximum(t_down, 0.0), np.inf))
    t_fall = np.where(np.isnan(t_fall) & ~falls, np.inf, t_fall)
    beta_max, beta_min = np.arccos(e1), np.arccos(e2)
    return HeavyTop(
        u_low=e1,
        u_high=e2,
        u_third=e3,
        beta_max=beta_max,
        beta_min=beta_min,
        nutation_amplitude=0.5 * (beta_max - beta_min),
        falls=falls,
        t_fall=t_fall,
        fell=t_fall <= t_end,
    )
