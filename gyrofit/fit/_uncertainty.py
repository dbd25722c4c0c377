"""Standard errors, correlations and intervals of a least-squares fit, and identifiability.

Near the optimum the cost's Hessian is ~ A = J^T J. Two estimates of the unknowns' covariance:

* **white**: s^2 A^-1, the residual variance s^2 = |r|^2 / (m - k) from the fit itself. It
  assumes every residual independent, which extraction errors are not: blur, tracking bias and
  leftover shake persist over many frames, and a white estimate is then several times too small.
* **correlated noise** (the default; never below the white one): the sandwich A^-1 S A^-1, with
  S the long-run covariance of the per-frame scores g_t = sum over frame t's residuals of
  J_i r_i (one frame's residuals are summed, so its markers' and angles' errors may be
  correlated with each other), from their autocovariances up to a lag L with Bartlett weights
  (Newey and West 1987), L chosen from the scores' own lag-one autocorrelation (Andrews 1991).
  White residuals give L ~ 1 and the white estimate back. Intervals take Student's t with
  T / (L + 1) degrees of freedom (T frames).

Beside the noise, what the recording does not say or no noise model sees, each held at an
assumed value: the shutter time, where a frame's timestamp lies in its exposure, and where the
markers' seen centres lie on the toy. Each moves the optimum by -A^-1 J^T (dr/dq) dq (the
residuals' derivative with respect to the quantity q); the spread of q enters the covariance as
the outer product of that shift. The timestamps' term is then made again without the
linearisation, by refitting (:mod:`._timestamps`).

A parameter the data do not constrain shows as a near-zero Jacobian column, a huge standard
error, or a correlation of +-1 with another.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

MAX_BANDWIDTH_FRACTION = 1 / 3  # of the frames: beyond, the long-run estimate is noise
# Twice Andrews' rate: the intervals cover better under strongly correlated errors, which matter
# most here, and as well under white ones (tests/test_uncertainty.py's setting).
BANDWIDTH_FACTOR = 2.0
# How the standard errors are made, in words (fit.json's uncertainty/method).
METHOD = (
    "sandwich over frames: Newey-West (Bartlett) long-run covariance of the per-frame scores, "
    "plus systematic terms (the shutter, the seen exposure, the markers' seen centres, a moving "
    "camera's path; the timestamps' place in the exposure by refitting under its shifts)"
)
MAX_LAG_ONE = 0.97  # the scores' lag-one autocorrelation used to choose the bandwidth


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """The unknowns' uncertainty (physical units, in the problem's order).

    Attributes:
        covariance: the reported covariance: correlated noise plus the systematic terms.
        stderr: its standard errors.
        correlation: its correlation matrix.
        stderr_white: the standard errors if every residual were independent (s^2 (J^T J)^-1).
        stderr_noise: the correlated-noise part alone.
        stderr_systematic: each systematic term's part alone, by name or group (the shift it
            causes over one standard deviation of the quantity).
        bandwidth_frames: the lags the long-run covariance sums over.
        dof: the degrees of freedom of the intervals' t quantile (frames per bandwidth).
        rank_ok: whether J^T J has full rank.
    """

    covariance: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    stderr_white: np.ndarray
    stderr_noise: np.ndarray
    stderr_systematic: dict[str, np.ndarray]
    bandwidth_frames: int
    dof: float
    rank_ok: bool

    def half_width(self, level: float = 0.95) -> np.ndarray:
        """The half width of each unknown's two-sided ``level`` interval."""
        return t_quantile(0.5 + level / 2, self.dof) * self.stderr

    def report(self, names, unknowns) -> UncertaintyReport:
        """How the standard errors of ``names`` were made, their parts by name.

        Arguments:
            names: the unknowns reported (those asked for).
            unknowns: every unknown, in the order of this uncertainty's arrays.
        """
        index = {n: i for i, n in enumerate(unknowns)}

        def by_name(values) -> dict[str, float]:
            return {n: float(values[index[n]]) for n in names}

        return UncertaintyReport(
            bandwidth_frames=self.bandwidth_frames,
            dof=self.dof,
            stderr_white=by_name(self.stderr_white),
            stderr_noise=by_name(self.stderr_noise),
            stderr_systematic={part: by_name(s) for part, s in self.stderr_systematic.items()},
        )


