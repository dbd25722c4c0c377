"""Rotation matrices, quaternions and the study's Euler angles (z-x-z: alpha, beta, gamma).

The study writes *passive* matrices, e.g. ``1_0R = [[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]]`` maps
components in {0} to components in {1}. Here ``frame_matrix(alpha, beta, gamma)`` is the *active*
orientation of the frame, ``0_3R = Rz(alpha) Rx(beta) Rz(gamma)``: it maps components in {3} to {0},
and equals the transpose of the study's ``3_2R 2_1R 1_0R``. Its third column is the axis (tip
direction) ``(sin a sin b, -cos a sin b, cos b)``; its third row is ``(sin b sin g, sin b cos g, cos b)``.

Quaternions are ``(w, x, y, z)``, unit, and rotate {3} components into {0}.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float


def rot_x(angle) -> Float[Array, "3 3"]:
    """Active rotation by ``angle`` about x."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.array([[one, zero, zero], [zero, c, -s], [zero, s, c]])


def rot_z(angle) -> Float[Array, "3 3"]:
    """Active rotation by ``angle`` about z (the study's passive ``1_0R`` is its transpose)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.array([[c, -s, zero], [s, c, zero], [zero, zero, one]])


def frame_matrix(alpha, beta, gamma) -> Float[Array, "3 3"]:
    """Orientation of the frame body {3} in {0}: ``Rz(alpha) Rx(beta) Rz(gamma)``."""
    return rot_z(alpha) @ rot_x(beta) @ rot_z(gamma)


def axis_direction(alpha, beta) -> Float[Array, 3]:
    """Unit vector along the gyroscope's axis (O towards the tip) in {0}."""
    return jnp.stack(
        [jnp.sin(alpha) * jnp.sin(beta), -jnp.cos(alpha) * jnp.sin(beta), jnp.cos(beta)]
    )


def body_rates(beta, gamma, alpha_dot, beta_dot, gamma_dot) -> Float[Array, 3]:
    """The frame's angular velocity in {3} from Euler rates (the study's ``3_omega_3``)."""
    sb, cb = jnp.sin(beta), jnp.cos(beta)
    sg, cg = jnp.sin(gamma), jnp.cos(gamma)
    return jnp.stack(
        [
            alpha_dot * sb * sg + beta_dot * cg,
            alpha_dot * sb * cg - beta_dot * sg,
            alpha_dot * cb + gamma_dot,
        ]
    )


def quat_multiply(p: Float[Array, 4], q: Float[Array, 4]) -> Float[Array, 4]:
    """Hamilton product ``p q``."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return jnp.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_from_euler(alpha, beta, gamma) -> Float[Array, 4]:
    """Unit quaternion of ``frame_matrix(alpha, beta, gamma)``."""
    zero = jnp.zeros_like(alpha)
    qa = jnp.stack([jnp.cos(alpha / 2), zero, zero, jnp.sin(alpha / 2)])
    qb = jnp.stack([jnp.cos(beta / 2), jnp.sin(beta / 2), zero, zero])
    qg = jnp.stack([jnp.cos(gamma / 2), zero, zero, jnp.sin(gamma / 2)])
    return quat_multiply(quat_multiply(qa, qb), qg)


def quat_to_matrix(q: Float[Array, 4]) -> Float[Array, "3 3"]:
    """Rotation matrix of a quaternion; normalises first, so a slightly drifted norm is harmless."""
    w, x, y, z = q / jnp.sqrt(jnp.sum(q * q))
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def wrap_angle(angle):
    """Map an angle to (-pi, pi]."""
    return jnp.pi - jnp.mod(jnp.pi - angle, 2 * jnp.pi)


def wrap_angle_np(angle) -> np.ndarray:
    """:func:`wrap_angle` in NumPy, for host-side code (extraction, reports)."""
    return np.pi - np.mod(np.pi - np.asarray(angle, float), 2 * np.pi)


def unwrap_by_steps(values, predicted_steps) -> np.ndarray:
    """Unwrap ``values`` (n,) so that each step is ``predicted_steps`` (n - 1,) plus a remainder
    within half a turn: where samples are far apart (missing frames) the whole turns follow the
    prediction instead of the smallest step. The first value is kept as it is."""
    values = np.asarray(values, float)
    predicted = np.asarray(predicted_steps, float)
    steps = predicted + wrap_angle_np(np.diff(values) - predicted)
    return values[0] + np.concatenate([[0.0], np.cumsum(steps)])
