"""Conserved quantities of the frictionless gyroscope: energy, vertical angular momentum, rotor
spin.

With no friction the total energy and the angular momentum about the vertical through O are
conserved (gravity's moment about O is horizontal), and so is the rotor's axial spin when the rotor
is axisymmetric (no moment about its axis). With friction they decay; that is how the fit sees it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax.numpy as jnp

from ._params import GyroParams
from ._rotation import body_rates, frame_matrix, rot_z

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float


class Invariants(NamedTuple):
    """Attributes:
    energy: kinetic plus potential energy (zero height at O), J.
    angular_momentum_z: angular momentum about the vertical through O, kg m^2/s.
    rotor_spin: the rotor's angular velocity along its axis, rad/s.
    """

    energy: Float[Array, ...]
    angular_momentum_z: Float[Array, ...]
    rotor_spin: Float[Array, ...]


def invariants_body(
    params: GyroParams,
    orientation: Float[Array, "3 3"],
    omega: Float[Array, "3"],
    delta: Float[Array, ""],
    delta_dot: Float[Array, ""],
) -> Invariants:
    """Invariants from the frame's orientation ({3} to {0}) and body rates."""
    r_OG = jnp.stack([0.0 * params.L, 0.0 * params.L, params.L])
    R34 = rot_z(delta)
    I_rotor_in_3 = R34 @ jnp.diag(params.I_rotor) @ R34.T
    omega_rotor = omega + jnp.stack([0.0 * delta_dot, 0.0 * delta_dot, delta_dot])
    v_G = jnp.cross(omega, r_OG)
    kinetic = 0.5 * (
        omega @ (params.I_frame * omega)
        + omega_rotor @ (I_rotor_in_3 @ omega_rotor)
        + params.m_total * (v_G @ v_G)
    )
    potential = params.m_total * params.g * params.L * orientation[2, 2]
    h_O = (
        params.I_frame * omega + I_rotor_in_3 @ omega_rotor + params.m_total * jnp.cross(r_OG, v_G)
    )
    return Invariants(
        energy=kinetic + potential,
        angular_momentum_z=orientation[2] @ h_O,
        rotor_spin=omega_rotor[2],
    )


def invariants(params: GyroParams, state: Float[Array, "8"]) -> Invariants:
    """Invariants of one study state X = (alpha, beta, gamma, delta, rates); regular at beta = 0."""
    alpha, beta, gamma, delta = state[0], state[1], state[2], state[3]
    omega = body_rates(beta, gamma, state[4], state[5], state[6])
    return invariants_body(params, frame_matrix(alpha, beta, gamma), omega, delta, state[7])
