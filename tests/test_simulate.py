"""Simulation: conservation, exact special cases, the vertical axis, and JAX transformations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import grid

import gyrofit

TIGHT = dict(rtol=1e-12, atol=1e-12)


def relative_drift(values):
    values = np.asarray(values)
    return np.max(np.abs(values - values[0])) / np.abs(values[0])


def tip(traj):
    ys = np.asarray(traj.ys)
    return np.asarray(jax.vmap(gyrofit.axis_direction)(ys[:, 0], ys[:, 1]))


@pytest.mark.parametrize("name", gyrofit.PRESET_NAMES)
def test_presets_conserve_invariants(params, name):
    traj = gyrofit.simulate(gyrofit.preset(name), grid(7.0), params, **TIGHT)
    assert bool(traj.success)
    assert relative_drift(traj.energy) < 1e-9
    assert relative_drift(traj.angular_momentum_z) < 1e-9
    assert relative_drift(traj.rotor_spin) < 1e-9


def test_random_states_conserve_invariants(params):
    rng = np.random.default_rng(7)
    for _ in range(3):
        x0 = np.concatenate([rng.uniform(-3, 3, 4) * [1, 0.2, 1, 1], rng.normal(0, [2, 1, 5, 300])])
        x0[1] = abs(x0[1]) + 0.02
        traj = gyrofit.simulate(x0, grid(7.0), params, **TIGHT)
        # The axis may swing far from vertical at these random rates; energy and momentum hold.
        assert relative_drift(traj.energy) < 1e-9, x0
        assert relative_drift(traj.angular_momentum_z) < 1e-9, x0
        assert relative_drift(traj.rotor_spin) < 1e-9, x0


def test_default_tolerance_accuracy(params):
    # The CLI's promise: default tolerances keep every angle within 1e-6 rad over 7 s.
    x0 = gyrofit.preset("ccw_iso")
    default = gyrofit.simulate(x0, grid(7.0), params)
    reference = gyrofit.simulate(x0, grid(7.0), params, rtol=1e-13, atol=1e-13)
    error = np.abs(np.asarray(default.ys[:, :4]) - np.asarray(reference.ys[:, :4])).max()
    assert error < 1e-6


def test_a_release_turned_about_the_vertical_moves_the_same_turned(params):
    # Gravity is vertical and friction acts on body rates: alpha0 + a gives the same motion
    # turned by a (alpha + a, the quaternion left-multiplied by the turn), friction on too. The
    # fit's Jacobian takes alpha0's derivative from this instead of through the solve.
    import dataclasses

    from gyrofit.model._rotation import quat_multiply

    rubbing = dataclasses.replace(
        params, pivot_damping=jnp.asarray(2e-4), bearing_damping=jnp.asarray(1e-6)
    )
    x0 = np.asarray(gyrofit.preset("ccw_iso"))
    turn = 0.7
    ts = grid(2.0)
    base = gyrofit.simulate(x0, ts, rubbing, **TIGHT)
    turned = gyrofit.simulate(x0 + turn * np.eye(8)[0], ts, rubbing, **TIGHT)
    np.testing.assert_allclose(turned.ys[:, 0], base.ys[:, 0] + turn, atol=1e-9)
    np.testing.assert_allclose(turned.ys[:, 1:], base.ys[:, 1:], rtol=1e-9, atol=1e-9)
    about_z = np.array([np.cos(turn / 2), 0.0, 0.0, np.sin(turn / 2)])
    np.testing.assert_allclose(
        turned.quaternion, quat_multiply(about_z, np.asarray(base.quaternion)), atol=1e-9
    )


def test_fast_top_precession_rate(params):
    # Fast top: Omega = m g L / (I3 omega3), I3 omega3 the axial angular momentum.
    spin = 1500.0
    H_axial = float(params.I_rotor[2]) * spin
    omega = float(params.m_total * params.g * params.L) / H_axial
    x0 = jnp.array([0.0, 0.3, 0.0, 0.0, omega, 0.0, -omega * np.cos(0.3), spin])
    traj = gyrofit.simulate(x0, grid(2.0), params)
    ys = np.asarray(traj.ys)
    measured = (ys[-1, 0] - ys[0, 0]) / 2.0
    assert measured == pytest.approx(omega, rel=0.02)


def test_exact_steady_precession(params):
    # An axisymmetric frame in exact steady precession keeps its tilt: m g L = Omega (H_a - I_O
    # Omega cos beta), the slow root. Frame spin omega_z = 0, so H_a = I_rz delta_dot.
    p = params.replace(I_frame=jnp.array([2.0e-5, 2.0e-5, 1.3675e-5]))
    beta, spin = 0.5, 300.0
    I_O = float(p.I_frame[0] + p.I_rotor[0] + p.m_total * p.L**2)
    H_a = float(p.I_rotor[2]) * spin
    mgL = float(p.m_total * p.g * p.L)
    a, b, c = I_O * np.cos(beta), -H_a, mgL
    omega = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    x0 = jnp.array([0.2, beta, 0.0, 0.0, omega, 0.0, -omega * np.cos(beta), spin])
    traj = gyrofit.simulate(x0, grid(3.0), p, **TIGHT)
    ys = np.asarray(traj.ys)
    np.testing.assert_allclose(ys[:, 1], beta, atol=1e-9)
    np.testing.assert_allclose(ys[:, 4], omega, rtol=1e-8)


def test_sleeping_top_at_beta_zero(params):
    # beta0 = 0 exactly: the study had to start at 3-4 degrees; the quaternion state does not.
    x0 = jnp.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 5.0, 400.0])
    traj = gyrofit.simulate(x0, grid(7.0), params)
    ys = np.asarray(traj.ys)
    assert np.all(np.isfinite(ys))
    assert np.max(ys[:, 1]) < 1e-12
    # alpha is undefined on the vertical: gyrofit holds it; alpha + gamma carries the spin.
    np.testing.assert_allclose(ys[:, 0], 1.0)
    np.testing.assert_allclose(ys[:, 0] + ys[:, 2], 1.5 + 5.0 * np.asarray(traj.ts), rtol=1e-9)


def test_tipping_out_of_vertical_converges(params):
    # Starting exactly vertical with a tilt rate: regular, and converges with the tolerance.
    x0 = jnp.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.4, 2.0, 300.0])
    loose = tip(gyrofit.simulate(x0, grid(2.0), params))
    tight = tip(gyrofit.simulate(x0, grid(2.0), params, **TIGHT))
    assert np.abs(loose - tight).max() < 1e-7
    assert np.isfinite(loose).all()


def test_passage_through_vertical_matches_pendulum(params):
    # No spin, swinging over the top in the y0-z0 plane: a 1-D inverted pendulum
    # I_O theta_ddot = m g L sin(theta), integrated independently with SciPy.
    from scipy.integrate import solve_ivp

    theta0, rate0, t_end = 0.3, -6.0, 0.25
    x0 = jnp.array([0.0, theta0, 0.0, 0.0, 0.0, rate0, 0.0, 0.0])
    traj = gyrofit.simulate(x0, grid(t_end), params, **TIGHT)
    I_O = float(params.I_frame[0] + params.I_rotor[0] + params.m_total * params.L**2)
    k = float(params.m_total * params.g * params.L) / I_O
    ts = np.asarray(traj.ts)
    ref = solve_ivp(
        lambda t, y: [y[1], k * np.sin(y[0])],
        (0, t_end),
        [theta0, rate0],
        t_eval=ts,
        rtol=1e-12,
        atol=1e-12,
        method="DOP853",
    )
    theta = ref.y[0]
    assert theta.min() < -0.3  # it really went over the top
    expected_tip = np.column_stack([0 * theta, -np.sin(theta), np.cos(theta)])
    np.testing.assert_allclose(tip(traj), expected_tip, atol=1e-9)
    ys = np.asarray(traj.ys)
    np.testing.assert_allclose(ys[:, 1], np.abs(theta), atol=1e-9)


def test_near_vertical_passage_with_spin(params):
    # Passing close to (not through) the vertical with spin: invariants hold, gamma continuous.
    x0 = jnp.array([0.0, 0.05, 0.0, 0.0, 0.0, -2.0, 0.0, 40.0])
    traj = gyrofit.simulate(x0, grid(0.2), params, **TIGHT)
    ys = np.asarray(traj.ys)
    assert ys[:, 1].min() < 0.01 and ys[:, 1].max() < 1.0
    assert relative_drift(traj.energy) < 1e-9
    assert relative_drift(traj.angular_momentum_z) < 1e-9
    # alpha + gamma is smooth through the passage: no jumps between 0.0003 s samples.
    assert np.abs(np.diff(ys[:, 0] + ys[:, 2])).max() < 0.05


def test_unwrapped_and_continuous(params):
    traj = gyrofit.simulate(gyrofit.preset("ccw_top"), grid(7.0), params)
    ys = np.asarray(traj.ys)
    assert ys[-1, 0] - ys[0, 0] > 4 * np.pi  # several turns of precession, unwrapped
    assert np.abs(np.diff(ys[:, 0])).max() < 0.2
    assert np.abs(np.diff(ys[:, 2])).max() < 0.5
    assert ys[-1, 3] > 2700  # the rotor's angle, unwrapped: ~400 rad/s for 7 s


def test_coarse_output_still_unwraps(params):
    # Outputs 0.5 s apart: alpha moves ~1.3 rad between them, more than pi only in two; the
    # internal substeps keep the winding right anyway.
    coarse = gyrofit.simulate(gyrofit.preset("ccw_top"), jnp.linspace(0, 7, 15), params)
    fine = gyrofit.simulate(gyrofit.preset("ccw_top"), grid(7.0), params)
    assert float(coarse.ys[-1, 0]) == pytest.approx(float(fine.ys[-1, 0]), abs=1e-6)


def test_jit_vmap_grad(params):
    ts = grid(1.0)
    x0 = gyrofit.preset("ccw_top")
    eager = np.asarray(gyrofit.simulate(x0, ts, params).ys)

    jitted = jax.jit(lambda x: gyrofit.simulate(x, ts, params).ys)(x0)
    # XLA fuses the closed-form field differently inside another program: rounding, which the
    # precession rate (divided by sin^2 beta ~ 5e-3 here) and the adaptive steps amplify.
    np.testing.assert_allclose(np.asarray(jitted), eager, rtol=1e-9, atol=1e-11)

    batch = jnp.stack([x0, x0.at[7].set(350.0), x0.at[1].set(0.1)])
    batched = jax.vmap(lambda x: gyrofit.simulate(x, ts, params).ys)(batch)
    np.testing.assert_allclose(np.asarray(batched[0]), eager, rtol=1e-9, atol=1e-9)
    single = gyrofit.simulate(batch[2], ts, params).ys
    np.testing.assert_allclose(np.asarray(batched[2]), np.asarray(single), rtol=1e-9, atol=1e-9)

    def final_alpha(spin):
        return gyrofit.simulate(x0.at[7].set(spin), ts, params).ys[-1, 0]

    derivative = float(jax.grad(final_alpha)(400.0))
    h = 1e-3
    finite_difference = (float(final_alpha(400.0 + h)) - float(final_alpha(400.0 - h))) / (2 * h)
    assert derivative == pytest.approx(finite_difference, rel=1e-5)
    assert derivative < 0  # faster spin, slower precession


def test_sensitivities_are_the_solves_derivatives(params):
    # The fit's Jacobian integrates the variational equations beside the motion
    # (solve_sensitivities) instead of differentiating through diffrax: the same steps, so the
    # same derivatives to rounding, in initial states and in a parameter (the pivot's friction).
    import diffrax

    from gyrofit.model._simulate import body_state, simulate_held, solve_sensitivities

    ts = jnp.asarray(grid(0.4)[1:])
    x0 = gyrofit.preset("ccw_top")
    settings = dict(t0=jnp.zeros(()), rtol=1e-8, atol=1e-8, max_steps=10_000)

    def release(unknowns):  # beta0, delta_dot0 and the pivot's damping
        x = x0.at[1].set(unknowns[0]).at[7].set(unknowns[1])
        return x, params.replace(pivot_damping=unknowns[2])

    unknowns = jnp.array([x0[1], x0[7], 2e-4])

    @jax.jit
    def both(unknowns):
        def states(u):  # the solver's states at t0 and ts, through diffrax
            x, p = release(u)
            traj = simulate_held(x, ts, p, adjoint=diffrax.ForwardMode(), **settings)
            return jnp.concatenate([body_state(x)[None, :4], traj.quaternion])

        sensitivities = solve_sensitivities(release, unknowns, ts, **settings)
        return jax.jacfwd(states)(unknowns), states(unknowns), sensitivities

    through, values, sensitivities = both(unknowns)
    assert bool(sensitivities.solved)
    quaternion = sensitivities.ys[:, :4]
    norm = jnp.linalg.norm(quaternion, axis=1, keepdims=True)
    np.testing.assert_allclose(quaternion / norm, values, rtol=0, atol=1e-12)
    # d(q / |q|) from the quaternion's tangents (|q| = 1 to the solver's accuracy)
    tangents = sensitivities.tangents[:, :4]
    radial = jnp.einsum("ni,nik->nk", quaternion, tangents)[:, None, :]
    normalised = (tangents - quaternion[..., None] * radial) / norm[..., None]
    assert np.abs(through).max() > 1e-3  # (every unknown moves the attitude)
    np.testing.assert_allclose(normalised, through, rtol=1e-7, atol=1e-10)


def test_solver_failure_names_time(params):
    with pytest.raises(gyrofit.SimulationError, match=r"reached t = .* s of 7 s: the step budget"):
        gyrofit.simulate(gyrofit.preset("ccw_top"), grid(7.0), params, max_steps=50)


def test_bad_arguments(params):
    with pytest.raises(gyrofit.InputError, match="8 entries"):
        gyrofit.simulate(jnp.zeros(7), grid(1.0), params)
    with pytest.raises(gyrofit.InputError, match="strictly increasing"):
        gyrofit.simulate(jnp.zeros(8), jnp.array([0.0, 1.0, 1.0]), params)


def test_initial_time_before_first_output(params):
    # x0 at t0 = 0, outputs from 0.5 s: the same as the tail of a run that outputs from 0.
    full = gyrofit.simulate(gyrofit.preset("ccw_top"), grid(1.0), params)
    ts = np.asarray(full.ts)
    tail = gyrofit.simulate(gyrofit.preset("ccw_top"), ts[350:], params, t0=0.0)
    np.testing.assert_allclose(np.asarray(tail.ys), np.asarray(full.ys)[350:], rtol=1e-7, atol=1e-7)
    with pytest.raises(gyrofit.InputError, match="t0 = 2.0 is after"):
        gyrofit.simulate(gyrofit.preset("ccw_top"), ts, params, t0=2.0)


def test_spans_continue_one_another(params):
    """simulate_in_spans: consecutive solves, each from where the last ended, make the same
    trajectory as one solve (to within the tolerances), without repeating a row, and their
    summary is the whole's."""
    from gyrofit.model._simulate import simulate_in_spans

    x0 = gyrofit.preset("ccw_top")
    ts = np.asarray(grid(1.4))
    whole = gyrofit.simulate(x0, ts, params)
    spans = list(simulate_in_spans(x0, ts, params, span_s=0.5))
    assert len(spans) == 3
    joined_ts = np.concatenate([np.asarray(s.ts) for s in spans])
    np.testing.assert_array_equal(joined_ts, ts)
    joined = np.concatenate([np.asarray(s.ys) for s in spans])
    np.testing.assert_allclose(joined, np.asarray(whole.ys), rtol=1e-6, atol=1e-6)
    one, parts = gyrofit.summarize(whole), gyrofit.summarize(*spans)
    for name in ("mean_precession_rate", "beta_min_deg", "beta_max_deg"):
        assert parts[name] == pytest.approx(one[name], rel=1e-6)
    assert parts["energy_drift"] < 1e-7 and parts["num_steps"] >= one["num_steps"]
