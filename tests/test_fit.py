"""Fit: initial conditions recovered from synthetic observations; uncertainty; failure reports.

Observations are simulated from known states and given extraction-like noise, so these tests
check the fitting itself; tests/test_extract.py checks the video side. Every case uses 90 frames
and three unknowns so that one compiled solver serves them all.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gyrofit
from gyrofit import fit as gf
from gyrofit.observations import observations_from_arrays, read_observations

N_FRAMES = 90
# released from rest, as the cases are: held so, where the push at the release is not what a
# test is about (one model fitted, not the two the default weighs)
AT_REST = {"alpha_dot": 0.0, "beta_dot": 0.0}


def observe(
    x0, params, fps=30.0, seed=0, noise_deg=(0.3, 0.2, 1.0), ring=True, hidden=(), n=N_FRAMES
):
    ts = np.arange(n) / fps
    ys = np.asarray(gyrofit.simulate(jnp.asarray(x0), jnp.asarray(ts), params).ys)
    rng = np.random.default_rng(seed)
    noise = [rng.normal(0, math.radians(s), n) for s in noise_deg]
    valid = np.ones(n, bool)
    valid[list(hidden)] = False
    gamma = ys[:, 2] + noise[2] if ring else None
    return observations_from_arrays(
        ts,
        ys[:, 0] + noise[0],
        ys[:, 1] + noise[1],
        gamma,
        valid,
        view="top",
        exposure_s=0.0,  # simulated instants
        source=f"synthetic seed {seed}",
    )


# Not Table 2.1: other spins and tilts, both directions, gamma_dot and delta_dot of opposite signs.
CASES = {
    "slow_ccw": [0.4, math.radians(6.0), 1.0, 0.0, 0.0, 0.0, 3.0, 250.0],
    "fast_cw": [-2.0, math.radians(2.5), -0.5, 0.0, 0.0, 0.0, -9.0, -600.0],
    "opposite_signs": [1.0, math.radians(8.0), 0.2, 0.0, 0.0, 0.0, -5.0, 320.0],
    "opposite_signs_cw": [3.0, math.radians(4.5), 2.0, 0.0, 0.0, 0.0, 6.5, -450.0],
}


@pytest.mark.parametrize("case", list(CASES))
def test_recovers_initial_conditions(params, case):
    truth = np.asarray(CASES[case])
    result = gf.fit(observe(truth, params, seed=len(case)), params, progress=False)
    assert result.converged, result.reason
    assert result.fitted["delta_dot"] == pytest.approx(truth[7], rel=0.01)
    assert abs(math.degrees(result.fitted["beta"] - truth[1])) < 0.3
    assert result.fitted["gamma_dot"] == pytest.approx(truth[6], rel=0.10)
    # The reported uncertainty is honest: the errors are a few standard errors at most.
    for name, index in (("beta", 1), ("gamma_dot", 6), ("delta_dot", 7)):
        assert abs(result.fitted[name] - truth[index]) < 5 * result.stderr[name] + 1e-9, name
    assert set(result.rmse_deg) == {"alpha", "beta", "gamma"}
    assert result.rmse_deg["alpha"] < 0.5
    # 95% intervals around the values, at least as wide as the white-noise ones
    for name in gf.DEFAULT_FIT:
        low, high = result.interval95[name]
        assert low < result.fitted[name] < high
        assert result.stderr[name] >= result.uncertainty.stderr_white[name] * (1 - 1e-9)
    assert result.shutter.exposure_sd_s == 0.0  # the data say: instants
    assert result.friction.fitted == () and "shorter" in result.friction.why


def test_initial_guess_is_close(params):
    truth = np.asarray(CASES["fast_cw"])
    guess = gf.initial_guess(observe(truth, params), params)
    assert guess["delta_dot"] == pytest.approx(truth[7], rel=0.05)
    assert guess["gamma_dot"] == pytest.approx(truth[6], rel=0.2)
    assert guess["precession_rate"] < 0  # clockwise rotor, clockwise precession


def test_hidden_frames_and_no_ring(params):
    truth = np.asarray(CASES["slow_ccw"])
    data = observe(truth, params, ring=False, hidden=range(20, 35))
    result = gf.fit(data, params, fixed=AT_REST, progress=False)
    # Without the ring only the axial angular momentum is seen: frame and rotor spin trade off.
    I_fz, I_rz = float(params.I_frame[2]), float(params.I_rotor[2])

    def axial_momentum(gamma_dot, delta_dot):  # alpha_dot0 = 0, so omega_z = gamma_dot
        return I_fz * gamma_dot + I_rz * (gamma_dot + delta_dot)

    fitted = axial_momentum(result.fitted["gamma_dot"], result.fitted["delta_dot"])
    assert fitted == pytest.approx(axial_momentum(truth[6], truth[7]), rel=0.005)
    assert any(
        "gamma_dot is not identifiable without the ring marker" in w for w in result.warnings
    )
    assert "gamma" not in result.rmse_deg


def test_not_converged_is_reported(params):
    data = observe(CASES["slow_ccw"], params)
    lm = gf.LevenbergMarquardt(max_iterations=1)
    result = gf.fit(data, params, fixed=AT_REST, solver=lm, progress=False)
    assert not result.converged
    assert "iteration budget ran out" in result.reason
    summary = result.summary()
    assert summary["converged"] is False and summary["reason"] == result.reason


def test_wrong_model_is_not_confident(params):
    # Observations of a gyroscope precessing the other way than the fit may start: the data-driven
    # start follows the data; corrupt alpha with a sawtooth the model cannot follow.
    data = observe(CASES["slow_ccw"], params)
    bad = observations_from_arrays(
        data.t,
        data.alpha + np.where(np.arange(N_FRAMES) % 10 < 5, 0.3, -0.3),
        data.beta,
        data.gamma,
        view="top",
        exposure_s=0.0,
    )
    result = gf.fit(bad, params, progress=False)
    assert not result.converged
    assert "residual RMS" in result.reason


def test_unfittable_ring_is_not_confident(params):
    # alpha and beta fine, but gamma is noise (a ring tracker on the wrong blob): no state fits
    # it, and a fit that leaves gamma 100 deg off is not reported as converged.
    data = observe(CASES["slow_ccw"], params)
    scrambled = np.random.default_rng(4).uniform(-np.pi, np.pi, N_FRAMES)
    bad = observations_from_arrays(
        data.t, data.alpha, data.beta, scrambled, view="top", exposure_s=0.0
    )
    result = gf.fit(bad, params, progress=False)
    assert result.rmse_deg["alpha"] < 3.0 and result.rmse_deg["gamma"] > 12.0
    assert not result.converged
    assert "gamma residual RMS" in result.reason


def test_exposure_is_modelled(params):
    # A camera whose shutter stays open half the frame interval sees each frame's angles averaged
    # over 1/60 s. Fitting that model (data.exposure_s) matches the data better than instants do.
    truth = np.asarray(CASES["opposite_signs"])
    exposure = 1.0 / 60.0
    ts = np.arange(N_FRAMES) / 30.0
    fine = (ts[:, None] + exposure * (np.arange(33) / 32 - 0.5)[None, :]).reshape(-1)
    instants, index = np.unique(
        np.maximum(fine, 0.0), return_inverse=True
    )  # held still before release
    ys = np.asarray(gyrofit.simulate(jnp.asarray(truth), jnp.asarray(instants), params).ys)[index]
    blurred = ys[:, :3].reshape(N_FRAMES, 33, 3).mean(axis=1)
    data = observations_from_arrays(ts, *blurred.T, view="top", exposure_s=exposure)
    modelled = gf.fit(data, params, fixed=AT_REST, progress=False)
    instant = gf.fit(data, params, fixed=AT_REST, exposure_s=0.0, progress=False)
    assert modelled.converged and modelled.exposure_s == exposure and instant.exposure_s == 0.0
    assert modelled.loss < 0.5 * instant.loss
    assert modelled.fitted["delta_dot"] == pytest.approx(truth[7], rel=1e-4)
    assert modelled.fitted["gamma_dot"] == pytest.approx(truth[6], rel=0.01)
    with pytest.raises(gyrofit.InputError, match="exposure"):
        observations_from_arrays(ts, *blurred.T, exposure_s=0.05)  # longer than a frame
    with pytest.raises(gyrofit.InputError, match="exposure"):
        gf.fit(data, params, exposure_s=-0.001, progress=False)


def test_bad_observations(params):
    t = np.arange(N_FRAMES) / 30.0
    none_valid = observations_from_arrays(t, np.zeros(N_FRAMES), valid=np.zeros(N_FRAMES, bool))
    with pytest.raises(gyrofit.InputError, match="every frame is invalid"):
        gf.fit(none_valid, params, progress=False)
    five = observations_from_arrays(t, np.r_[np.zeros(5), np.full(N_FRAMES - 5, np.nan)])
    with pytest.raises(gyrofit.InputError, match="only 5 valid frames"):
        gf.fit(five, params, progress=False)
    with pytest.raises(gyrofit.InputError, match="increasing"):
        observations_from_arrays(t[::-1], np.zeros(N_FRAMES))


def test_bad_options(params):
    data = observe(CASES["slow_ccw"], params)
    with pytest.raises(gyrofit.InputError, match="cannot fit 'spin'"):
        gf.fit(data, params, fit_names="beta,spin")
    with pytest.raises(gyrofit.InputError, match="solver must be"):
        gf.fit(data, params, solver="newton")
    with pytest.raises(gyrofit.InputError, match="both fitted and fixed"):
        gf.fit(data, params, fixed={"beta": 0.1})


def test_csv_with_missing_columns(tmp_path):
    path = tmp_path / "obs.csv"
    path.write_text("t,alpha\n0,0\n")
    with pytest.raises(gyrofit.InputError, match="lacks column"):
        read_observations(path)


@pytest.mark.slow
def test_friction_from_a_long_record(params):
    # 30 s with bearing and pivot friction: the rotor slows, the frame spins up, the precession
    # speeds up. The fit starts its friction guesses from those drifts (experiments/
    # fit_dissipation.py does the same on a rendered video).
    truth = params.replace(bearing_damping=2.7e-7, pivot_damping=1e-5)
    x0 = jnp.array([1.0, math.radians(4.0), 0.5, 0.0, 0.0, 0.0, 4.0, 400.0])
    ts = np.arange(450) / 15.0
    ys = np.asarray(gyrofit.simulate(x0, jnp.asarray(ts), truth).ys)
    rng = np.random.default_rng(1)
    noisy = [
        ys[:, i] + rng.normal(0, math.radians(s), ts.size)
        for i, s in ((0, 0.3), (1, 0.2), (2, 1.0))
    ]
    data = observations_from_arrays(ts, *noisy, view="top", exposure_s=0.0)
    result = gf.fit(data, params, progress=False)  # friction="auto" sees the drifts
    assert result.converged, result.reason
    assert result.friction.fitted == ("bearing_damping", "pivot_damping")
    assert "precession rate drifts" in result.friction.why
    assert all(result.friction.significant.values())
    assert result.fitted["bearing_damping"] == pytest.approx(2.7e-7, rel=0.05)
    assert result.fitted["pivot_damping"] == pytest.approx(1e-5, rel=0.1)
    assert result.fitted["delta_dot"] == pytest.approx(400.0, rel=0.01)


@pytest.mark.slow
def test_lbfgs_agrees_with_levenberg_marquardt(params):
    # optax's L-BFGS with reverse-mode gradients, from the data's start, finds the minimum that
    # the default Levenberg-Marquardt fit finds. Slow: compiling reverse mode through the ODE
    # inside optax's line search takes a minute (test_solvers_find_a_known_minimum checks the
    # solvers themselves in the default run).
    truth = np.asarray(CASES["opposite_signs"])
    data = observe(truth, params, seed=3)
    lm = gf.fit(data, params, progress=False)  # the defaults: the suite's compiled program
    lbfgs = gf.fit(data, params, starts=1, refine=1, solver=gf.LBFGS(), progress=False)
    assert lm.converged and lbfgs.converged, (lm.reason, lbfgs.reason)
    assert lbfgs.method == "lbfgs" and lm.method == "lm"
    for name in gf.DEFAULT_FIT:
        assert lbfgs.fitted[name] == pytest.approx(lm.fitted[name], abs=0.05 * lm.stderr[name])


def test_long_records_are_fitted_by_continuation(params):
    # 9 s at 10 fps (the suite's 90-frame shape): longer than the continuation span, so the fit
    # runs over windows of 1.1, 2.2, 4.5 and 8.9 s, each starting where the last ended.
    assert gf.continuation_windows(8.9) == [1.1125, 2.225, 4.45, 8.9]
    truth = np.asarray(CASES["slow_ccw"])
    data = observe(truth, params, fps=10.0, seed=5)
    result = gf.fit(data, params, progress=False)
    assert result.converged, result.reason
    assert result.fitted["delta_dot"] == pytest.approx(truth[7], rel=0.002)
    assert abs(math.degrees(result.fitted["beta"] - truth[1])) < 0.1


def test_fit_report_leaves_matplotlib_alone(params, tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    data = observe(CASES["slow_ccw"], params)
    result = gf.fit(data, params, starts=1, refine=1, progress=False)
    paths = gf.write_fit_outputs(result, tmp_path)
    assert paths["plot"].stat().st_size > 10_000 and paths["json"].is_file()
    assert matplotlib.get_backend() == backend
    # a row (fit, residuals) per observed angle; the time axis labelled under the last row alone
    axes = np.reshape(gf.fit_figure(result).axes, (-1, 2))
    assert len(axes) == sum(data.observed(n) for n in ("alpha", "beta", "gamma"))
    shown = [[ax.xaxis.get_tick_params()["labelbottom"] for ax in row] for row in axes]
    assert shown == [[False, False]] * (len(axes) - 1) + [[True, True]]
    # a few round ticks an axis (each costs the plot its own lines and text)
    figure = gf.fit_figure(result)
    for ax in figure.axes:
        for axis in (ax.xaxis, ax.yaxis):
            low, high = axis.get_view_interval()
            ticks = [t for t in axis.get_majorticklocs() if low <= t <= high]
            assert 2 <= len(ticks) <= 6, ticks


def test_mirror_tilt_is_reported_as_the_same_motion():
    """A fit landing on beta0 < 0 reports the identical motion with beta0 >= 0."""
    from gyrofit.fit._result import canonical_tilt
    from gyrofit.model._rotation import body_rates, frame_matrix
    from gyrofit.quantities import STATE_NAMES

    names = ("beta", "gamma_dot", "delta_dot", "alpha", "gamma", "beta_dot")
    values = np.array([-0.1, 3.0, 400.0, 0.4, -2.9, 0.2])
    corr = np.full((6, 6), 0.5) + 0.5 * np.eye(6)
    x0 = np.array([0.4, -0.1, -2.9, 0.0, 0.0, 0.2, 3.0, 400.0])
    guess = {"alpha": 0.4 + math.pi, "gamma": 0.0}
    new, new_corr, new_x0 = canonical_tilt(names, values, corr, x0, guess)
    a, b, g, _, ad, bd, gd, _ = (new_x0[STATE_NAMES.index(n)] for n in STATE_NAMES)
    assert b == pytest.approx(0.1) and new[0] == pytest.approx(0.1)
    np.testing.assert_allclose(new[[3, 4]], [a, g])
    assert abs(a - guess["alpha"]) < math.pi and abs(g - guess["gamma"]) < math.pi
    # the same attitude and the same body angular velocity: the same motion
    np.testing.assert_allclose(frame_matrix(a, b, g), frame_matrix(0.4, -0.1, -2.9), atol=1e-12)
    np.testing.assert_allclose(
        body_rates(b, g, ad, bd, gd), body_rates(-0.1, -2.9, 0.0, 0.2, 3.0), atol=1e-12
    )
    assert new_corr[0, 1] == -0.5 and new_corr[0, 5] == 0.5 and new_corr[1, 2] == 0.5
    unchanged = canonical_tilt(names, np.abs(values), corr, x0, guess)
    assert unchanged[0] is not None and np.array_equal(unchanged[0], np.abs(values))


def test_recordings_of_nearby_lengths_share_one_program(params, monkeypatch):
    """Frames are padded to a few bucket sizes (masked), so a shorter recording reuses the
    compiled solver of the tests above, and the padding changes nothing."""
    from gyrofit.fit._problem import frame_bucket

    assert [frame_bucket(n) for n in (1, 90, 96, 97, 150, 211, 600)] == [
        32, 96, 96, 112, 160, 224, 640
    ]  # fmt: skip
    truth = np.asarray(CASES["slow_ccw"])
    full = observe(truth, params, seed=5)
    keep = slice(0, 84)
    short = observations_from_arrays(
        full.t[keep], full.alpha[keep], full.beta[keep], full.gamma[keep], full.valid[keep],
        view="top", exposure_s=0.0,
    )  # fmt: skip
    problem = gf.make_problem(
        short, params, ("beta",), gf.initial_guess(short, params),
        gf.DEFAULT_SIGMA_DEG, 0.0, 1e-8, 1e-8, 1000,
    )  # fmt: skip
    assert problem.t_rel.shape == (96,) and problem.mask.shape == (3, 96)
    assert not np.asarray(problem.mask)[:, 84:].any()
    assert float(problem.t_rel[-1]) == pytest.approx(float(full.t[83] - full.t[0]))
    screened = []

    def screen(thetas, problem, solver=None):  # (spied on: the fit's own call)
        costs = screen_costs(thetas, problem, solver)
        screened.append((thetas, problem, costs))
        return costs

    from gyrofit.fit import _fit
    from gyrofit.fit._refine import solver_tolerances

    refined = []

    def refine(thetas, problem, *rest):  # (spied on: the problem before windows)
        refined.append(problem)
        return refine_over_windows(thetas, problem, *rest)

    screen_costs, refine_over_windows = _fit.screen_costs, _fit.refine_over_windows
    monkeypatch.setattr(_fit, "screen_costs", screen)
    monkeypatch.setattr(_fit, "refine_over_windows", refine)
    result = gf.fit(short, params, fixed=AT_REST, progress=False)
    assert result.converged, result.reason
    assert result.predicted["alpha"].shape == (84,)
    # The start screen's costs, taken by the refine program allowed its start's evaluation
    # alone, are the costs of a plain solve at each start
    ((thetas, problem, costs),) = screened
    plain = jax.jit(jax.vmap(gf.residuals, (0, None)))
    screen_residuals = np.asarray(plain(thetas, problem))
    np.testing.assert_allclose(costs, 0.5 * np.sum(screen_residuals**2, axis=1), rtol=1e-10)
    # The screen sees the first 2 s of the 2.8 s: the later frames masked out, their times held
    # at its last frame (the solves end there); inside it the residuals are the whole record's,
    # but for the last solver step, cut short (to 1% of a frame's noise)
    (whole,) = refined
    t_rel = np.asarray(whole.t_rel)
    inside = t_rel <= 2.0 + 1e-9
    assert 50 < inside.sum() < 84 and not np.asarray(problem.mask)[:, ~inside].any()
    np.testing.assert_array_equal(np.asarray(problem.t_rel), np.minimum(t_rel, t_rel[inside][-1]))
    # the whole record's window: the problem itself, to the bit
    same = jax.tree.map(np.array_equal, whole.windowed(float(whole.t_rel[-1])), whole)
    assert all(jax.tree.leaves(same))
    seen = inside[whole.residual_frames()]
    whole_residuals = np.asarray(plain(thetas, whole))
    np.testing.assert_allclose(screen_residuals[:, seen], whole_residuals[:, seen], atol=0.01)
    assert np.abs(whole_residuals[:, ~seen]).max() > 0  # (the whole record's do count there)
    # and the batched refinement (refine_starts, public, not the fit's) agrees with the fit's
    # one start at a time
    lm = gf.LevenbergMarquardt()
    batch = gf.refine_starts(jnp.asarray(thetas[:2]), problem, lm)
    whole, own = jnp.int32(lm.max_iterations), jnp.asarray(solver_tolerances(lm))
    for i, theta in enumerate(thetas[:2]):
        alone = gf.refine_start(jnp.asarray(theta), problem, lm, whole, own)
        np.testing.assert_allclose(batch.theta[i], alone.theta, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(batch.cost[i], alone.cost, rtol=1e-9)
        # both stop by the tolerances, not the budget; how many steps the last crawl down a flat
        # valley takes depends on rounding (the two are different programs: XLA's flags alone
        # turned 10 and 10 into 14 and 11), so the counts themselves are not compared
        for refined in (alone, jax.tree.map(lambda leaf, i=i: leaf[i], batch)):
            assert bool(refined.succeeded) and not bool(refined.out_of_budget)
            assert 1 <= int(refined.iterations) < lm.max_iterations
    assert result.fitted["delta_dot"] == pytest.approx(truth[7], rel=0.01)
    assert abs(math.degrees(result.fitted["beta"] - truth[1])) < 0.3


def decay_residual(theta):
    """A least-squares problem with a known answer, (2, 1.3, 0.1), and no ODE."""
    t = jnp.linspace(0.0, 2.0, 30)
    return theta[0] * jnp.exp(-theta[1] * t) + theta[2] - (2.0 * jnp.exp(-1.3 * t) + 0.1)


def solve_decay(solver, start, residual=decay_residual, has_aux=False):
    """optimistix.least_squares with ``solver`` on ``residual`` (the decay problem's)."""
    import optimistix as optx

    return optx.least_squares(
        lambda theta, _: residual(theta), solver, start, has_aux=has_aux, max_steps=40, throw=False
    )


def test_levenberg_marquardt_batched_starts_equal_one_by_one():
    # gyrofit's solver under optimistix, every start together (jax.vmap) against each start
    # alone, on a problem with a known answer; the aux is the one of the accepted point.
    import optimistix as optx

    from gyrofit.fit._levenberg_marquardt import LevenbergMarquardtSolver

    def residual(theta):
        return decay_residual(theta), {"model_at_0": theta[0] + theta[2]}

    solver = LevenbergMarquardtSolver()
    starts = jnp.array([[1.0, 1.0, 0.0], [3.0, 0.5, 0.2], [0.5, 2.5, -0.1]])
    batch = jax.vmap(lambda start: solve_decay(solver, start, residual, has_aux=True))(starts)
    for i, start in enumerate(starts):
        alone = solve_decay(solver, start, residual, has_aux=True)
        assert alone.result == optx.RESULTS.successful
        assert (batch.result == optx.RESULTS.successful)[i]
        np.testing.assert_allclose(batch.value[i], alone.value, rtol=1e-12)
        assert int(batch.stats["num_steps"][i]) == int(alone.stats["num_steps"])
        np.testing.assert_allclose(alone.value, [2.0, 1.3, 0.1], rtol=1e-9)
        np.testing.assert_allclose(batch.aux["model_at_0"][i], 2.1, rtol=1e-9)
        np.testing.assert_allclose(
            batch.stats["jacobian"][i],
            jax.jacfwd(lambda th: residual(th)[0])(batch.value[i]),
            rtol=1e-12,
        )


def test_levenberg_marquardt_budget_may_be_traced():
    # One compiled program serves every budget: 1 evaluates the start alone (its cost and
    # Jacobian, no step), the solver's own limit gives the usual answer
    import optimistix as optx

    from gyrofit.fit._levenberg_marquardt import LevenbergMarquardtSolver

    start = jnp.array([1.0, 1.0, 0.0])
    lm = gf.LevenbergMarquardt()
    traced = jax.jit(lambda budget: solve_decay(lm.optimistix_solver(budget=budget), start))
    first = traced(jnp.int32(1))
    assert int(first.stats["num_steps"]) == 1 and first.result != optx.RESULTS.successful
    np.testing.assert_array_equal(first.value, start)
    r = decay_residual(start)
    np.testing.assert_allclose(first.state.cost, 0.5 * r @ r, rtol=1e-14)
    np.testing.assert_allclose(
        first.stats["jacobian"], jax.jacfwd(decay_residual)(start), rtol=1e-14
    )
    whole, plain = (
        traced(jnp.int32(40)),
        solve_decay(LevenbergMarquardtSolver(damping0=lm.damping0), start),
    )
    assert whole.result == optx.RESULTS.successful
    assert int(whole.stats["num_steps"]) == int(plain.stats["num_steps"])
    np.testing.assert_allclose(whole.value, plain.value, rtol=1e-14)


def test_levenberg_marquardt_tolerances_may_be_traced():
    # One compiled program for a stage fitted loosely and the last, fitted tightly: the loose
    # one stops sooner, near the same minimum; the tight one is the static tolerances' answer
    import optimistix as optx

    from gyrofit.fit._levenberg_marquardt import LevenbergMarquardtSolver

    start = jnp.array([1.0, 1.0, 0.0])
    lm = gf.LevenbergMarquardt()
    traced = jax.jit(lambda tol: solve_decay(lm.optimistix_solver(tolerances=tol), start))
    loose, tight = traced(jnp.array([1e-2, 1e-2])), traced(jnp.array([1e-8, 1e-8]))
    plain = solve_decay(LevenbergMarquardtSolver(damping0=lm.damping0), start)
    assert loose.result == optx.RESULTS.successful
    assert int(loose.stats["num_steps"]) < int(tight.stats["num_steps"])
    assert int(tight.stats["num_steps"]) == int(plain.stats["num_steps"])
    np.testing.assert_allclose(tight.value, plain.value, rtol=1e-14)
    np.testing.assert_allclose(loose.value, plain.value, rtol=0.05)


def test_a_small_first_damping_goes_the_whole_way_along_a_flat_direction():
    # two unknowns the data hardly tell apart (as alpha_dot0 and gamma_dot0 from above), from
    # near the answer: the default's small first damping reaches it in fewer steps, where a
    # cautious one (1e-3) takes more, or from nearer still stops at once, short of it
    import optimistix as optx

    mixing = jnp.array([[1.0, 1.0, 0.0], [1.0, 1.0 + 1e-3, 0.0], [0.0, 0.0, 1.0]])
    answer = jnp.linalg.solve(mixing, jnp.array([2.0, 1.3, 0.1]))
    off = jnp.array([0.5, -0.5, 0.0])

    def solved(damping0, start):
        solver = gf.LevenbergMarquardt(damping0=damping0).optimistix_solver()
        return solve_decay(solver, start, lambda phi: decay_residual(mixing @ phi))

    default = gf.LevenbergMarquardt().damping0
    slow, quick = solved(1e-3, answer + off), solved(default, answer + off)
    assert quick.result == optx.RESULTS.successful
    assert int(quick.stats["num_steps"]) < int(slow.stats["num_steps"])
    np.testing.assert_allclose(quick.value, answer, atol=1e-7)
    short, reached = solved(1e-3, answer + 0.1 * off), solved(default, answer + 0.1 * off)
    assert float(jnp.abs(short.value - answer).max()) > 0.01
    np.testing.assert_allclose(reached.value, answer, atol=1e-7)


def test_a_start_that_fails_has_no_cost():
    # A start whose evaluation fails (NaN residuals) is never accepted: it hands back NaN
    # residuals, not the zeros the loop started from, whose cost 0 would make the start screen
    # choose it first
    import optimistix as optx

    failed = solve_decay(
        gf.LevenbergMarquardt(max_iterations=1).optimistix_solver(),
        jnp.array([1.0, 1.0, 0.0]),
        lambda theta: decay_residual(theta) * jnp.nan,
    )
    assert bool(failed.state.stalled) and failed.result == optx.RESULTS.nonlinear_divergence
    assert float(failed.state.cost) == np.inf
    assert np.all(np.isnan(failed.stats["residuals"]))
    assert np.all(np.isnan(failed.stats["jacobian"]))


def test_the_cost_s_rounding_at_the_answer_stops_the_solver_there():
    # Residuals rounded to 1e-6 with exact derivatives, as an ODE solve's tolerances round the
    # fit's: at the answer no trial lowers the cost, though the linear model still promises a
    # little. MINPACK's test stops it there, at the best point; without it the damping blew up
    # and a good answer read as a failed fit.
    import optimistix as optx

    from gyrofit.fit._levenberg_marquardt import LevenbergMarquardtSolver

    noise = 0.05 * jnp.asarray(np.random.default_rng(0).standard_normal(30))

    def exact(theta):
        return decay_residual(theta) - noise

    def rounded(theta):
        r = exact(theta)
        return r + jax.lax.stop_gradient(jnp.round(r / 1e-6) * 1e-6 - r)

    start = jnp.array([1.0, 1.0, 0.0])
    answer = solve_decay(LevenbergMarquardtSolver(), start, exact)
    stopped = solve_decay(LevenbergMarquardtSolver(), start, rounded)
    assert stopped.result == optx.RESULTS.successful and not bool(stopped.state.stalled)
    np.testing.assert_allclose(stopped.value, answer.value, atol=1e-5)


def test_levenberg_marquardt_and_optimistix_are_interchangeable():
    # gyrofit's solver and optimistix's own, each handed to optimistix.least_squares as it is,
    # reach the same minimum
    import optimistix as optx

    from gyrofit.fit._levenberg_marquardt import LevenbergMarquardtSolver

    start = jnp.array([1.0, 1.0, 0.0])
    ours = solve_decay(LevenbergMarquardtSolver(), start)
    theirs = solve_decay(optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10), start)
    assert ours.result == theirs.result == optx.RESULTS.successful
    np.testing.assert_allclose(ours.value, theirs.value, rtol=1e-8)


