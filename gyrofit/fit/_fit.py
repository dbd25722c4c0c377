"""``fit``: initial conditions (and optionally physical parameters) from observed angles.

A short pipeline of stages, each a function of its own:

    validate the request -> a start from the data (:mod:`._initial`) -> the problem
    (:mod:`._problem`) -> several starts screened, each by its cost (periodic signals have local
    minima) -> the best few refined by the solver (:mod:`._solvers`), side by side, over
    growing windows for long records -> the best answer's standard errors (:mod:`._uncertainty`)
    -> the verdict (did it converge, do the residuals look like noise) -> the result.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any

import jax
import numpy as np
from equinox import Module, field, is_array
from tqdm.auto import tqdm

from .._constants import DEFAULT_FIT, RESIDUAL_KINDS, STATE_NAMES
from .._errors import InputError
from .._runtime.lazy import lazy_module
from .._runtime.programs import Program, announcing_new_programs, program_seconds
from ..camera import Camera
from ..model._params import GyroParams, load_params
from ..observations import ANGLE_NAMES, Observations, angle_difference
from ._initial import friction_evidence, initial_guess
from ._problem import DEFAULT_SIGMA_DEG, PIXEL_MARKERS, FitProblem, make_problem
from ._quantities import CAMERA_NAMES, TIME_SHIFT, assemble, check_quantity, parse_fit_names
from ._residuals import fitted_camera, jacobian_by_parts, residuals
from ._solvers import SOLVERS, LevenbergMarquardt, least_squares, result_message
from ._uncertainty import Uncertainty, fit_uncertainty, identifiability_warnings

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

# imported on first use: a run whose programs are exported never needs it
diffrax = lazy_module("diffrax")

# The ODE tolerances inside the fit: what the data need, no more. At 1e-6 Dopri8 moves no fitted
# value by more than 0.05 standard errors from a 1e-10 solve and computes in 0.63x the time of
# 1e-8 (experiments/fit_ode_accuracy.py; Tsit5 is slower at every tolerance that keeps the values).
FIT_RTOL = 1e-6
FIT_MAX_STEPS = 20_000
SCREEN_MARGIN = 10.0  # refine only screened starts within this factor of the best cost
CONTINUATION_SPAN = 8.0  # s: longer records are fitted over windows doubling up to the whole
FIRST_WINDOW = 2.0  # s: the first window of a continuation
# the progress bar while a first run makes the fit's program (tracing and compiling, seconds)
PREPARING = "compiling the fit (a first run only: kept for the next)"
SCREEN_WINDOW = 2.0  # s: the starts are screened on the record's first seconds, at most this
# (ftol, xtol) of a stage that only leads the next one's start (a continuation window, the stage
# with the frames' times held): the MuJoCo clip's held stage took 6 iterations instead of 11,
# and every fitted value moved by < 1e-6 of its standard error
LEADING = np.array([1e-4, 1e-4])
MIN_VALID_FRAMES = 10


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`fit`. Values are SI, angles in radians, named as in the CSVs.

    Attributes:
        names: the fitted quantities, in order.
        fitted, stderr: value and standard error of each fitted quantity.
        correlation: correlation matrix of the fitted quantities (order of ``names``).
        converged: whether the optimiser met its stopping test *and* the fit is plausible;
            ``reason`` says why not.
        reason: why it did or did not converge.
        loss: 1/2 sum of squared weighted residuals at the optimum.
        rmse_deg: residual RMS per observed angle, degrees.
        iterations: the solver's iterations for the best start (the last stage).
        seconds: wall time of the fit.
        warnings: identifiability and quality warnings.
        nuisance: unknowns fitted but not asked for (alpha0, gamma0): value and standard error.
        initial: the start of every unknown, from the data.
        x0: the full initial state used (fitted and fixed entries), at the release time.
        t_offset: the release time before the first frame, s.
        params: the gyroscope with any fitted parameters.
        observations: the data fitted.
        predicted: the fitted model's alpha, beta, gamma at the frames.
        method: the solver's name.
        starts: each start's screened cost and, if refined, its outcome.
        sigma_deg: the angles' expected noise (residual weights), degrees.
        exposure_s: the shutter time the simulation was averaged over, s.
        residual_kind: what was compared: ``pixels`` or ``angles``.
        rmse_px: residual RMS per marker, px (a pixel-space fit).
        camera: the camera as fitted (a pixel-space fit), else None.
        timings: where the seconds went: ``tracing``, ``lowering``, ``compiling``,
            ``cache_loading`` (making the programs) and ``computing`` (the rest), s.
        interval95: each fitted quantity's 95% interval ``(low, high)``.
        uncertainty: how the standard errors were made (:func:`uncertainty_summary`).
        shutter: what was known of the shutter and the frames' timestamps, and what was
            assumed (:class:`Shutter`).
        friction: which friction model was fitted and why (see :func:`fit`).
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
    observations: Observations
    predicted: dict[str, np.ndarray]
    method: str
    starts: list[dict[str, Any]]
    sigma_deg: dict[str, float]
    exposure_s: float = 0.0
    residual_kind: str = "angles"
    rmse_px: dict[str, float] = dataclasses.field(default_factory=dict)
    camera: Camera | None = None
    timings: dict[str, float] = dataclasses.field(default_factory=dict)
    interval95: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    uncertainty: dict[str, Any] = dataclasses.field(default_factory=dict)
    shutter: dict[str, Any] = dataclasses.field(default_factory=dict)
    friction: dict[str, Any] = dataclasses.field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The JSON document ``fit.json`` holds."""
        obs = self.observations
        return {
            "fitted": self.fitted,
            "stderr": self.stderr,
            "interval95": {n: list(v) for n, v in self.interval95.items()},
            "uncertainty": self.uncertainty,
            "shutter": self.shutter,
            "friction": self.friction,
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
            "timings_s": self.timings,
            "warnings": self.warnings,
            "nuisance": self.nuisance,
            "initial": self.initial,
            "x0": dict(zip(STATE_NAMES, map(float, self.x0))),
            "t_offset": self.t_offset,
            "method": self.method,
            "starts": self.starts,
            "sigma_deg": self.sigma_deg,
            "exposure_s": self.exposure_s,
            "residuals": self.residual_kind,
            "rmse_px": self.rmse_px,
            "camera": None if self.camera is None else self.camera.as_dict(),
            "n_frames": obs.n_frames,
            "n_valid": {n: int(obs.mask(n).sum()) for n in ANGLE_NAMES},
            "view": obs.view,
            "source": obs.source,
        }


