"""The study's four Newton–Euler equations (1)–(4), solved for the accelerations.

Unknowns, twelve in all: the frame's angular acceleration in {3} (three), the rotor's relative
acceleration delta_ddot (one), the force of the frame on the rotor at G in {4} (three), the moment
of the frame on the rotor about G in {4}, x and y (two; its z part is the bearing torque, zero
without friction), and the force of the ground on the frame at O in {3} (three). Equations, twelve
in all:

1. rotor, linear:   F_rotor + 4_0R W_rotor = m_rotor a_G
2. rotor, angular:  M_rotor = I_rotor dw4/dt + w4 x I_rotor w4           (z part: the first EOM)
3. frame, linear:   F_frame + 3_0R W_frame - 3_4R F_rotor = m_frame a_G
4. frame, angular:  0 = M_O = dh_G/dt + 3_4R M_rotor + r_OG x F_frame      (three more EOMs)

Equations (1), (3) and the x, y parts of (2) give the constraint forces directly once the
accelerations are known, so substituting them leaves four equations (4 and the z part of 2) affine
in the four accelerations; forward-mode autodiff reads off their matrix (the JAX analogue of the
study's ``equationsToMatrix``) and one 4 x 4 solve gives the accelerations, then the forces.
Written with the frame's body rates as generalised speeds, the system is regular at every
attitude; :func:`euler_rhs` maps it to the study's Euler-angle state (singular at beta = 0, pi).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._params import GyroParams
from ._rotation import body_rates, frame_matrix, rot_z

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float

# NumPy, not jnp: importing gyrofit must not start a JAX backend (jax.distributed needs that).
E_Z = np.array([0.0, 0.0, 1.0])


class NewtonEuler(NamedTuple):
    """Solution of the Newton–Euler system at one state.

    Attributes:
        omega_dot: the frame's angular acceleration in {3}, rad/s^2.
        delta_ddot: the rotor's acceleration relative to the frame, rad/s^2.
        rotor_force: force of the frame on the rotor at G, in {4}, N.
        rotor_moment: moment of the frame on the rotor about G, in {4}, N m.
        pivot_force: force of the ground on the frame at O, in {3}, N.
    """

    omega_dot: Float[Array, "3"]
    delta_ddot: Float[Array, ""]
    rotor_force: Float[Array, "3"]
    rotor_moment: Float[Array, "3"]
    pivot_force: Float[Array, "3"]


def newton_euler(
    params: GyroParams,
    up_in_body: Float[Array, "3"],
    omega: Float[Array, "3"],
    delta: Float[Array, ""],
    delta_dot: Float[Array, ""],
) -> NewtonEuler:
    """Solve the study's equations (1)–(4) for accelerations and constraint forces.

    The structure does most of the elimination: (1) gives the rotor force and (3) the pivot force
    in terms of G's acceleration, (2) gives the rotor moment, so (4) and the axial part of (2) are
    four equations in the four accelerations. They are affine; forward-mode autodiff reads off the
    4 x 4 matrix (the study's ``equationsToMatrix``) and one solve gives the accelerations.

    Arguments:
        params: the gyroscope.
        up_in_body: the vertical z0 in {3} components (third row of the frame's orientation).
        omega: the frame's angular velocity in {3}, rad/s.
        delta: the rotor's angle relative to the frame, rad.
        delta_dot: its rate, rad/s.

    Returns:
        A :class:`NewtonEuler` with the accelerations and the constraint forces.
    """
    r_OG = jnp.stack([0.0 * params.L, 0.0 * params.L, params.L])
    gravity = -params.g * up_in_body  # acceleration of gravity in {3}
    R43 = rot_z(delta).T  # the study's passive 4_3R
    I_f, I_r = params.I_frame, params.I_rotor
    bearing_torque = -params.bearing_damping * delta_dot  # on the rotor, about its axis
    pivot_moment = -params.pivot_damping * omega  # ball-joint friction on the frame
    w4 = R43 @ (omega + delta_dot * E_Z)

    def forces(accelerations):
        omega_dot, delta_ddot = accelerations[:3], accelerations[3]
        a_G = jnp.cross(omega_dot, r_OG) + jnp.cross(omega, jnp.cross(omega, r_OG))
        # (1) rotor, linear, in {4}: the frame's force on the rotor at G.
        F_rotor = params.m_rotor * (R43 @ a_G) - params.m_rotor * (R43 @ gravity)
        # (2) rotor, angular about G, in {4}: the moment the frame must apply to the rotor.
        dw4 = R43 @ (omega_dot + jnp.cross(omega, delta_dot * E_Z) + delta_ddot * E_Z)
        M_rotor = I_r * dw4 + jnp.cross(w4, I_r * w4)
        # (3) frame, linear, in {3}: the ground's force on the frame at O.
        F_frame = params.m_frame * (a_G - gravity) + R43.T @ F_rotor
        return F_rotor, M_rotor, F_frame

    def residual(accelerations):
        omega_dot = accelerations[:3]
        F_rotor, M_rotor, F_frame = forces(accelerations)
        # (4) frame, angular about G, in {3}: the ground's moment about O is only friction.
        h_dot = I_f * omega_dot + jnp.cross(omega, I_f * omega)
        eq4 = pivot_moment - (h_dot + R43.T @ M_rotor + jnp.cross(r_OG, F_frame))
        # (2), z: the bearing transmits no axial moment but its friction — the first EOM.
        return jnp.concatenate([eq4, (M_rotor[2] - bearing_torque)[None]])

    zero = jnp.zeros(4, dtype=omega.dtype)
    accelerations = jnp.linalg.solve(jax.jacfwd(residual)(zero), -residual(zero))
    F_rotor, M_rotor, F_frame = forces(accelerations)
    return NewtonEuler(
        omega_dot=accelerations[:3],
        delta_ddot=accelerations[3],
        rotor_force=F_rotor,
        rotor_moment=M_rotor,
        pivot_force=F_frame,
    )


def euler_rhs(params: GyroParams, state: Float[Array, "8"]) -> Float[Array, "8"]:
    """The study's ODE: d/dt X for X = (alpha, beta, gamma, delta, and their rates).

    Singular at beta = 0 and beta = pi (the Euler-angle chart, not the physics); :func:`simulate`
    integrates a quaternion instead. Useful to compare with the study's ``state_space.m``.

    Arguments:
        params: the gyroscope.
        state: the study's 8-state X, radians and rad/s.

    Returns:
        d/dt X = (alpha_dot, beta_dot, gamma_dot, delta_dot, h1, h2, h3, h4).
    """
    angles, rates = state[:3], state[4:7]

    def omega_of(angles):
        return body_rates(angles[1], angles[2], rates[0], rates[1], rates[2])

    omega, omega_dot_from_angles = jax.jvp(omega_of, (angles,), (rates,))
    up = frame_matrix(angles[0], angles[1], angles[2])[2]
    sol = newton_euler(params, up, omega, state[3], state[7])
    # omega_dot = E(beta, gamma) q_ddot + (dE/dt) q_dot, and E is the Jacobian of omega in the
    # rates.
    E = jax.jacfwd(lambda r: body_rates(angles[1], angles[2], r[0], r[1], r[2]))(rates)
    q_ddot = jnp.linalg.solve(E, sol.omega_dot - omega_dot_from_angles)
    return jnp.concatenate([rates, state[7:8], q_ddot, sol.delta_ddot[None]])
