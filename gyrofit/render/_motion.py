"""Poses to draw: the gyroscope's state and body orientations at any set of times.

From an initial state the motion is simulated once on the union of all times needed (frame times
and every motion-blur sub-frame). Sub-frames of the first frame fall slightly before t = 0; they
are simulated backwards, using that the equations are time-reversible: X(-s) is the state at s of
the motion started from the same angles with negated rates (and negated damping), rates negated.

From a trajectory CSV written by ``gyrofit simulate`` the state is interpolated: each angle with a
quintic Hermite spline through its value, its rate column and its acceleration (the study's ODE at
the row), each rate with a cubic one through value and acceleration; exact at the rows and within
about 1e-4 rad between the CSV's default 0.03 s rows (nutation is fast). For exact ground truth at
every frame, write the CSV with ``--dt`` equal to 1/fps.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from equinox import Module

from .._errors import InputError
from .._runtime.io import read_csv
from ..model._dynamics import euler_rhs
from ..model._params import GyroParams
from ..model._rotation import frame_matrix, quat_to_matrix, rot_z
from ..model._simulate import simulate
from ..quantities import STATE_NAMES

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float

_MIN_SIN_BETA = 1e-3


class Motion(Module):
    """States and orientations at increasing times.

    Attributes:
        ts: times, s.
        states: the study's X (alpha, beta, gamma, delta and their rates) at each time, SI.
        frame_rotations: orientation of the frame {3} in {0} at each time (0_3R).
    """

    ts: Float[np.ndarray, " n"]
    states: Float[np.ndarray, "n 8"]
    frame_rotations: Float[np.ndarray, "n 3 3"]

    def body_rotations(self) -> Float[np.ndarray, "n 3 3 3"]:
        """World (identity), frame (0_3R) and rotor (0_3R Rz(delta)) orientation per time."""
        n = self.ts.shape[0]
        out = np.empty((n, 3, 3, 3))
        out[:, 0] = np.eye(3)
        out[:, 1] = self.frame_rotations
        out[:, 2] = self.frame_rotations @ rot_z(self.states[:, 3])
        return out


def _forward(x0, times, params):
    """Simulate from t = 0 and keep the requested increasing times (all >= 0)."""
    first = 0 if times[0] == 0.0 else 1
    grid = times if first == 0 else np.concatenate([[0.0], times])
    if grid.size < 2:  # simulate needs two times; only t = 0 was asked for
        grid = np.array([0.0, 1e-6])
    traj = simulate(x0, grid, params)
    keep = slice(first, first + times.size)
    return np.asarray(traj.ys)[keep], quat_to_matrix(np.asarray(traj.quaternion)[keep])


def simulated_motion(x0, times: Float[np.ndarray, " n"], params: GyroParams) -> Motion:
    """The motion from ``x0`` (at t = 0) at ``times`` (any order; negative times allowed).

    The model is simulated once forwards over all times >= 0 and, if some are negative, once
    backwards over those (time reversal, see the module docstring).

    Arguments:
        x0: the study's initial state at t = 0.
        times: times, s.
        params: the gyroscope.

    Returns:
        A :class:`Motion` at ``times`` (same order).
    """
    times = np.asarray(times, dtype=float)
    unique, inverse = np.unique(times, return_inverse=True)
    x0 = np.asarray(x0, dtype=float)
    states = np.empty((unique.size, 8))
    rotations = np.empty((unique.size, 3, 3))
    ahead = unique >= 0.0
    if ahead.any():
        states[ahead], rotations[ahead] = _forward(x0, unique[ahead], params)
    if (~ahead).any():
        back = -unique[~ahead][::-1]  # increasing positive times
        reversed_x0 = np.concatenate([x0[:4], -x0[4:]])
        reversed_params = params.replace(
            bearing_damping=-params.bearing_damping, pivot_damping=-params.pivot_damping
        )
        ys, rots = _forward(reversed_x0, back, reversed_params)
        ys = np.concatenate([ys[:, :4], -ys[:, 4:]], axis=1)
        states[~ahead], rotations[~ahead] = ys[::-1], rots[::-1]
    return Motion(ts=times, states=states[inverse], frame_rotations=rotations[inverse])


def read_trajectory(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read and check a trajectory CSV (``t`` and the study's eight state columns, SI).

    Raises:
        InputError: unreadable file, missing column, fewer than two rows, non-finite value, or
            times that do not strictly increase (the message names the row).
    """
    table = read_csv(path, required=("t",) + STATE_NAMES)
    t = table["t"]
    if t.size < 2:
        raise InputError(f"trajectory {str(path)!r} needs at least two rows, has {t.size}")
    for name in ("t",) + STATE_NAMES:
        bad = np.flatnonzero(~np.isfinite(table[name]))
        if bad.size:
            raise InputError(
                f"trajectory {str(path)!r} row {bad[0] + 2}: {name} is not a finite number"
            )
    steps = np.diff(t)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 3
        raise InputError(
            f"trajectory {str(path)!r} row {row}: t = {t[row - 2]:g} does not increase"
        )
    return {name: table[name] for name in ("t",) + STATE_NAMES}


