"""Benchmark: gyrofit's own Levenberg–Marquardt (gyrofit.fit.LevenbergMarquardt, the default)
against optimistix's (gyrofit.fit.OptimistixLevenbergMarquardt).

Both are optimistix least-squares solvers, driven the same way (gyrofit.fit.least_squares:
optimistix.least_squares), on the same residuals (gyrofit.fit.residuals on one FitProblem: a 7 s,
30 fps record with extraction-like noise, five unknowns) with forward-mode Jacobians through the
ODE solve, every start in one jitted program (jax.vmap over the starts). Measured in one run:
compile time (the first call less a solve), solve time (the quickest of the next ``--repeats``
calls), iterations, final cost, and robustness: how many of 8 Halton starts around the
data-driven start reach the best cost.

    python experiments/bench_least_squares.py [--json out.json] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import gyrofit
from gyrofit import fit as gf
from gyrofit.observations import observations_from_arrays

TRUTH = np.array([0.7, math.radians(5.0), 0.4, 0.0, 0.0, 0.0, -5.0, 420.0])


def synthetic(params, fps=30.0, seconds=7.0, seed=3):
    ts = np.arange(int(round(seconds * fps))) / fps
    ys = np.asarray(gyrofit.simulate(jnp.asarray(TRUTH), jnp.asarray(ts), params).ys)
    rng = np.random.default_rng(seed)
    noise = [rng.normal(0, math.radians(s), ts.size) for s in (0.3, 0.2, 1.0)]
    return observations_from_arrays(
        ts, *(ys[:, i] + noise[i] for i in range(3)), view="top", source="benchmark"
    )


def problem_for(observations, params):
    request = gf.validate_request(observations, gf.DEFAULT_FIT, None, None, True)
    guess = gf.initial_guess(observations, params)
    return gf.make_problem(
        observations, params, request.names, guess, request.sigma_deg, 0.0, 1e-8, 1e-8, 20_000
    )


@eqx.filter_jit
def solve(thetas, problem, solver):
    # every start at once, the same residual function for both solvers
    def one(theta):
        return gf.least_squares(solver, theta, lambda th: gf.residuals(th, problem, solver.adjoint))

    out = jax.vmap(one)(thetas)

    def cost(theta):
        r = gf.residuals(theta, problem)
        return 0.5 * r @ r

    return out.theta, jax.vmap(cost)(out.theta), out.iterations, out.succeeded


def measure(solver, thetas, problem, repeats):
    start = time.perf_counter()
    jax.block_until_ready(solve(thetas, problem, solver))
    first = time.perf_counter() - start
    solves = []
    for _ in range(repeats):  # the quickest: the machine's other work only slows a run down
        start = time.perf_counter()
        theta, cost, iterations, ok = jax.block_until_ready(solve(thetas, problem, solver))
        solves.append(time.perf_counter() - start)
    second = min(solves)
    return {
        "compile_s": first - second,
        "solve_s": second,
        "cost": np.asarray(cost),
        "iterations": np.asarray(iterations),
        "converged": np.asarray(ok),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--repeats", type=int, default=5, help="solves timed (the quickest kept)")
    args = parser.parse_args()
    params = gyrofit.load_params()
    problem = problem_for(synthetic(params), params)
    k = problem.n_unknowns
    figures = {}
    for label, thetas in (
        ("data-driven start, 2 copies", jnp.zeros((2, k))),
        ("8 Halton starts (spread 1.5)", jnp.asarray(gf.start_points(8, k))),
    ):
        rows = {
            "optimistix": measure(gf.OptimistixLevenbergMarquardt(), thetas, problem, args.repeats),
            "gyrofit": measure(gf.LevenbergMarquardt(), thetas, problem, args.repeats),
        }
        best = min(float(np.min(r["cost"])) for r in rows.values())
        print(f"\n{label}: {len(thetas)} starts, {k} unknowns, best cost {best:.2f}")
        print(
            f"{'solver':<14} {'compile s':>10} {'solve s':>8} {'iterations':>18} "
            f"{'reach best':>10} {'converged':>9}"
        )
        for name, r in rows.items():
            reach = int(np.sum(r["cost"] <= best * (1 + 1e-6) + 1e-9))
            print(
                f"{name:<14} {r['compile_s']:>10.1f} {r['solve_s']:>8.2f} "
                f"{str(r['iterations'].tolist()):>18} {reach:>6}/{len(thetas):<3} "
                f"{int(r['converged'].sum()):>5}/{len(thetas)}"
            )
            figures[f"{label}: {name}"] = {
                "compile_s": r["compile_s"],
                "solve_s": r["solve_s"],
                "iterations": r["iterations"].tolist(),
                "cost": r["cost"].tolist(),
                "reach_best": reach,
            }
        ratio = rows["optimistix"]["solve_s"] / rows["gyrofit"]["solve_s"]
        compile_ratio = rows["optimistix"]["compile_s"] / rows["gyrofit"]["compile_s"]
        print(f"optimistix / gyrofit: solve time {ratio:.2f}x, compile time {compile_ratio:.2f}x")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
