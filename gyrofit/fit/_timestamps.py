"""The timestamps' unknown place in the exposure, carried in the error bars by refitting.

A frame's time may mark the middle of its exposure, its opening or its close, and a camera does
not say which. The fit assumes the middle; anything from the opening to the close is as likely,
a shift of the frames' times up to half the longest exposure either way
(:meth:`~._shutter.Shutter.timestamp_shifts`). With the whole state free such a shift is the same
motion from another start: the answer under it is the fitted motion read that much earlier,
which no residual tells apart. Over a shift of a sixth of the nutation's period the motion is
far from linear in time (the rates swing and turn back), so the derivative at the answer times
the shift's spread misstates what it moves, too much or too little. The fit is made again
under each of the shifts' Gauss-Legendre nodes instead, from its answer (the same compiled
solver, to the leading stages' tolerances), and the answers' second moment about the assumed
one is the term ``timestamps``. A
refit that fails leaves the term linearised, as the other systematic terms are, with a
warning.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from .._runtime.arrays import on_device
from ._refine import LEADING, finite_costs, refine_on_each
from ._systematic import SYSTEMATIC_NAMES
from ._uncertainty import Uncertainty, finite_bread, systematic_shift, with_systematic

if TYPE_CHECKING:
    from jaxtyping import Float

    from ._problem import FitProblem
    from ._shutter import Shutter

TERM = "timestamps"  # the term's name (SYSTEMATIC_NAMES)


def timestamps_covariance(
    problem: FitProblem,
    theta: Float[np.ndarray, " k"],
    shutter: Shutter,
    solver,
) -> Float[np.ndarray, "k k"] | None:
    """The unknowns' covariance from the timestamps' unknown place: the fit made again from
    ``theta`` under each of the shutter's :meth:`~._shutter.Shutter.timestamp_shifts`, the
    answers' second moment about ``theta``.

    Arguments:
        problem: the whole record's problem (the frames' times as assumed).
        theta: ``(k,)`` its answer, scaled.
        shutter: the shutter as assumed.
        solver: the solver choice.

    Returns:
        ``(k, k)`` in physical units; None where the timestamps are known or fitted, or a refit
        failed.
    """
    shifts, weights = shutter.timestamp_shifts()
    moving = shifts != 0  # (the assumed place itself moves nothing)
    shifts, weights = shifts[moving], weights[moving]
    if not shifts.size:
        return None
    base = float(np.asarray(problem.time_shift))
    shifted = [
        dataclasses.replace(problem, time_shift=on_device(base + s, np.float64)) for s in shifts
    ]
    scale = np.asarray(problem.scale)
    moves = []
    # (to the leading stages' tolerances: a spread needs no more digits than they give)
    for refined in refine_on_each(theta, shifted, solver, LEADING):
        if not (np.isfinite(finite_costs(refined.cost)[0]) and refined.succeeded[0]):
            return None
        moves.append((np.asarray(refined.theta[0]) - theta) * scale)
    moves = np.asarray(moves)
    return (moves.T * weights) @ moves


def carry_timestamps(
    problem: FitProblem,
    theta: Float[np.ndarray, " k"],
    shutter: Shutter,
    uncertainty: Uncertainty,
    jacobian,
    systematic,
    solver,
) -> tuple[Uncertainty, list[str]]:
    """``uncertainty`` with its linearised ``timestamps`` term replaced by the refits'
    (:func:`timestamps_covariance`).

    Arguments:
        problem: the whole record's problem, on the host or the device.
        theta: ``(k,)`` its answer, scaled.
        shutter: the shutter as assumed.
        uncertainty: the answer's uncertainty, the timestamps' term linearised.
        jacobian: ``(m, k)`` the answer's Jacobian.
        systematic: the residuals' derivatives in the held quantities
            (:data:`~._systematic.SYSTEMATIC_NAMES`' order).
        solver: the solver choice.

    Returns:
        ``(uncertainty, warnings)``: a warning where a refit failed and the term stays
        linearised.
    """
    if not shutter.timestamp_shifts()[0].size:
        return uncertainty, []
    covariance = timestamps_covariance(problem, np.asarray(theta), shutter, solver)
    if covariance is None:
        return uncertainty, [
            "the timestamps' unknown place is carried linearised: the fit made again under the "
            "timestamps' shifts did not converge"
        ]
    J = np.asarray(jacobian, float)
    bread = finite_bread(J)
    column = np.asarray(systematic, float)[:, SYSTEMATIC_NAMES[problem.kind].index(TERM)]
    linear = systematic_shift(bread, J, column, problem.scale, shutter.time_shift_sd_s)
    return with_systematic(uncertainty, covariance, TERM, replacing=linear), []
