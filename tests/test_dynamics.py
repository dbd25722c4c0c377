"""The Newton-Euler equations against an independent Lagrangian formulation and exact statics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _lagrangian import lagrangian_rhs

import gyrofit


def random_states(seed, n):
    rng = np.random.default_rng(seed)
    states = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.15, np.pi - 0.15, n),  # away from the Euler chart's singularity
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.normal(0, 3, n),
            rng.normal(0, 3, n),
            rng.normal(0, 10, n),
            rng.normal(0, 400, n),
        ]
    )
    return jnp.asarray(states)


@pytest.fixture(scope="module")
def both_forms():
    newton = jax.jit(jax.vmap(gyrofit.euler_rhs, in_axes=(None, 0)))
    lagrange = jax.jit(jax.vmap(lagrangian_rhs, in_axes=(None, 0)))
    return newton, lagrange


def _params_variants(params):
    # The study's toy; a non-axisymmetric rotor (delta matters); friction on.
    return {
        "study": params,
        "asymmetric_rotor": params.replace(I_rotor=jnp.array([1.0e-5, 1.8e-5, 2.6e-5])),
        "friction": params.replace(bearing_damping=2e-6, pivot_damping=5e-5),
        "long_arm": params.replace(L=0.07, g=3.7),
    }


@pytest.mark.parametrize("variant", ["study", "asymmetric_rotor", "friction", "long_arm"])
def test_newton_euler_equals_lagrange(params, both_forms, variant):
    newton, lagrange = both_forms
    p = _params_variants(params)[variant]
    states = random_states(1, 64)
    a = np.asarray(newton(p, states))[:, 4:]
    b = np.asarray(lagrange(p, states))[:, 4:]
    scale = np.abs(b).max(axis=1, keepdims=True)
    assert np.max(np.abs(a - b) / scale) < 1e-10


def test_gravity_only_at_rest(params):
    # At rest, tilted by beta, the axis starts to fall: I_O beta_ddot = m g L sin(beta) about x1.
    beta = 0.4
    x = jnp.array([0.3, beta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    rhs = np.asarray(gyrofit.euler_rhs(params, x))
    I_O = float(params.I_frame[0] + params.I_rotor[0] + params.m_total * params.L**2)
    expected = float(params.m_total * params.g * params.L) * np.sin(beta) / I_O
    assert rhs[5] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(rhs[[4, 6, 7]], 0.0, atol=1e-12)


def test_pivot_force_carries_the_weight(params):
    # Upright and at rest, the ground pushes up with the total weight; the rotor hangs on the frame
    # with its own weight.
    sol = gyrofit.newton_euler(params, jnp.array([0.0, 0.0, 1.0]), jnp.zeros(3), 0.3, 0.0)
    weight = float(params.m_total * params.g)
    np.testing.assert_allclose(np.asarray(sol.pivot_force), [0, 0, weight], atol=1e-14)
    np.testing.assert_allclose(
        np.asarray(sol.rotor_force), [0, 0, float(params.m_rotor * params.g)], atol=1e-14
    )


def test_steady_spin_has_no_axial_torque(params):
    # A vertical spinning top: no accelerations at all (frictionless bearing, axis on the vertical).
    sol = gyrofit.newton_euler(
        params, jnp.array([0.0, 0.0, 1.0]), jnp.array([0, 0, 3.0]), 1.0, 400.0
    )
    np.testing.assert_allclose(np.asarray(sol.omega_dot), 0.0, atol=1e-9)
    assert abs(float(sol.delta_ddot)) < 1e-9


def test_bearing_friction_slows_the_rotor(params):
    p = params.replace(bearing_damping=1e-6)
    x = jnp.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 400.0])
    sol = gyrofit.newton_euler(p, jnp.array([0.0, 0.0, 1.0]), jnp.zeros(3), 0.0, 400.0)
    # The frame and rotor exchange the bearing torque: total axial momentum stays (no pivot
    # friction).
    I_fz, I_rz = float(p.I_frame[2]), float(p.I_rotor[2])
    omega_z_dot = float(sol.omega_dot[2])
    rotor_accel = omega_z_dot + float(sol.delta_ddot)
    assert I_fz * omega_z_dot + I_rz * rotor_accel == pytest.approx(0.0, abs=1e-15)
    # The torque -c delta_dot turns the rotor back and the frame forward: exactly
    # delta_ddot = -c delta_dot (1/I_rz + 1/I_fz) for a frame at rest with its axis vertical.
    c = float(p.bearing_damping)
    assert omega_z_dot == pytest.approx(c * 400.0 / I_fz, rel=1e-10)
    assert float(sol.delta_ddot) == pytest.approx(-c * 400.0 * (1 / I_rz + 1 / I_fz), rel=1e-10)
    # The Euler-angle form of the same state (tilted off the vertical) agrees on delta_ddot.
    tilted = gyrofit.euler_rhs(p, x.at[1].set(0.2))
    assert float(tilted[7]) == pytest.approx(-c * 400.0 * (1 / I_rz + 1 / I_fz), rel=1e-9)
