"""The quantities a fit can adjust or hold (named and given units in :mod:`gyrofit.quantities`):
their O(1) scales, how each is printed, and where each goes in a simulation's inputs (the
initial state, the parameters, or the release time)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..model._params import GyroParams
from ..model._rotation import array_namespace
from ..quantities import (
    CAMERA_NAMES,
    FITTED_PARAMETER_NAMES,
    STATE_ANGLE_NAMES,
    STATE_NAMES,
    UNITS,
    parse_fixed_item,
)

# Typical sizes: the optimiser sees (value - start) / scale, so every unknown is O(1). Without
# this, delta_dot ~ 400 rad/s and beta ~ 0.07 rad differ by 4 orders and gradient methods wander.
FLOOR_SCALE = {
    "alpha": 0.1,
    "beta": 0.02,
    "gamma": 0.5,
    "delta": 1.0,
    "alpha_dot": 0.5,
    "beta_dot": 0.5,
    "gamma_dot": 1.0,
    "delta_dot": 20.0,
    "t_offset": 0.05,
    "L": 0.005,
    "bearing_damping": 1e-7,
    "pivot_damping": 1e-6,
    "camera_log_focal": 0.02,
    "camera_tilt_x": 0.005,
    "camera_tilt_y": 0.005,
    "camera_x": 0.001,
    "camera_y": 0.001,
    "camera_z": 0.005,
    "time_shift": 0.002,
    "table_height": 0.005,
}


def parse_fixed(items) -> dict[str, float]:
    """``NAME=VALUE`` strings (SI; angles in radians) as a dict, validated."""
    return dict(parse_fixed_item(item) for item in items)


def describe(name: str, value: float, stderr: float | None = None) -> str:
    """``value ± stderr unit`` for a person, with angles also in degrees."""
    unit = UNITS[name]
    text = f"{value:+.6g}" + ("" if stderr is None else f" ± {stderr:.2g}") + f" {unit}"
    if name in STATE_ANGLE_NAMES:
        text += f" ({math.degrees(value):.4f} deg)"
    return text


def scale_of(name: str, start: float) -> float:
    """The O(1) scale of an unknown around its start value."""
    return max(FLOOR_SCALE[name], 0.05 * abs(start))


def assemble(names, values, base_state, base_params: GyroParams, base_offset):
    """Put fitted values into ``(x0, params, t_offset)``; the others keep their base values
    (the camera's unknowns go to :func:`camera_offsets`)."""
    x0, params, t_offset = base_state, base_params, base_offset
    if isinstance(x0, np.ndarray):  # on the host (a result), NumPy throughout
        x0 = x0.copy()
    for i, name in enumerate(names):
        if name in STATE_NAMES:
            if isinstance(x0, np.ndarray):
                x0[STATE_NAMES.index(name)] = values[i]
            else:
                x0 = x0.at[STATE_NAMES.index(name)].set(values[i])
        elif name == "t_offset":
            t_offset = values[i]
        elif name in FITTED_PARAMETER_NAMES:
            params = dataclasses.replace(params, **{name: values[i]})
    return x0, params, t_offset


def camera_offsets(names, values):
    """The camera's unknowns in ``CAMERA_NAMES`` order (zero where not fitted); NumPy or JAX,
    like ``values``."""
    xp = array_namespace(values)
    return xp.stack([values[names.index(n)] if n in names else xp.zeros(()) for n in CAMERA_NAMES])
