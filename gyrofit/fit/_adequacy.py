"""Whether a fit's error bars are supported by its data: the record's first half and second half
fitted apart, and whether the problem is well posed.

Error bars from the noise alone assume the model fits: a held quantity off its true value, a
camera or marker slightly wrong, or friction left out all bend the answer the same way over the
whole record, and the residuals' noise does not show it. Two halves of the record see such a
mismatch differently, so each is fitted alone (from the whole record's answer, the same compiled
solver) and their answers compared with the noise of each: where an asked quantity differs by
more than ``MAX_HALVES_Z`` of that noise, the halves' difference joins the systematic terms
(``stderr_systematic["halves"]``) as one more held quantity would (its shift on every unknown),
so the bars widen where the data disagree with themselves. The whole difference, not half of
it: a mismatch that grows along the record (friction left out) moves the whole record's answer
as far as it moves the halves' apart.

A record too short to be halved, a half that cannot be fitted, or a problem without full rank
leaves the error bars unsupported: the fit reports why (``untrusted``) and the command line
exits non-zero.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from .._runtime.arrays import on_device
from ._refine import finite_costs, refine_on_each
from ._request import MIN_VALID_FRAMES
from ._uncertainty import Uncertainty, fit_uncertainty, with_systematic

if TYPE_CHECKING:
    from jaxtyping import Float

    from ._problem import FitProblem

MAX_HALVES_Z = 2.0  # halves differing by more noise than this widen the bars
HALVES = ("first", "second")


@dataclasses.dataclass(frozen=True)
class Adequacy:
    """What the adequacy checks found.

    Attributes:
        checked: whether the halves could be fitted and compared.
        halves: each asked quantity's value in the first and second half, their difference
            over its noise (``z``), and the systematic part it added (``stderr``).
        widened: whether the halves disagreed beyond their noise (the bars widened).
        untrusted: why the error bars are not supported (empty: they are).
    """

    checked: bool
    halves: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    widened: bool = False
    untrusted: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """For fit.json."""
        return {
            "checked": self.checked,
            "halves": self.halves,
            "widened": self.widened,
            "max_halves_z": MAX_HALVES_Z,
            "untrusted": list(self.untrusted),
        }


def masked_to(problem: FitProblem, keep: np.ndarray) -> FitProblem:
    """``problem`` seeing only the frames where ``keep`` (``(n,)``, the padded frames) is true."""
    mask = on_device(np.asarray(problem.mask) & keep[None, :])
    pixels = problem.pixels
    if pixels is not None:
        pixels = dataclasses.replace(pixels, mask=on_device(np.asarray(pixels.mask) & keep[None]))
    return dataclasses.replace(problem, mask=mask, pixels=pixels)


def _measured_frames(problem: FitProblem) -> np.ndarray:
    """``(n,)``: the (padded) frames where something was measured."""
    mask = problem.pixels.mask if problem.kind == "pixels" else problem.mask
    return np.asarray(mask).any(axis=0)


def fit_halves(problem: FitProblem, theta: Float[np.ndarray, " k"], solver):
    """The first and the second half of the record's measured frames, each fitted from
    ``theta``.

    Returns:
        ``[(values, stderr_noise) or None, ..]`` for each half (None: too few frames, or its
        solve failed).
    """
    measured = _measured_frames(problem)
    frames = np.flatnonzero(measured)
    middle = frames[len(frames) // 2] if len(frames) else 0
    host_scale = np.asarray(problem.scale)
    early = np.arange(measured.size) < middle
    keeps = (measured & early, measured & ~early)
    halves = [masked_to(problem, keep) for keep in keeps]
    # a half too short for its unknowns is not fitted; the others are refined side by side
    # (one compiled solver, from the whole record's answer)
    fitted = [
        keep.sum() >= MIN_VALID_FRAMES and half.n_measured > 2 * len(theta)
        for keep, half in zip(keeps, halves)
    ]
    refined_halves = iter(refine_on_each(theta, [h for h, ok in zip(halves, fitted) if ok], solver))
    out = []
    for half, ok in zip(halves, fitted):
        refined = next(refined_halves) if ok else None
        if refined is None or not (
            np.isfinite(finite_costs(refined.cost)[0]) and refined.succeeded[0]
        ):
            out.append(None)
            continue
        noise = fit_uncertainty(
            refined.jacobian[0], refined.residuals[0], half.residual_frames(), half.n_measured,
            host_scale,
        )  # fmt: skip
        values = np.asarray(problem.start) + host_scale * refined.theta[0]
        out.append((values, noise.stderr))
    return out


def check_adequacy(
    problem: FitProblem,
    theta: Float[np.ndarray, " k"],
    uncertainty: Uncertainty,
    requested: tuple[str, ...],
    solver,
) -> tuple[Uncertainty, Adequacy]:
    """The halves compared, the bars widened where they disagree, and whether the bars are
    supported (see the module's notes).

    Arguments:
        problem: the whole record's problem.
        theta: ``(k,)`` its answer, scaled.
        uncertainty: its uncertainty.
        requested: the quantities asked for (those the halves are compared on).
        solver: the solver choice.

    Returns:
        ``(uncertainty, adequacy)``: the uncertainty, widened where the halves disagree.
    """
    untrusted = _ill_posed(problem.names, uncertainty, requested)
    halves = fit_halves(problem, theta, solver)
    if any(h is None for h in halves):
        reason = (
            "the record is too short to fit its halves apart"
            if _measured_frames(problem).sum() < 2 * MIN_VALID_FRAMES
            else "a half of the record could not be fitted alone"
        )
        untrusted.append(f"the fit could not be checked against itself: {reason}")
        return uncertainty, Adequacy(False, untrusted=tuple(untrusted))
    (first, sd1), (second, sd2) = halves
    difference = second - first
    with np.errstate(invalid="ignore", divide="ignore"):
        z = difference / np.hypot(sd1, sd2)
    index = [problem.names.index(n) for n in requested]
    asked_z = np.abs(z[index])
    widened = bool(np.any(~(asked_z <= MAX_HALVES_Z)))
    shift = np.where(np.isfinite(difference), difference, 0.0) if widened else None
    if shift is not None:
        uncertainty = widen(uncertainty, shift, "halves")
    report = {
        n: {
            HALVES[0]: float(first[i]),
            HALVES[1]: float(second[i]),
            "z": float(z[i]),
            "stderr": float(abs(shift[i])) if shift is not None else 0.0,
        }
        for n, i in zip(requested, index)
    }
    return uncertainty, Adequacy(True, report, widened, tuple(untrusted))


def widen(uncertainty: Uncertainty, shift: np.ndarray, part: str) -> Uncertainty:
    """``uncertainty`` with one more systematic term: the shift ``shift`` of every unknown over
    one standard deviation, reported as ``part``."""
    return with_systematic(uncertainty, np.outer(shift, shift), part)


def _ill_posed(names, uncertainty: Uncertainty, requested) -> list[str]:
    """Why the problem itself leaves the bars unsupported: rank, infinite standard errors."""
    reasons = []
    if not uncertainty.rank_ok:
        reasons.append("the problem is singular: some combination of the unknowns has no effect")
    bad = [n for n in requested if not np.isfinite(uncertainty.stderr[names.index(n)])]
    if bad:
        reasons.append(f"no finite standard error for {', '.join(bad)}")
    return reasons
