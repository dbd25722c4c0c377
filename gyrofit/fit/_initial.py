"""A start from the data: precession rate, tilt and ring rate give delta_dot, beta and gamma_dot.

The fast-top relation, in its exact steady-precession form m g L = Omega (H_a - I_O Omega cos b)
(Goldstein's slow root), turns the mean precession rate Omega into the axial angular momentum H_a,
and H_a = I_fz w_z + I_rz (w_z + delta_dot) into the rotor's spin.
"""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from .._params import GyroParams
from ._data import FitData


def _slope(t, values):
    a, _ = np.polyfit(t, values, 1)
    return float(a)


def _first_value(t, values, window: int = 8) -> float:
    """The value at the first sample, from a straight line through the first ``window`` samples:
    steadier than one noisy frame."""
    if values.size < 3:
        return float(values[0])
    tw, vw = t[:window], values[:window]
    a, b = np.polyfit(tw - tw[0], vw, 1)
    return float(b)


def initial_guess(data: FitData, params: GyroParams, fixed: dict[str, float] | None = None) -> dict:
    """Start values for every state entry (and t_offset, physical parameters) from the data.

    Arguments:
        data: the observations.
        params: the gyroscope (masses, inertia, L).
        fixed: values given by the caller; they override the data-driven ones.

    Returns:
        A dict of start values by name, plus ``precession_rate`` (rad/s) for reports.
    """
    fixed = dict(fixed or {})
    t = data.t
    ma, mb, mg = data.mask_alpha, data.mask_beta, data.mask_gamma
    # The precession rate at release: the slope at t0 of a parabola through alpha(t), so that a
    # long record whose precession speeds up (friction) still starts from the right rate.
    t_alpha = t[ma] - t[0]
    precession = (
        float(np.polyfit(t_alpha, data.alpha[ma], 2)[1]) if t_alpha[-1] > 3.0 else _slope(t_alpha, data.alpha[ma])
    )
    if abs(precession) < 1e-3:
        raise InputError(
            f"{data.source or 'observations'}: alpha barely moves ({precession:.2g} rad/s): no "
            "precession to fit"
        )
    beta0 = float(data.beta[np.argmax(mb)]) if mb.any() else None
    if beta0 is None:
        if "beta" not in fixed:
            raise InputError(
                f"{data.source or 'observations'}: beta is not observed; give it (--beta) or use a "
                "view that measures the tilt"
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
        omega_z = _slope(t[mg], data.gamma[mg]) + precession * np.cos(beta0)
    else:
        omega_z = 0.0  # no ring marker: the frame's spin is not seen (the fit warns)
    gamma0 = _first_value(t[mg], data.gamma[mg]) if mg.any() else 0.0
    gamma_dot0 = omega_z - alpha_dot0 * np.cos(beta0)
    delta_dot0 = (H_axial - (I_fz + I_rz) * omega_z) / I_rz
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
        "bearing_damping": float(params.bearing_damping),
        "pivot_damping": float(params.pivot_damping),
    }
    guess.update(fixed)
    guess["precession_rate"] = precession
    return guess
