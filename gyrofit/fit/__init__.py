"""Fit initial conditions (and optionally physical parameters) to angles extracted from video.

Quick use::

    import gyrofit.fit as gf
    from gyrofit.observations import read_observations
    result = gf.fit(read_observations("obs.csv"))            # beta0, gamma_dot0, delta_dot0
    result.fitted, result.stderr, result.converged
    gf.fit(obs, fit_names=("beta", "delta_dot"), solver=gf.LBFGS())
"""

from ..observations import Observations, read_observations
from ._fit import (
    FitRequest,
    FitResult,
    choose_starts,
    continuation_windows,
    fit,
    refine_starts,
    screen_costs,
    start_points,
    validate_request,
    verdict,
)
from ._initial import initial_guess
from ._problem import DEFAULT_SIGMA_DEG, FitProblem, make_problem
from ._quantities import DEFAULT_FIT, FITTABLE, UNITS, parse_fit_names, parse_fixed
from ._report import fit_figure, plot_fit, write_fit_outputs
from ._residuals import predict, residuals
from ._solvers import LBFGS, SOLVERS, LevenbergMarquardt, OptimistixLevenbergMarquardt
from ._uncertainty import gauss_newton_covariance, identifiability_warnings
from ._video import fit_video

__all__ = [
    "DEFAULT_FIT",
    "DEFAULT_SIGMA_DEG",
    "FITTABLE",
    "FitProblem",
    "FitRequest",
    "FitResult",
    "LBFGS",
    "LevenbergMarquardt",
    "Observations",
    "OptimistixLevenbergMarquardt",
    "SOLVERS",
    "UNITS",
    "choose_starts",
    "continuation_windows",
    "fit",
    "fit_figure",
    "fit_video",
    "gauss_newton_covariance",
    "identifiability_warnings",
    "initial_guess",
    "make_problem",
    "parse_fit_names",
    "parse_fixed",
    "plot_fit",
    "predict",
    "read_observations",
    "refine_starts",
    "residuals",
    "screen_costs",
    "start_points",
    "validate_request",
    "verdict",
    "write_fit_outputs",
]
