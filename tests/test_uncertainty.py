"""Error bars: the correlated-noise sandwich, the systematic terms, the shutter and friction rules.

Linear least squares, where the truth of every estimator is known, so these run in NumPy alone;
tests/test_fit.py and experiments/coverage.py check the same on the fit itself.
"""

import math

import numpy as np
import pytest

import gyrofit
from gyrofit import fit as gf
from gyrofit.fit._initial import friction_evidence
from gyrofit.fit._uncertainty import bartlett_bandwidth, frame_scores, t_quantile
from gyrofit.observations import observations_from_arrays

N = 240


def ar1(rng, rho: float, n: int = N) -> np.ndarray:
    """Unit-variance AR(1) noise."""
    e = rng.normal(size=n) * math.sqrt(1 - rho**2)
    x = np.empty(n)
    x[0] = rng.normal()
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def line_fit(noise: np.ndarray, systematic=None, systematic_sd=None):
    """A straight line fitted to pure noise (the truth is 0, 0): the error is the estimate."""
    t = np.linspace(-1, 1, noise.size)
    J = np.stack([np.ones_like(t), t], axis=1)
    theta, *_ = np.linalg.lstsq(J, noise, rcond=None)
    r = J @ theta - noise
    u = gf.fit_uncertainty(
        J, r, np.arange(noise.size), noise.size, np.ones(2), systematic, systematic_sd
    )
    return theta, u


def coverage(rho: float, trials: int = 300) -> tuple[float, float]:
    rng = np.random.default_rng(0)
    hits = np.zeros(2)
    for _ in range(trials):
        theta, u = line_fit(ar1(rng, rho))
        t95 = t_quantile(0.975, u.dof)
        hits += [
            np.mean(np.abs(theta) <= t95 * u.stderr),
            np.mean(np.abs(theta) <= 1.96 * u.stderr_white),
        ]
    return tuple(hits / trials)  # the share of intervals (of both unknowns) holding the truth


def test_white_residuals_keep_the_white_errors():
    theta, u = line_fit(np.random.default_rng(1).normal(size=N))
    assert u.bandwidth_frames <= 6
    np.testing.assert_allclose(u.stderr, u.stderr_white, rtol=0.25)
    assert u.dof >= 30  # t(30) is within 5% of the normal quantile


def test_correlated_residuals_widen_the_errors_to_cover():
    # AR(1) noise with rho = 0.8 (a tracking bias that lasts ~5 frames): the white errors are
    # ~3x too small and their 95% intervals hold the truth half the time; the sandwich's ~88%
    # (the bar: 85%; 94% for white noise, 82% at rho = 0.95, where 240 frames hold
    # only ~6 independent ones).
    sandwich, white = coverage(0.8)
    assert white < 0.6
    assert sandwich > 0.85
    rng = np.random.default_rng(2)
    fits = [line_fit(ar1(rng, 0.8))[1] for _ in range(50)]
    # the mean's standard error grows by sqrt((1 + rho) / (1 - rho)) = 3
    ratio = np.mean([u.stderr[0] / u.stderr_white[0] for u in fits])
    assert 1.8 < ratio < 4.0
    assert min(u.bandwidth_frames for u in fits) > 5


def test_a_systematic_term_is_the_shift_it_causes():
    # Residuals that move with an assumed quantity q: r(q) = r + q * d. Refitting at q = sd
    # moves the line by exactly the systematic term's standard error.
    rng = np.random.default_rng(3)
    noise = rng.normal(scale=1e-3, size=N)
    t = np.linspace(-1, 1, N)
    d = 0.5 + t  # a derivative with a slope: moves both unknowns
    theta, u = line_fit(noise, systematic=d[:, None], systematic_sd={"shutter": 0.2})
    theta_moved, _ = line_fit(noise - 0.2 * d)  # the data seen as if q were 0.2 higher
    np.testing.assert_allclose(u.stderr_systematic["shutter"], np.abs(theta_moved - theta))
    np.testing.assert_allclose(u.stderr**2, u.stderr_noise**2 + u.stderr_systematic["shutter"] ** 2)


