"""``fit``: initial conditions (and optionally physical parameters) from observed angles.

Pipeline: a start from the data (:mod:`._initial`) -> several starts around it, solved together
under ``jax.vmap`` (periodic signals have local minima) -> the best one -> Gauss–Newton standard
errors (:mod:`._uncertainty`). The default solver is Levenberg–Marquardt with forward-mode
Jacobians; ``method="lbfgs"`` uses optax's L-BFGS with reverse-mode gradients instead.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from .._errors import InputError
from .._params import GyroParams, load_params
from .._simulate import STATE_NAMES
from ._data import ANGLE_NAMES, FitData, check_exposure
from ._initial import initial_guess
from ._lbfgs import lbfgs_minimize
from ._levenberg_marquardt import levenberg_marquardt
from ._parameters import DEFAULT_FIT, FitSpace, assemble, parse_fit_names
from ._residuals import DEFAULT_SIGMA_DEG, angle_difference, predict, residuals
from ._uncertainty import gauss_newton_covariance, identifiability_warnings

METHODS = ("lm", "lbfgs")
FIT_RTOL = 1e-8  # solver tolerances inside the fit: far below the video's angle noise
FIT_MAX_STEPS = 20_000
SCREEN_MARGIN = 10.0  # refine only screened starts within this factor of the best cost
EXPOSURE_SAMPLES = 5  # instants averaged over an open shutter
CONTINUATION_SPAN = 8.0  # s: longer records are fitted over windows doubling up to the whole
FIRST_WINDOW = 2.0  # s: the first window of a continuation


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`fit`. Values are SI, angles in radians, named as in the CSVs.

    Attributes:
        fitted, stderr: value and standard error of each fitted quantity.
        correlation: correlation matrix of the fitted quantities (order of ``names``).
        converged: whether the optimiser met its stopping test *and* the fit is plausible;
            ``reason`` says why not.
        loss: 1/2 sum of squared weighted residuals at the optimum.
        rmse_deg: residual RMS per observed angle, degrees.
        x0: the full initial state used (fitted and fixed entries), at the release time.
        warnings: identifiability and quality warnings.
        exposure_s: the shutter time the simulation was averaged over, s.
    """

    names: tuple[str, ...]
    fitted: dict[str, float]
    stderr: dict[str, float]
    correlation: np.ndarray
    converged: bool
    reason: str
    loss: float
    rmse_deg: dict[str, float]
    iterations: int
    seconds: float
    warnings: list[str]
    nuisance: dict[str, dict[str, float]]
    initial: dict[str, float]
    x0: np.ndarray
    t_offset: float
    params: GyroParams
    data: FitData
    predicted: dict[str, np.ndarray]
    method: str
    starts: list[dict[str, Any]]
    sigma_deg: dict[str, float]
    exposure_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The JSON document ``fit.json`` holds."""
        return {
            "fitted": self.fitted,
            "stderr": self.stderr,
            "correlation": {
                "names": list(self.names),
                "matrix": np.round(self.correlation, 6).tolist(),
            },
            "converged": self.converged,
            "reason": self.reason,
            "loss": self.loss,
            "rmse_deg": self.rmse_deg,
            "iterations": self.iterations,
            "seconds": self.seconds,
            "warnings": self.warnings,
            "nuisance": self.nuisance,
            "initial": self.initial,
            "x0": dict(zip(STATE_NAMES, map(float, self.x0))),
            "t_offset": self.t_offset,
            "method": self.method,
            "starts": self.starts,
            "sigma_deg": self.sigma_deg,
            "exposure_s": self.exposure_s,
            "n_frames": self.data.n_frames,
            "n_valid": {n: int(self.data.mask(n).sum()) for n in ANGLE_NAMES},
            "view": self.data.view,
            "source": self.data.source,
        }


def _problem(data: FitData, params, guess, sigma_deg, rtol, atol, exposure_s: float):
    x0 = jnp.asarray([guess[n] for n in STATE_NAMES], dtype=jnp.float64)
    # Where the shutter stays open a while, each frame is the mean over EXPOSURE_SAMPLES instants
    # across it (motion blur damps the fast nutation the fit reads alpha_dot0 from).
    fractions = (
        (np.arange(EXPOSURE_SAMPLES) + 0.5) / EXPOSURE_SAMPLES - 0.5
        if exposure_s > 0
        else np.zeros(1)
    )
    problem = {
        "x0": x0,
        "params": params,
        "t_offset": jnp.asarray(guess["t_offset"], dtype=jnp.float64),
        "t_rel": jnp.asarray(data.t - data.t[0]),
        "exposure_offsets": jnp.asarray(exposure_s * fractions),
        "rtol": jnp.asarray(rtol, dtype=jnp.float64),
        "atol": jnp.asarray(atol, dtype=jnp.float64),
        "max_steps": FIT_MAX_STEPS,
    }
    for name in ANGLE_NAMES:
        problem[name] = jnp.asarray(np.nan_to_num(getattr(data, name)))
        problem[f"mask_{name}"] = jnp.asarray(data.mask(name))
        problem[f"sigma_{name}"] = jnp.asarray(math.radians(sigma_deg[name]))
    return problem


def _split(problem):
    # Arrays are traced (no recompilation per video of the same length); max_steps is static.
    dynamic = {k: v for k, v in problem.items() if k != "max_steps"}
    return dynamic, problem["max_steps"]


@eqx.filter_jit
def _screen(starts, space, dynamic, max_steps):
    """The cost at every start, from one batched forward solve (no derivatives)."""
    problem = {**dynamic, "max_steps": max_steps}

    def cost(theta):
        r = residuals(theta, space, problem)
        return 0.5 * r @ r

    return jax.vmap(cost)(starts)


@eqx.filter_jit
def _solve_lm(starts, space, dynamic, max_steps, max_iterations):
    """All starts under vmap, then the predicted angles of each: one compiled program."""
    problem = {**dynamic, "max_steps": max_steps}
    forward = diffrax.ForwardMode()

    def one(theta0):
        result = levenberg_marquardt(
            lambda th: residuals(th, space, problem, forward), theta0, max_iterations=max_iterations
        )
        # LM's last accepted Jacobian and residuals are those at its answer.
        return (
            result,
            result.cost,
            result.jacobian,
            result.residuals,
            predict(result.theta, space, problem),
        )

    return jax.vmap(one)(starts)


@eqx.filter_jit
def _solve_lbfgs(starts, space, dynamic, max_steps, max_iterations):
    """All starts under vmap with optax L-BFGS; Jacobian and predictions at each answer."""
    problem = {**dynamic, "max_steps": max_steps}
    forward = diffrax.ForwardMode()

    def loss(th):
        r = residuals(th, space, problem)
        return 0.5 * r @ r

    def one(theta0):
        result = lbfgs_minimize(loss, theta0, max_iterations=max_iterations)
        f = lambda th: residuals(th, space, problem, forward)  # noqa: E731
        jacobian, r = jax.jacfwd(lambda th: (f(th),) * 2, has_aux=True)(result.theta)
        return result, 0.5 * r @ r, jacobian, r, predict(result.theta, space, problem)

    return jax.vmap(one)(starts)


def start_points(n_starts: int, k: int, spread: float = 1.5) -> np.ndarray:
    """``n_starts`` scaled starts: the data-driven one (zeros) and a Halton spread around it."""
    if n_starts < 1:
        raise InputError(f"--starts must be >= 1, got {n_starts}")
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37][:k]
    points = [np.zeros(k)]
    for i in range(1, n_starts):
        u = []
        for p in primes:
            f, x, n = 1.0, 0.0, i
            while n:
                f /= p
                x += f * (n % p)
                n //= p
            u.append(x)
        points.append(spread * (2 * np.asarray(u) - 1))
    return np.asarray(points)


def fit(
    data: FitData,
    params: GyroParams | None = None,
    *,
    fit_names=DEFAULT_FIT,
    fixed: dict[str, float] | None = None,
    starts: int = 8,
    refine: int = 2,
    method: str = "lm",
    sigma_deg: dict[str, float] | None = None,
    max_iterations: int = 40,
    max_rmse_deg: float = 3.0,
    refine_start: bool = True,
    exposure_s: float | None = None,
    rtol: float = FIT_RTOL,
    atol: float = FIT_RTOL,
    progress: bool = True,
) -> FitResult:
    """Fit initial conditions to observed angles.

    By default beta0, gamma_dot0 and delta_dot0 are fitted (the study's tuned quantities); alpha0
    comes from the first valid observations, gamma0 from the first ring observations (0 if none),
    and alpha_dot0 = beta_dot0 = 0 (the study's constraints: released without precession or
    wobble). With ``refine_start`` (default) alpha0 and gamma0 are then refined with the fit as
    nuisance unknowns, so that one noisy first frame neither biases the fit nor makes its
    standard errors look better than they are; they are reported under ``nuisance``. Any state entry, ``t_offset`` (release before the first frame), ``L``,
    ``bearing_damping`` and ``pivot_damping`` can be fitted too.

    Arguments:
        data: observations (:func:`read_observations`, :func:`from_observations`).
        params: the gyroscope; default :func:`gyrofit.load_params` ().
        fit_names: the quantities to fit (names as in the CSVs).
        fixed: values for unfitted quantities that override the defaults above.
        starts: number of starts; their costs are screened together under ``jax.vmap`` and the
            best ``refine`` of them are optimised together under ``jax.vmap``.
        refine: how many screened starts to optimise.
        method: ``"lm"`` (Levenberg–Marquardt, forward mode) or ``"lbfgs"`` (optax, reverse mode).
        sigma_deg: expected measurement noise per angle (weights), degrees.
        max_iterations: per start.
        max_rmse_deg: a fit whose alpha residual RMS exceeds this is reported as not converged;
            so is one whose beta or gamma RMS exceeds it scaled by ``sigma_deg[name] /
            sigma_deg["alpha"]`` (with the defaults 1.8 deg and 12 deg).
        refine_start: also fit alpha0 (and gamma0, if the ring is observed) as nuisance unknowns
            unless they are fitted or fixed already.
        exposure_s: the camera's shutter time, s (default ``data.exposure_s``, which a rendered
            recording's sidecar gives): each frame is compared with the simulation averaged over
            it. 0 compares instants.
        rtol, atol: ODE tolerances inside the fit.
        progress: show a progress bar.

    Returns:
        A :class:`FitResult`; check ``converged`` and ``warnings``.
    """
    t_start = time.perf_counter()
    params = load_params() if params is None else params
    names = parse_fit_names(fit_names)
    if method not in METHODS:
        raise InputError(f"unknown fit method {method!r} (choose from {', '.join(METHODS)})")
    fixed = dict(fixed or {})
    for name in fixed:
        if name not in STATE_NAMES + ("t_offset", "L", "bearing_damping", "pivot_damping"):
            raise InputError(f"cannot fix unknown quantity {name!r}")
        if name in names:
            raise InputError(f"{name} is both fitted and fixed")
    nuisance_names = ()
    if refine_start:
        nuisance_names = tuple(
            n
            for n in ("alpha", "gamma")
            if n not in names and n not in fixed and (n == "alpha" or data.observed("gamma"))
        )
    requested, names = names, names + nuisance_names
    sigma = {**DEFAULT_SIGMA_DEG, **(sigma_deg or {})}
    for name, value in sigma.items():
        if name not in ANGLE_NAMES or not value > 0:
            raise InputError(f"sigma for {name!r} must be a positive number of degrees")
    n_unknowns = len(names)
    n_measured = sum(int(data.mask(n).sum()) for n in ANGLE_NAMES)
    if n_measured <= 2 * n_unknowns:
        raise InputError(
            f"{data.source or 'observations'}: {n_measured} measured angles are too few to fit "
            f"{n_unknowns} unknowns"
        )

    bar = tqdm(total=3, desc="fit", unit="stage", disable=not progress, leave=False)
    guess = initial_guess(data, params, fixed)
    space = FitSpace.around(names, guess)
    exposure = (
        data.exposure_s if exposure_s is None else check_exposure(exposure_s, data.t, data.source)
    )
    problem = _problem(data, params, guess, sigma, rtol, atol, exposure)
    dynamic, max_steps = _split(problem)
    if refine < 1:
        raise InputError(f"refine must be >= 1, got {refine}")
    # Continuation for long records: the wrapped residuals of a many-turn record are full of
    # local minima, so fit the first part, then twice as much, and so on, each stage starting
    # where the last ended. Windows are masks, so one compiled solver serves every stage.
    span = float(data.t[-1] - data.t[0])
    windows = [span]
    if span > CONTINUATION_SPAN:
        while windows[0] > FIRST_WINDOW:
            windows.insert(0, windows[0] / 2)
    full_masks = {n: dynamic[f"mask_{n}"] for n in ANGLE_NAMES}

    def windowed(limit):
        inside = jnp.asarray(data.t - data.t[0] <= limit + 1e-9)
        return {**dynamic, **{f"mask_{n}": full_masks[n] & inside for n in ANGLE_NAMES}}

    candidates = jnp.asarray(start_points(starts, n_unknowns))
    screened = np.asarray(_screen(candidates, space, windowed(windows[0]), max_steps))
    order = np.argsort(np.where(np.isfinite(screened), screened, np.inf))[: min(refine, starts)]
    # A start far worse than the best is in another basin; refining it only makes the batch wait
    # for its slow descent. Its slot repeats the best start (the batch keeps one compiled size).
    far = screened[order] > SCREEN_MARGIN * screened[order[0]]
    order = np.where(far, order[0], order)
    thetas = candidates[jnp.asarray(order)]
    bar.set_postfix_str(f"{starts} starts screened, {len(order)} refined by {method}")
    bar.update(1)
    solve = _solve_lm if method == "lm" else _solve_lbfgs
    for stage, limit in enumerate(windows):
        out, costs, jacobians, residual_vectors, predictions = solve(
            thetas, space, windowed(limit), max_steps, jnp.asarray(max_iterations, jnp.int32)
        )
        if stage + 1 < len(windows):
            finite = np.where(np.isfinite(np.asarray(costs)), np.asarray(costs), np.inf)
            thetas = jnp.broadcast_to(out.theta[int(np.argmin(finite))], thetas.shape)
    costs = np.asarray(costs)
    start_converged = np.asarray(out.converged)
    costs = np.where(np.isfinite(costs), costs, np.inf)
    best = int(np.argmin(costs))
    bar.update(1)
    theta = out.theta[best]
    jacobian, r = np.asarray(jacobians[best]), np.asarray(residual_vectors[best])
    values = np.asarray(space.values(theta))
    _, stderr, corr, _ = gauss_newton_covariance(jacobian, r, n_measured, np.asarray(space.scale))
    alpha, beta, gamma = (np.asarray(a[best]) for a in predictions)
    bar.update(1)
    bar.close()

    predicted = {"alpha": alpha, "beta": beta, "gamma": gamma}
    rmse = {}
    for name in ANGLE_NAMES:
        mask = data.mask(name)
        if mask.any():
            diff = angle_difference(name, predicted[name][mask], getattr(data, name)[mask])
            rmse[name] = float(np.degrees(np.sqrt(np.mean(diff**2))))
    observed = [n for n in ANGLE_NAMES if data.observed(n)]
    warnings = identifiability_warnings(names, values, stderr, corr, jacobian, observed)
    keep = [names.index(n) for n in requested]

    iterations = int(np.asarray(out.iterations)[best])
    converged = bool(start_converged[best]) and np.isfinite(costs[best])
    if not np.isfinite(costs[best]):
        reason = "every start failed: the simulation did not finish for any of them"
    elif not converged:
        stalled = bool(np.asarray(getattr(out, "stalled", np.zeros(len(order), bool)))[best])
        reason = (
            "no step reduced the cost any further before the stopping test passed"
            if stalled
            else f"the iteration budget ({max_iterations}) ran out before the stopping test passed"
        )
    else:
        reason = "stopping test passed"
    for name, value in rmse.items():
        # Each angle against its own noise: alpha's limit, scaled by the angle's sigma.
        limit = max_rmse_deg * sigma[name] / sigma["alpha"]
        if converged and value > limit:
            converged = False
            reason = (
                f"{name} residual RMS {value:.2f} deg exceeds {limit:.3g} deg: a wrong basin "
                "or a model/data mismatch"
            )
    x0, _, t_offset = assemble(
        names, jnp.asarray(values), problem["x0"], params, problem["t_offset"]
    )
    fitted_params = assemble(
        names, jnp.asarray(values), problem["x0"], params, problem["t_offset"]
    )[1]
    return FitResult(
        names=requested,
        fitted={n: float(values[names.index(n)]) for n in requested},
        stderr={n: float(stderr[names.index(n)]) for n in requested},
        correlation=corr[np.ix_(keep, keep)],
        nuisance={
            n: {"value": float(values[names.index(n)]), "stderr": float(stderr[names.index(n)])}
            for n in nuisance_names
        },
        converged=bool(converged),
        reason=reason,
        loss=float(costs[best]),
        rmse_deg=rmse,
        iterations=iterations,
        seconds=time.perf_counter() - t_start,
        warnings=warnings,
        initial={n: float(guess[n]) for n in names},
        x0=np.asarray(x0),
        t_offset=float(t_offset),
        params=fitted_params,
        data=data,
        predicted=predicted,
        method=method,
        starts=[
            {
                "start": int(i),
                "screened_cost": float(screened[i]),
                "refined": j is not None,
                **(
                    {
                        "cost": float(costs[j]),
                        "converged": bool(start_converged[j]),
                        "iterations": int(np.asarray(out.iterations)[j]),
                    }
                    if j is not None
                    else {}
                ),
            }
            for i, j in (
                (i, (list(order).index(i) if i in set(order) else None)) for i in range(starts)
            )
        ],
        sigma_deg=sigma,
        exposure_s=exposure,
    )
