"""The verdict on a fit: did its solver's stopping test pass, and do the residuals look like the
noise they were weighted by (else a wrong basin or a model/data mismatch)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..observations import ANGLE_NAMES, Observations, angle_difference
from ..quantities import CAMERA_NAMES
from ._problem import PIXEL_MARKERS, FitProblem
from ._solvers import result_message

if TYPE_CHECKING:
    from jaxtyping import Float

# Where a pixel fit holds its camera as given and misses: a hard light moves a sticker's seen
# centre pixels off its mark (3-9 px on MuJoCo's renders), which a camera refined from the
# motion absorbs and a held one cannot.
HELD_CAMERA_HINT = (
    "the camera is held as given: under a hard light a sticker's seen centre can lie pixels "
    "off its mark; --refine-camera (fit_camera=True) refines the camera with the motion"
)


def held_camera_hint(problem: FitProblem) -> str | None:
    """:data:`HELD_CAMERA_HINT` for a pixel fit that holds its camera as given (none of its
    unknowns fitted), for the message of a fit that misses; None for any other fit."""
    if problem.kind != "pixels" or set(CAMERA_NAMES) & set(problem.names):
        return None
    return HELD_CAMERA_HINT


def residual_rms_deg(observations: Observations, predicted: dict) -> dict[str, float]:
    """The RMS of each observed angle's residual, degrees."""
    rmse = {}
    for name in ANGLE_NAMES:
        mask = observations.mask(name)
        if mask.any():
            diff = angle_difference(name, predicted[name][mask], getattr(observations, name)[mask])
            rmse[name] = float(np.degrees(np.sqrt(np.mean(diff**2))))
    return rmse


def residual_rms_px(
    problem: FitProblem, refined_residuals: Float[np.ndarray, " m"]
) -> dict[str, float]:
    """The RMS of each marker's pixel residual (a pixel-space fit), px."""
    data = problem.pixels
    r = np.asarray(refined_residuals).reshape(len(PIXEL_MARKERS), -1, 2)
    sigma, mask = np.asarray(data.sigma), np.asarray(data.mask)
    return {
        name: float(np.sqrt(np.mean(np.sum(r[i][mask[i]] ** 2, axis=1))) * sigma[i])
        for i, name in enumerate(PIXEL_MARKERS)
        if mask[i].any()
    }


def residual_checks(
    rmse_deg: dict[str, float],
    rmse_px: dict[str, float],
    problem: FitProblem,
    sigma_deg: dict[str, float],
    max_rmse_deg: float,
) -> dict[str, tuple[float, float, str]]:
    """Each residual RMS against its limit: ``max_rmse_deg`` for alpha, every other residual's
    limit scaled by its noise (in a pixel fit the markers', else the angles').

    Returns:
        ``name -> (value, limit, unit)``, as :func:`verdict` takes them.
    """
    per_noise = max_rmse_deg / sigma_deg["alpha"]
    if problem.kind == "pixels":
        sigma_of = dict(zip(PIXEL_MARKERS, np.asarray(problem.pixels.sigma).tolist()))
        return {f"{m} pixel": (v, per_noise * sigma_of[m], "px") for m, v in rmse_px.items()}
    return {n: (v, per_noise * sigma_deg[n], "deg") for n, v in rmse_deg.items()}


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
