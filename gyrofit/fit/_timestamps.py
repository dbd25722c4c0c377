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
from ._refine import LEADING, refined_parts

if TYPE_CHECKING:
    from jaxtyping import Float

    from ._problem import FitProblem
    from ._shutter import Shutter

TERM = "timestamps"  # the term's name (in :data:`~._systematic.SYSTEMATIC_NAMES`)


def timestamps_term(
    problem: FitProblem,
    theta: Float[np.ndarray, " k"],
    shutter: Shutter,
    solver,
) -> tuple[Float[np.ndarray, "k k"] | None, list[str]]:
    """The unknowns' covariance from the timestamps' unknown place: the fit made again from
    ``theta`` under each of the shutter's :meth:`~._shutter.Shutter.timestamp_shifts`, the
    answers' second moment about ``theta``.

    Arguments:
        problem: the whole record's problem (the frames' times as assumed).
        theta: ``(k,)`` its answer, scaled.
        shutter: the shutter as assumed.
        solver: the solver choice.

    Returns:
        ``(covariance, warnings)``: ``(k, k)`` in physical units, to carry in place of the
        linearised term; None where the timestamps are known or fitted, or where a refit failed
        (then a warning says so, and the linearised term stays).
    """
    shifts, weights = shutter.timestamp_shifts()
    moving = shifts != 0  # (the assumed place itself moves nothing)
    shifts, weights = shifts[moving], weights[moving]
    if not shifts.size:
        return None, []
    base = float(np.asarray(problem.time_shift))
    shifted = [
        dataclasses.replace(problem, time_shift=on_device(base + s, np.float64)) for s in shifts
    ]
    # (to the leading stages' tolerances: a spread needs no more digits than they give)
    refits = refined_parts(problem, theta, shifted, solver, LEADING)
    if any(refit is None for refit in refits):
        return None, [
            "the timestamps' unknown place is carried linearised: the fit made again under the "
            "timestamps' shifts did not converge"
        ]
    answer = np.asarray(problem.start) + np.asarray(problem.scale) * np.asarray(theta)
    moves = np.array([values - answer for values, _ in refits])
    return (moves.T * weights) @ moves, []
