"""Sweep axes: ``NAME:START:STOP:N`` specs over the initial state or the parameters.

Names are the study's CSV state names and the parameters file's ``[derived]`` names, with units in
the name where it has one:

==================================  =========================================  ==================
name                                meaning                                    unit in a spec
==================================  =========================================  ==================
alpha, beta, gamma, delta           the study's angles                         degrees
alpha_dot, beta_dot, gamma_dot,     their rates                                rad/s
delta_dot
L_m                                 pivot O to centre G                        m
m_frame_kg, m_rotor_kg              masses                                     kg
I_frame_xx_kgm2 ... I_frame_zz_kgm2 frame's principal inertia about G in {3}   kg m^2
I_rotor_xx_kgm2 ... I_rotor_zz_kgm2 rotor's principal inertia about G in {4}   kg m^2
g_mps2                              gravity                                    m/s^2
bearing_damping_Nms,                viscous friction coefficients              N m s
pivot_damping_Nms
==================================  =========================================  ==================

Angles are given in degrees, as in the study's tables; everything else is SI. Inside gyrofit every
value is SI (radians).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import jax
import numpy as np

from .._errors import InputError, ParamsError
from ..model._params import GyroParams, check_inertia
from ..quantities import (
    AXIS_NAMES,
    PARAMETER_AXES,
    STATE_ANGLE_NAMES,
    STATE_NAMES,
    quantity,
    split_axis_spec,
)

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float


@dataclasses.dataclass(frozen=True)
class SweepAxis:
    """One swept variable.

    Attributes:
        name: the variable's name (see the module docstring).
        values: its values in SI (radians for angles), increasing or decreasing.
        spec_values: the same values in the spec's units (degrees for angles).
        unit: the spec's unit, for labels (``deg``, ``rad/s``, ``m``, ...).
    """

    name: str
    values: np.ndarray
    spec_values: np.ndarray
    unit: str

    @property
    def is_state(self) -> bool:
        return self.name in STATE_NAMES

    @property
    def is_angle(self) -> bool:
        return self.name in STATE_ANGLE_NAMES

    @property
    def label(self) -> str:
        return f"{self.name} ({self.unit})"

    def __len__(self) -> int:
        return len(self.values)


def make_axis(name: str, start: float, stop: float, n: int) -> SweepAxis:
    """An axis of ``n`` evenly spaced values from ``start`` to ``stop`` (spec units, inclusive).

    Raises:
        InputError: an unknown name, ``n < 1``, a non-finite bound, or ``n == 1`` with
            ``start != stop``.
        ParamsError: a parameter value no gyroscope can have (a mass <= 0, ...).
    """
    if name not in AXIS_NAMES:
        raise InputError(f"unknown sweep variable {name!r} (choose from: {', '.join(AXIS_NAMES)})")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"{name}: the number of points N = {n!r} must be an integer >= 1")
    for what, value in (("START", start), ("STOP", stop)):
        if not math.isfinite(value):
            raise InputError(f"{name}: {what} = {value!r} is not finite")
    if n == 1 and start != stop:
        raise InputError(
            f"{name}: N = 1 gives a single value; set START = STOP (got {start} and {stop})"
        )
    spec_values = np.linspace(float(start), float(stop), int(n))
    swept = quantity(name)
    values = np.radians(spec_values) if swept.spec_unit == "deg" else spec_values.copy()
    if swept.lower is not None:
        bound = swept.lower
        bad = values <= bound if swept.lower_open else values < bound
        if np.any(bad):
            relation = ">" if swept.lower_open else ">="
            raise ParamsError(
                f"sweep over {name}: value {values[bad][0]:g} is not physical "
                f"(must be {relation} {bound:g})"
            )
    return SweepAxis(name=name, values=values, spec_values=spec_values, unit=swept.axis_unit)


def parse_axis(spec: str) -> SweepAxis:
    """Parse ``NAME:START:STOP:N`` (e.g. ``delta_dot:100:600:64``; angles in degrees).

    Raises:
        InputError: a malformed spec, an unknown name, a bad number, ``N < 1``.
    """
    name, start, stop, n = split_axis_spec(spec)
    return make_axis(name, start, stop, n)


@dataclasses.dataclass(frozen=True)
class SweepGrid:
    """A 1-D or 2-D grid of points (``y`` outer, ``x`` inner: point ``k`` is
    ``(x[k % nx], y[k // nx])``).

    Attributes:
        x: the first (horizontal) axis.
        y: the second (vertical) axis, or ``None`` for a 1-D sweep.
    """

    x: SweepAxis
    y: SweepAxis | None = None

    def __post_init__(self):
        if self.y is not None and self.y.name == self.x.name:
            raise InputError(
                f"--x and --y both sweep {self.x.name!r}; choose two different variables"
            )

    @property
    def axes(self) -> tuple[SweepAxis, ...]:
        return (self.x,) if self.y is None else (self.x, self.y)

    @property
    def shape(self) -> tuple[int, ...]:
        """The metric grids' shape: ``(nx,)`` or ``(ny, nx)`` (``grid[i, j]`` at ``y[i], x[j]``)."""
        return (len(self.x),) if self.y is None else (len(self.y), len(self.x))

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def point_values(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """SI values of the swept variables at points ``start:stop``, shape ``(n, len(axes))``."""
        stop = self.size if stop is None else min(stop, self.size)
        k = np.arange(start, stop)
        nx = len(self.x)
        columns = [self.x.values[k % nx]]
        if self.y is not None:
            columns.append(self.y.values[k // nx])
        return np.stack(columns, axis=1)


def check_grid_params(grid: SweepGrid, params: GyroParams) -> None:
    """Every inertia on the grid must be a rigid body's (positive, triangle inequality).

    Raises:
        ParamsError: names the axis and the offending value.
    """
    for field in ("I_frame", "I_rotor"):
        swept = [
            a
            for a in grid.axes
            if a.name in PARAMETER_AXES and PARAMETER_AXES[a.name].field == field
        ]
        if not swept:
            continue
        base = np.asarray(params.I_frame if field == "I_frame" else params.I_rotor, dtype=float)
        # The extremes of each swept moment decide the triangle inequality (it is linear in them).
        choices = [[(a, a.values.min()), (a, a.values.max())] for a in swept]
        for combo in np.array(np.meshgrid(*[range(2)] * len(swept))).T.reshape(-1, len(swept)):
            moments = base.copy()
            where = []
            for axis_choice, pick in zip(choices, combo):
                axis, value = axis_choice[pick]
                moments[PARAMETER_AXES[axis.name].index] = value
                where.append(f"{axis.name} = {value:g}")
            check_inertia(moments, f"sweep at {', '.join(where)}: {field}")


def batch_inputs(
    axes: tuple[SweepAxis, ...],
    values: Float[np.ndarray, "n k"],
    x0: Float[Array, "8"],
    params: GyroParams,
) -> tuple[Float[np.ndarray, "n 8"], GyroParams]:
    """Initial states and parameters for a batch of points: the base values with the swept ones set.

    Arguments:
        axes: the swept variables.
        values: their SI values, one row per point.
        x0: the base initial state (SI).
        params: the base parameters.

    Returns:
        ``(x0s, params)`` as host (NumPy) arrays; every leaf of ``params`` has a leading batch axis
        of length n.
    """
    n = values.shape[0]
    x0s = np.tile(np.asarray(x0, dtype=np.float64), (n, 1))
    fields = {
        f.name: np.broadcast_to(
            np.asarray(getattr(params, f.name), dtype=np.float64),
            (n,) + np.shape(getattr(params, f.name)),
        ).copy()
        for f in dataclasses.fields(params)
        if f.name != "geometry"
    }
    for column, axis in enumerate(axes):
        if axis.is_state:
            x0s[:, STATE_NAMES.index(axis.name)] = values[:, column]
        else:
            swept = PARAMETER_AXES[axis.name]
            if swept.index is None:
                fields[swept.field][:] = values[:, column]
            else:
                fields[swept.field][:, swept.index] = values[:, column]
    # Every leaf gets the batch axis (the geometry too, though only drawing uses it), so that the
    # whole pytree can be vmapped and sharded along one axis.
    geometry = jax.tree.map(
        lambda leaf: np.broadcast_to(np.asarray(leaf, dtype=np.float64), (n,) + np.shape(leaf)),
        params.geometry,
    )
    return x0s, dataclasses.replace(params, **fields, geometry=geometry)