class FitRequest(Module):
    """A validated request: the unknowns (asked for, then nuisance), the fixed values, weights,
    and what is compared (``pixels`` or ``angles``)."""

    requested: tuple[str, ...] = field(static=True)
    nuisance: tuple[str, ...] = field(static=True)
    fixed: dict = field(static=True)
    sigma_deg: dict = field(static=True)
    kind: str = field(static=True, default="angles")

    @property
    def names(self) -> tuple[str, ...]:
        return self.requested + self.nuisance


def residual_kind(observations: Observations, kind: str | None) -> str:
    """``pixels`` where the observations carry the camera and the tip's pixels, else ``angles``
    (or what is asked, checked)."""
    if kind is None:
        usable = observations.camera is not None and "tip" in observations.pixels
        return "pixels" if usable else "angles"
    if kind not in RESIDUAL_KINDS:
        raise InputError(f"residuals must be one of {', '.join(RESIDUAL_KINDS)}, got {kind!r}")
    return kind


def validate_request(
    observations: Observations,
    fit_names,
    fixed,
    sigma_deg,
    refine_start: bool,
    kind: str = "angles",
    fit_camera: bool | None = None,
    fit_time_shift: bool = False,
) -> FitRequest:
    """Check what is asked against the data (stage 1).

    Raises:
        InputError: an unknown or doubly given quantity, a bad weight, too little data.
    """
    requested = parse_fit_names(fit_names)
    fixed = dict(fixed or {})
    for name in fixed:
        check_quantity(name, "fix")
        if name in requested:
            raise InputError(f"{name} is both fitted and fixed")
    nuisance = ()
    if refine_start:
        # alpha0 and gamma0 come from the first frames; refined with the fit, one noisy first
        # frame neither biases it nor makes its standard errors look better than they are.
        nuisance = tuple(
            n
            for n in ("alpha", "gamma")
            if n not in requested and n not in fixed and (n == "alpha" or observations.observed(n))
        )
    if kind == "pixels":
        if fit_camera is None:  # the camera of a self-calibration is refined with the motion
            fit_camera = observations.metadata.get("calibration") == "self-calibrated"
        if fit_camera:
            nuisance += CAMERA_NAMES
    elif fit_camera:
        raise InputError("the camera can only be fitted in pixel space (residuals='pixels')")
    if fit_time_shift and "t_offset" not in requested and "t_offset" not in fixed:
        nuisance += (TIME_SHIFT,)
    sigma = {**DEFAULT_SIGMA_DEG, **(sigma_deg or {})}
    for name, value in sigma.items():
        if name not in ANGLE_NAMES or not value > 0:
            raise InputError(f"sigma for {name!r} must be a positive number of degrees")
    where = observations.source or "observations"
    n_alpha = int(observations.mask("alpha").sum())
    if n_alpha == 0:
        raise InputError(f"{where}: every frame is invalid (no alpha measured)")
    if n_alpha < MIN_VALID_FRAMES:
        raise InputError(
            f"{where}: only {n_alpha} valid frames with alpha; a fit needs at least "
            f"{MIN_VALID_FRAMES}"
        )
    n_measured = sum(int(observations.mask(n).sum()) for n in ANGLE_NAMES)
    n_unknowns = len(requested) + len(nuisance)
    if n_measured <= 2 * n_unknowns:
        raise InputError(
            f"{where}: {n_measured} measured angles are too few to fit {n_unknowns} unknowns"
        )
    return FitRequest(
        requested=requested, nuisance=nuisance, fixed=fixed, sigma_deg=sigma, kind=kind
    )


def start_points(n_starts: int, k: int, spread: float = 1.5) -> np.ndarray:
    """``n_starts`` scaled starts: the data-driven one (zeros) and a Halton spread around it."""
    if n_starts < 1:
        raise InputError(f"--starts must be >= 1, got {n_starts}")
    primes = [p for p in range(2, 200) if all(p % q for q in range(2, p))][:k]  # Halton bases
    if len(primes) < k:
        raise InputError(f"too many unknowns for the start design: {k}")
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


def continuation_windows(span_s: float) -> list[float]:
    """The windows a record is fitted over: the whole, or for long records 2 s doubling up to it.

    The wrapped residuals of a many-turn record are full of local minima, so long records are
    fitted over the first part, then twice as much, and so on, each stage starting where the
    last ended.
    """
    windows = [span_s]
    if span_s > CONTINUATION_SPAN:
        while windows[0] > FIRST_WINDOW:
            windows.insert(0, windows[0] / 2)
    return windows


