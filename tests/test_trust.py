"""Nothing confidently wrong: the push at the release freed where the data call for it, what is
held listed, confounded pairs reported by the combination the data fix, the halves of a record
compared, and a fit whose error bars the data do not support reported so (exit status 4).

The records are tests/test_fit.py's 90 simulated frames (its compiled fits serve)."""

import json
import math
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest
from test_cli_fit import run_cli, write_obs
from test_fit import AT_REST, observe

import gyrofit
from gyrofit import fit as gf
from gyrofit.fit._adequacy import MAX_HALVES_Z, widen
from gyrofit.fit._held import RELEASE_NAMES, fit_release_model
from gyrofit.fit._shutter import Shutter
from gyrofit.fit._systematic import BLUR, BLUR_SHARE, systematic_columns, systematic_spreads
from gyrofit.fit._uncertainty import fit_uncertainty
from gyrofit.observations import observations_from_arrays

# a frame pushed round at the release (alpha_dot0 = 2 rad/s, as the study's cw_top row)
PUSHED = [1.2, math.radians(5.0), 0.4, 0.0, 2.0, 0.0, -6.0, -420.0]


@pytest.fixture(scope="module")
def pushed(params):
    return gf.fit(observe(PUSHED, params, seed=11), params, progress=False)


def test_a_push_at_the_release_is_fitted_and_what_is_held_is_listed(pushed):
    assert pushed.converged, pushed.reason
    assert "alpha_dot" in pushed.release.tried and "alpha_dot" in pushed.release.freed
    assert "alpha_dot" in pushed.names and "alpha_dot" not in pushed.held
    low, high = pushed.interval95["alpha_dot"]
    assert low < PUSHED[4] < high
    for name, index in (("beta", 1), ("gamma_dot", 6), ("delta_dot", 7)):
        low, high = pushed.interval95[name]
        assert low < PUSHED[index] < high, name
    # every quantity it could fit and did not is listed with its value
    assert set(pushed.held) == {"delta", "t_offset", "L", "bearing_damping", "pivot_damping"}
    assert pushed.held["L"]["value"] == pytest.approx(0.044)
    summary = json.loads(json.dumps(pushed.summary()))
    assert summary["held"] == pushed.held and summary["release"]["freed"] == list(
        pushed.release.freed
    )


def test_statistical_and_systematic_parts_make_the_standard_error(pushed):
    report = pushed.summary()["uncertainty"]
    for name in pushed.names:
        statistical = report["stderr_statistical"][name]
        systematic = report["stderr_systematic_total"][name]
        assert math.hypot(statistical, systematic) == pytest.approx(pushed.stderr[name], rel=1e-6)
    assert pushed.adequacy.checked and set(pushed.adequacy.halves) == set(pushed.names)
    assert pushed.trusted and pushed.summary()["trusted"] is True


def test_confounded_pairs_report_the_combination(pushed):
    # a pair made confounded by hand: the combination's interval comes from the covariance
    names = pushed.names
    i, j = names.index("gamma_dot"), names.index("alpha_dot")
    corr = np.array(pushed.correlation)
    corr[i, j] = corr[j, i] = -0.999
    from gyrofit.fit._held import confounded_combinations

    faked = type(pushed)(**{**pushed.__dict__, "correlation": corr})
    (pair,) = [p for p in confounded_combinations(faked, 30.0) if "alpha_dot" in p["names"]]
    assert pair["label"] == "gamma_dot + alpha_dot" and pair["sign"] == 1.0
    sa, sb = pushed.stderr["gamma_dot"], pushed.stderr["alpha_dot"]
    assert pair["stderr"] == pytest.approx(math.sqrt(sa**2 + sb**2 - 2 * 0.999 * sa * sb))
    assert pair["value"] == pytest.approx(pushed.fitted["gamma_dot"] + pushed.fitted["alpha_dot"])
    # a pair whose sum means nothing (the rotor's spin and the tilt's rate) is named, not summed
    k = names.index("delta_dot")
    corr[j, k] = corr[k, j] = 0.99
    faked = type(pushed)(**{**pushed.__dict__, "correlation": corr})
    pairs = {tuple(p["names"]): p for p in confounded_combinations(faked, 30.0)}
    assert pairs[("delta_dot", "alpha_dot")]["label"] is None
    # each pair is warned of once, by its confounded warning (the identifiability warnings of
    # the same correlations name no pair)
    from gyrofit.fit._held import with_holdings
    from gyrofit.fit._uncertainty import identifiability_warnings

    values = [faked.fitted[n] for n in names]
    stderr = [faked.stderr[n] for n in names]
    jacobian = np.eye(len(names))
    identifiable = identifiability_warnings(names, values, stderr, jacobian, ["alpha", "gamma"])
    faked = type(pushed)(**{**faked.__dict__, "warnings": [*identifiable, "another warning"]})
    warned = with_holdings(faked, None).warnings
    assert [w for w in warned if "gamma_dot and alpha_dot" in w] == [
        w for w in warned if w.startswith("gamma_dot and alpha_dot are confounded")
    ]
    assert len([w for w in warned if "gamma_dot and alpha_dot" in w]) == 1
    assert "another warning" in warned


