"""Refining starts: one start's least squares as a kept program, and the continuation windows a
long record is refined over.

The wrapped residuals of a many-turn record are full of local minima, so a long record is
fitted over its first seconds, then twice as much, and so on up to the whole, each window
starting where the last one's best answer ended (:func:`continuation_windows`,
:func:`refine_over_windows`). A window that only leads the next one's start is fitted to looser
tolerances (:data:`LEADING`): the same compiled program, its tolerances traced.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import numpy as np
from equinox import Module

from .._runtime.lazy import lazy_module
from .._runtime.programs import Program
from ._problem import FitProblem
from ._residuals import jacobian_by_parts, residuals
from ._solvers import LevenbergMarquardt, least_squares

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

# imported on first use: a run whose programs are exported never needs it
diffrax = lazy_module("diffrax")

CONTINUATION_SPAN = 8.0  # s: longer records are fitted over windows doubling up to the whole
FIRST_WINDOW = 2.0  # s: the first window of a continuation
# (ftol, xtol) of a stage that only leads the next one's start (a continuation window, the stage
# with the frames' times held): far below a standard error, and fewer iterations
LEADING = np.array([1e-4, 1e-4])


class Refined(Module):
    """Each refined start's answer, result, cost, Jacobian, residuals and predicted angles, and
    the residuals' derivatives with respect to what is held at assumed values
    (``systematic``, :data:`~._systematic.SYSTEMATIC_NAMES`: the shutter time and a shift of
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


def continuation_windows(span_s: float) -> list[float]:
    """The windows a record is fitted over: the whole, or for long records 2 s doubling up to it.

    Arguments:
        span_s: the record's length, s.

    Returns:
        The windows' lengths, s, the last the whole record.
    """
    windows = [span_s]
    if span_s > CONTINUATION_SPAN:
        while windows[0] > FIRST_WINDOW:
            windows.insert(0, windows[0] / 2)
    return windows


def finite_costs(costs: Float[np.ndarray, "*n"]) -> Float[np.ndarray, "*n"]:
    """Host costs, ``inf`` where a solve failed (NaN): never the best."""
    costs = np.asarray(costs)
    return np.where(np.isfinite(costs), costs, np.inf)


def solver_tolerances(solver) -> Float[np.ndarray, "2"]:
    """``(ftol, xtol)`` of gyrofit's Levenberg–Marquardt (its defaults for another solver, which
    does not use them)."""
    lm = solver if isinstance(solver, LevenbergMarquardt) else LevenbergMarquardt()
    return np.array([lm.ftol, lm.xtol])


def iteration_limit(solver):
    """The solver's own iteration limit, as the refine program takes it (on the device)."""
    return jax.device_put(np.int32(getattr(solver, "max_iterations", 0)))


def _refine_start(
    theta: Float[Array, " k"], problem: FitProblem, solver, budget=None, tolerances=None
) -> tuple:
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
            as :func:`~._starts.screen_costs` asks); traced, so one program serves every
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


def _refine_starts(thetas: Float[Array, "n k"], problem: FitProblem, solver) -> tuple:
    """Every row of ``thetas`` (``(n, k)`` scaled starts) refined by ``solver``, under
    ``jax.vmap``: a :class:`Refined` with a row per start (through the kernel). The fit itself
    refines each start alone (:data:`refine_start`)."""
    return jax.vmap(lambda theta: _refine_start(theta, problem, solver))(thetas)


# One start alone (the fit refines each distinct start so, beside the others on the processors:
# no batching of diffrax's loops), and every start of a batch together.
refine_start = Program("fit-refine-one", _refine_start, rebuild=lambda out: Refined(*out))
refine_starts = Program("fit-refine", _refine_starts, rebuild=lambda out: Refined(*out))


def refine_over_windows(
    thetas: Float[np.ndarray, "n k"], problem: FitProblem, windows, solver, last=True
) -> Refined:
    """The continuation: each window starts every start where the last window's best answer
    ended; the last window is the whole record. Each distinct start is refined once, on its own
    (:data:`refine_start`), beside the others on the processors: a start repeated
    (:func:`~._starts.choose_starts`) shares its answer.

    A window that only leads the next one's start is fitted to the :data:`LEADING` tolerances,
    the last to the solver's own, unless ``last`` is False (another stage follows: all lead).

    Arguments:
        thetas: ``(n, k)`` scaled starts.
        problem: the problem over the whole record.
        windows: the windows' lengths (:func:`continuation_windows`).
        solver: the solver choice.
        last: whether the last window is the fit's last stage.

    Returns:
        :class:`Refined` of host arrays, a row for each row of ``thetas``.
    """
    thetas = np.asarray(thetas)
    whole = iteration_limit(solver)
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
            best = int(np.argmin(finite_costs(refined.cost)))
            thetas = np.broadcast_to(np.asarray(refined.theta)[best], thetas.shape)
    return refined


def refine_on_each(
    theta: Float[np.ndarray, " k"], problems: list[FitProblem], solver, tolerances=None
) -> list[Refined]:
    """One start refined on each of several problems of one shape (parts of one record), side
    by side on the processors, each to the solver's own tolerances (or ``tolerances``, as
    :data:`LEADING`: the same compiled program).

    Returns:
        A :class:`Refined` of host arrays, one row, for each problem.
    """
    whole = iteration_limit(solver)
    own = jax.device_put(solver_tolerances(solver) if tolerances is None else tolerances)
    start = jax.device_put(np.asarray(theta))
    answers = refine_start.map((start, problem, solver, whole, own) for problem in problems)
    return [_rows([answer], np.zeros(1, int)) for answer in answers]


def refined_parts(
    problem: FitProblem, theta: Float[np.ndarray, " k"], parts, solver, tolerances=None
) -> list[tuple[np.ndarray, Refined] | None]:
    """Each problem of ``parts`` (the record's, masked, held or shifted; None: not fitted)
    refined from ``theta`` (:func:`refine_on_each`).

    Returns:
        ``[(values, refined) or None, ..]`` for each part (None: not fitted, or its solve
        failed): the values in physical units, as ``problem`` reads its unknowns, and the
        :class:`Refined` answer.
    """
    answers = iter(refine_on_each(theta, [p for p in parts if p is not None], solver, tolerances))
    out = []
    for part in parts:
        refined = next(answers) if part is not None else None
        if refined is None or not (
            np.isfinite(finite_costs(refined.cost)[0]) and refined.succeeded[0]
        ):
            out.append(None)
            continue
        values = np.asarray(problem.start) + np.asarray(part.scale) * refined.theta[0]
        out.append((values, refined))
    return out


def _rows(answers: list[Refined], row_of: Int[np.ndarray, " n"]) -> Refined:
    """One :class:`Refined` of host arrays whose row ``i`` is ``answers[row_of[i]]``."""
    return jax.tree.map(lambda *fields: np.stack(fields)[row_of], *answers)
