"""The starts a fit refines: a spread of them around the data's start, each screened by its cost
(periodic signals have local minima), the best few refined.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from .._errors import FitError, InputError
from ._problem import FitProblem
from ._refine import Refined, finite_costs, refine_start, solver_tolerances
from ._solvers import LevenbergMarquardt
from ._verdict import held_camera_hint

if TYPE_CHECKING:
    from jaxtyping import Float, Int

SCREEN_MARGIN = 10.0  # refine only screened starts within this factor of the best cost
SCREEN_WINDOW = 2.0  # s: the starts are screened on the record's first seconds, at most this
# px: the best start's mean miss of the markers beyond which no refinement is tried (a start
# from the data lands within 0.3-3 px where the camera and the markers are right; another
# view's camera file, 56-74 px)
HOPELESS_PX = 20.0
PROBE_EVALUATIONS = 6  # refining steps a start that misses so far is given before the stop


def check_at_least_one(count: int, what: str) -> None:
    """Raise an InputError where ``count`` (of starts, named ``what``) is below 1."""
    if count < 1:
        raise InputError(f"{what} must be >= 1, got {count}")


def start_points(n_starts: int, k: int, spread: float = 1.5) -> Float[np.ndarray, "n k"]:
    """``n_starts`` scaled starts: the data-driven one (zeros) and a Halton spread around it.

    Arguments:
        n_starts: how many.
        k: the unknowns.
        spread: the Halton points' half-width, in the unknowns' scales.

    Returns:
        ``(n_starts, k)`` scaled starts, the first zeros.
    """
    check_at_least_one(n_starts, "--starts")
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


def screen_costs(
    thetas: Float[np.ndarray, "n k"], problem: FitProblem, solver=None, evaluations: int = 1
) -> Float[np.ndarray, " n"]:
    """The cost at every start, each from the refine program (:data:`~._refine.refine_start`,
    gyrofit's Levenberg–Marquardt) allowed ``evaluations`` (1: its start's evaluation alone),
    the starts side by side on the processors
    (:meth:`~gyrofit._runtime.programs.Program.map`): one compiled program serves the screen,
    the probe of a start that misses (:func:`check_hopeful`) and the refinement.

    Arguments:
        thetas: ``(n, k)`` scaled starts.
        problem: the problem (windowed as the first stage fits it).
        solver: the fit's solver: its program where it is gyrofit's Levenberg–Marquardt, else
            that solver's default.
        evaluations: the Jacobian evaluations each start is allowed.

    Returns:
        ``(n,)`` host costs (inf where the start's solve failed).
    """
    lm = solver if isinstance(solver, LevenbergMarquardt) else LevenbergMarquardt()
    budget = jax.device_put(np.int32(evaluations))
    own = jax.device_put(solver_tolerances(solver))  # (unused at one evaluation: one program)
    answers = refine_start.map(
        (jax.device_put(theta), problem, lm, budget, own) for theta in thetas
    )
    return finite_costs(np.array([np.asarray(answer.cost) for answer in answers], dtype=float))


def screened_miss_px(cost: float, problem: FitProblem) -> float:
    """A pixel-space start's cost as the RMS distance, px, by which its markers miss theirs:
    the cost is half the sum of the squared misses over each marker's noise squared."""
    pixels = problem.pixels
    counts = np.asarray(pixels.mask).sum(axis=1)
    weight = float(np.sum(counts / np.asarray(pixels.sigma) ** 2))
    return float(np.sqrt(2.0 * cost / weight)) if weight > 0 else float("nan")


def check_hopeful(
    screened: Float[np.ndarray, " n"], problem: FitProblem, probe: Callable[[int], float]
) -> None:
    """Stop a pixel-space fit whose best start misses the markers by ``HOPELESS_PX`` or more on
    average (over the screened window ``problem`` sees) and still does after
    ``PROBE_EVALUATIONS`` of refining: the camera or the markers do not match the recording. A
    rough start from the data (a toy that rubs, a close side view) misses by tens of pixels too,
    but refines to a few within those evaluations, as another view's camera does not.

    Arguments:
        screened: every start's screened cost.
        problem: the screened window's problem.
        probe: the cost of the start of a given index refined within ``PROBE_EVALUATIONS``.

    Raises:
        FitError: naming the best start's miss, screened and probed.
    """
    if problem.kind != "pixels" or not np.isfinite(screened).any():
        return
    best = int(np.argmin(screened))
    miss = screened_miss_px(float(screened[best]), problem)
    if not miss >= HOPELESS_PX:
        return
    probed = screened_miss_px(float(probe(best)), problem)
    if probed >= HOPELESS_PX or not np.isfinite(probed):
        hint = held_camera_hint(problem)
        held = f"; {hint}" if hint else ""
        raise FitError(
            f"the camera or the markers do not match the recording: the best of {screened.size} "
            f"starts misses the markers by {miss:.0f} px RMS, and by {probed:.0f} px after "
            f"{PROBE_EVALUATIONS} steps (a start from the data lands within a few pixels): check "
            "the camera (a camera file's, --camera, or the video's own: the extraction's "
            f"--overlay draws it) and the markers' colours{held}"
        )


def probe_cost(thetas: Float[np.ndarray, "n k"], problem: FitProblem, solver) -> Callable:
    """For :func:`check_hopeful`: the cost of start ``i`` of ``thetas`` on ``problem`` after
    ``PROBE_EVALUATIONS`` of the refine program (:func:`screen_costs`)."""
    return lambda i: float(screen_costs(thetas[i : i + 1], problem, solver, PROBE_EVALUATIONS)[0])


def choose_starts(screened: Float[np.ndarray, " n"], refine: int) -> Int[np.ndarray, " refine"]:
    """The indices of the starts to refine: the ``refine`` best, where those far worse than the
    best (another basin; refining them only makes the batch wait) repeat the best."""
    check_at_least_one(refine, "refine")
    order = np.argsort(np.where(np.isfinite(screened), screened, np.inf))[:refine]
    far = screened[order] > SCREEN_MARGIN * screened[order[0]]
    return np.where(far, order[0], order)


@dataclasses.dataclass(frozen=True)
class StartOutcome:
    """One start of a fit: its screened cost and, if it was refined, where that ended.

    Attributes:
        start: its index among the starts (:func:`start_points`).
        screened_cost: its cost at the start (:func:`screen_costs`).
        refined: whether it was refined.
        cost: the refined cost (None: not refined).
        converged: whether its solver's stopping test passed (None: not refined).
        iterations: its solver's iterations in the last stage (None: not refined).
    """

    start: int
    screened_cost: float
    refined: bool
    cost: float | None = None
    converged: bool | None = None
    iterations: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """For fit.json: the refined outcome only where it was refined."""
        out = {"start": self.start, "screened_cost": self.screened_cost, "refined": self.refined}
        if self.refined:
            out.update(cost=self.cost, converged=self.converged, iterations=self.iterations)
        return out


def start_outcomes(
    screened: Float[np.ndarray, " n"], order: Int[np.ndarray, " r"], refined: Refined
) -> tuple[StartOutcome, ...]:
    """Every start's outcome.

    Arguments:
        screened: ``(n,)`` each start's screened cost.
        order: the starts refined (:func:`choose_starts`), a row of ``refined`` each.
        refined: their host answers, costs ``inf`` where a solve failed.
    """
    row_of = {int(i): j for j, i in enumerate(order)}
    costs = finite_costs(refined.cost)
    succeeded, iterations = np.asarray(refined.succeeded), np.asarray(refined.iterations)
    outcomes = []
    for i, screened_cost in enumerate(screened):
        row = row_of.get(i)
        where_it_ended = {}
        if row is not None:
            where_it_ended = dict(
                cost=float(costs[row]),
                converged=bool(succeeded[row]),
                iterations=int(iterations[row]),
            )
        outcomes.append(StartOutcome(i, float(screened_cost), row is not None, **where_it_ended))
    return tuple(outcomes)