def screen_costs(thetas, problem: FitProblem, solver=None) -> np.ndarray:
    """The cost at every start (stage 3), each from the refine program (:data:`refine_start`,
    gyrofit's Levenberg–Marquardt) allowed its start's evaluation alone, the starts side by side
    on the processors (:meth:`~gyrofit._runtime.programs.Program.map`). One compiled program
    then serves both stages. The screen's own program (one batched forward solve) cost a first
    run 4-5 s more to trace and compile, and a second run 0.14 s of CPU to load, against the
    0.1-0.15 s that eight differentiated evaluations add to computing (the MuJoCo clip, 2
    processors).

    Arguments:
        thetas: ``(n, k)`` scaled starts.
        problem: the problem (windowed as the first stage fits it).
        solver: the fit's solver: its program where it is gyrofit's Levenberg–Marquardt, else
            that solver's default.

    Returns:
        ``(n,)`` host costs (inf where the start's solve failed).
    """
    lm = solver if isinstance(solver, LevenbergMarquardt) else LevenbergMarquardt()
    first_only = jax.device_put(np.int32(1))
    own = jax.device_put(solver_tolerances(solver))  # (unused at one evaluation: one program)
    answers = refine_start.map(
        (jax.device_put(theta), problem, lm, first_only, own) for theta in thetas
    )
    costs = np.array([np.asarray(answer.cost) for answer in answers], dtype=float)
    return np.where(np.isfinite(costs), costs, np.inf)


def solver_tolerances(solver) -> np.ndarray:
    """``(ftol, xtol)`` of gyrofit's Levenberg–Marquardt (its defaults for another solver, for
    which :data:`refine_start` ignores them)."""
    lm = solver if isinstance(solver, LevenbergMarquardt) else LevenbergMarquardt()
    return np.array([lm.ftol, lm.xtol])


def choose_starts(screened: np.ndarray, refine: int) -> np.ndarray:
    """The indices of the starts to refine: the ``refine`` best, where those far worse than the
    best (another basin; refining them only makes the batch wait) repeat the best."""
    if refine < 1:
        raise InputError(f"refine must be >= 1, got {refine}")
    order = np.argsort(np.where(np.isfinite(screened), screened, np.inf))[:refine]
    far = screened[order] > SCREEN_MARGIN * screened[order[0]]
    return np.where(far, order[0], order)


class Refined(Module):
    """Each refined start's answer, result, cost, Jacobian, residuals and predicted angles, and
    the residuals' derivatives with respect to what is held at assumed values
    (``systematic``, :data:`SYSTEMATIC_NAMES`: the shutter time and a shift of
    the frames' times, per second; in a pixel fit also the markers' positions on the toy, per
    metre). A leading axis of starts where several are refined together."""

    theta: Float[Array, "*starts k"]
    iterations: Int[Array, "*starts"]
    succeeded: Bool[Array, "*starts"]
    out_of_budget: Bool[Array, "*starts"]
    cost: Float[Array, "*starts"]
    jacobian: Float[Array, "*starts m k"]
    residuals: Float[Array, "*starts m"]
    predicted: Float[Array, "*starts 3 n"]
    systematic: Float[Array, "*starts m q"]


def _refine_start(theta, problem: FitProblem, solver, budget=None, tolerances=None) -> tuple:
    """One start ``theta`` refined by ``solver``, with what the answer needs: the fields of a
    :class:`Refined`, in order (through the kernel).

    gyrofit's Levenberg–Marquardt is handed the residuals with their Jacobian
    (:func:`~._residuals.jacobian_by_parts`) and hands back their evaluation at its answer, so
    the program holds one differentiated ODE solve; other solvers' answers are evaluated once
    more.

    Arguments:
        theta: ``(k,)`` scaled start.
        problem: the problem.
        solver: the solver choice (:mod:`._solvers`).
        budget: an integer array, the Jacobian evaluations allowed to gyrofit's
            Levenberg–Marquardt within its ``max_iterations`` (1: the start's evaluation alone,
            as :func:`screen_costs` asks); traced, so one program serves every
            budget. None (default): ``max_iterations``. Other solvers run to their own limit.
        tolerances: an array ``(ftol, xtol)`` for gyrofit's Levenberg–Marquardt instead of its
            own (looser for a stage that only leads the next one's start: :data:`LEADING`);
            traced, like ``budget``. None (default): the solver's own.
    """

    def evaluated_by_parts(theta):
        # the Jacobian, the residuals, and beside them the fitted angles and the derivatives
        # in SYSTEMATIC_NAMES
        return jacobian_by_parts(theta, problem, diffrax.ForwardMode())

    def plain(theta):  # (under reverse mode, the aux would be differentiated too)
        return residuals(theta, problem, solver.adjoint)

    outcome = least_squares(solver, theta, plain, evaluated_by_parts, budget, tolerances)
    if outcome.evaluation is None:  # a solver that keeps none: one more evaluation
        jacobian, r, (angles, systematic) = evaluated_by_parts(outcome.theta)
    else:
        jacobian, r, (angles, systematic) = outcome.evaluation
    refined = Refined(
        theta=outcome.theta,
        iterations=outcome.iterations,
        succeeded=outcome.succeeded,
        out_of_budget=outcome.out_of_budget,
        cost=0.5 * r @ r,
        jacobian=jacobian,
        residuals=r,
        predicted=angles,
        systematic=systematic,
    )
    return tuple(jax.tree.leaves(refined))


def _refine_starts(thetas, problem: FitProblem, solver) -> tuple:
    """Every row of ``thetas`` (``(n, k)`` scaled starts) refined by ``solver``, under
    ``jax.vmap``: a :class:`Refined` with a row per start (through the kernel). The fit itself
    refines each start alone (:data:`refine_start`)."""
    return jax.vmap(lambda theta: _refine_start(theta, problem, solver))(thetas)


