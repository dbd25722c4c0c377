"""Standard errors and correlations from the Gauss–Newton approximation, and identifiability.

Near the optimum the cost's Hessian is ~ J^T J, so cov(theta) = s^2 (J^T J)^-1 with the residual
variance s^2 = |r|^2 / (m - k) estimated from the fit itself (the weights only set the angles'
relative trust). A parameter the data do not constrain shows as a near-zero Jacobian column, a
huge standard error, or a correlation of +-1 with another.
"""

from __future__ import annotations

import numpy as np


def gauss_newton_covariance(jacobian, residuals, n_observations: int, scale):
    """Covariance, standard errors and correlation matrix of the physical (unscaled) unknowns.

    Arguments:
        jacobian: d residuals / d theta at the optimum (m x k, theta scaled).
        residuals: the residual vector at the optimum.
        n_observations: the number of residuals that are real measurements (masked ones excluded).
        scale: value = start + scale * theta, per unknown.

    Returns:
        ``(covariance, stderr, correlation, rank_ok)``.
    """
    J = np.asarray(jacobian)
    r = np.asarray(residuals)
    scale = np.asarray(scale)
    k = J.shape[1]
    dof = max(n_observations - k, 1)
    s2 = float(r @ r) / dof
    H = J.T @ J
    # SVD: a rank-deficient J^T J gives infinite errors along the null directions, not garbage.
    u, sv, vt = np.linalg.svd(H)
    tiny = sv <= sv.max() * 1e-13 if sv.size else np.array([], bool)
    inv_sv = np.where(tiny, np.inf, 1.0 / np.where(tiny, 1.0, sv))
    with np.errstate(invalid="ignore"):
        cov_theta = (vt.T * inv_sv) @ vt
        cov_theta = np.where(np.isnan(cov_theta), np.inf, cov_theta) * s2
    cov = cov_theta * np.outer(scale, scale)
    stderr = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return cov, stderr, corr, not bool(tiny.any())


def identifiability_warnings(names, values, stderr, corr, jacobian, observed_angles) -> list[str]:
    """Plain-language warnings for unknowns the data do not pin down."""
    warnings = []
    J = np.asarray(jacobian)
    column = np.linalg.norm(J, axis=0)
    for i, name in enumerate(names):
        if column[i] <= 1e-9 * max(column.max(), 1e-300) or not np.isfinite(stderr[i]):
            warnings.append(f"{name} is not identifiable from these data (no sensitivity)")
        elif abs(stderr[i]) > 0.5 * max(abs(values[i]), 1e-12):
            warnings.append(
                f"{name} is poorly identified: standard error {stderr[i]:.3g} vs value "
                f"{values[i]:.3g}"
            )
    if "gamma_dot" in names and "gamma" not in observed_angles:
        warnings.append(
            "gamma_dot is not identifiable without the ring marker: frame spin and rotor spin "
            "enter alpha only through their total axial momentum"
        )
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.995:
                warnings.append(
                    f"{names[i]} and {names[j]} are correlated {corr[i, j]:+.3f}: the data fix "
                    "their combination, not each"
                )
    return warnings
