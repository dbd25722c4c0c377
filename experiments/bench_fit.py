"""Benchmark: gyrofit.fit against SciPy least_squares over solve_ivp with finite differences.

The problem: a 7 s, 30 fps recording's angles (alpha, beta, gamma with extraction-like noise),
simulated from an initial state that is not in the study's Table 2.1. Both fitters start from
gyrofit's data-driven start and fit the same five unknowns (beta, gamma_dot, delta_dot and the
nuisance alpha0, gamma0). SciPy integrates the same Newton–Euler model with a NumPy right-hand side
(experiments/bench_simulate.py) at the same tolerance. Prints the times, the ratio, and the errors.

    python experiments/bench_fit.py [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from bench_simulate import numpy_rhs_factory  # noqa: E402

import gyrofit  # noqa: E402
from gyrofit import fit as gf  # noqa: E402
from gyrofit.fit._options import FIT_RTOL  # noqa: E402
from gyrofit.model._simulate import body_state  # noqa: E402
from gyrofit.observations import observations_from_arrays  # noqa: E402

TRUTH = np.array([0.7, math.radians(5.0), 0.4, 0.0, 0.0, 0.0, -5.0, 420.0])
NAMES = ("beta", "gamma_dot", "delta_dot", "alpha", "gamma")
INDEX = {n: gyrofit.STATE_NAMES.index(n) for n in NAMES}


def synthetic(params, fps=30.0, seconds=7.0, seed=3):
    ts = np.arange(int(round(seconds * fps))) / fps
    ys = np.asarray(gyrofit.simulate(jnp.asarray(TRUTH), jnp.asarray(ts), params).ys)
    rng = np.random.default_rng(seed)
    noise = [rng.normal(0, math.radians(s), ts.size) for s in (0.3, 0.2, 1.0)]
    return observations_from_arrays(
        ts,
        ys[:, 0] + noise[0],
        ys[:, 1] + noise[1],
        ys[:, 2] + noise[2],
        view="top",
        source="benchmark",
    )


def scipy_angles(rhs, x0, ts, rtol):
    y0 = np.asarray(body_state(jnp.asarray(x0)))
    sol = solve_ivp(rhs, (ts[0], ts[-1]), y0, method="DOP853", t_eval=ts, rtol=rtol, atol=rtol)
    if not sol.success:
        return None
    q = sol.y[0:4] / np.linalg.norm(sol.y[0:4], axis=0)
    w, x, y, z = q
    axis_x, axis_y = 2 * (x * z + w * y), 2 * (y * z - w * x)
    cos_beta = 1 - 2 * (x * x + y * y)
    alpha = np.unwrap(np.arctan2(axis_x, -axis_y))
    alpha += 2 * np.pi * np.round((x0[0] - alpha[0]) / (2 * np.pi))
    beta = np.arctan2(np.hypot(axis_x, axis_y), cos_beta)
    return alpha, beta, sol.y[9] - alpha


def scipy_fit(data, params, guess, rtol):
    rhs = numpy_rhs_factory(params)
    sigma = {k: math.radians(v) for k, v in gf.DEFAULT_SIGMA_DEG.items()}
    base = np.array([guess[n] for n in gyrofit.STATE_NAMES])
    scale = np.array(
        [
            max(
                abs(guess[n]) * 0.05,
                {"beta": 0.02, "alpha": 0.1, "gamma": 0.5, "gamma_dot": 1.0, "delta_dot": 20.0}[n],
            )
            for n in NAMES
        ]
    )
    ts = data.t - data.t[0]
    evaluations = [0]

    def residuals(theta):
        evaluations[0] += 1
        x0 = base.copy()
        for i, name in enumerate(NAMES):
            x0[INDEX[name]] = guess[name] + scale[i] * theta[i]
        angles = scipy_angles(rhs, x0, ts, rtol)
        if angles is None:
            return np.full(3 * ts.size, 1e6)
        out = []
        for name, sim in zip(("alpha", "beta", "gamma"), angles):
            mask = data.mask(name)
            diff = sim - np.nan_to_num(getattr(data, name))
            if name != "beta":
                diff = (diff + np.pi) % (2 * np.pi) - np.pi
            out.append(np.where(mask, diff / sigma[name], 0.0))
        return np.concatenate(out)

    start = time.perf_counter()
    result = least_squares(residuals, np.zeros(len(NAMES)), method="lm", x_scale=1.0)
    seconds = time.perf_counter() - start
    values = {n: guess[n] + scale[i] * result.x[i] for i, n in enumerate(NAMES)}
    return values, seconds, evaluations[0], result.success


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    params = gyrofit.load_params()
    data = synthetic(params)

    # the same five unknowns as SciPy's: the push at the release held at 0 (the record was
    # released from rest), not weighed against a freed one as the default does
    at_rest = {"alpha_dot": 0.0, "beta_dot": 0.0}
    start = time.perf_counter()
    gf.fit(data, params, fixed=at_rest, progress=False)
    cold = time.perf_counter() - start
    runs = {}
    for starts in (1, 8):
        gf.fit(data, params, starts=starts, fixed=at_rest, progress=False)  # compile for it
        begin = time.perf_counter()
        result = gf.fit(data, params, starts=starts, fixed=at_rest, progress=False)
        runs[starts] = (time.perf_counter() - begin, result)
    guess = gf.initial_guess(data, params)
    values, scipy_s, n_eval, ok = scipy_fit(data, params, guess, FIT_RTOL)

    def errors(fitted):
        return {
            "delta_dot_rel": abs(fitted["delta_dot"] / TRUTH[7] - 1),
            "beta_deg": abs(math.degrees(fitted["beta"] - TRUTH[1])),
            "gamma_dot_rel": abs(fitted["gamma_dot"] / TRUTH[6] - 1),
        }

    print(f"7 s at 30 fps ({data.n_frames} frames), unknowns {', '.join(NAMES)}")
    print(f"{'fitter':<48} {'seconds':>8} {'ratio':>7}  errors")
    for starts, (seconds, result) in runs.items():
        label = f"gyrofit.fit LM, {starts} start(s) screened, best 2 refined"
        print(f"{label:<48} {seconds:>8.2f} {scipy_s / seconds:>6.1f}x  {errors(result.fitted)}")
    print(
        f"{'SciPy least_squares(lm) + solve_ivp DOP853, FD':<48} {scipy_s:>8.2f} {1.0:>6.1f}x  "
        f"{errors(values)}  ({n_eval} solves, success={ok})"
    )
    print(f"gyrofit cold (compile + fit, 8 starts): {cold:.1f} s")
    figures = {
        "gyrofit_1start_s": runs[1][0],
        "gyrofit_8starts_s": runs[8][0],
        "gyrofit_cold_s": cold,
        "scipy_s": scipy_s,
        "scipy_solves": n_eval,
        "ratio_1start": scipy_s / runs[1][0],
        "ratio_8starts": scipy_s / runs[8][0],
    }
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(figures, indent=2))
    return figures


if __name__ == "__main__":
    main()