@pytest.mark.parametrize(
    "solver", [gf.LBFGS(), gf.OptimistixLevenbergMarquardt(), gf.LevenbergMarquardt()]
)
def test_solvers_find_a_known_minimum(solver):
    # Every solver object the fit offers, driven as the fit drives them (gyrofit.fit.least_squares)
    # from several starts under jax.vmap, on a problem with a known answer (no ODE: seconds, not
    # a minute of compiling); gyrofit's keeps the answer's evaluation, the others do not.
    starts = jnp.array([[1.0, 1.0, 0.0], [2.5, 1.0, 0.2]])
    solve = jax.vmap(lambda theta: gf.least_squares(solver, theta, decay_residual))
    outcome = jax.jit(solve)(starts)
    assert np.all(np.asarray(outcome.succeeded)), outcome.result
    np.testing.assert_allclose(outcome.theta, [[2.0, 1.3, 0.1]] * 2, rtol=1e-4)
    if not solver.keeps_evaluation:
        assert outcome.evaluation is None
        return
    jacobian, residuals, aux = outcome.evaluation
    assert aux is None
    for i, theta in enumerate(outcome.theta):
        np.testing.assert_allclose(residuals[i], decay_residual(theta), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(jacobian[i], jax.jacfwd(decay_residual)(theta), rtol=1e-12)


@eqx.filter_jit  # one program (called eagerly, each of its operations would compile apart)
def _jacobian_and_difference(theta, step, problem):
    import diffrax

    jacobian = jax.jacfwd(gf.residuals)(theta, problem, diffrax.ForwardMode())
    return jacobian, gf.residuals(theta + step, problem) - gf.residuals(theta - step, problem)


def test_time_derivatives_match_finite_differences(params):
    # The fit differentiates the instants' times (a fitted t_offset, or time_shift where the
    # timestamps are unknown) through the saved states' own rates, with the ODE's save times
    # held: its Jacobian columns against central differences that move the solve's own save
    # times (an open shutter, so every frame averages five instants).
    data = observe(CASES["slow_ccw"], params, seed=2, n=45)  # 1.5 s: the check needs no more
    guess = {**gf.initial_guess(data, params), "t_offset": 0.05, "time_shift": 0.0}
    for fitted, shift, name in (
        ("beta,delta_dot,t_offset", False, "t_offset"),
        ("beta,delta_dot", True, "time_shift"),
    ):
        request = gf.validate_request(data, fitted, None, None, True, fit_time_shift=shift)
        problem = gf.make_problem(
            data, params, request.names, guess, request.sigma_deg, 0.01, 1e-10, 1e-10, 20_000
        )
        theta = jnp.zeros(len(request.names)).at[0].set(0.3)
        j = request.names.index(name)
        h = 1e-5 / float(problem.scale[j])  # 10 us
        step = jnp.zeros_like(theta).at[j].set(h)

        jacobian, difference = _jacobian_and_difference(theta, step, problem)
        central = difference / (2 * h)
        assert float(jnp.abs(central).max()) > 1.0  # the column is not trivially zero
        np.testing.assert_allclose(
            jacobian[:, j], central, rtol=1e-4, atol=1e-4 * float(jnp.abs(central).max())
        )


def test_a_damping_below_zero_is_never_a_result():
    """A damping is a loss: fitted below 0 beyond its 95% interval, the fit fails with why; below
    0 within its interval, it carries a warning that no friction is seen in it."""
    import dataclasses

    from gyrofit.fit._friction import FrictionChoice, _with_choice

    @dataclasses.dataclass(frozen=True)
    class Fitted:  # the fields of a FitResult that the choice reads and writes
        fitted: dict
        interval95: dict
        converged: bool = True
        reason: str = "converged"
        warnings: list = dataclasses.field(default_factory=list)
        friction: object = None

    choice = FrictionChoice("on", "friction='on'")
    impossible = Fitted(
        {"beta": 0.1, "pivot_damping": -2e-5},
        {"beta": (0.09, 0.11), "pivot_damping": (-3e-5, -1e-5)},
    )
    failed = _with_choice(impossible, choice)
    assert not failed.converged and "pivot_damping fitted below 0" in failed.reason
    assert "do not match the recording" in failed.reason
    within = Fitted({"bearing_damping": -1e-9}, {"bearing_damping": (-4e-9, 2e-9)})
    warned = _with_choice(within, choice)
    assert warned.converged and warned.friction.fitted == ("bearing_damping",)
    assert warned.warnings == [
        "bearing_damping fitted below 0 (-1e-09 N m s, its 95% interval holding 0): no friction "
        "is seen in it"
    ]
    plain = Fitted({"bearing_damping": 2e-9}, {"bearing_damping": (1e-9, 3e-9)})
    assert _with_choice(plain, choice).warnings == [] and _with_choice(plain, choice).converged


def test_a_rough_start_is_refined_before_the_fit_is_called_hopeless():
    # A screened start that misses the markers by tens of pixels stops the fit only where a few
    # refining steps leave it as far (another view's camera), not where they close in on the
    # markers (a start from a toy that rubs, whose early precession is faster than its mean)
    from types import SimpleNamespace

    from gyrofit.fit._starts import HOPELESS_PX, check_hopeful, screened_miss_px
    from gyrofit.quantities import CAMERA_NAMES

    pixels = SimpleNamespace(mask=np.ones((2, 100), bool), sigma=np.array([0.5, 1.0]))
    window = SimpleNamespace(kind="pixels", pixels=pixels, names=("beta", *CAMERA_NAMES))
    weight = 100 / 0.5**2 + 100 / 1.0**2

    def cost_of(miss_px):  # the cost whose RMS miss is miss_px
        return 0.5 * weight * miss_px**2

    assert screened_miss_px(cost_of(30.0), window) == pytest.approx(30.0)
    screened = np.array([cost_of(60.0), cost_of(2 * HOPELESS_PX), np.inf])
    probed = []

    def closes_in(i):
        probed.append(i)
        return cost_of(2.0)

    check_hopeful(screened, window, closes_in)  # no stop
    assert probed == [1]  # the best start alone was probed
    with pytest.raises(gyrofit.FitError, match="misses the markers by 40 px RMS, and by 39 px"):
        check_hopeful(screened, window, lambda i: cost_of(39.0))
    with pytest.raises(gyrofit.FitError) as refined_camera:
        check_hopeful(screened, window, lambda i: cost_of(39.0))
    assert "--refine-camera" not in str(refined_camera.value)
    # a camera held as given (none of its unknowns fitted): the error names its refinement
    held = SimpleNamespace(kind="pixels", pixels=pixels, names=("beta",))
    with pytest.raises(gyrofit.FitError, match="--refine-camera"):
        check_hopeful(screened, held, lambda i: cost_of(39.0))
    check_hopeful(np.array([cost_of(3.0)]), window, lambda i: pytest.fail("probed"))
