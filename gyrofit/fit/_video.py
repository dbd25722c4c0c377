"""Video in, fit out: ``extract`` then ``fit`` in one call."""

from __future__ import annotations

import os

from .._constants import DEFAULT_FIT
from ..model._params import GyroParams, load_params
from ..observations import Observations
from ._fit import fit
from ._result import FitResult


def fit_video(
    video: str | os.PathLike,
    params: GyroParams | None = None,
    *,
    fit_names=DEFAULT_FIT,
    fixed: dict[str, float] | None = None,
    friction: str = "auto",
    starts: int = 8,
    solver=None,
    progress: bool = True,
    **extract_options,
) -> tuple[FitResult, Observations]:
    """Extract the angles from ``video`` with :func:`gyrofit.vision.extract` and fit them.

    Arguments:
        video: any video OpenCV reads (its sidecar JSON, if any, gives the camera).
        params: the gyroscope; default the study's toy.
        fit_names, fixed, friction, starts, solver: as for :func:`fit`.
        progress: progress bars for both stages.
        **extract_options: passed to :func:`gyrofit.vision.extract` (``view``, ``camera``,
            ``marker_hsv``, ``pivot_px``, ``scale_px_per_mm``, ...).

    Returns:
        ``(result, observations)``: the :class:`FitResult` and the extracted observations.
    """
    from ..vision import extract  # OpenCV is only needed on this path

    params = load_params() if params is None else params
    observations = extract(video, params=params, progress=progress, **extract_options)
    result = fit(
        observations,
        params,
        fit_names=fit_names,
        fixed=fixed,
        friction=friction,
        starts=starts,
        solver=solver,
        progress=progress,
    )
    return result, observations
