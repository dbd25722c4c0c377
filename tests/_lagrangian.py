"""A second formulation of the gyroscope's dynamics: Lagrange's equations through autodiff.

Independent of the Newton-Euler code: only the kinetic and potential energy in the study's
generalised coordinates q = (alpha, beta, gamma, delta) are written down; the mass matrix and the
Coriolis/gravity terms come from jax.hessian / jax.jacfwd. Friction enters through Rayleigh's
dissipation function D = 1/2 c_pivot |omega|^2 + 1/2 c_bearing delta_dot^2.
"""

import jax
import jax.numpy as jnp

from gyrofit._rotation import body_rates, rot_z


def kinetic_energy(params, q, q_dot):
    omega = body_rates(q[1], q[2], q_dot[0], q_dot[1], q_dot[2])
    r_OG = jnp.array([0.0, 0.0, 1.0]) * params.L
    v_G = jnp.cross(omega, r_OG)
    R34 = rot_z(q[3])
    I_rotor = R34 @ jnp.diag(params.I_rotor) @ R34.T
    omega_rotor = omega + jnp.array([0.0, 0.0, 1.0]) * q_dot[3]
    return 0.5 * (
        omega @ (params.I_frame * omega)
        + params.m_frame * v_G @ v_G
        + omega_rotor @ I_rotor @ omega_rotor
        + params.m_rotor * v_G @ v_G
    )


def potential_energy(params, q):
    return (params.m_frame + params.m_rotor) * params.g * params.L * jnp.cos(q[1])


def dissipation(params, q, q_dot):
    omega = body_rates(q[1], q[2], q_dot[0], q_dot[1], q_dot[2])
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
