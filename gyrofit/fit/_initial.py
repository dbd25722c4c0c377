"""A start from the data: precession rate, tilt and ring rate give delta_dot, beta and gamma_dot.

The fast-top relation, in its exact steady-precession form m g L = Omega (H_a - I_O Omega cos b)
(Goldstein's slow root), turns the mean precession rate Omega into the axial angular momentum H_a,
and H_a = I_fz w_z + I_rz (w_z + delta_dot) into the rotor's spin.
"""

from __future__ import annotations

import jax
import numpy as np

from .._errors import InputError
from ..model._params import GyroParams
from ..model._rotation import unwrap_by_steps, wrap_angle
from ..observations import Observations


def _slope(t, values):
    a, _ = np.polyfit(t, values, 1)
    return float(a)


def _rate_at_start(t, values, window_s: float = 1.0) -> float:
    """The rate near release: a straight line through the first ``window_s`` of the record
    (at least 10 samples). Friction makes rates drift over a long record, and the frame's spin
    can change within a second, so a fit over the whole record would start in the wrong basin.

    The angles are unwrapped again here, step by step, with the whole turns across a gap
    (hidden frames) predicted by the mean rate over consecutive frames: an observations CSV
    unwrapped by the smallest step turns a fast ring's rate round where frames are missing.
    """
    inside = (t - t[0]) <= window_s
    if inside.sum() < 10:
        inside = np.arange(t.size) < 10
    t, values = t[inside], values[inside]
    dt, step = np.diff(t), np.diff(values)
    consecutive = dt <= 1.5 * np.median(dt)
    rate = (
        wrap_angle(step[consecutive]).sum() / dt[consecutive].sum()
        if consecutive.any()
        else step.sum() / dt.sum()
    )
    return _slope(t, unwrap_by_steps(values, rate * dt))


def _first_value(t, values, window: int = 8) -> float:
    """The value at the first sample, from a straight line through the first ``window`` samples:
    steadier than one noisy frame."""
    if values.size < 3:
        return float(values[0])
    tw, vw = t[:window], values[:window]
    a, b = np.polyfit(tw - tw[0], vw, 1)
    return float(b)


def initial_guess(
    data: Observations, params: GyroParams, fixed: dict[str, float] | None = None
) -> dict:
    """Start values for every state entry (and t_offset, physical parameters) from the data.

    Arguments:
        data: the observations.
        params: the gyroscope (masses, inertia, L).
        fixed: values given by the caller; they override the data-driven ones.

    Returns:
        A dict of start values by name, plus ``precession_rate`` (rad/s) for reports.
    """
    fixed = dict(fixed or {})
    # NumPy values: JAX's eager arithmetic would run (and load) a small program per operation
    params = jax.tree.map(np.asarray, params)
    t = data.t
    ma, mb, mg = data.valid_alpha, data.valid_beta, data.valid_gamma
    precession = _rate_at_start(t[ma] - t[0], data.alpha[ma])
    if abs(precession) < 1e-3:
        raise InputError(
            f"{data.source or 'observations'}: alpha barely moves ({precession:.2g} rad/s): no "
            "precession to fit"
        )
    beta0 = float(data.beta[np.argmax(mb)]) if mb.any() else None
    if beta0 is None:
        if "beta" not in fixed:
            raise InputError(
                f"{data.source or 'observations'}: beta is not observed; hold it fixed at a known "
                "value (fix beta) or use a view that measures the tilt"
            )
        beta0 = fixed["beta"]
    beta0 = fixed.get("beta", beta0)
    mgl = float(params.m_total * params.g * params.L)
    I_O = float(params.I_frame[0] + params.I_rotor[0] + params.m_total * params.L**2)
    I_fz, I_rz = float(params.I_frame[2]), float(params.I_rotor[2])
    H_axial = mgl / precession + I_O * precession * np.cos(beta0)
    alpha_dot0 = fixed.get("alpha_dot", 0.0)  # the study's constraint: released without precession
    if "gamma_dot" in fixed:
        omega_z = fixed["gamma_dot"] + alpha_dot0 * np.cos(beta0)
    elif mg.sum() >= 3:
        # With alpha_dot ~ Omega on average, gamma_dot ~ w_z - Omega cos(beta); w_z is conserved.
        omega_z = _rate_at_start(t[mg] - t[0], data.gamma[mg]) + precession * np.cos(beta0)
    else:
        omega_z = 0.0  # no ring marker: the frame's spin is not seen (the fit warns)
    gamma0 = _first_value(t[mg], data.gamma[mg]) if mg.any() else 0.0
    gamma_dot0 = omega_z - alpha_dot0 * np.cos(beta0)
    delta_dot0 = (H_axial - (I_fz + I_rz) * omega_z) / I_rz
    bearing, pivot = _friction_guess(data, params, precession, H_axial, omega_z, delta_dot0)
    guess = {
        "alpha": _first_value(t[ma], data.alpha[ma]),
        "beta": beta0,
        "gamma": gamma0,
        "delta": 0.0,
        "alpha_dot": alpha_dot0,
        "beta_dot": 0.0,
        "gamma_dot": float(gamma_dot0),
        "delta_dot": float(delta_dot0),
        "t_offset": 0.0,
        "L": float(params.L),
        "bearing_damping": bearing,
        "pivot_damping": pivot,
    }
    guess.update(fixed)
    guess["precession_rate"] = precession
    return guess


