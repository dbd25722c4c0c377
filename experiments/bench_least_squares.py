"""Benchmark: optimistix's Levenberg–Marquardt (what gyrofit.fit uses) against the hand-written
Levenberg–Marquardt gyrofit used before (kept here, and only here, as the peer).

Both minimise the same residuals (gyrofit.fit.residuals on one FitProblem: a 7 s, 30 fps record
with extraction-like noise, five unknowns) with forward-mode Jacobians through the ODE solve,
vmapped over starts in one jitted program. Measured in one run: compile time (first call), solve
time (second call), iterations, final cost, and robustness: how many of 8 Halton starts around the
data-driven start reach the best cost.

    python experiments/bench_least_squares.py [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time
from collections.abc import Callable
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import gyrofit
from gyrofit import fit as gf
from gyrofit.observations import observations_from_arrays

TRUTH = np.array([0.7, math.radians(5.0), 0.4, 0.0, 0.0, 0.0, -5.0, 420.0])


class LMResult(NamedTuple):
    theta: jnp.ndarray
    cost: jnp.ndarray  # 1/2 |r|^2 at theta
    residuals: jnp.ndarray
    jacobian: jnp.ndarray
    iterations: jnp.ndarray
    converged: jnp.ndarray
    stalled: jnp.ndarray  # damping blew up: no step reduced the cost


def levenberg_marquardt(
    residual_fn: Callable,
    theta0: jnp.ndarray,
    *,
    max_iterations: int = 40,
    ftol: float = 1e-8,
    xtol: float = 1e-8,
    gtol: float = 1e-8,
    damping0: float = 1e-3,
) -> LMResult:
    """Minimise ``1/2 |residual_fn(theta)|^2``.

    Arguments:
        residual_fn: theta -> residual vector (pure JAX, forward-differentiable).
        theta0: start (scaled, O(1) entries).
        max_iterations: Jacobian evaluations allowed.
        ftol: stop when an accepted step lowers the cost by less than ``ftol * cost``.
        xtol: stop when an accepted step is below ``xtol * (|theta| + xtol)``.
        gtol: stop when every Jacobian column is orthogonal to the residual to within ``gtol``
            (the cosine, as in MINPACK: free of the unknowns' units).

    Returns:
        An :class:`LMResult`; ``converged`` is False when the iteration budget ran out or the
        damping blew up before a stopping test passed.
    """

    def value_and_jacobian(theta):
        # One forward-mode pass gives the residuals and their Jacobian together.
        J, r = jax.jacfwd(lambda th: (residual_fn(th),) * 2, has_aux=True)(theta)
        return J, r

    J0, r0 = value_and_jacobian(theta0)

    class State(NamedTuple):
        theta: jnp.ndarray
        r: jnp.ndarray
        J: jnp.ndarray
        cost: jnp.ndarray
        damping: jnp.ndarray
        iteration: jnp.ndarray
        converged: jnp.ndarray
        stalled: jnp.ndarray

    def cond(s: State):
        return (~s.converged) & (~s.stalled) & (s.iteration < max_iterations)

    def gradient_small(J, r):
        cosines = jnp.abs(J.T @ r) / (jnp.linalg.norm(J, axis=0) * jnp.linalg.norm(r) + 1e-300)
        return jnp.max(cosines) <= gtol

    def body(s: State):
        g = s.J.T @ s.r
        H = s.J.T @ s.J
        diag = jnp.maximum(jnp.diag(H), 1e-12 * jnp.max(jnp.diag(H)) + 1e-300)
        step = jnp.linalg.solve(H + s.damping * jnp.diag(diag), -g)
        J_new, r_new = value_and_jacobian(s.theta + step)
        cost_new = 0.5 * r_new @ r_new
        cost_new = jnp.where(jnp.isfinite(cost_new), cost_new, jnp.inf)
        predicted = -(g @ step) - 0.5 * step @ (H @ step)
        ratio = (s.cost - cost_new) / jnp.maximum(predicted, 1e-300)
        accept = cost_new < s.cost
        theta = jnp.where(accept, s.theta + step, s.theta)
        damping = jnp.where(
            accept,
            s.damping * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3),
            s.damping * 4.0,
        )
        small_decrease = (s.cost - cost_new <= ftol * s.cost) & (predicted <= ftol * s.cost)
        small_step = jnp.linalg.norm(step) <= xtol * (jnp.linalg.norm(s.theta) + xtol)
        converged = (accept & (small_decrease | small_step | gradient_small(J_new, r_new))) | (
            gradient_small(s.J, s.r)
        )
        return State(
            theta=theta,
            r=jnp.where(accept, r_new, s.r),
            J=jnp.where(accept, J_new, s.J),
            cost=jnp.where(accept, cost_new, s.cost),
            damping=damping,
            iteration=s.iteration + 1,
            converged=converged,
            stalled=damping > 1e12,
        )

    cost0 = 0.5 * r0 @ r0
    state = State(
        theta=theta0,
        r=r0,
        J=J0,
        cost=jnp.where(jnp.isfinite(cost0), cost0, jnp.inf),
        damping=jnp.asarray(damping0, theta0.dtype),
        iteration=jnp.zeros((), jnp.int32),
        converged=jnp.zeros((), bool),
        stalled=jnp.zeros((), bool),
    )
    final = jax.lax.while_loop(cond, body, state)
    return LMResult(
        theta=final.theta,
        cost=final.cost,
        residuals=final.r,
        jacobian=final.J,
        iterations=final.iteration,
        converged=final.converged,
        stalled=final.stalled,
    )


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
def solve_optimistix(thetas, problem):
    solver = gf.LevenbergMarquardt()

    def one(theta0):
        out = solver.minimise(lambda th: gf.residuals(th, problem, solver.adjoint), theta0)
        r = gf.residuals(out.theta, problem)
        return out.theta, 0.5 * r @ r, out.iterations, out.succeeded

    return jax.vmap(one)(thetas)


@eqx.filter_jit
def solve_hand_written(thetas, problem):
    forward = diffrax.ForwardMode()

    def one(theta0):
        out = levenberg_marquardt(lambda th: gf.residuals(th, problem, forward), theta0)
        return out.theta, out.cost, out.iterations, out.converged

    return jax.vmap(one)(thetas)


def measure(solve, thetas, problem):
    start = time.perf_counter()
    jax.block_until_ready(solve(thetas, problem))
    first = time.perf_counter() - start
    start = time.perf_counter()
    theta, cost, iterations, ok = jax.block_until_ready(solve(thetas, problem))
    second = time.perf_counter() - start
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
            "optimistix": measure(solve_optimistix, thetas, problem),
            "hand-written": measure(solve_hand_written, thetas, problem),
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
        ratio = rows["hand-written"]["solve_s"] / rows["optimistix"]["solve_s"]
        print(f"solve time, hand-written / optimistix: {ratio:.2f}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
