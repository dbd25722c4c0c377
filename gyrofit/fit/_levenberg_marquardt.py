"""Levenberg–Marquardt on a residual vector, as one jit-able, vmap-able ``lax.while_loop``.

The Jacobian comes from forward-mode autodiff through the ODE solve (``diffrax.ForwardMode``):
with a handful of unknowns that is far cheaper than reverse mode, and Gauss–Newton steps
converge in a few iterations near the optimum. Marquardt's diagonal scaling makes the steps
invariant to the units of the unknowns. One ``jax.jacfwd`` gives the residuals and the Jacobian
together, and the loop carries both, so the answer's Jacobian comes for free.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import _jax  # noqa: F401  (float64 before any array)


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