def test_frame_scores_sum_each_frames_residuals():
    J = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    r = np.array([1.0, 1.0, 3.0])
    scores = frame_scores(J, r, np.array([0, 0, 2]))
    np.testing.assert_allclose(scores, [[1.0, 2.0], [0.0, 0.0], [3.0, 3.0]])
    assert bartlett_bandwidth(scores) == 0  # too few frames to choose


def test_shutter_known_given_or_assumed():
    t = np.arange(60) / 30.0
    known = observations_from_arrays(t, 0.1 * t, exposure_s=0.01)
    shutter = gf.shutter_of(known, None, None)
    assert shutter.exposure_s == 0.01 and shutter.exposure_sd_s == 0.0
    assert shutter.time_shift_sd_s == 0.0  # a recording's own exposure is centred on its time
    unknown = observations_from_arrays(t, 0.1 * t)
    shutter = gf.shutter_of(unknown, None, None)
    assert shutter.exposure_s == pytest.approx(1 / 60)
    assert shutter.exposure_sd_s == pytest.approx((1 / 30) / math.sqrt(12))
    assert shutter.time_shift_sd_s > 0 and "unknown" in shutter.timestamps_from
    given = gf.shutter_of(unknown, 0.004, "opening")
    assert given.exposure_sd_s == 0.0 and given.time_shift_s == pytest.approx(0.002)
    closed = gf.shutter_of(unknown, 0.004, "close")  # the middle half an exposure earlier
    assert closed.time_shift_s == pytest.approx(-0.002) and closed.time_shift_sd_s == 0.0
    assert "close" in closed.timestamps_from
    with pytest.raises(gyrofit.InputError, match="middle"):
        gf.shutter_of(unknown, None, "start")


def test_the_timestamps_may_lie_anywhere_from_the_opening_to_the_close():
    t = np.arange(60) / 30.0
    unknown = observations_from_arrays(t, 0.1 * t)
    given = gf.shutter_of(unknown, 0.01, None)  # up to half the given shutter time either way
    assumed = gf.shutter_of(unknown, None, None)  # up to half a frame interval either way
    for shutter, half in ((given, 0.005), (assumed, 1 / 60)):
        shifts, weights = shutter.timestamp_shifts()
        assert np.all(np.abs(shifts) < half) and weights.sum() == pytest.approx(1.0)
        np.testing.assert_allclose(shifts, -shifts[::-1])  # either way alike
        assert weights @ shifts**8 == pytest.approx(half**8 / 9)  # uniform, exact to degree 9
        # the linearised term carries their root mean square
        assert shutter.time_shift_sd_s == pytest.approx(math.sqrt(weights @ shifts**2))
    for known in (gf.shutter_of(unknown, 0.01, "close"), gf.shutter_of(unknown, None, "middle")):
        assert known.timestamp_shifts()[0].size == 0 and known.time_shift_sd_s == 0


def test_friction_is_seen_in_a_drifting_precession():
    t = np.arange(300) / 30.0
    rng = np.random.default_rng(4)
    steady = 2.5 * t + 0.05 * np.sin(70 * t) + rng.normal(0, 0.005, t.size)
    gamma = 3.0 * t + rng.normal(0, 0.02, t.size)
    calm = friction_evidence(observations_from_arrays(t, steady, None, gamma))
    assert not calm["shows_friction"] and abs(calm["precession_drift"]) < 0.005
    speeding = steady + 0.5 * 2.5 * 0.01 * t**2  # the rate grows by 1% per second: 10% in 10 s
    rubbing = friction_evidence(observations_from_arrays(t, speeding, None, gamma))
    assert rubbing["shows_friction"] and rubbing["precession_drift"] == pytest.approx(0.1, rel=0.1)
    short = friction_evidence(observations_from_arrays(t[:60], speeding[:60]))
    assert not short["shows_friction"] and short["precession_drift"] is None


def test_t_quantile_matches_scipy():
    # gyrofit's own t quantile (SciPy's import is slow) against SciPy's, which JAX installs.
    stats = pytest.importorskip("scipy.stats")
    for dof in (1.0, 1.5, 2.0, 3.7, 8.0, 30.0, 400.0):
        for p in (0.5, 0.8413, 0.95, 0.975, 0.995, 0.0005):
            assert t_quantile(p, dof) == pytest.approx(stats.t.ppf(p, dof), rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="p must lie"):
        t_quantile(1.0, 5.0)
