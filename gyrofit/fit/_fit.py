"""``fit``: initial conditions (and optionally physical parameters) from observed angles.

A short pipeline, each stage a function of its own:

    the friction model (:mod:`._friction`) chooses what to fit; for each model fitted:
    the problem (the request :mod:`._request`, the shutter :mod:`._shutter`, a start from the
    data :mod:`._initial`, :mod:`._problem`) -> the starts, each screened by its cost
    (:mod:`._starts`) -> the best few solved (:mod:`._solvers`), over growing windows for long
    records (:mod:`._refine`) -> diagnostics (the standard errors :mod:`._uncertainty` with the
    systematic terms :mod:`._systematic`, the verdict :mod:`._verdict`) -> the result
    (:mod:`._result`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import jax
import numpy as np
from equinox import is_array
from tqdm.auto import tqdm

from .._constants import DEFAULT_FIT, DEFAULT_TABLE_HEIGHT_M
from .._runtime.programs import announcing_new_programs, program_seconds
from ..camera import Camera, camera_of_frame
from ..model._params import GyroParams, load_params
from ..observations import ANGLE_NAMES, Observations
from ..quantities import CAMERA_NAMES, TABLE_HEIGHT, TIME_SHIFT, parse_fit_names
from ._adequacy import check_adequacy
from ._friction import fit_friction_model
from ._held import fit_release_model, whole_state_free, with_holdings
from ._initial import initial_guess
from ._options import FIT_MAX_STEPS, FIT_RTOL, FitOptions
from ._problem import FitProblem, camera_path_record, make_problem
from ._quantities import assemble
from ._refine import Refined, continuation_windows, finite_costs, refine_over_windows
from ._request import FitRequest, residual_kind, validate_request
from ._residuals import fitted_camera, path_cameras
from ._result import FitResult, canonical_tilt, numpy_camera
from ._shutter import Shutter, shutter_of
from ._solvers import LevenbergMarquardt
from ._starts import (
    SCREEN_WINDOW,
    check_hopeful,
    choose_starts,
    probe_cost,
    screen_costs,
    start_outcomes,
    start_points,
)
from ._systematic import FRAME_INDEPENDENT, systematic_columns, systematic_spreads
from ._timestamps import TERM as TIMESTAMPS_TERM
from ._timestamps import timestamps_term
from ._uncertainty import (
    Uncertainty,
    fit_uncertainty,
    identifiability_warnings,
    with_systematic,
)
from ._verdict import (
    held_camera_hint,
    residual_checks,
    residual_rms_deg,
    residual_rms_px,
    verdict,
)

if TYPE_CHECKING:
    from jaxtyping import Float, Int

# the progress bar while a first run makes the fit's program (tracing and compiling, seconds)
PREPARING = "compiling the fit (a first run only: kept for the next)"


def fit(
    observations: Observations,
    params: GyroParams | None = None,
    *,
    fit_names=DEFAULT_FIT,
    fixed: dict[str, float] | None = None,
    friction: str = "auto",
    starts: int = 8,
    refine: int = 2,
    solver=None,
    sigma_deg: dict[str, float] | None = None,
    max_rmse_deg: float = 3.0,
    refine_start: bool = True,
    exposure_s: float | None = None,
    rtol: float = FIT_RTOL,
    atol: float = FIT_RTOL,
    ode_solver=None,
    residuals: str | None = None,
    fit_camera: bool | None = None,
    sigma_px: dict[str, float] | None = None,
    timestamps: str | None = None,
    progress: bool = True,
) -> FitResult:
    """Fit initial conditions to a recording's angles or its markers' pixels.

    By default beta0, gamma_dot0 and delta_dot0 are fitted (the study's tuned quantities), and
    the push at the release (alpha_dot0, beta_dot0) beside them unless the data show it 0
    (:func:`~._held.fit_release_model`); alpha0 comes from the first valid observations, gamma0
    from the first ring observations (0 if none). With ``refine_start`` (default) alpha0 and
    gamma0 are refined with the fit as nuisance unknowns, reported under ``nuisance``. Any state
    entry, ``t_offset`` (release before the first frame), ``L``, ``bearing_damping`` and
    ``pivot_damping`` can be fitted too.

    Arguments:
        observations: the measured angles (:func:`gyrofit.vision.extract`,
            :func:`gyrofit.observations.read_observations`).
        params: the gyroscope; default :func:`gyrofit.load_params` ().
        fit_names: the quantities to fit (names as in the CSVs).
        fixed: values for unfitted quantities that override the defaults above.
        friction, starts, refine, solver, sigma_deg, max_rmse_deg, refine_start, exposure_s,
            rtol, atol, ode_solver, residuals, fit_camera, sigma_px, timestamps, progress: how
            it fits, each as :class:`FitOptions` describes it (``solver`` None: gyrofit's
            :class:`LevenbergMarquardt`).

    Returns:
        A :class:`FitResult`; check ``converged``, ``trusted`` and ``warnings``; ``friction``
        and ``release`` say which friction model and push were fitted and why, ``held`` what
        was held at what value, ``confounded`` what the data fix of confounded pairs.

    Raises:
        InputError: a quantity, setting or recording the fit cannot take.
    """
    t_start, programs_before = time.perf_counter(), program_seconds()
    requested = parse_fit_names(fit_names)
    options = FitOptions(
        friction=friction,
        starts=starts,
        refine=refine,
        solver=LevenbergMarquardt() if solver is None else solver,
        sigma_deg=sigma_deg,
        max_rmse_deg=max_rmse_deg,
        refine_start=refine_start,
        exposure_s=exposure_s,
        rtol=rtol,
        atol=atol,
        ode_solver=ode_solver,
        residuals=residuals,
        fit_camera=fit_camera,
        sigma_px=sigma_px,
        timestamps=timestamps,
        progress=progress,
    )
    params = load_params() if params is None else params

    result = fit_chosen_models(observations, params, requested, fixed, options)
    total = time.perf_counter() - t_start
    return dataclasses.replace(result, seconds=total, timings=stage_timings(total, programs_before))


def fit_chosen_models(
    observations: Observations,
    params: GyroParams,
    requested: tuple[str, ...],
    fixed: dict[str, float] | None,
    options: FitOptions,
) -> FitResult:
    """The fit of the models the data choose: the push at the release
    (:func:`~._held.fit_release_model`), then friction (:func:`~._friction.fit_friction_model`),
    each model fitted once; with what it held (:func:`~._held.with_holdings`)."""
    fits: dict[tuple[str, ...], FitResult] = {}

    def fit_one(names: tuple[str, ...]) -> FitResult:
        if names not in fits:  # the release's choice and the friction's may ask for one twice
            fits[names] = fit_model(observations, params, names, fixed, options)
        return fits[names]

    names, release = fit_release_model(fit_one, requested, fixed)
    result = fit_friction_model(fit_one, observations, names, fixed, options.friction)
    return with_holdings(dataclasses.replace(result, release=release), fixed)


def stage_timings(total_s: float, programs_before: dict[str, float]) -> dict[str, float]:
    """``total_s`` split into making programs (by kind, since ``programs_before``) and the rest."""
    spent = {k: v - programs_before[k] for k, v in program_seconds().items()}
    return {**spent, "computing": max(total_s - sum(spent.values()), 0.0), "total": total_s}


def fit_model(
    observations: Observations,
    params: GyroParams,
    fit_names,
    fixed: dict[str, float] | None,
    options: FitOptions,
) -> FitResult:
    """One model fitted: :func:`fit` without the choice of a friction model.

    Arguments:
        observations: the data.
        params: the gyroscope.
        fit_names: the quantities to fit.
        fixed: values for unfitted quantities, or None.
        options: the fit's settings.
    """
    t_start, programs_before = time.perf_counter(), program_seconds()
    posed = pose(observations, params, fit_names, fixed, options)
    bar = tqdm(total=3, desc="fit", unit="stage", disable=not options.progress, leave=False)
    # (the seconds a first run waits are named: the program is made once, then kept; the bar
    # is closed before an error's line is printed)
    with bar, announcing_new_programs(lambda _: bar.set_postfix_str(PREPARING)):
        screened, order, refined = solve(posed, options, bar)
        bar.update(1)
        diagnosis = diagnose(posed, refined, options)
        adequacy = None
        # the halves fitted apart: the bars widened where they differ
        if np.isfinite(diagnosis.loss):
            uncertainty, adequacy = check_adequacy(
                posed.problem,
                refined.theta[diagnosis.best],
                diagnosis.uncertainty,
                posed.request.requested,
                options.solver,
            )
            diagnosis = dataclasses.replace(diagnosis, uncertainty=uncertainty)
        bar.update(1)
    result = fit_result(posed, params, screened, order, refined, diagnosis, options.solver.name)
    result = dataclasses.replace(result, adequacy=adequacy)
    elapsed = time.perf_counter() - t_start
    return dataclasses.replace(
        result, seconds=elapsed, timings=stage_timings(elapsed, programs_before)
    )


@dataclasses.dataclass(frozen=True)
class Posed:
    """One model's fit as posed: the data, what is asked, what is assumed, the start and the
    problem.

    Attributes:
        observations: the data (with the shutter time the fit compares, where given).
        request: the unknowns, fixed values and weights, checked.
        shutter: what the fit assumes of the shutter.
        guess: the start of every unknown and state entry, from the data.
        problem: what the solver minimises.
    """

    observations: Observations
    request: FitRequest
    shutter: Shutter
    guess: dict[str, float]
    problem: FitProblem


def pose(
    observations: Observations,
    params: GyroParams,
    fit_names,
    fixed: dict[str, float] | None,
    options: FitOptions,
) -> Posed:
    """The problem: the request checked against the data, the shutter, the start, the arrays."""
    kind = residual_kind(observations, options.residuals)
    shutter = shutter_of(observations, options.exposure_s, options.timestamps)
    request = validate_request(
        observations,
        fit_names,
        fixed,
        options.sigma_deg,
        options.refine_start,
        kind,
        options.fit_camera,
        # with the whole state free a shift of the frames' times is another start: held, and
        # carried in the error bars
        fit_time_shift=shutter.time_shift_sd_s > 0 and not whole_state_free(fit_names),
    )
    if TIME_SHIFT in request.nuisance:
        shutter = shutter.with_time_shift_fitted()
    if options.exposure_s is not None:  # checked there
        observations = observations.replace(exposure_s=float(options.exposure_s))
    guess = initial_guess(observations, params, request.fixed)
    guess.update({n: 0.0 for n in CAMERA_NAMES})  # the camera's unknowns move from its start
    guess[TIME_SHIFT] = 0.0
    guess[TABLE_HEIGHT] = float(
        camera_path_record(observations).get("table_height_m", DEFAULT_TABLE_HEIGHT_M)
    )
    problem = make_problem(
        observations,
        params,
        request.names,
        guess,
        request.sigma_deg,
        shutter.exposure_s,
        options.rtol,
        options.atol,
        FIT_MAX_STEPS,
        kind,
        options.sigma_px,
        options.ode_solver,
        exposure_uncertain=shutter.exposure_sd_s > 0,
        time_shift=shutter.time_shift_s,
    )
    return Posed(observations, request, shutter, guess, problem)


def solve(
    posed: Posed, options: FitOptions, bar
) -> tuple[Float[np.ndarray, " n"], Int[np.ndarray, " r"], Refined]:
    """The starts screened, the best few solved over the continuation windows.

    With the frames' times fitted (nuisance ``time_shift``) the solve is made first with them
    held, then freed from there: freed from the start, a side view's shift wanders while the
    motion is still far off (to a minimum far worse in cost, the first frames before the
    release). Held by a zero scale, not by dropping it: both stages are then one compiled
    program.

    Returns:
        ``(screened, order, refined)``: every start's screened cost, the starts refined, and
        their answers (host arrays, a row each).
    """
    problem, names, solver = posed.problem, posed.request.names, options.solver
    t = posed.observations.t
    windows = continuation_windows(float(t[-1] - t[0]))
    # The host side stays in NumPy: each eager JAX operation would compile a program of its own.
    first = problem
    candidates = start_points(options.starts, len(names))
    if TIME_SHIFT in names:
        held_scale = np.asarray(problem.scale).copy()
        held_scale[names.index(TIME_SHIFT)] = 0.0
        first = dataclasses.replace(problem, scale=jax.device_put(held_scale))
        candidates[:, names.index(TIME_SHIFT)] = 0.0
    # the starts' basins differ within the first seconds: screened there, at that cost
    window = first.windowed(min(windows[0], SCREEN_WINDOW))
    screened = screen_costs(candidates, window, solver)
    check_hopeful(screened, window, probe_cost(candidates, window, solver))
    order = choose_starts(screened, min(options.refine, options.starts))
    bar.set_postfix_str(f"{options.starts} starts screened, {len(order)} refined by {solver.name}")
    bar.update(1)
    refined = refine_over_windows(candidates[order], first, windows, solver, first is problem)
    if first is not problem:  # freed, from where the held stage ended (its shift still 0)
        refined = refine_over_windows(np.asarray(refined.theta), problem, windows[-1:], solver)
    return screened, order, jax.tree.map(np.asarray, refined)


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """What the best answer says: its standard errors, residuals, camera and verdict.

    Attributes:
        best: the row of the best refined start.
        loss: its cost (inf: every solve failed).
        values: ``(k,)`` the unknowns' values there.
        uncertainty: their standard errors and correlations.
        predicted: the simulated angles at the frames.
        rmse_deg, rmse_px: the residuals' RMS per angle, degrees, and per marker, px.
        camera: the camera as fitted (a pixel-space fit), else None.
        frame_cameras: a moving camera's camera per frame as fitted, else None.
        converged, reason: the verdict (:func:`~._verdict.verdict`).
        warnings: identifiability warnings.
    """

    best: int
    loss: float
    values: Float[np.ndarray, " k"]
    uncertainty: Uncertainty
    predicted: dict[str, np.ndarray]
    rmse_deg: dict[str, float]
    rmse_px: dict[str, float]
    camera: Camera | None
    converged: bool
    reason: str
    warnings: list[str]
    frame_cameras: Camera | None = None


def diagnose(posed: Posed, refined: Refined, options: FitOptions) -> Diagnosis:
    """The best answer's standard errors, residuals, camera, verdict and warnings."""
    observations, request, problem = posed.observations, posed.request, posed.problem
    costs = finite_costs(refined.cost)
    best = int(np.argmin(costs))
    theta = refined.theta[best]
    host = jax.tree.map(lambda leaf: np.asarray(leaf) if is_array(leaf) else leaf, problem)
    values = host.values(theta)
    spreads = systematic_spreads(posed.shutter, host, problem.kind)
    timestamps, carried = None, []
    if np.isfinite(costs[best]):  # the fit made again where the timestamps would put the frames
        timestamps, carried = timestamps_term(problem, theta, posed.shutter, options.solver)
    if timestamps is not None:  # in place of the linearised term
        spreads[TIMESTAMPS_TERM] = 0.0
    uncertainty = fit_uncertainty(
        refined.jacobian[best],
        refined.residuals[best],
        host.residual_frames(),
        problem.n_measured,
        host.scale,
        systematic=systematic_columns(refined.systematic[best], problem.kind),
        systematic_sd=spreads,
        frame_independent=FRAME_INDEPENDENT,
    )
    if timestamps is not None:
        uncertainty = with_systematic(uncertainty, timestamps, TIMESTAMPS_TERM)
    n = observations.n_frames  # the problem's frames are padded beyond this (masked)
    predicted = dict(zip(ANGLE_NAMES, refined.predicted[best][:, :n]))
    rmse = residual_rms_deg(observations, predicted)
    rmse_px, camera, frames = {}, None, None
    if problem.kind == "pixels":
        rmse_px = residual_rms_px(problem, refined.residuals[best])
        camera = numpy_camera(fitted_camera(theta, host), like=observations.camera)
        if host.pixels.path is not None:
            every = path_cameras(theta, host, fitted_camera(theta, host))
            frames = numpy_camera(camera_of_frame(every, slice(0, n)), like=observations.camera)
    checks = residual_checks(rmse, rmse_px, problem, request.sigma_deg, options.max_rmse_deg)
    converged, reason = verdict(
        bool(refined.succeeded[best]), bool(refined.out_of_budget[best]), costs[best], checks
    )
    hint = held_camera_hint(problem)
    if not converged and hint:
        reason += f" ({hint})"
    observed = [n for n in ANGLE_NAMES if observations.observed(n)]
    warnings = (
        identifiability_warnings(
            request.names,
            values,
            uncertainty.stderr,
            refined.jacobian[best],
            observed,
            request.requested,
        )
        + carried
    )
    return Diagnosis(
        best,
        float(costs[best]),
        values,
        uncertainty,
        predicted,
        rmse,
        rmse_px,
        camera,
        converged,
        reason,
        warnings,
        frames,
    )


def fit_result(
    posed: Posed,
    params: GyroParams,
    screened: Float[np.ndarray, " n"],
    order: Int[np.ndarray, " r"],
    refined: Refined,
    diagnosis: Diagnosis,
    method: str,
) -> FitResult:
    """The result of one model's fit, its tilt written with beta0 >= 0 (:func:`canonical_tilt`);
    its ``seconds`` and ``timings`` are left for the caller (``method``: the solver's name)."""
    request, problem, best = posed.request, posed.problem, diagnosis.best
    names, uncertainty = request.names, diagnosis.uncertainty
    host_x0, host_offset = np.asarray(problem.x0), np.asarray(problem.t_offset)
    x0, fitted_params, t_offset = assemble(names, diagnosis.values, host_x0, params, host_offset)
    values, corr, x0 = canonical_tilt(
        names, diagnosis.values, uncertainty.correlation, x0, posed.guess
    )
    index = {n: i for i, n in enumerate(names)}
    keep = [index[n] for n in request.requested]
    half = uncertainty.half_width(0.95)
    stderr = uncertainty.stderr
    return FitResult(
        names=request.requested,
        fitted={n: float(values[index[n]]) for n in request.requested},
        stderr={n: float(stderr[index[n]]) for n in request.requested},
        correlation=corr[np.ix_(keep, keep)],
        nuisance={
            n: {"value": float(values[index[n]]), "stderr": float(stderr[index[n]])}
            for n in request.nuisance
        },
        converged=bool(diagnosis.converged),
        reason=diagnosis.reason,
        loss=diagnosis.loss,
        rmse_deg=diagnosis.rmse_deg,
        iterations=int(refined.iterations[best]),
        seconds=0.0,
        warnings=diagnosis.warnings,
        initial={n: float(posed.guess[n]) for n in names},
        x0=np.asarray(x0),
        t_offset=float(t_offset),
        params=fitted_params,
        observations=posed.observations,
        predicted=diagnosis.predicted,
        method=method,
        starts=start_outcomes(screened, order, refined),
        sigma_deg=request.sigma_deg,
        uncertainty=uncertainty.report(request.requested, names),
        shutter=posed.shutter,
        exposure_s=posed.shutter.exposure_s,
        residual_kind=problem.kind,
        rmse_px=diagnosis.rmse_px,
        camera=diagnosis.camera,
        frame_cameras=diagnosis.frame_cameras,
        interval95={
            n: (float(values[index[n]] - half[index[n]]), float(values[index[n]] + half[index[n]]))
            for n in request.requested
        },
    )