@dataclasses.dataclass(frozen=True)
class UncertaintyReport:
    """How a fit's standard errors were made: the statistical and the systematic parts of each
    quantity asked for (physical units, by name).

    Attributes:
        bandwidth_frames: the lags the long-run covariance sums over.
        dof: the degrees of freedom of the intervals' t quantile.
        stderr_white: the standard errors if every residual were independent.
        stderr_noise: the correlated-noise part alone.
        stderr_systematic: each systematic term's part alone, by term (``shutter``, ``blur``,
            ``timestamps``, ``markers``, ``camera_path``, ``halves``).
        method: how, in words.
    """

    bandwidth_frames: int
    dof: float
    stderr_white: dict[str, float]
    stderr_noise: dict[str, float]
    stderr_systematic: dict[str, dict[str, float]]
    method: str = METHOD

    @property
    def stderr_systematic_total(self) -> dict[str, float]:
        """Each quantity's systematic part, all terms together (the reported variance is the
        noise's plus each term's)."""
        return {
            n: math.sqrt(sum(part[n] ** 2 for part in self.stderr_systematic.values()))
            for n in self.stderr_noise
        }

    def as_dict(self) -> dict[str, Any]:
        """For fit.json: ``stderr_statistical`` (the noise) and ``stderr_systematic_total``
        (every systematic term) are the two parts of the reported standard error, in
        quadrature."""
        return {
            "method": self.method,
            "bandwidth_frames": self.bandwidth_frames,
            "dof": self.dof,
            "stderr_white": self.stderr_white,
            "stderr_noise": self.stderr_noise,
            "stderr_statistical": self.stderr_noise,
            "stderr_systematic_total": self.stderr_systematic_total,
            "stderr_systematic": self.stderr_systematic,
        }


def t_quantile(p: float, dof: float) -> float:
    """Student's t quantile: the ``t`` with ``P(T <= t) = p`` for ``dof`` degrees of freedom
    (at least 1; fractional allowed), by bisection on :func:`t_cdf` to rounding. Written out
    rather than taken from SciPy: ``scipy.stats`` is slow to import."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    dof = max(float(dof), 1.0)
    if p < 0.5:
        return -t_quantile(1.0 - p, dof)
    low, high = 0.0, 1.0
    while t_cdf(high, dof) < p:
        low, high = high, 2.0 * high
    for _ in range(200):
        middle = 0.5 * (low + high)
        if middle in (low, high):
            break
        low, high = (middle, high) if t_cdf(middle, dof) < p else (low, middle)
    return 0.5 * (low + high)


def t_cdf(t: float, dof: float) -> float:
    """Student's t distribution function: ``1 - I_x(dof/2, 1/2) / 2`` for ``t >= 0``, with
    ``x = dof / (dof + t^2)`` and ``I`` the regularised incomplete beta function."""
    tail = 0.5 * _incomplete_beta(dof / (dof + t * t), 0.5 * dof, 0.5)
    return 1.0 - tail if t >= 0 else tail


def _incomplete_beta(x: float, a: float, b: float) -> float:
    """The regularised incomplete beta function ``I_x(a, b)``: its continued fraction (modified
    Lentz), on the side of ``x`` where that converges fast."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    if x > (a + 1.0) / (a + b + 2.0):
        return 1.0 - _incomplete_beta(1.0 - x, b, a)
    log_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    fraction = d
    for m in range(1, 500):
        for numerator in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            fraction *= c * d
        if abs(c * d - 1.0) < 1e-16:
            break
    return math.exp(log_front) * fraction / a


def _pseudo_inverse(H: np.ndarray) -> tuple[np.ndarray, bool]:
    """H^-1 by SVD: a rank-deficient H gives infinite variances along its null directions, not
    garbage; and whether H has full rank."""
    u, sv, vt = np.linalg.svd(H)
    tiny = sv <= sv.max() * 1e-13 if sv.size else np.array([], bool)
    inv_sv = np.where(tiny, np.inf, 1.0 / np.where(tiny, 1.0, sv))
    with np.errstate(invalid="ignore"):
        inverse = (vt.T * inv_sv) @ vt
    return np.where(np.isnan(inverse), np.inf, inverse), not bool(tiny.any())