# One start alone (the fit refines each distinct start so, beside the others on the processors:
# no batching of diffrax's loops), and every start of a batch together.
refine_start = Program("fit-refine-one", _refine_start, rebuild=lambda out: Refined(*out))
refine_starts = Program("fit-refine", _refine_starts, rebuild=lambda out: Refined(*out))


def refine_over_windows(thetas, problem: FitProblem, windows, solver, last=True) -> Refined:
    """The continuation (stage 4): each window starts every start where the last window's best
    answer ended; the last window is the whole record. Each distinct start is refined once, on
    its own (:data:`refine_start`), beside the others on the processors: a start repeated
    (:func:`choose_starts`) shares its answer.

    A window that only leads the next one's start is fitted to the :data:`LEADING` tolerances,
    the last to the solver's own, unless ``last`` is False (another stage follows: all lead).

    Returns:
        :class:`Refined` of host arrays, a row for each row of ``thetas``.
    """
    thetas = np.asarray(thetas)
    whole = jax.device_put(np.int32(getattr(solver, "max_iterations", 0)))  # (its own limit)
    leading, own = (jax.device_put(t) for t in (LEADING, solver_tolerances(solver)))
    for stage, limit in enumerate(windows):
        distinct, row_of = np.unique(thetas, axis=0, return_inverse=True)
        windowed = problem.windowed(limit)
        tolerances = own if last and stage + 1 == len(windows) else leading
        answers = refine_start.map(
            (jax.device_put(theta), windowed, solver, whole, tolerances) for theta in distinct
        )
        refined = _rows(answers, row_of.ravel())
        if stage + 1 < len(windows):
            costs = np.asarray(refined.cost)
            best = int(np.argmin(np.where(np.isfinite(costs), costs, np.inf)))
            thetas = np.broadcast_to(np.asarray(refined.theta)[best], thetas.shape)
    return refined


def _rows(answers: list[Refined], row_of: np.ndarray) -> Refined:
    """One :class:`Refined` of host arrays whose row ``i`` is ``answers[row_of[i]]``."""
    return jax.tree.map(lambda *fields: np.stack(fields)[row_of], *answers)


def residual_rms_deg(observations: Observations, predicted: dict) -> dict[str, float]:
    """The RMS of each observed angle's residual, degrees."""
    rmse = {}
    for name in ANGLE_NAMES:
        mask = observations.mask(name)
        if mask.any():
            diff = angle_difference(name, predicted[name][mask], getattr(observations, name)[mask])
            rmse[name] = float(np.degrees(np.sqrt(np.mean(diff**2))))
    return rmse


def residual_rms_px(problem: FitProblem, refined_residuals) -> dict[str, float]:
    """The RMS of each marker's pixel residual (a pixel-space fit), px."""
    data = problem.pixels
    r = np.asarray(refined_residuals).reshape(len(PIXEL_MARKERS), -1, 2)
    sigma, mask = np.asarray(data.sigma), np.asarray(data.mask)
    return {
        name: float(np.sqrt(np.mean(np.sum(r[i][mask[i]] ** 2, axis=1))) * sigma[i])
        for i, name in enumerate(PIXEL_MARKERS)
        if mask[i].any()
    }


def stage_timings(total_s: float, programs_before: dict[str, float]) -> dict[str, float]:
    """``total_s`` split into making programs (by kind, since ``programs_before``) and the rest."""
    spent = {k: v - programs_before[k] for k, v in program_seconds().items()}
    return {**spent, "computing": max(total_s - sum(spent.values()), 0.0), "total": total_s}


def canonical_tilt(names, values, corr, x0, guess):
    """The same motion written with beta0 >= 0.

    ``Rz(a) Rx(b) Rz(g)`` equals ``Rz(a + pi) Rx(-b) Rz(g + pi)``, so a fit may land on the
    mirror form with beta0 < 0 (seen from a low side view); it is the same toy, and it is
    reported as alpha0 + pi, -beta0, gamma0 + pi, -beta_dot0. The rates alpha_dot, gamma_dot
    and delta_dot are unchanged; the correlations of beta0 and beta_dot0 change sign. Only done
    where alpha0 and gamma0 are fitted too (otherwise a value the user held would move).

    Returns:
        ``(values, corr, x0)``, unchanged where beta0 >= 0.
    """
    index = {n: i for i, n in enumerate(names)}
    if not {"alpha", "beta", "gamma"} <= index.keys() or values[index["beta"]] >= 0:
        return values, corr, x0
    values, corr, x0 = np.array(values), np.array(corr), np.array(x0)
    for name in ("alpha", "gamma"):
        turned = values[index[name]] + np.pi
        # the turn that keeps the angle nearest its start (the first frames' value)
        values[index[name]] = turned - 2 * np.pi * np.round((turned - guess[name]) / (2 * np.pi))
        x0[STATE_NAMES.index(name)] = values[index[name]]
    flip = np.ones(len(names))
    for name in ("beta", "beta_dot"):
        x0[STATE_NAMES.index(name)] *= -1
        if name in index:
            values[index[name]] *= -1
            flip[index[name]] = -1
    return values, corr * np.outer(flip, flip), x0


def verdict(succeeded: bool, out_of_budget: bool, cost: float, checks: dict):
    """``(converged, reason)``: the solver's test passed, the cost is finite, and every residual
    RMS is within its limit (``checks``: name -> (value, limit, unit))."""
    if not np.isfinite(cost):
        return False, "every start failed: the simulation did not finish for any of them"
    reason = result_message(succeeded, out_of_budget)
    if not succeeded:
        return False, reason
    for name, (value, limit, unit) in checks.items():
        if value > limit:
            return False, (
                f"{name} residual RMS {value:.2f} {unit} exceeds {limit:.3g} {unit}: a wrong "
                "basin or a model/data mismatch"
            )
    return True, reason