def test_a_release_from_rest_holds_the_push_only_where_the_data_agree(params):
    rest = [0.4, math.radians(6.0), 1.0, 0.0, 0.0, 0.0, 3.0, 250.0]
    result = gf.fit(observe(rest, params, seed=3), params, progress=False)
    assert result.release.tried == ("alpha_dot", "beta_dot")
    for name in result.release.tried:
        low, high = result.release.interval95[name]
        assert low < 0 < high, name  # the data say 0 ...
        # ... and the push is held only where freeing it would not widen the bars
        assert (name in result.held) == all(w <= 1.5 for w in result.release.widening.values()), (
            result.release.why
        )
    if "alpha_dot" in result.held:
        assert result.held["alpha_dot"]["value"] == 0.0


def test_a_fixed_push_is_held_as_given(params):
    data = observe(PUSHED, params, seed=11)
    result = gf.fit(data, params, fixed={"alpha_dot": 2.0, "beta_dot": 0.0}, progress=False)
    assert result.release.tried == () and "alpha_dot" not in result.names
    assert result.held["alpha_dot"] == {"value": 2.0, "unit": "rad/s", "why": "fixed by the caller"}


def test_halves_that_disagree_widen_the_bars():
    # the halves' difference is one more systematic term: each unknown moved by half of it
    rng = np.random.default_rng(0)
    J, r = rng.normal(size=(60, 2)), rng.normal(size=60)
    base = fit_uncertainty(J, r, np.arange(60), 60, np.ones(2))
    shift = np.array([3.0, -4.0])
    wide = widen(base, shift, "halves")
    assert wide.stderr == pytest.approx(np.sqrt(base.stderr**2 + shift**2))
    assert wide.stderr_systematic["halves"] == pytest.approx(np.abs(shift))
    assert MAX_HALVES_Z > 1


def test_friction_left_out_is_caught_by_the_halves(params):
    # a top with a rubbing ball joint fitted without friction: the halves see different rates
    damped = params.replace(bearing_damping=3e-7, pivot_damping=2e-5)
    data = observe([0.4, math.radians(6.0), 1.0, 0.0, 0.0, 0.0, 3.0, 250.0], damped, seed=2)
    result = gf.fit(data, params, friction="off", fixed=AT_REST, progress=False)
    assert result.converged and result.adequacy.checked, result.reason
    z = {n: abs(h["z"]) for n, h in result.adequacy.halves.items()}
    assert result.adequacy.widened == any(v > MAX_HALVES_Z for v in z.values())
    assert result.adequacy.widened, z
    assert "halves" in result.uncertainty.stderr_systematic
    # the rotor's spin: 246.2, its noise alone +-2.4 (95%), now holds the truth. (gamma_dot0 does
    # not: 3.57 against 3.0, its halves differing by 2.6 times their noise, 0.13 rad/s.)
    for name, truth in (("beta", math.radians(6.0)), ("delta_dot", 250.0)):
        low, high = result.interval95[name]
        assert low < truth < high, name


