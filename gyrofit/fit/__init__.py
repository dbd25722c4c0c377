"""Fit initial conditions (and optionally physical parameters) to angles extracted from video.

Quick use::

    import gyrofit.fit as gf
    from gyrofit.observations import read_observations
    result = gf.fit(read_observations("obs.csv"))            # beta0, gamma_dot0, delta_dot0
    result.fitted, result.stderr, result.converged
    gf.fit(obs, fit_names=("beta", "delta_dot"), solver=gf.LBFGS())
"""

from .._runtime.lazy import lazy_names

# Public name -> the module that defines it (loaded on first use).
_NAMES = {
    "Adequacy": "._adequacy",
    "choose_starts": "._starts",
    "continuation_windows": "._refine",
    "DEFAULT_FIT": ".._constants",
    "DEFAULT_SIGMA_DEG": "._problem",
    "fit": "._fit",
    "fit_figure": "._report",
    "fit_uncertainty": "._uncertainty",
    "fit_video": "._video",
    "FitOptions": "._options",
    "FitProblem": "._problem",
    "FitRequest": "._request",
    "FitResult": "._result",
    "FITTABLE": ".._constants",
    "FrictionChoice": "._friction",
    "identifiability_warnings": "._uncertainty",
    "initial_guess": "._initial",
    "LBFGS": "._solvers",
    "least_squares": "._solvers",
    "LevenbergMarquardt": "._solvers",
    "make_problem": "._problem",
    "ModelFit": "._friction",
    "Observations": "..observations",
    "OptimistixLevenbergMarquardt": "._solvers",
    "Outcome": "._solvers",
    "parse_fit_names": "..quantities",
    "parse_fixed": "._quantities",
    "plot_fit": "._report",
    "predict": "._residuals",
    "read_observations": "..observations",
    "refine_start": "._refine",
    "refine_starts": "._refine",
    "ReleaseChoice": "._held",
    "Refined": "._refine",
    "residuals": "._residuals",
    "screen_costs": "._starts",
    "Shutter": "._shutter",
    "shutter_of": "._shutter",
    "SOLVERS": "._solvers",
    "start_points": "._starts",
    "StartOutcome": "._starts",
    "Uncertainty": "._uncertainty",
    "UncertaintyReport": "._uncertainty",
    "UNITS": "..quantities",
    "validate_request": "._request",
    "verdict": "._verdict",
    "write_fit_outputs": "._report",
}
__getattr__, __dir__ = lazy_names(__name__, _NAMES)
__all__ = sorted(_NAMES)
