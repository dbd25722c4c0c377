"""gyrofit: from a video of a spinning toy gyroscope to its physics.

Data flows one way: parameters -> dynamics -> simulate -> (render | extract) -> fit / sweep.
"""

import os as _os
import sys as _sys

# The `gyrofit` command keeps a persistent compilation cache; equinox's runtime errors (host
# callbacks) would keep programs out of it, so the command turns them into NaNs, which gyrofit
# checks for itself. Library users keep equinox's default.
if _os.path.basename(_sys.argv[0]) in ("gyrofit", "gyrofit.exe"):
    _os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from ._dynamics import NewtonEuler, euler_rhs, newton_euler  # noqa: E402
from ._errors import GyrofitError, InputError, ParamsError, SimulationError  # noqa: E402
from ._invariants import Invariants, invariants, invariants_body  # noqa: E402
from ._params import Geometry, GyroParams, derive, load_params, params_from_dict  # noqa: E402
from ._presets import PRESET_NAMES, preset, preset_view  # noqa: E402
from ._rotation import axis_direction, body_rates, frame_matrix, quat_to_matrix  # noqa: E402
from ._simulate import (  # noqa: E402
    STATE_NAMES,
    Trajectory,
    body_vector_field,
    simulate,
    summarize,
    trajectory_dict,
)

__version__ = "0.1.0"

_SUBPACKAGES = ("render", "vision", "fit", "sweep")


def __getattr__(name):
    # gyrofit.render, gyrofit.vision, gyrofit.fit, gyrofit.sweep on first use: `import gyrofit`
    # stays light (no OpenCV, no matplotlib) for users who only simulate.
    if name in _SUBPACKAGES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'gyrofit' has no attribute {name!r}")


__all__ = [
    "GyroParams",
    "Geometry",
    "GyrofitError",
    "InputError",
    "Invariants",
    "NewtonEuler",
    "PRESET_NAMES",
    "ParamsError",
    "STATE_NAMES",
    "SimulationError",
    "Trajectory",
    "axis_direction",
    "body_rates",
    "body_vector_field",
    "derive",
    "euler_rhs",
    "frame_matrix",
    "invariants",
    "invariants_body",
    "load_params",
    "newton_euler",
    "params_from_dict",
    "preset",
    "preset_view",
    "quat_to_matrix",
    "simulate",
    "summarize",
    "trajectory_dict",
]
