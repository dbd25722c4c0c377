"""Fit initial conditions (and optionally physical parameters) to angles extracted from video."""

from ._data import FitData, fit_data, from_observations, read_observations
from ._fit import METHODS, FitResult, fit, start_points
from ._initial import initial_guess
from ._lbfgs import lbfgs_minimize
from ._levenberg_marquardt import levenberg_marquardt
from ._parameters import DEFAULT_FIT, FITTABLE, parse_fit_names
from ._report import plot_fit, write_fit_outputs
from ._residuals import DEFAULT_SIGMA_DEG, predict, residuals
from ._uncertainty import gauss_newton_covariance, identifiability_warnings
from ._video import fit_video

__all__ = [
    "DEFAULT_FIT",
    "DEFAULT_SIGMA_DEG",
    "FITTABLE",
    "FitData",
    "FitResult",
    "METHODS",
    "fit",
    "fit_data",
    "fit_video",
    "from_observations",
    "gauss_newton_covariance",
    "identifiability_warnings",
    "initial_guess",
    "lbfgs_minimize",
    "levenberg_marquardt",
    "parse_fit_names",
    "predict",
    "read_observations",
    "residuals",
    "plot_fit",
    "start_points",
    "write_fit_outputs",
]