@dataclasses.dataclass(frozen=True)
class Shutter:
    """The shutter time and where a frame's timestamp lies in its exposure: known, or assumed
    with a spread that the error bars carry.

    Attributes:
        exposure_s: the shutter time the model averages each frame over, s.
        exposure_sd_s: its standard deviation (0: known).
        time_shift_s: added to every frame's time (a timestamp at the opening of an exposure
            marks a moment half the exposure before its middle).
        time_shift_sd_s: its standard deviation (0: known).
        exposure_from, timestamps_from: where each came from, in words (for fit.json).
    """

    exposure_s: float
    exposure_sd_s: float
    time_shift_s: float
    time_shift_sd_s: float
    exposure_from: str
    timestamps_from: str

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


TIMESTAMPS = ("middle", "opening")
# What the error bars carry beside the noise, in the order of Refined.systematic's columns.
# The tip's along the axis; the ring marker's every way (a shift across the axis moves the tip's
# seen centre with the frame's spin, which MuJoCo's renders did not show).
MARKER_AXES = ("markers/tip_z", "markers/ring_x", "markers/ring_y", "markers/ring_z")
SYSTEMATIC_NAMES = {"angles": ("shutter", "timestamps"), "pixels": ("shutter", "timestamps")}
SYSTEMATIC_NAMES["pixels"] += tuple(f"markers/{m}_{axis}" for m in PIXEL_MARKERS for axis in "xyz")
# A sticker's seen centre is not its centre: shading, blur through a camera's tone curve and the
# ring's edge shift it. On MuJoCo's renders (experiments/coverage.py) the tip's seen track lay
# 0.04-0.15 px outside its true one and the ring marker's 0.06-0.26 px, the same over a whole
# record, so no noise model sees it: each marker's body position is uncertain by this much
# (in pixels at its depth), in each direction.
MARKER_BIAS_PX = {"tip": 0.15, "ring": 0.3}
FRICTION_MODES = ("auto", "on", "off")
FRICTION_NAMES = ("bearing_damping", "pivot_damping")


def shutter_of(observations: Observations, exposure_s, timestamps) -> Shutter:
    """What the fit assumes of the shutter (stage 1b).

    The recording's own exposure (a sidecar's) is known, and its timestamps mark the middle of
    each exposure (as :class:`~gyrofit.observations.Observations` defines). A shutter time given
    by the caller is known, but a real camera does not say where its timestamp lies: the
    middle is assumed with a spread of half the exposure (which :func:`fit` replaces by fitting
    the frames' times, nuisance ``time_shift``, where it can). With neither, the
    exposure is taken as half the frame interval (the middle of what a camera can do) and its
    spread over 0 .. 1 frame interval, uniform, goes into the error bars.
    """
    if timestamps is not None and timestamps not in TIMESTAMPS:
        raise InputError(f"timestamps must be one of {', '.join(TIMESTAMPS)}, got {timestamps!r}")
    t = observations.t
    interval = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if exposure_s is not None:
        exposure, exposure_sd, source = float(exposure_s), 0.0, "given"
    elif observations.exposure_s is not None:
        exposure, exposure_sd = float(observations.exposure_s), 0.0
        source = "the recording's"
        timestamps = "middle" if timestamps is None else timestamps
    else:
        exposure, exposure_sd = 0.5 * interval, interval / math.sqrt(12.0)
        source = "unknown: half the frame interval assumed, 0 .. 1 interval in the error bars"
    if timestamps == "middle":
        shift, shift_sd, when = 0.0, 0.0, "the middle of each exposure"
    elif timestamps == "opening":
        shift, shift_sd, when = 0.5 * exposure, 0.0, "the opening of each exposure"
    else:
        # the middle assumed; the opening (half the longest exposure later) is as likely
        longest = exposure if exposure_sd == 0 else interval
        shift, shift_sd = 0.0, 0.5 * longest / math.sqrt(3.0)
        when = "unknown: the middle of each exposure assumed, the opening in the error bars"
    return Shutter(exposure, exposure_sd, shift, shift_sd, source, when)


def systematic_spreads(shutter: Shutter, problem: FitProblem, kind: str) -> dict[str, float]:
    """The standard deviation of each of ``SYSTEMATIC_NAMES[kind]``: the shutter's and the
    timestamps' (:class:`Shutter`), and each marker's body position, ``MARKER_BIAS_PX`` at the
    scale of its depth in the camera."""
    spreads = {"shutter": shutter.exposure_sd_s, "timestamps": shutter.time_shift_sd_s}
    if kind == "pixels":
        camera = problem.pixels.camera
        focal = float(np.asarray(camera.K)[0, 0])
        for i, marker in enumerate(PIXEL_MARKERS):
            upright = np.asarray(camera.R) @ np.asarray(problem.pixels.body)[i]
            depth = float(upright[2] + np.asarray(camera.t)[2])
            for axis in "xyz":  # every axis has a column; those not in MARKER_AXES held known
                name = f"markers/{marker}_{axis}"
                spread = MARKER_BIAS_PX[marker] * depth / focal
                spreads[name] = spread if name in MARKER_AXES else 0.0
    return spreads


def uncertainty_summary(uncertainty: Uncertainty, names, index) -> dict[str, Any]:
    """How the standard errors were made, for fit.json."""
    return {
        "method": "sandwich over frames: Newey-West (Bartlett) long-run covariance of the "
        "per-frame scores, plus systematic terms (the shutter, the timestamps, the markers' "
        "seen centres)",
        "bandwidth_frames": uncertainty.bandwidth_frames,
        "dof": uncertainty.dof,
        "stderr_white": {n: float(uncertainty.stderr_white[index[n]]) for n in names},
        "stderr_noise": {n: float(uncertainty.stderr_noise[index[n]]) for n in names},
        "stderr_systematic": {
            part: {n: float(shift[index[n]]) for n in names}
            for part, shift in uncertainty.stderr_systematic.items()
        },
    }


