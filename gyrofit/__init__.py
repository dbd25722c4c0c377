"""gyrofit: from a video of a spinning toy gyroscope to its physics.

Data flows one way: parameters -> dynamics -> simulate -> (render | extract) -> fit / sweep.

Importing ``gyrofit`` is cheap: its names load on first use (``gyrofit.simulate`` imports JAX,
``gyrofit.vision`` OpenCV), so the command line answers ``--help`` at once. Importing it turns
on JAX's float64 for the whole process (``jax_enable_x64``), whether JAX is imported before or
after it: the model's tolerances (1e-9) and the fits need it.
"""

import importlib as _importlib
import os as _os
import sys as _sys

from ._constants import PRESET_NAMES
from ._errors import FitError, GyrofitError, InputError, ParamsError, ParamsWarning, SimulationError
from .quantities import STATE_NAMES


def _command_settings() -> None:
    """The settings of the ``gyrofit`` command (the console script, and ``python -m gyrofit``),
    made before anything imports equinox: the command keeps its compiled programs, which
    equinox's runtime errors (host callbacks) would keep out, so it turns them into NaNs, which
    gyrofit checks for itself. Library users keep equinox's default."""
    _os.environ.setdefault("EQX_ON_ERROR", "nan")


def _float64() -> None:
    """JAX's float64 on: set directly where JAX is imported already, else through JAX's own
    setting, ``JAX_ENABLE_X64``, which JAX reads when it is imported."""
    if "jax" in _sys.modules:
        _sys.modules["jax"].config.update("jax_enable_x64", True)
    else:
        _os.environ["JAX_ENABLE_X64"] = "1"


if _os.path.basename(_sys.argv[0]) in ("gyrofit", "gyrofit.exe"):
    _command_settings()
_float64()

__version__ = "0.1.0"

# Public name -> the module that defines it (loaded on first use).
_LAZY = {
    "NewtonEuler": ".model._dynamics",
    "euler_rhs": ".model._dynamics",
    "newton_euler": ".model._dynamics",
    "Invariants": ".model._invariants",
    "invariants": ".model._invariants",
    "invariants_body": ".model._invariants",
    "GyroParams": ".model._params",
    "Geometry": ".model._params",
    "derive": ".model._params",
    "load_params": ".model._params",
    "params_from_dict": ".model._params",
    "preset": ".model._presets",
    "preset_view": ".model._presets",
    "axis_direction": ".model._rotation",
    "body_rates": ".model._rotation",
    "frame_matrix": ".model._rotation",
    "quat_to_matrix": ".model._rotation",
    "Trajectory": ".model._simulate",
    "body_vector_field": ".model._simulate",
    "closed_form_vector_field": ".model._field",
    "simulate": ".model._simulate",
    "summarize": ".model._simulate",
    "trajectory_dict": ".model._simulate",
}
_SUBPACKAGES = (
    "camera",
    "markers",
    "observations",
    "recording",
    "render",
    "vision",
    "fit",
    "sweep",
)


def __getattr__(name):
    if name in _LAZY:
        value = getattr(_importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return _importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'gyrofit' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBPACKAGES))


__all__ = [
    "FitError",
    "Geometry",
    "GyroParams",
    "GyrofitError",
    "InputError",
    "Invariants",
    "NewtonEuler",
    "PRESET_NAMES",
    "ParamsError",
    "ParamsWarning",
    "STATE_NAMES",
    "SimulationError",
    "Trajectory",
    "axis_direction",
    "body_rates",
    "body_vector_field",
    "closed_form_vector_field",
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
