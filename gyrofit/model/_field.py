"""The equations of motion in closed form: what the ODE solver integrates.

:func:`gyrofit.body_vector_field` solves the study's Newton–Euler equations (accelerations and
constraint forces together: autodiff reads their 4 x 4 matrix off the equations, then a general
solve) at every evaluation. Integration needs only the accelerations, and eliminating the
constraint forces by hand leaves the angular-momentum balance of the whole toy about O plus the
rotor's axial balance:

    d/dt H_O = r_OG x (m g) + (pivot friction),    H_O = A omega + J(delta) omega_rotor,
    e_z . d/dt (J omega_rotor) = (bearing friction),

with A = I_frame + m L^2 diag(1, 1, 0), J the rotor's inertia about G in {3} and
omega_rotor = omega + delta_dot e_z. J keeps e_z as an eigenvector (the rotor turns about z3), so
the axial rows decouple and the transverse rows are a 2 x 2 solve: a few dozen flops instead of a
general factorisation. Same state layout and same values as the Newton–Euler form (tests check
agreement to rounding for asymmetric rotors and friction), about an order of magnitude faster
under ``vmap``, and a smaller program to compile: :func:`gyrofit.simulate` (and with it the fit)
and the sweeps integrate this form; the Newton–Euler form gives the constraint forces and is the
reference it is held to.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from ._params import GyroParams
from ._rotation import quat_rate
from ._rotation import quat_vertical as up_in_body

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float


def closed_form_vector_field(t, y: Float[Array, "10"], params: GyroParams) -> Float[Array, "10"]:
    """d/dt of the core's solver state ``(q, omega, delta, delta_dot, alpha + gamma)``.

    Equal to :func:`gyrofit.body_vector_field` (diffrax signature ``f(t, y, args)``).
    """
    q, delta, delta_dot = y[0:4], y[7], y[8]
    wx, wy, wz = y[4], y[5], y[6]
    up = up_in_body(q)
    mL2 = params.m_total * params.L**2
    ax, ay, az = params.I_frame[0] + mL2, params.I_frame[1] + mL2, params.I_frame[2]
    Ix, Iy, Iz = params.I_rotor[0], params.I_rotor[1], params.I_rotor[2]
    c, s = jnp.cos(delta), jnp.sin(delta)
    # The rotor's inertia in {3}: Rz(delta) diag(I_rotor) Rz(delta)^T (transverse block).
    Jxx, Jyy, Jxy = Ix * c * c + Iy * s * s, Ix * s * s + Iy * c * c, (Ix - Iy) * c * s
    h_x, h_y = Jxx * wx + Jxy * wy, Jxy * wx + Jyy * wy  # rotor momentum J omega_rotor, x and y
    h_z = Iz * (wz + delta_dot)
    H_x, H_y, H_z = ax * wx + h_x, ay * wy + h_y, az * wz + h_z
    mgL = params.m_total * params.g * params.L
    bearing = -params.bearing_damping * delta_dot  # torque on the rotor about its axis
    # Moments about O in {3}: gravity r_OG x (-m g up) and ball-joint friction.
    M_x = mgL * up[1] - params.pivot_damping * wx
    M_y = -mgL * up[0] - params.pivot_damping * wy
    M_z = -params.pivot_damping * wz
    # dJ/dt omega_rotor = delta_dot (S J - J S) omega, S = [e_z]x (transverse block only).
    Jdot_x = delta_dot * (-2 * Jxy * wx + (Jxx - Jyy) * wy)
    Jdot_y = delta_dot * ((Jxx - Jyy) * wx + 2 * Jxy * wy)
    rhs_x = M_x - (wy * H_z - wz * H_y) - Jdot_x
    rhs_y = M_y - (wz * H_x - wx * H_z) - Jdot_y
    A_xx, A_yy = ax + Jxx, ay + Jyy
    det = A_xx * A_yy - Jxy * Jxy
    wdot_x = (A_yy * rhs_x - Jxy * rhs_y) / det
    wdot_y = (A_xx * rhs_y - Jxy * rhs_x) / det
    # Axial rows: the whole toy's minus the rotor's leaves the frame's Euler equation.
    wdot_z = (M_z - (ay - ax) * wx * wy - bearing) / az
    delta_ddot = (bearing - (wx * h_y - wy * h_x)) / Iz - wdot_z
    omega = y[4:7]
    q_dot = quat_rate(q, omega)
    # d(alpha + gamma)/dt, regular at beta = 0 (as in the core).
    sum_rate = wz + (wx * up[0] + wy * up[1]) / (1.0 + up[2])
    return jnp.concatenate(
        [q_dot, jnp.stack([wdot_x, wdot_y, wdot_z, delta_dot, delta_ddot, sum_rate])]
    )