def test_the_seen_exposure_is_uncertain_along_the_shutter_times_derivative():
    known = Shutter(1 / 60, 0.0, 0.0, 0.0, "sidecar", "middle")
    unknown = Shutter(1 / 60, (1 / 30) / math.sqrt(12), 0.0, 0.0, "assumed", "unknown")
    instants = Shutter(0.0, 0.0, 0.0, 0.0, "given", "middle")
    spread = {s: systematic_spreads(s, None, "angles")[BLUR] for s in (known, unknown, instants)}
    assert spread[known] == pytest.approx(BLUR_SHARE / 60)
    assert spread[unknown] == pytest.approx(BLUR_SHARE / 30)  # the longest a frame allows
    assert spread[instants] == 0.0
    derivatives = np.arange(12.0).reshape(6, 2)  # the shutter time's, then the timestamps'
    columns = systematic_columns(derivatives, "angles")
    assert list(systematic_spreads(known, None, "angles")) == ["shutter", "timestamps", BLUR]
    np.testing.assert_array_equal(columns, np.column_stack([derivatives, derivatives[:, 0]]))


def test_a_blurred_stickers_streak_middle_is_inside_the_bars(params):
    # Each frame shows the middle of the path over a half-frame exposure (a binary mask's centre,
    # the far end of what an extraction sees), not the mean over it that the model takes: the
    # nutation that splits gamma_dot0 from alpha_dot0 is seen larger than it is.
    n, exposure = 90, 0.5 / 30
    ts = np.arange(n) / 30.0
    ends = np.concatenate([np.maximum(ts - exposure / 2, 0.0), ts + exposure / 2])
    instants, where = np.unique(ends, return_inverse=True)
    ys = np.asarray(gyrofit.simulate(jnp.asarray(PUSHED), jnp.asarray(instants), params).ys)
    middle = 0.5 * (ys[where][:n] + ys[where][n:])
    rng = np.random.default_rng(3)
    noisy = [middle[:, i] + rng.normal(0, math.radians(s), n) for i, s in enumerate((0.3, 0.2, 1))]
    data = observations_from_arrays(
        ts, *noisy, np.ones(n, bool), view="top", exposure_s=exposure, source="streak middles"
    )
    result = gf.fit(data, params, progress=False)
    assert result.converged, result.reason
    blur = result.uncertainty.stderr_systematic[BLUR]
    for name, index in (("beta", 1), ("gamma_dot", 6), ("delta_dot", 7), ("alpha_dot", 4)):
        error = result.fitted[name] - PUSHED[index]
        assert abs(error) < 3 * result.stderr[name], name
        if name == "gamma_dot":  # without the term, the split would be far outside its bars
            assert abs(error) > 4 * math.sqrt(result.stderr[name] ** 2 - blur[name] ** 2)


def _earlier(state, dt: float, params) -> np.ndarray:
    """The frictionless motion through ``state``, ``dt`` earlier (it runs backward as the motion
    from the same attitude with every rate reversed)."""
    reversed_rates = np.asarray(state, float) * np.r_[np.ones(4), -np.ones(4)]
    reads = jnp.array([0.0, dt])
    back = np.asarray(gyrofit.simulate(jnp.asarray(reversed_rates), reads, params).ys)[1]
    return back * np.r_[np.ones(4), -np.ones(4)]


