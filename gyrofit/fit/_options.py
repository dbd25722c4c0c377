"""How a fit fits: the settings of :func:`~gyrofit.fit.fit` beyond the data and the unknowns,
checked once."""

from __future__ import annotations

from typing import Any

from equinox import Module, field

from .._errors import InputError
from ._friction import FRICTION_MODES
from ._request import check_residual_kind
from ._shutter import check_timestamps
from ._solvers import SOLVERS, LevenbergMarquardt
from ._starts import check_at_least_one

# The ODE tolerances inside the fit: what the data need, no more (experiments/fit_ode_accuracy.py
# weighs the fitted values against the time at each tolerance and solver).
FIT_RTOL = 1e-6
FIT_MAX_STEPS = 20_000


class FitOptions(Module):
    """The settings of :func:`~gyrofit.fit.fit` (its arguments of these names), checked when
    made.

    Attributes:
        friction: ``auto`` (default): where the recording shows friction (the precession rate
            or the frame's spin drifting, :func:`~gyrofit.fit._initial.friction_evidence`) or
            the frictionless fit fails its checks, the bearing's and the ball joint's damping
            are fitted too, and kept if that fit passes the same checks; ``on``: always fitted;
            ``off``: never. Naming a damping in ``fit_names`` or ``fixed`` decides it.
        starts: number of starts; each one's cost is screened
            (:func:`~gyrofit.fit.screen_costs`) and the best ``refine`` of them are optimised,
            each alone, side by side on the processors.
        refine: how many screened starts to optimise.
        solver: :class:`~gyrofit.fit.LevenbergMarquardt` (default),
            :class:`~gyrofit.fit.OptimistixLevenbergMarquardt` or :class:`~gyrofit.fit.LBFGS`.
        sigma_deg: expected measurement noise per angle (weights), degrees.
        max_rmse_deg: a fit whose alpha residual RMS exceeds this is reported as not converged;
            so is one whose beta or gamma RMS exceeds it scaled by ``sigma_deg[name] /
            sigma_deg["alpha"]`` (with the defaults 1.8 deg and 12 deg).
        refine_start: also fit alpha0 (and gamma0, if the ring is observed) as nuisance unknowns
            unless they are fitted or fixed already.
        exposure_s: the camera's shutter time, s (default ``observations.exposure_s``, which a
            rendered recording's sidecar gives): each frame is compared with the simulation
            averaged over it; 0 compares instants. Unknown (neither), half the frame interval
            is assumed and the error bars carry the range 0 .. 1 interval
            (:func:`~gyrofit.fit.shutter_of`).
        rtol, atol: ODE tolerances inside the fit.
        ode_solver: the diffrax solver inside the fit (default ``diffrax.Dopri8()``).
        residuals: ``pixels`` (compare the markers' projected positions with their pixels;
            needs the observations' camera) or ``angles``; default pixels where the observations
            carry the camera (as :func:`gyrofit.vision.extract` gives them), else angles.
        fit_camera: fit the camera's unknowns with the motion (pixels only); default where the
            camera was estimated from the video itself.
        sigma_px: the markers' expected pixel noise, ``{"tip": .., "ring": ..}`` (weights).
        timestamps: where a frame's time lies in its exposure, ``middle``, ``opening`` or
            ``close``;
            default ``middle`` for the recording's own exposure, else unknown (the middle
            assumed, the opening or the close in the error bars).
        progress: show a progress bar.

    Raises:
        InputError: a friction mode, solver, residual kind or timestamp placement that is none
            of those offered, or fewer than one start to screen or to refine.
    """

    friction: str = field(static=True, default="auto")
    starts: int = field(static=True, default=8)
    refine: int = field(static=True, default=2)
    solver: Any = field(static=True, default_factory=LevenbergMarquardt)
    sigma_deg: dict[str, float] | None = field(static=True, default=None)
    max_rmse_deg: float = field(static=True, default=3.0)
    refine_start: bool = field(static=True, default=True)
    exposure_s: float | None = field(static=True, default=None)
    rtol: float = field(static=True, default=FIT_RTOL)
    atol: float = field(static=True, default=FIT_RTOL)
    ode_solver: Any = field(static=True, default=None)
    residuals: str | None = field(static=True, default=None)
    fit_camera: bool | None = field(static=True, default=None)
    sigma_px: dict[str, float] | None = field(static=True, default=None)
    timestamps: str | None = field(static=True, default=None)
    progress: bool = field(static=True, default=True)

    def __check_init__(self):
        if self.friction not in FRICTION_MODES:
            raise InputError(
                f"friction must be one of {', '.join(FRICTION_MODES)}, got {self.friction!r}"
            )
        if not isinstance(self.solver, tuple(SOLVERS.values())):
            raise InputError(
                "solver must be gyrofit.fit.LevenbergMarquardt(), OptimistixLevenbergMarquardt() "
                f"or LBFGS(), got {self.solver!r}"
            )
        check_residual_kind(self.residuals)
        check_timestamps(self.timestamps)
        check_at_least_one(self.starts, "--starts")
        check_at_least_one(self.refine, "refine")
