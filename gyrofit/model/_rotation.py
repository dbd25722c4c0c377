"""Rotations for the whole package: matrices, quaternions and the study's z-x-z Euler angles.

Every function here works on NumPy arrays (host code: rendering, extraction, reports) and on JAX
arrays or tracers (the dynamics, simulation and fits) alike: NumPy in gives NumPy out, JAX in
gives JAX out. All of them broadcast over leading axes; matrices are ``(..., 3, 3)``, vectors
``(..., 3)`` and quaternions ``(..., 4)``.

The study writes *passive* matrices, e.g. ``1_0R = [[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]]`` maps
components in {0} to components in {1}. Here ``frame_matrix(alpha, beta, gamma)`` is the *active*
orientation of the frame, ``0_3R = Rz(alpha) Rx(beta) Rz(gamma)``: it maps components in {3} to
{0}, and equals the transpose of the study's ``3_2R 2_1R 1_0R``. Its third column is the axis (tip
direction) ``(sin a sin b, -cos a sin b, cos b)``; its third row is
``(sin b sin g, sin b cos g, cos b)``, the vertical in {3}.

Quaternions are ``(w, x, y, z)``, unit, and rotate {3} components into {0}.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float


def array_namespace(*values):
    """``jax.numpy`` if any value is a JAX array (or tracer), else ``numpy``."""
    for value in values:
        if isinstance(value, jax.Array):
            return jnp
    return np


def _matrix(xp, rows):
    """Stack nine same-shaped entries, row by row, into ``(..., 3, 3)``."""
    if xp is np:
        # Filled in place: the same values as the stacks, in fewer NumPy calls.
        entries = [np.asarray(entry) for row in rows for entry in row]
        shapes = {entry.shape for entry in entries}
        shape = shapes.pop() if len(shapes) == 1 else np.broadcast_shapes(*shapes)
        dtypes = {entry.dtype for entry in entries}
        dtype = dtypes.pop() if len(dtypes) == 1 else np.result_type(*dtypes)
        out = np.empty((*shape, 3, 3), dtype)
        for i, entry in enumerate(entries):
            out[..., i // 3, i % 3] = entry
        return out
    return xp.stack([xp.stack(row, axis=-1) for row in rows], axis=-2)


def rot_x(angle) -> Float[Array, "*batch 3 3"]:
    """Active rotation by ``angle`` about x."""
    xp = array_namespace(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    zero, one = xp.zeros_like(c), xp.ones_like(c)
    return _matrix(xp, [[one, zero, zero], [zero, c, -s], [zero, s, c]])


def rot_y(angle) -> Float[Array, "*batch 3 3"]:
    """Active rotation by ``angle`` about y."""
    xp = array_namespace(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    zero, one = xp.zeros_like(c), xp.ones_like(c)
    return _matrix(xp, [[c, zero, s], [zero, one, zero], [-s, zero, c]])


def rot_z(angle) -> Float[Array, "*batch 3 3"]:
    """Active rotation by ``angle`` about z (the study's passive ``1_0R`` is its transpose)."""
    xp = array_namespace(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    zero, one = xp.zeros_like(c), xp.ones_like(c)
    return _matrix(xp, [[c, -s, zero], [s, c, zero], [zero, zero, one]])


def skew(v: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """The cross-product matrix ``[v]x`` of vectors ``v``: ``[v]x w = v x w``."""
    xp = array_namespace(v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    if xp is np:  # filled in place, the zeros left as they are
        out = np.zeros(v.shape + (3,))
        out[..., 0, 1], out[..., 0, 2] = -z, y
        out[..., 1, 0], out[..., 1, 2] = z, -x
        out[..., 2, 0], out[..., 2, 1] = -y, x
        return out
    zero = xp.zeros_like(x)
    return _matrix(xp, [[zero, -z, y], [z, zero, -x], [-y, x, zero]])


def rotation_vector_matrix(v: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """Rodrigues' formula: the rotation ``exp([v]x)`` by ``|v|`` radians about ``v``.

    Arguments:
        v: rotation vectors (axis times angle, rad).

    Returns:
        Their rotation matrices (the identity for ``v = 0``).
    """
    xp = array_namespace(v)
    theta = xp.linalg.norm(v, axis=-1, keepdims=True)[..., None]
    vx = skew(v)
    small = theta < 1e-8
    safe = xp.where(small, 1.0, theta)
    a = xp.where(small, 1.0 - theta**2 / 6.0, xp.sin(safe) / safe)
    b = xp.where(small, 0.5 - theta**2 / 24.0, (1.0 - xp.cos(safe)) / safe**2)
    return xp.eye(3) + a * vx + b * (vx @ vx)


def frame_matrix(alpha, beta, gamma) -> Float[Array, "*batch 3 3"]:
    """Orientation of the frame body {3} in {0}: ``Rz(alpha) Rx(beta) Rz(gamma)``."""
    return rot_z(alpha) @ rot_x(beta) @ rot_z(gamma)


def axis_direction(alpha, beta) -> Float[Array, "*batch 3"]:
    """Unit vector along the gyroscope's axis (O towards the tip) in {0}."""
    xp = array_namespace(alpha, beta)
    sb = xp.sin(beta)
    return xp.stack([xp.sin(alpha) * sb, -xp.cos(alpha) * sb, xp.cos(beta)], axis=-1)


def axis_angles(direction: Float[Array, "*batch 3"]):
    """``(alpha, beta)`` of axis directions (any length; the inverse of :func:`axis_direction`)."""
    xp = array_namespace(direction)
    n = direction / xp.linalg.norm(direction, axis=-1, keepdims=True)
    alpha = xp.arctan2(n[..., 0], -n[..., 1])
    beta = xp.arccos(xp.clip(n[..., 2], -1.0, 1.0))
    return alpha, beta


def body_rates(beta, gamma, alpha_dot, beta_dot, gamma_dot) -> Float[Array, "*batch 3"]:
    """The frame's angular velocity in {3} from Euler rates (the study's ``3_omega_3``)."""
    xp = array_namespace(beta, gamma, alpha_dot, beta_dot, gamma_dot)
    sb, cb = xp.sin(beta), xp.cos(beta)
    sg, cg = xp.sin(gamma), xp.cos(gamma)
    return xp.stack(
        [
            alpha_dot * sb * sg + beta_dot * cg,
            alpha_dot * sb * cg - beta_dot * sg,
            alpha_dot * cb + gamma_dot,
        ],
        axis=-1,
    )


# The Hamilton product's entry i is the sum over j of SIGN[i, j] p_j q_Q[i, j]: one gather, two
# products and a sum, the terms summed in the order they are written.
_HAMILTON_Q = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_HAMILTON_SIGN = np.array(
    [[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0]]
)


def quat_multiply(
    p: Float[Array, "*batch 4"], q: Float[Array, "*batch 4"]
) -> Float[Array, "*batch 4"]:
    """Hamilton product ``p q``."""
    terms = p[..., None, :] * q[..., _HAMILTON_Q] * _HAMILTON_SIGN
    return ((terms[..., 0] + terms[..., 1]) + terms[..., 2]) + terms[..., 3]


def quat_rate(
    q: Float[Array, "*batch 4"], omega: Float[Array, "*batch 3"]
) -> Float[Array, "*batch 4"]:
    """``dq/dt = q (0, omega) / 2`` for body rates ``omega``: the Hamilton product with a pure
    quaternion, written out elementwise (the same arithmetic as :func:`quat_multiply`, without
    its zero terms)."""
    xp = array_namespace(q, omega)
    w, x, y, z = (q[..., i] for i in range(4))
    a, b, c = (omega[..., i] for i in range(3))
    product = xp.stack(
        [
            -x * a - y * b - z * c,
            w * a + y * c - z * b,
            w * b - x * c + z * a,
            w * c + x * b - y * a,
        ],
        axis=-1,
    )
    return 0.5 * product


def quat_from_euler(alpha, beta, gamma) -> Float[Array, "*batch 4"]:
    """Unit quaternion of ``frame_matrix(alpha, beta, gamma)``."""
    xp = array_namespace(alpha, beta, gamma)
    alpha, beta, gamma = xp.broadcast_arrays(alpha, beta, gamma)
    zero = xp.zeros_like(alpha)

    def turn(angle, axis):
        parts = [zero, zero, zero]
        parts[axis] = xp.sin(angle / 2)
        return xp.stack([xp.cos(angle / 2), *parts], axis=-1)

    return quat_multiply(quat_multiply(turn(alpha, 2), turn(beta, 0)), turn(gamma, 2))


# Entry k of a rotation matrix (row by row) from its unit quaternion (w, x, y, z), as
# ONE[k] + TWICE[k] (q_A q_B + SIGN[k] q_C q_D): 1 - 2 (y y + z z) on the diagonal,
# 2 (x y - w z) and the like off it; gathered, each entry is the same arithmetic as written out.
def _entry_table():
    names = "wxyz"
    written = [
        "1-yy-zz", "2+xy-wz", "2+xz+wy",
        "2+xy+wz", "1-xx-zz", "2+yz-wx",
        "2+xz-wy", "2+yz+wx", "1-xx-yy",
    ]  # fmt: skip
    one = np.array([float(e[0] == "1") for e in written])
    twice = np.array([-2.0 if e[0] == "1" else 2.0 for e in written])
    first = [(names.index(e[2]), names.index(e[3])) for e in written]
    second = [(names.index(e[5]), names.index(e[6])) for e in written]
    # on the diagonal both squares are subtracted: -2 (a + b), so the sign inside is +
    sign = np.array([1.0 if e[0] == "1" or e[4] == "+" else -1.0 for e in written])
    index = np.array([[a for a, _ in first], [b for _, b in first]])
    index2 = np.array([[a for a, _ in second], [b for _, b in second]])
    return one, twice, np.concatenate([index, index2]), sign


_ENTRY_ONE, _ENTRY_TWICE, _ENTRY_INDEX, _ENTRY_SIGN = _entry_table()


def quat_to_matrix(q: Float[Array, "*batch 4"]) -> Float[Array, "*batch 3 3"]:
    """Rotation matrix of a quaternion; normalises first, so a slightly drifted norm is harmless."""
    xp = array_namespace(q)
    q = q / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    gathered = q[..., _ENTRY_INDEX]  # (..., 4, 9): q_A, q_B, q_C, q_D of each entry
    a, b, c, d = (gathered[..., i, :] for i in range(4))
    entries = _ENTRY_ONE + _ENTRY_TWICE * (a * b + _ENTRY_SIGN * c * d)
    return entries.reshape(*q.shape[:-1], 3, 3)


def quat_vertical(q: Float[Array, "*batch 4"]) -> Float[Array, "*batch 3"]:
    """The vertical z0 in {3} components: the third row of :func:`quat_to_matrix` (only it),
    written out elementwise."""
    xp = array_namespace(q)
    q = q / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    w, x, y, z = (q[..., i] for i in range(4))
    return xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def quat_axis(q: Float[Array, "*batch 4"]) -> Float[Array, "*batch 3"]:
    """The axis z3 in {0}: the third column of :func:`quat_to_matrix` (only it), written out
    elementwise."""
    xp = array_namespace(q)
    q = q / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True))
    w, x, y, z = (q[..., i] for i in range(4))
    return xp.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def wrap_angle(angle):
    """Map an angle to (-pi, pi]."""
    xp = array_namespace(angle)
    return xp.pi - xp.mod(xp.pi - angle, 2 * xp.pi)


def unwrap_by_steps(values, predicted_steps) -> np.ndarray:
    """Unwrap ``values`` (n,) so that each step is ``predicted_steps`` (n - 1,) plus a remainder
    within half a turn: where samples are far apart (missing frames) the whole turns follow the
    prediction instead of the smallest step. The first value is kept as it is."""
    values = np.asarray(values, float)
    predicted = np.asarray(predicted_steps, float)
    steps = predicted + wrap_angle(np.diff(values) - predicted)
    return values[0] + np.concatenate([[0.0], np.cumsum(steps)])
