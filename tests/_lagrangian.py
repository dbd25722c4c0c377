"""A second formulation of the gyroscope's dynamics: Lagrange's equations through autodiff.

Independent of the Newton-Euler code and of gyrofit's kinematics: the bodies' orientations are
written here from elementary rotations (frame R = Rz(alpha) Rx(beta) Rz(gamma), rotor R Rz(delta)),
and every velocity comes from differentiating them: a body's angular velocity in its own frame is
the axial vector of R^T dR/dt, and G's velocity is dR/dt (0, 0, L). Only the kinetic and potential
energy in the study's generalised coordinates q = (alpha, beta, gamma, delta) are written down; the
mass matrix and the Coriolis/gravity terms come from jax.hessian / jax.jacfwd. Friction enters
through Rayleigh's dissipation function D = 1/2 c_pivot |omega|^2 + 1/2 c_bearing delta_dot^2.
"""

import jax
import jax.numpy as jnp


def _about_z(angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _about_x(angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def frame_orientation(q):
    return _about_z(q[0]) @ _about_x(q[1]) @ _about_z(q[2])


def rotor_orientation(q):
    return frame_orientation(q) @ _about_z(q[3])


def _body_angular_velocity(orientation, q, q_dot):
    """The axial vector of R^T dR/dt: the body's angular velocity in its own frame."""
    R, R_dot = jax.jvp(orientation, (q,), (q_dot,))
    W = R.T @ R_dot
    return jnp.array([W[2, 1], W[0, 2], W[1, 0]])


def frame_angular_velocity(q, q_dot):
    return _body_angular_velocity(frame_orientation, q, q_dot)


def kinetic_energy(params, q, q_dot):
    omega_frame = frame_angular_velocity(q, q_dot)
    omega_rotor = _body_angular_velocity(rotor_orientation, q, q_dot)
    r_OG = jnp.array([0.0, 0.0, 1.0]) * params.L
    _, v_G = jax.jvp(lambda qq: frame_orientation(qq) @ r_OG, (q,), (q_dot,))
    # Both inertias are principal in their own bodies ({3} for the frame, {4} for the rotor).
    return 0.5 * (
        omega_frame @ (params.I_frame * omega_frame)
        + omega_rotor @ (params.I_rotor * omega_rotor)
        + (params.m_frame + params.m_rotor) * v_G @ v_G
    )


def potential_energy(params, q):
    height = (frame_orientation(q) @ jnp.array([0.0, 0.0, 1.0]))[2] * params.L
    return (params.m_frame + params.m_rotor) * params.g * height


def dissipation(params, q, q_dot):
    omega = frame_angular_velocity(q, q_dot)
    return 0.5 * params.pivot_damping * omega @ omega + 0.5 * params.bearing_damping * q_dot[3] ** 2


def lagrangian_rhs(params, state):
    """d/dt of the study's 8-state from Lagrange's equations."""
    q, q_dot = state[:4], state[4:]

    def lagrangian(q, q_dot):
        return kinetic_energy(params, q, q_dot) - potential_energy(params, q)

    mass = jax.hessian(lagrangian, argnums=1)(q, q_dot)
    mixed = jax.jacfwd(jax.grad(lagrangian, argnums=1), argnums=0)(q, q_dot)
    force = jax.grad(lagrangian, argnums=0)(q, q_dot) - mixed @ q_dot
    force = force - jax.grad(dissipation, argnums=2)(params, q, q_dot)
    return jnp.concatenate([q_dot, jnp.linalg.solve(mass, force)])