# fit()'s settings that fit_model() takes as they are (fit() keeps the friction choice)
FIT_OPTIONS = (
    "starts", "refine", "solver", "sigma_deg", "max_rmse_deg", "refine_start", "exposure_s",
    "rtol", "atol", "ode_solver", "residuals", "fit_camera", "sigma_px", "timestamps", "progress",
)  # fmt: skip


def fit_model(
    observations: Observations,
    params: GyroParams | None,
    fit_names,
    fixed: dict[str, float] | None,
    options: dict[str, Any],
) -> FitResult:
    """One model fitted: :func:`fit` without the choice of a friction model (``options``: the
    rest of its arguments, by the names in ``FIT_OPTIONS``)."""
    starts, refine, solver, sigma_deg, max_rmse_deg, refine_start, exposure_s = (
        options[n] for n in FIT_OPTIONS[:7]
    )
    rtol, atol, ode_solver, residuals, fit_camera, sigma_px, timestamps, progress = (
        options[n] for n in FIT_OPTIONS[7:]
    )
    t_start, programs_before = time.perf_counter(), program_seconds()
    params = load_params() if params is None else params
    solver = LevenbergMarquardt() if solver is None else solver
    if not isinstance(solver, tuple(SOLVERS.values())):
        raise InputError(
            "solver must be gyrofit.fit.LevenbergMarquardt(), OptimistixLevenbergMarquardt() or "
            f"LBFGS(), got {solver!r}"
        )
    kind = residual_kind(observations, residuals)
    shutter = shutter_of(observations, exposure_s, timestamps)
    request = validate_request(
        observations,
        fit_names,
        fixed,
        sigma_deg,
        refine_start,
        kind,
        fit_camera,
        fit_time_shift=shutter.time_shift_sd_s > 0,
    )
    if TIME_SHIFT in request.nuisance:  # estimated, its spread no longer a systematic term
        shutter = dataclasses.replace(
            shutter,
            time_shift_sd_s=0.0,
            timestamps_from="unknown: the frames' times against the release fitted "
            "(nuisance time_shift)",
        )
    if exposure_s is not None:
        observations = observations.replace(exposure_s=float(exposure_s))  # checked there
    exposure = shutter.exposure_s
    bar = tqdm(total=3, desc="fit", unit="stage", disable=not progress, leave=False)

    guess = initial_guess(observations, params, request.fixed)
    guess.update({n: 0.0 for n in CAMERA_NAMES})  # the camera's unknowns move from its start
    guess[TIME_SHIFT] = 0.0
    names = request.names
    problem = make_problem(
        observations,
        params,
        names,
        guess,
        request.sigma_deg,
        exposure,
        rtol,
        atol,
        FIT_MAX_STEPS,
        kind,
        sigma_px,
        ode_solver,
        exposure_uncertain=shutter.exposure_sd_s > 0,
        time_shift=shutter.time_shift_s,
    )
    windows = continuation_windows(float(observations.t[-1] - observations.t[0]))
    # The host side stays in NumPy: each eager JAX operation would compile a program of its own.
    first = problem
    candidates = start_points(starts, len(names))
    if TIME_SHIFT in names:
        # Solved first with the frames' times held, then freed from there: freed from the
        # start, a side view's shift wanders while the motion is still far off (to a minimum
        # 10x worse in cost, the first frames before the release). Held by a zero scale, not
        # by dropping it: both stages are then one compiled program.
        held_scale = np.asarray(problem.scale).copy()
        held_scale[names.index(TIME_SHIFT)] = 0.0
        first = dataclasses.replace(problem, scale=jax.device_put(held_scale))
        candidates[:, names.index(TIME_SHIFT)] = 0.0
    # (the seconds a first run waits are named: the program is made once, then kept)
    with announcing_new_programs(lambda _: bar.set_postfix_str(PREPARING)):
        # the starts' basins differ within the first seconds: screened there, at that cost
        window = first.windowed(min(windows[0], SCREEN_WINDOW))
        screened = screen_costs(candidates, window, solver)
        order = choose_starts(screened, min(refine, starts))
        bar.set_postfix_str(f"{starts} starts screened, {len(order)} refined by {solver.name}")
        bar.update(1)
        refined = refine_over_windows(candidates[order], first, windows, solver, first is problem)
        if first is not problem:  # freed, from where the held stage ended (its shift still 0)
            last = windows[-1:]
            refined = refine_over_windows(np.asarray(refined.theta), problem, last, solver)
    refined = jax.tree.map(np.asarray, refined)
    bar.update(1)

    costs = np.asarray(refined.cost)
    costs = np.where(np.isfinite(costs), costs, np.inf)
    best = int(np.argmin(costs))
    theta = refined.theta[best]
    host = jax.tree.map(lambda leaf: np.asarray(leaf) if is_array(leaf) else leaf, problem)
    values = host.values(theta)
    jacobian = refined.jacobian[best]
    uncertainty = fit_uncertainty(
        jacobian,
        refined.residuals[best],
        host.residual_frames(),
        problem.n_measured,
        host.scale,
        systematic=refined.systematic[best],
        systematic_sd=systematic_spreads(shutter, host, kind),
    )
    stderr, corr = uncertainty.stderr, uncertainty.correlation
    n = observations.n_frames  # the problem's frames are padded beyond this (masked)
    predicted = dict(zip(ANGLE_NAMES, refined.predicted[best][:, :n]))
    rmse = residual_rms_deg(observations, predicted)
    sigma = request.sigma_deg
    # Each residual against its own noise: alpha's limit, scaled by the noise.
    per_noise = max_rmse_deg / sigma["alpha"]
    rmse_px, camera = {}, None
    if kind == "pixels":
        rmse_px = residual_rms_px(problem, refined.residuals[best])
        sigma_of = dict(zip(PIXEL_MARKERS, np.asarray(problem.pixels.sigma).tolist()))
        checks = {f"{m} pixel": (v, per_noise * sigma_of[m], "px") for m, v in rmse_px.items()}
        camera = numpy_camera(fitted_camera(theta, host), like=observations.camera)
    else:
        checks = {n: (v, per_noise * sigma[n], "deg") for n, v in rmse.items()}
    succeeded = np.asarray(refined.succeeded)
    converged, reason = verdict(
        bool(succeeded[best]), bool(np.asarray(refined.out_of_budget)[best]), costs[best], checks
    )
    observed = [n for n in ANGLE_NAMES if observations.observed(n)]
    warnings = identifiability_warnings(
        names, values, stderr, corr, jacobian, observed, request.requested
    )
    x0, fitted_params, t_offset = assemble(names, values, host.x0, params, host.t_offset)
    values, corr, x0 = canonical_tilt(names, values, corr, x0, guess)
    bar.update(1)
    bar.close()

    index = {n: i for i, n in enumerate(names)}
    keep = [index[n] for n in request.requested]
    half = uncertainty.half_width(0.95)
    iterations = np.asarray(refined.iterations)
    refined_at = {int(i): j for j, i in enumerate(order)}
    return FitResult(
        names=request.requested,
        fitted={n: float(values[index[n]]) for n in request.requested},
        stderr={n: float(stderr[index[n]]) for n in request.requested},
        correlation=corr[np.ix_(keep, keep)],
        nuisance={
            n: {"value": float(values[index[n]]), "stderr": float(stderr[index[n]])}
            for n in request.nuisance
        },
        converged=bool(converged),
        reason=reason,
        loss=float(costs[best]),
        rmse_deg=rmse,
        iterations=int(iterations[best]),
        seconds=time.perf_counter() - t_start,
        timings=stage_timings(time.perf_counter() - t_start, programs_before),
        warnings=warnings,
        initial={n: float(guess[n]) for n in names},
        x0=np.asarray(x0),
        t_offset=float(t_offset),
        params=fitted_params,
        observations=observations,
        predicted=predicted,
        method=solver.name,
        starts=[
            {
                "start": i,
                "screened_cost": float(screened[i]),
                "refined": i in refined_at,
                **(
                    {
                        "cost": float(costs[refined_at[i]]),
                        "converged": bool(succeeded[refined_at[i]]),
                        "iterations": int(iterations[refined_at[i]]),
                    }
                    if i in refined_at
                    else {}
                ),
            }
            for i in range(starts)
        ],
        sigma_deg=request.sigma_deg,
        exposure_s=exposure,
        residual_kind=kind,
        rmse_px=rmse_px,
        camera=camera,
        interval95={
            n: (float(values[index[n]] - half[index[n]]), float(values[index[n]] + half[index[n]]))
            for n in request.requested
        },
        uncertainty=uncertainty_summary(uncertainty, request.requested, index),
        shutter=shutter.as_dict(),
    )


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

    By default beta0, gamma_dot0 and delta_dot0 are fitted (the study's tuned quantities); alpha0
    comes from the first valid observations, gamma0 from the first ring observations (0 if none),
    and alpha_dot0 = beta_dot0 = 0 (the study's constraints: released without precession or
    wobble). With ``refine_start`` (default) alpha0 and gamma0 are refined with the fit as
    nuisance unknowns, reported under ``nuisance``. Any state entry, ``t_offset`` (release
    before the first frame), ``L``, ``bearing_damping`` and ``pivot_damping`` can be fitted too.

    Arguments:
        observations: the measured angles (:func:`gyrofit.vision.extract`,
            :func:`gyrofit.observations.read_observations`).
        params: the gyroscope; default :func:`gyrofit.load_params` ().
        fit_names: the quantities to fit (names as in the CSVs).
        fixed: values for unfitted quantities that override the defaults above.
        friction: ``auto`` (default): where the recording shows friction (the precession rate
            or the frame's spin drifting, :func:`~gyrofit.fit._initial.friction_evidence`) or
            the frictionless fit fails its checks, the bearing's and the ball joint's damping
            are fitted too, and kept if that fit passes the same checks; ``on``: always fitted;
            ``off``: never. Naming a damping in ``fit_names`` or ``fixed`` decides it.
        starts: number of starts; each one's cost is screened (:func:`screen_costs`) and the
            best ``refine`` of them are optimised, each alone, side by side on the processors
            (:meth:`gyrofit._runtime.programs.Program.map`).
        refine: how many screened starts to optimise.
        solver: :class:`LevenbergMarquardt` (default), :class:`OptimistixLevenbergMarquardt` or
            :class:`LBFGS`.
        sigma_deg: expected measurement noise per angle (weights), degrees.
        max_rmse_deg: a fit whose alpha residual RMS exceeds this is reported as not converged;
            so is one whose beta or gamma RMS exceeds it scaled by ``sigma_deg[name] /
            sigma_deg["alpha"]`` (with the defaults 1.8 deg and 12 deg).
        refine_start: also fit alpha0 (and gamma0, if the ring is observed) as nuisance unknowns
            unless they are fitted or fixed already.
        exposure_s: the camera's shutter time, s (default ``observations.exposure_s``, which a
            rendered recording's sidecar gives): each frame is compared with the simulation
            averaged over it; 0 compares instants. Unknown (neither), half the frame interval
            is assumed and the error bars carry the range 0 .. 1 interval (:func:`shutter_of`).
        rtol, atol: ODE tolerances inside the fit.
        ode_solver: the diffrax solver inside the fit (default ``diffrax.Dopri8()``).
        residuals: ``pixels`` (compare the markers' projected positions with their pixels;
            needs the observations' camera) or ``angles``; default pixels where the observations
            carry the camera (as :func:`gyrofit.vision.extract` gives them), else angles.
        fit_camera: fit the camera's unknowns with the motion (pixels only); default where the
            camera was estimated from the video itself.
        sigma_px: the markers' expected pixel noise, ``{"tip": .., "ring": ..}`` (weights).
        timestamps: where a frame's time lies in its exposure, ``middle`` or ``opening``;
            default ``middle`` for the recording's own exposure, else unknown (the middle
            assumed, the opening in the error bars).
        progress: show a progress bar.

    Returns:
        A :class:`FitResult`; check ``converged`` and ``warnings``; ``friction`` says which
        friction model was fitted and why.
    """
    t_start, programs_before = time.perf_counter(), program_seconds()
    requested = parse_fit_names(fit_names)
    if friction not in FRICTION_MODES:
        raise InputError(f"friction must be one of {', '.join(FRICTION_MODES)}, got {friction!r}")
    options = {
        "starts": starts, "refine": refine, "solver": solver, "sigma_deg": sigma_deg,
        "max_rmse_deg": max_rmse_deg, "refine_start": refine_start, "exposure_s": exposure_s,
        "rtol": rtol, "atol": atol, "ode_solver": ode_solver, "residuals": residuals,
        "fit_camera": fit_camera, "sigma_px": sigma_px, "timestamps": timestamps,
        "progress": progress,
    }  # fmt: skip
    assert tuple(options) == FIT_OPTIONS
    named = [n for n in FRICTION_NAMES if n in requested or n in (fixed or {})]
    damped_names = requested + tuple(n for n in FRICTION_NAMES if n not in requested)
    if named or friction == "off":
        result = fit_model(observations, params, requested, fixed, options)
        why = f"named: {', '.join(named)}" if named else "friction='off'"
        return _with_friction(result, {"mode": friction, "why": why}, t_start, programs_before)
    if friction == "on":
        result = fit_model(observations, params, damped_names, fixed, options)
        report = {"mode": "on", "why": "friction='on'"}
        return _with_friction(result, report, t_start, programs_before)
    evidence = friction_evidence(observations)
    plain = fit_model(observations, params, requested, fixed, options)
    report = {"mode": "auto", "evidence": evidence}
    if evidence["precession_drift"] is None:  # too short to tell friction from the start
        report["why"] = evidence["why"]
        return _with_friction(plain, report, t_start, programs_before)
    if plain.converged and not evidence["shows_friction"]:
        report["why"] = f"no sign of friction ({evidence['why']}); the frictionless fit holds"
        return _with_friction(plain, report, t_start, programs_before)
    report["why"] = (
        evidence["why"]
        if evidence["shows_friction"]
        else f"the frictionless fit failed its checks ({plain.reason})"
    )
    report["frictionless_fit"] = {
        "converged": plain.converged,
        "reason": plain.reason,
        "loss": plain.loss,
    }
    damped = fit_model(observations, params, damped_names, fixed, options)
    # Model selection stays honest: the friction model is kept only if it passes the same
    # checks, and a frictionless fit that passed is not replaced by one that did not, nor by
    # one whose dampings are both indistinguishable from 0.
    significant = [n for n in FRICTION_NAMES if _excludes_zero(damped.interval95[n])]
    if damped.converged and plain.converged and not significant:
        report["friction_fit"] = {
            "converged": True,
            "why_not_kept": "neither damping's 95% interval excludes 0",
            "interval95": {n: list(damped.interval95[n]) for n in FRICTION_NAMES},
        }
        return _with_friction(plain, report, t_start, programs_before)
    if damped.converged or (not plain.converged and damped.loss < plain.loss):
        return _with_friction(damped, report, t_start, programs_before)
    plain = dataclasses.replace(
        plain,
        warnings=plain.warnings
        + [
            f"friction suspected ({report['why']}) but the fit with friction did not pass: "
            f"{damped.reason}"
        ],
    )
    report["friction_fit"] = {"converged": damped.converged, "reason": damped.reason}
    return _with_friction(plain, report, t_start, programs_before)


def _excludes_zero(interval) -> bool:
    low, high = interval
    return bool(low > 0 or high < 0)


def _with_friction(result: FitResult, report: dict, t_start, programs_before) -> FitResult:
    """``result`` with the friction model's report (what was fitted, how significant) and the
    seconds of every fit it took."""
    fitted = [n for n in FRICTION_NAMES if n in result.fitted]
    report = {**report, "fitted": fitted}
    for name in fitted:
        report.setdefault("significant", {})[name] = _excludes_zero(result.interval95[name])
    total = time.perf_counter() - t_start
    return dataclasses.replace(
        result,
        friction=report,
        seconds=total,
        timings=stage_timings(total, programs_before),
    )


def numpy_camera(camera: Camera, like: Camera) -> Camera:
    """A fitted camera of JAX arrays as one of NumPy arrays (for files and reports), with the
    image size and view name of ``like`` (the problem's camera carries none: see
    :func:`~gyrofit.fit._problem.pixel_data`)."""
    return Camera(
        K=np.asarray(camera.K, float),
        R=np.asarray(camera.R, float),
        t=np.asarray(camera.t, float),
        dist=np.asarray(camera.dist, float),
        width=like.width,
        height=like.height,
        view=like.view,
    )
