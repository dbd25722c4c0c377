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

Where the camera's unknowns are fitted (a camera calibrated from the video itself, refined with
the motion), the fit is made again with the camera held as calibrated from the scene: two
estimates of the camera that must agree. Where an asked quantity moves by more than
``MAX_HALVES_Z`` of its noise between them, the difference joins the systematic terms
(``stderr_systematic["camera"]``), as the halves' does.

A record too short to be halved, a half or a held-camera fit that cannot be made, or a problem
without full rank leaves the error bars unsupported: the fit reports why (``untrusted``) and
the command line exits non-zero.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from .._runtime.arrays import on_device
from ..quantities import CAMERA_NAMES
from ._refine import LEADING, refined_parts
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
        camera: where the camera is fitted, each asked quantity's value with the camera
            refined and held as calibrated, their difference over its noise (``z``) and the
            systematic part it added (``stderr``); empty where the camera is not fitted.
        camera_widened: whether the two disagreed beyond the noise (the bars widened).
    """

    checked: bool
    halves: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    widened: bool = False
    untrusted: tuple[str, ...] = ()
    camera: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    camera_widened: bool = False

    def as_dict(self) -> dict[str, Any]:
        """For fit.json."""
        return {
            "checked": self.checked,
            "halves": self.halves,
            "widened": self.widened,
            "max_halves_z": MAX_HALVES_Z,
            "camera": self.camera,
            "camera_widened": self.camera_widened,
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


def halves_of(problem: FitProblem, theta_size: int) -> list[FitProblem | None]:
    """The record's first and second half of its measured frames, each as a problem (None: too
    few frames for ``theta_size`` unknowns)."""
    measured = _measured_frames(problem)
    frames = np.flatnonzero(measured)
    middle = frames[len(frames) // 2] if len(frames) else 0
    early = np.arange(measured.size) < middle
    halves = []
    for keep in (measured & early, measured & ~early):
        half = masked_to(problem, keep)
        enough = keep.sum() >= MIN_VALID_FRAMES and half.n_measured > 2 * theta_size
        halves.append(half if enough else None)
    return halves


def camera_held(problem: FitProblem) -> FitProblem | None:
    """``problem`` with its camera held where it started, as calibrated from the video (the
    camera's unknowns' scales 0: one compiled solver serves both); None where the camera is
    not fitted."""
    held = [i for i, name in enumerate(problem.names) if name in CAMERA_NAMES]
    if not held:
        return None
    scale = np.asarray(problem.scale).copy()
    scale[held] = 0.0
    return dataclasses.replace(problem, scale=on_device(scale))


def _noise(part: FitProblem, refined) -> np.ndarray:
    """A part's answer's noise standard errors (physical units)."""
    return fit_uncertainty(
        refined.jacobian[0], refined.residuals[0], part.residual_frames(), part.n_measured,
        np.asarray(part.scale),
    ).stderr  # fmt: skip


def _compared(values, other, sd, index, names) -> tuple[np.ndarray | None, dict]:
    """Two answers' difference over ``sd``: the shift that widens the bars where an asked
    quantity's exceeds ``MAX_HALVES_Z`` (None: none does), and each asked quantity's ``z``
    and the part it added (``stderr``)."""
    difference = other - values
    with np.errstate(invalid="ignore", divide="ignore"):
        z = difference / sd
    widened = bool(np.any(~(np.abs(z[index]) <= MAX_HALVES_Z)))
    shift = np.where(np.isfinite(difference), difference, 0.0) if widened else None
    report = {
        n: {"z": float(z[i]), "stderr": float(abs(shift[i])) if shift is not None else 0.0}
        for n, i in zip(names, index)
    }
    return shift, report


def check_adequacy(
    problem: FitProblem,
    theta: Float[np.ndarray, " k"],
    uncertainty: Uncertainty,
    requested: tuple[str, ...],
    solver,
) -> tuple[Uncertainty, Adequacy]:
    """The halves compared, and a fitted camera against the camera as calibrated: the bars
    widened where they disagree, and whether the bars are supported (see the module's notes).

    Arguments:
        problem: the whole record's problem.
        theta: ``(k,)`` its answer, scaled.
        uncertainty: its uncertainty.
        requested: the quantities asked for (those compared).
        solver: the solver choice.

    Returns:
        ``(uncertainty, adequacy)``: the uncertainty, widened where the checks disagree.
    """
    untrusted = _ill_posed(problem.names, uncertainty, requested)
    held, parts = camera_held(problem), halves_of(problem, len(theta))
    # (side by side, to the leading stages' tolerances: their moves are weighed against the
    # noise, far above them)
    *halves, camera = refined_parts(problem, theta, [*parts, held], solver, LEADING)
    if any(h is None for h in halves):
        reason = (
            "the record is too short to fit its halves apart"
            if _measured_frames(problem).sum() < 2 * MIN_VALID_FRAMES
            else "a half of the record could not be fitted alone"
        )
        untrusted.append(f"the fit could not be checked against itself: {reason}")
        return uncertainty, Adequacy(False, untrusted=tuple(untrusted))
    index = [problem.names.index(n) for n in requested]
    (first, sd1), (second, sd2) = [(v, _noise(p, r)) for p, (v, r) in zip(parts, halves)]
    shift, report = _compared(first, second, np.hypot(sd1, sd2), index, requested)
    for n, i in zip(requested, index):
        report[n].update({HALVES[0]: float(first[i]), HALVES[1]: float(second[i])})
    if shift is not None:
        uncertainty = widen(uncertainty, shift, "halves")
    camera_shift, camera_report = None, {}
    if held is not None and camera is None:
        untrusted.append(
            "the fit could not be checked against its camera as calibrated from the video: "
            "held there, the fit did not converge"
        )
    elif held is not None:
        whole = np.asarray(problem.start) + np.asarray(problem.scale) * np.asarray(theta)
        noise = uncertainty.stderr_noise
        camera_shift, camera_report = _compared(whole, camera[0], noise, index, requested)
        for n, i in zip(requested, index):
            camera_report[n].update({"refined": float(whole[i]), "calibrated": float(camera[0][i])})
        if camera_shift is not None:
            uncertainty = widen(uncertainty, camera_shift, "camera")
    widened = (shift is not None, camera_shift is not None)
    adequacy = Adequacy(True, report, widened[0], tuple(untrusted), camera_report, widened[1])
    return uncertainty, adequacy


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