def test_timestamps_at_the_opening_are_inside_the_bars_they_carry(params):
    # Each frame is the mean over a 1/30 s exposure that opens at its time; the shutter time is
    # given, where its timestamp lies is not. The fit assumes the middle and reports the motion
    # half an exposure on: here PUSHED, where the nutation turns (gamma_dot's rate is nearly 0).
    # Anything from the opening to the close is as likely, and over a third of the nutation's
    # period the motion is far from linear in time: the term is the fit made again at each
    # shift. The derivative at the answer times the shift's spread would be nearly 0.
    n, exposure = 90, 1 / 30
    truth = _earlier(PUSHED, exposure / 2, params)
    ts = np.arange(n) / 30.0
    fine = (ts[:, None] + exposure * (np.arange(32)[None, :] + 0.5) / 32).reshape(-1)
    ys = np.asarray(gyrofit.simulate(jnp.asarray(truth), jnp.asarray(fine), params).ys)
    opened = ys.reshape(n, 32, -1).mean(axis=1)
    rng = np.random.default_rng(5)
    noisy = [opened[:, i] + rng.normal(0, math.radians(s), n) for i, s in enumerate((0.3, 0.2, 1))]
    data = observations_from_arrays(ts, *noisy, np.ones(n, bool), view="top", source="opening")
    result = gf.fit(data, params, exposure_s=exposure, progress=False)
    assert result.converged, result.reason
    shifts, weights = result.shutter.timestamp_shifts()
    assert shifts.size and result.shutter.time_shift_sd_s > 0  # unknown, and carried
    carried = result.uncertainty.stderr_systematic["timestamps"]
    # what the shifts move: the motion as fitted (the truth half an exposure on), read earlier
    tiny = 1e-5
    answer_at = exposure / 2
    reads = np.unique(np.concatenate([[0.0, answer_at, answer_at + tiny], answer_at - shifts]))
    motion = gyrofit.simulate(jnp.asarray(truth), jnp.asarray(reads), params)
    at = dict(zip(reads, np.asarray(motion.ys)))
    answer = at[answer_at]
    np.testing.assert_allclose(answer, PUSHED, atol=1e-6)
    moves = np.array([at[answer_at - s] - answer for s in shifts])
    expected = np.sqrt(weights @ moves**2)
    tangent = result.shutter.time_shift_sd_s * np.abs(at[answer_at + tiny] - answer) / tiny
    for name, index in (("beta", 1), ("gamma_dot", 6), ("alpha_dot", 4)):
        error = result.fitted[name] - truth[index]
        assert abs(error) < 3 * result.stderr[name], name
        moved = answer[index] - truth[index]  # the error, but for the noise
        assert abs(error - moved) < 0.2 * abs(moved) + 2 * result.uncertainty.stderr_noise[name]
        assert carried[name] == pytest.approx(expected[index], rel=0.08), name
    # a linearised term would carry under a tenth of gamma_dot0's error (0.05 of 2.9 rad/s):
    # a tight bar round a wrong value
    assert tangent[6] < 0.1 * abs(result.fitted["gamma_dot"] - truth[6])


def test_a_clip_too_short_to_check_exits_4(tmp_path, params, capsys):
    # 14 frames seen (of the suite's 90, the rest invalid: its compiled fits serve)
    data = observe(PUSHED, params, seed=11, hidden=range(14, 90))
    write_obs(tmp_path / "obs.csv", data)
    args = ["fit", str(tmp_path / "obs.csv"), "--view", "top", "--exposure-ms", "0"]
    code = run_cli([*args, "--out", str(tmp_path / "fit")])
    doc = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert code == 4, capsys.readouterr().err
    assert doc["trusted"] is False and doc["adequacy"]["checked"] is False
    assert any("too short" in reason for reason in doc["adequacy"]["untrusted"])
    assert "error bars not supported" in capsys.readouterr().err


def _outcome(names, converged, interval=(-1.0, 1.0), stderr=1.0):
    """A stand-in for a fit's result, as the release's choice reads it."""
    return SimpleNamespace(
        names=names,
        converged=converged,
        reason="stopping test passed" if converged else "the iteration budget ran out",
        interval95={n: interval for n in names},
        stderr={n: stderr for n in names},
        correlation=np.eye(len(names)),
    )


def test_the_push_is_held_only_with_the_datas_support():
    asked = ("beta", "gamma_dot", "delta_dot")
    freed = asked + RELEASE_NAMES

    def fits(freed_passes, interval=(-1.0, 1.0)):
        made = []

        def fit_model(names):
            made.append(names)
            return _outcome(names, freed_passes or names == asked, interval)

        return fit_model, made

    # significant: freed, one fit
    fit_model, made = fits(True, interval=(0.5, 1.5))
    names, choice = fit_release_model(fit_model, asked, None)
    assert names == freed and made == [freed] and not choice.assumed
    # consistent with 0, uncorrelated (holding it narrows nothing): held, after a second fit
    fit_model, made = fits(True)
    names, choice = fit_release_model(fit_model, asked, None)
    assert names == asked and made == [freed, asked] and not choice.assumed
    assert choice.widening == {n: pytest.approx(1.0) for n in asked}
    # the fit that frees it fails and the held one passes: held, but as an assumption
    fit_model, made = fits(False)
    names, choice = fit_release_model(fit_model, asked, None)
    assert names == asked and choice.assumed and "did not pass" in choice.why