def _accelerations(table: dict[str, np.ndarray], params: GyroParams) -> np.ndarray | None:
    """d/dt of the rates at every row from the study's ODE, or None where it is singular."""
    states = np.stack([table[name] for name in STATE_NAMES], axis=1)
    if np.min(np.abs(np.sin(states[:, 1]))) < _MIN_SIN_BETA:
        return None  # the Euler-angle ODE is singular at beta = 0
    rhs = np.asarray(_batched_rhs(params, jnp.asarray(states)))[:, 4:]
    return rhs if np.all(np.isfinite(rhs)) else None


@jax.jit
def _batched_rhs(params, states):
    return jax.vmap(lambda x: euler_rhs(params, x))(states)


def interpolated_motion(
    table: dict[str, np.ndarray], times: Float[np.ndarray, " n"], params: GyroParams | None = None
) -> Motion:
    """The motion at ``times`` interpolated from a trajectory table (see the module docstring).

    With ``params``, each angle follows a quintic Hermite spline through its value, rate and
    acceleration (from the study's ODE) at the rows, and each rate a cubic one through its value
    and acceleration; without them (or where the ODE is singular, beta = 0) a cubic through value
    and rate, and the rates linearly. Times slightly outside the table (motion-blur sub-frames of
    the first or last frame) use the end interval's spline.
    """
    t = table["t"]
    times = np.asarray(times, dtype=float)
    acc = _accelerations(table, params) if params is not None else None
    i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 2)
    h = t[i + 1] - t[i]
    s = (times - t[i]) / h
    s2, s3, s4, s5 = s**2, s**3, s**4, s**5
    cubic = (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)
    quintic = (
        1 - 10 * s3 + 15 * s4 - 6 * s5,
        s - 6 * s3 + 8 * s4 - 3 * s5,
        0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
        0.5 * s3 - s4 + 0.5 * s5,
        -4 * s3 + 7 * s4 - 3 * s5,
        10 * s3 - 15 * s4 + 6 * s5,
    )
    states = np.empty((times.size, 8))
    for k in range(4):
        y, dy = table[STATE_NAMES[k]], table[STATE_NAMES[k + 4]]
        if acc is None:
            c0, c1, c2, c3 = cubic
            states[:, k] = c0 * y[i] + c1 * h * dy[i] + c2 * y[i + 1] + c3 * h * dy[i + 1]
        else:
            q0, q1, q2, q3, q4, q5 = quintic
            ddy = acc[:, k]
            states[:, k] = (
                q0 * y[i]
                + q1 * h * dy[i]
                + q2 * h * h * ddy[i]
                + q3 * h * h * ddy[i + 1]
                + q4 * h * dy[i + 1]
                + q5 * y[i + 1]
            )
    for k in range(4, 8):
        y = table[STATE_NAMES[k]]
        if acc is None:
            states[:, k] = (1 - s) * y[i] + s * y[i + 1]
        else:
            c0, c1, c2, c3 = cubic
            dy = acc[:, k - 4]
            states[:, k] = c0 * y[i] + c1 * h * dy[i] + c2 * y[i + 1] + c3 * h * dy[i + 1]
    rotations = frame_matrix(states[:, 0], states[:, 1], states[:, 2])
    return Motion(ts=times, states=states, frame_rotations=rotations)


def frame_count(t_end: float, fps: float) -> int:
    """Frames in a clip of ``t_end`` seconds: ``floor(t_end * fps)`` (frame k at t = k / fps)."""
    for name, value in (("fps", fps), ("t_end", t_end)):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value <= 0
        ):
            raise InputError(f"{name} must be a positive number, got {value!r}")
    n = int(math.floor(t_end * fps + 1e-9))
    if n < 1:
        raise InputError(f"t_end = {t_end:g} s is shorter than one frame at {fps:g} fps")
    return n
