"""Which quantities a fit adjusts, their O(1) scaling, and how they make a simulation's inputs."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from .._errors import InputError
from .._params import GyroParams
from .._simulate import STATE_NAMES

DEFAULT_FIT = ("beta", "gamma_dot", "delta_dot")  # the study's hand-tuned quantities
EXTRA_NAMES = ("t_offset", "L", "bearing_damping", "pivot_damping")
FITTABLE = STATE_NAMES + EXTRA_NAMES
PARAM_FIELDS = {"L": "L", "bearing_damping": "bearing_damping", "pivot_damping": "pivot_damping"}
UNITS = {
    "alpha": "rad",
    "beta": "rad",
    "gamma": "rad",
    "delta": "rad",
    "alpha_dot": "rad/s",
    "beta_dot": "rad/s",
    "gamma_dot": "rad/s",
    "delta_dot": "rad/s",
    "t_offset": "s",
    "L": "m",
    "bearing_damping": "N m s",
    "pivot_damping": "N m s",
}
# Typical sizes: the optimiser sees (value - start) / scale, so every unknown is O(1). Without
# this, delta_dot ~ 400 rad/s and beta ~ 0.07 rad differ by 4 orders and adam/L-BFGS wander.
_FLOOR_SCALE = {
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
}


def parse_fit_names(names) -> tuple[str, ...]:
    """Validate a list of names to fit (e.g. ``"beta,gamma_dot,delta_dot"``)."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = tuple(names)
    if not names:
        raise InputError("--fit needs at least one name")
    for name in names:
        if name not in FITTABLE:
            raise InputError(f"cannot fit {name!r}: choose from {', '.join(FITTABLE)}")
    if len(set(names)) != len(names):
        raise InputError(f"--fit names a quantity twice: {','.join(names)}")
    return names


class FitSpace(eqx.Module):
    """The map between the optimiser's scaled vector theta and physical inputs.

    value = start + scale * theta, for each fitted name in order.
    """

    names: tuple[str, ...] = eqx.field(static=True)
    start: jnp.ndarray  # physical start values of the fitted names
    scale: jnp.ndarray

    @staticmethod
    def around(names, start_values: dict[str, float]) -> FitSpace:
        start = jnp.asarray([start_values[n] for n in names], dtype=jnp.float64)
        scale = jnp.asarray(
            [max(_FLOOR_SCALE[n], 0.05 * abs(start_values[n])) for n in names], dtype=jnp.float64
        )
        return FitSpace(tuple(names), start, scale)

    def values(self, theta):
        return self.start + self.scale * theta

    def theta(self, values):
        return (jnp.asarray(values) - self.start) / self.scale


def assemble(names, values, base_state, base_params: GyroParams, base_offset):
    """Put fitted values into (x0, params, t_offset); unfitted ones keep their base values."""
    x0, params, t_offset = base_state, base_params, base_offset
    for i, name in enumerate(names):
        if name in STATE_NAMES:
            x0 = x0.at[STATE_NAMES.index(name)].set(values[i])
        elif name == "t_offset":
            t_offset = values[i]
        else:
            params = dataclasses.replace(params, **{PARAM_FIELDS[name]: values[i]})
    return x0, params, t_offset