def _correlation(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    stderr = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return stderr, corr


def frame_scores(jacobian, residuals, frames) -> np.ndarray:
    """``(n_frames, k)``: each frame's sum of J_i r_i over its residuals (frames where nothing
    was measured are rows of zeros)."""
    J, r = np.asarray(jacobian), np.asarray(residuals)
    frames = np.asarray(frames)
    scores = np.zeros((int(frames.max()) + 1, J.shape[1]))
    np.add.at(scores, frames, J * r[:, None])
    return scores


def bartlett_bandwidth(scores: np.ndarray) -> int:
    """Andrews' (1991) AR(1) plug-in bandwidth for the Bartlett kernel, from the frames where
    something was measured: 1.1447 (a T)^(1/3), each score component standardised, times
    ``BANDWIDTH_FACTOR``."""
    used = scores[np.any(scores != 0, axis=1)]
    T = used.shape[0]
    if T < 8:
        return 0
    numerator = denominator = 0.0
    for column in used.T:
        x = column - column.mean()
        if not np.any(x):
            continue
        rho = float(np.clip(x[1:] @ x[:-1] / (x[:-1] @ x[:-1]), -MAX_LAG_ONE, MAX_LAG_ONE))
        innovation = 1.0 - rho**2  # of the standardised series
        numerator += 4 * rho**2 * innovation**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        denominator += innovation**2 / (1 - rho) ** 4
    if denominator == 0:
        return 0
    bandwidth = BANDWIDTH_FACTOR * 1.1447 * (numerator / denominator * T) ** (1 / 3)
    return int(min(math.ceil(bandwidth), MAX_BANDWIDTH_FRACTION * T))


def long_run_covariance(scores: np.ndarray, bandwidth: int) -> np.ndarray:
    """Newey–West: sum over lags |l| <= L of (1 - |l| / (L + 1)) sum_t g_t g_{t+l}^T."""
    S = scores.T @ scores
    for lag in range(1, bandwidth + 1):
        gamma = scores[lag:].T @ scores[:-lag]
        S += (1 - lag / (bandwidth + 1)) * (gamma + gamma.T)
    return S


def fit_uncertainty(
    jacobian,
    residuals,
    frames,
    n_observations: int,
    scale,
    systematic=None,
    systematic_sd: dict[str, float] | None = None,
    frame_independent: tuple[str, ...] = (),
) -> Uncertainty:
    """The unknowns' uncertainty: correlated measurement noise plus what the recording leaves
    unknown.

    Arguments:
        jacobian: d residuals / d theta at the optimum (m x k, theta scaled).
        residuals: the residual vector at the optimum (masked entries 0).
        frames: the frame of each residual (m,).
        n_observations: the number of residuals that are real measurements.
        scale: value = start + scale * theta, per unknown.
        systematic: ``(m, q)``: the residuals' derivatives with respect to ``q`` quantities
            held at assumed values (the shutter time, a shift of the frames' times), or None.
        systematic_sd: each of those quantities' standard deviation, by name, in the order of
            ``systematic``'s columns (0: known); ``group/name`` names are reported together
            under ``group``.
        frame_independent: prefixes of the names whose quantity is drawn anew in every frame
            (the frames' shifts add in variance); the others hold one value over the record.

    Returns:
        An :class:`Uncertainty`.
    """
    J, r = np.asarray(jacobian, float), np.asarray(residuals, float)
    scale = np.asarray(scale, float)
    k = J.shape[1]
    bread, rank_ok = _pseudo_inverse(J.T @ J)
    s2 = float(r @ r) / max(n_observations - k, 1)
    with np.errstate(invalid="ignore"):
        white = bread * s2 * np.outer(scale, scale)
    scores = frame_scores(J, r, frames)
    bandwidth = bartlett_bandwidth(scores)
    n_frames = int(np.any(scores != 0, axis=1).sum())
    correction = n_observations / max(n_observations - k, 1)  # as s^2's m - k
    finite = np.where(np.isfinite(bread), bread, 0.0)
    with np.errstate(invalid="ignore"):
        noise = finite @ long_run_covariance(scores, bandwidth) @ finite * correction
    noise = np.where(np.isfinite(bread), noise, np.inf) * np.outer(scale, scale)
    # Never below the white estimate: residuals that alternate (a fast nutation seen at 30 fps)
    # make the sandwich smaller than s^2 A^-1, which no data warrant. Scaled, so correlations stay.
    white_sd, noise_sd = np.sqrt(np.abs(np.diag(white))), np.sqrt(np.abs(np.diag(noise)))
    with np.errstate(invalid="ignore", divide="ignore"):
        lift = np.where(noise_sd < white_sd, white_sd / noise_sd, 1.0)
    lift = np.where(np.isfinite(lift), lift, 1.0)
    noise = noise * np.outer(lift, lift)
    held, parts = _systematic_parts(
        J, finite, scale, frames, systematic, systematic_sd or {}, frame_independent
    )
    covariance = noise + held
    stderr, corr = _correlation(covariance)
    # A long-run covariance from T frames over lags up to L is about as certain as a variance
    # from T / (L + 1) independent ones: the intervals take Student's t at that many.
    dof = n_frames / (bandwidth + 1)
    return Uncertainty(
        covariance=covariance,
        stderr=stderr,
        correlation=corr,
        stderr_white=white_sd,
        stderr_noise=noise_sd * lift,
        stderr_systematic=parts,
        bandwidth_frames=int(bandwidth),
        dof=float(max(dof, 2.0)),
        rank_ok=rank_ok,
    )


def _systematic_parts(
    J, bread, scale, frames, systematic, systematic_sd: dict[str, float], frame_independent
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The covariance that the quantities held at assumed values add (``(k, k)``, physical
    units), and each group's standard errors, as :func:`fit_uncertainty` describes them."""
    k = J.shape[1]
    covariance, parts = np.zeros((k, k)), {}
    for j, (name, sd) in enumerate(systematic_sd.items()):
        if not sd:
            continue
        group = name.split("/")[0]  # "markers/tip_x" is reported with the markers
        column = np.asarray(systematic, float)[:, j]
        if name.startswith(frame_independent):  # drawn anew in each frame: their shifts add
            shifts = -(frame_scores(J, column, frames) @ bread.T) * scale * sd  # (frames, k)
            part = shifts.T @ shifts
            spread = np.sqrt(np.abs(np.diag(part)))
        else:
            spread = -(bread @ (J.T @ column)) * scale * sd
            part = np.outer(spread, spread)
        parts[group] = np.hypot(parts.get(group, 0.0), spread)
        covariance = covariance + part
    return covariance, parts


def with_systematic(uncertainty: Uncertainty, part: np.ndarray, name: str) -> Uncertainty:
    """``uncertainty`` with one more systematic term, reported as ``name``.

    Arguments:
        uncertainty: the uncertainty.
        part: the term's covariance, ``(k, k)``, physical units.
        name: its name.
    """
    covariance = uncertainty.covariance + part
    stderr, corr = _correlation(covariance)
    parts = {**uncertainty.stderr_systematic, name: np.sqrt(np.abs(np.diag(part)))}
    return dataclasses.replace(
        uncertainty, covariance=covariance, stderr=stderr, correlation=corr, stderr_systematic=parts
    )


def identifiability_warnings(
    names, values, stderr, jacobian, observed_angles, requested=None
) -> list[str]:
    """Plain-language warnings for unknowns the data do not pin down (``requested``: those
    whose standard error is weighed against their value; default all. A nuisance unknown that
    moves from its start, such as a camera offset, has no value to weigh it against). Pairs
    the data do not tell apart are named, with what they do fix, by
    :func:`~._held.confounded_combinations`."""
    warnings = []
    J = np.asarray(jacobian)
    column = np.linalg.norm(J, axis=0)
    for i, name in enumerate(names):
        if column[i] <= 1e-9 * max(column.max(), 1e-300) or not np.isfinite(stderr[i]):
            warnings.append(f"{name} is not identifiable from these data (no sensitivity)")
        elif (requested is None or name in requested) and abs(stderr[i]) > 0.5 * max(
            abs(values[i]), 1e-12
        ):
            warnings.append(
                f"{name} is poorly identified: standard error {stderr[i]:.3g} vs value "
                f"{values[i]:.3g}"
            )
    if "gamma_dot" in names and "gamma" not in observed_angles:
        warnings.append(
            "gamma_dot is not identifiable without the ring marker: frame spin and rotor spin "
            "enter alpha only through their total axial momentum"
        )
    return warnings
