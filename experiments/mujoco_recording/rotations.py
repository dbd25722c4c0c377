"""Rotations of the toy's frame and of the camera, written here (none of gyrofit's helpers is used).

Quaternions are (w, x, y, z); the frame's attitude is R = Rz(alpha) Rx(beta) Rz(gamma), the
study's Euler angles, and its angular velocity is taken in the frame's axes {3}. A rotation vector
v is the turn by |v| rad about v / |v| (``rotvec_matrix``, ``matrix_rotvec``).
"""

from __future__ import annotations

import math

import numpy as np


def quat_mul(p, q):
    """Hamilton product of (w, x, y, z) quaternions."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_from_euler(alpha, beta, gamma):
    """Unit quaternion of Rz(alpha) Rx(beta) Rz(gamma)."""
    qz = lambda a: np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])  # noqa: E731
    qx = np.array([math.cos(beta / 2), math.sin(beta / 2), 0.0, 0.0])
    return quat_mul(quat_mul(qz(alpha), qx), qz(gamma))


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of (..., 4) quaternions (w, x, y, z), normalised first."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def euler_from_matrix(R):
    """(alpha, beta, gamma) of R = Rz(alpha) Rx(beta) Rz(gamma), each wrapped to (-pi, pi]."""
    alpha = np.arctan2(R[..., 0, 2], -R[..., 1, 2])
    beta = np.arctan2(np.hypot(R[..., 0, 2], R[..., 1, 2]), R[..., 2, 2])
    gamma = np.arctan2(R[..., 2, 0], R[..., 2, 1])
    return alpha, beta, gamma


def euler_matrix(alpha, beta, gamma):
    ca, sa, cb, sb, cg, sg = (f(v) for v in (alpha, beta, gamma) for f in (math.cos, math.sin))
    rz = lambda c, s: np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # noqa: E731
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]])
    return rz(ca, sa) @ rx @ rz(cg, sg)


def body_rates(beta, gamma, alpha_dot, beta_dot, gamma_dot):
    """The frame's angular velocity in {3} from the Euler rates."""
    sb, cb, sg, cg = math.sin(beta), math.cos(beta), math.sin(gamma), math.cos(gamma)
    return np.array(
        [
            alpha_dot * sb * sg + beta_dot * cg,
            alpha_dot * sb * cg - beta_dot * sg,
            alpha_dot * cb + gamma_dot,
        ]
    )


def euler_rates(beta, gamma, omega):
    """(alpha_dot, beta_dot, gamma_dot) from the body rates omega (..., 3) in {3}; beta > 0."""
    w0, w1, w2 = np.moveaxis(np.asarray(omega), -1, 0)
    sg, cg = np.sin(gamma), np.cos(gamma)
    alpha_dot = (w0 * sg + w1 * cg) / np.sin(beta)
    beta_dot = w0 * cg - w1 * sg
    gamma_dot = w2 - alpha_dot * np.cos(beta)
    return alpha_dot, beta_dot, gamma_dot


def frame_rotations(states):
    return np.stack([euler_matrix(a, b, g) for a, b, g in states[:, :3]])


def rotvec_matrix(v):
    """The rotation matrix of rotation vector v (rad), by Rodrigues' formula."""
    v = np.asarray(v, float)
    angle = float(np.linalg.norm(v))
    if angle == 0.0:
        return np.eye(3)
    x, y, z = v / angle
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def matrix_rotvec(R):
    """Rotation vectors (..., 3), rad, of rotation matrices (..., 3, 3) turning less than pi."""
    R = np.asarray(R, float)
    axis = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    s = 0.5 * np.linalg.norm(axis, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1)
    angle = np.arctan2(s, c)
    scale = np.where(s > 1e-12, angle / np.maximum(2 * s, 1e-300), 0.5)
    return axis * scale[..., None]