def _friction_guess(data, params, precession, H_axial, omega_z, delta_dot):
    """Friction coefficients that explain how the precession and the frame's spin drift.

    The ball joint's friction drains the axial momentum (-c_p w_z), so the precession speeds up:
    dH_a/dt / H_a = -dOmega/dt / Omega. The bearing's friction drives the frame's spin against
    the joint's: c_b delta_dot = c_p w_z + I_fz dw_z/dt. Without a drift both are 0 (the params'
    own values are kept when the record is too short to tell).
    """
    t = data.t - data.t[0]
    ma, mg = data.valid_alpha, data.valid_gamma
    if t[ma][-1] - t[ma][0] <= 3.0:
        return float(params.bearing_damping), float(params.pivot_damping)
    c2, c1, _ = np.polyfit(t[ma], data.alpha[ma], 2)
    omega_dot = 2 * c2  # d(precession rate)/dt
    pivot = 0.0
    if abs(omega_z) > 1e-3:
        pivot = max(0.0, float(H_axial * (omega_dot / precession) / omega_z))
    spin_dot = 0.0
    if mg.sum() >= 10:
        g2, _, _ = np.polyfit(t[mg], data.gamma[mg], 2)
        spin_dot = 2 * g2
    bearing = max(0.0, float((pivot * omega_z + float(params.I_frame[2]) * spin_dot) / delta_dot))
    return bearing, pivot


# Drifts that a frictionless toy does not show: its mean precession rate and frame spin are
# steady (frictionless recordings drift far less than these limits; the study's friction moves
# the precession several times more, experiments/coverage.py).
PRECESSION_DRIFT = 0.02  # relative change of the precession rate over the record
SPIN_DRIFT = 0.5  # rad/s: change of the frame's spin over the record
MIN_DRIFT_SPAN_S = 3.0
DRIFT_SIGNIFICANCE = 3.0  # a drift counts only beyond this many (white) standard errors


def friction_evidence(data: Observations) -> dict:
    """How much the precession rate and the frame's spin drift over the record (a parabola
    through alpha(t) and gamma(t)), and whether that shows friction.

    Returns:
        ``{"precession_drift": relative, "precession_drift_stderr": .., "spin_drift_radps":
        .., "shows_friction": bool, "why": text}``; drifts are None where the record is too
        short or the ring not seen.
    """
    t = data.t - data.t[0]
    ma, mg = data.valid_alpha, data.valid_gamma
    out = {"precession_drift": None, "spin_drift_radps": None, "shows_friction": False}
    if ma.sum() < 10 or t[ma][-1] - t[ma][0] < MIN_DRIFT_SPAN_S:
        out["why"] = f"the record is shorter than {MIN_DRIFT_SPAN_S:g} s: no drift to measure"
        return out
    span = float(t[ma][-1] - t[ma][0])
    (c2, c1, _), cov = np.polyfit(t[ma], data.alpha[ma], 2, cov=True)
    out["precession_drift"] = float(2 * c2 * span / c1) if c1 else 0.0
    # a side view's alpha errors (degrees, correlated) can bend the parabola on their own
    noise = float(2 * np.sqrt(max(cov[0, 0], 0.0)) * span / abs(c1)) if c1 else np.inf
    out["precession_drift_stderr"] = noise
    if mg.sum() >= 10:
        g2, _, _ = np.polyfit(t[mg], data.gamma[mg], 2)
        out["spin_drift_radps"] = float(2 * g2 * (t[mg][-1] - t[mg][0]))
    reasons = []
    if abs(out["precession_drift"]) > max(PRECESSION_DRIFT, DRIFT_SIGNIFICANCE * noise):
        reasons.append(
            f"the precession rate drifts by {100 * out['precession_drift']:+.1f}% over {span:.1f} s"
        )
    if out["spin_drift_radps"] is not None and abs(out["spin_drift_radps"]) > SPIN_DRIFT:
        reasons.append(f"the frame's spin drifts by {out['spin_drift_radps']:+.2f} rad/s")
    out["shows_friction"] = bool(reasons)
    out["why"] = "; ".join(reasons) or (
        f"steady: precession drift {100 * out['precession_drift']:+.2f}% ± {100 * noise:.2f}% "
        f"(limit {100 * PRECESSION_DRIFT:g}% and {DRIFT_SIGNIFICANCE:g} standard errors)"
    )
    return out
