"""Levenberg–Marquardt on a residual vector, as one jit-able, vmap-able ``lax.while_loop``.

The Jacobian comes from forward mode (``jax.jacfwd``; through the ODE solve,
``diffrax.ForwardMode``, or the fit's forward sensitivities beside it):
with a handful of unknowns that is far cheaper than reverse mode, and Gauss–Newton steps
converge in a few iterations near the optimum. Marquardt's diagonal scaling makes the steps
invariant to the units of the unknowns. One ``jax.jacfwd`` gives the residuals and the Jacobian
together, and the loop carries both, so the answer's Jacobian comes for free; the loop evaluates
them in one place only (each copy of a differentiated ODE solve is seconds of compiling).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class LMResult(NamedTuple):
    theta: jnp.ndarray
    cost: jnp.ndarray  # 1/2 |r|^2 at theta
    residuals: jnp.ndarray
    jacobian: jnp.ndarray
    iterations: jnp.ndarray
    converged: jnp.ndarray
    stalled: jnp.ndarray  # damping blew up: no step reduced the cost
    aux: Any = None  # what residual_fn returned beside the residuals at theta (has_aux)


def residuals_and_jacobian(residual_fn: Callable, theta, has_aux: bool = False):
    """``(jacobian, residuals, aux)`` of ``residual_fn`` at ``theta`` from one forward-mode pass
    (``aux`` None unless ``has_aux``: then ``residual_fn`` returns ``(residuals, aux)``)."""

    def with_value(theta):
        r, aux = residual_fn(theta) if has_aux else (residual_fn(theta), None)
        return r, (r, aux)

    J, (r, aux) = jax.jacfwd(with_value, has_aux=True)(theta)
    return J, r, aux


def levenberg_marquardt(
    residual_fn: Callable,
    theta0: jnp.ndarray,
    *,
    max_iterations: int | jax.Array = 40,
    ftol: float | jax.Array = 1e-8,
    xtol: float | jax.Array = 1e-8,
    gtol: float = 1e-8,
    damping0: float = 1e-3,
    has_aux: bool = False,
    like=None,
    batched: bool = False,
    jacobian_fn: Callable | None = None,
) -> LMResult:
    """Minimise ``1/2 |residual_fn(theta)|^2``.

    Arguments:
        residual_fn: theta -> residual vector (pure JAX, forward-differentiable); with
            ``has_aux``, theta -> (residual vector, aux): the aux of the answer is returned too
            (taken at no extra solve, from the evaluation that found it).
        theta0: start (scaled, O(1) entries); ``(b, k)`` with ``batched``.
        has_aux: see ``residual_fn``.
        like: what ``residual_fn`` returns for one start, as shapes and dtypes
            (``jax.ShapeDtypeStruct`` leaves); default found by tracing it once more.
        batched: ``theta0`` holds ``b`` starts, minimised together: one loop, run until every
            start has stopped, whose evaluations are batched (``jax.vmap``). The same as
            ``jax.vmap`` of the whole, and cheaper to trace: vmap of a loop re-traces its body
            (here a differentiated ODE solve) until the batched parts settle.
        jacobian_fn: ``theta -> (jacobian, residuals, aux)`` (``aux`` None without
            ``has_aux``), computed together, for a problem that knows a cheaper way than one
            ``jax.jacfwd`` of ``residual_fn`` over every unknown; default that jacfwd
            (:func:`residuals_and_jacobian`). ``residual_fn`` then gives the shapes alone.
        max_iterations: Jacobian evaluations allowed (the start's included); may be a traced
            integer, so that one compiled program serves every budget (1: the start's
            evaluation alone, its cost and Jacobian).
        ftol: stop when an accepted step lowers the cost by less than ``ftol * cost``.
        xtol: stop when an accepted step is below ``xtol * (|theta| + xtol)``. Both may be
            traced.
        gtol: stop when every Jacobian column is orthogonal to the residual to within ``gtol``
            (the cosine, as in MINPACK: free of the unknowns' units).

    Returns:
        An :class:`LMResult`; ``converged`` is False when the iteration budget ran out or the
        damping blew up before a stopping test passed.
    """

    def value_and_jacobian(theta):
        if jacobian_fn is not None:
            return jacobian_fn(theta)
        return residuals_and_jacobian(residual_fn, theta, has_aux)

    class State(NamedTuple):
        theta: jnp.ndarray  # the best point so far, with its residuals, Jacobian and cost
        r: jnp.ndarray
        J: jnp.ndarray
        aux: Any
        cost: jnp.ndarray
        trial: jnp.ndarray  # the point the next iteration evaluates
        predicted: jnp.ndarray  # the decrease the linear model promised for it
        damping: jnp.ndarray
        iteration: jnp.ndarray
        converged: jnp.ndarray
        stalled: jnp.ndarray

    def cond(s: State):
        return (~s.converged) & (~s.stalled) & (s.iteration < max_iterations)

    def gradient_small(J, r):
        cosines = jnp.abs(J.T @ r) / (jnp.linalg.norm(J, axis=0) * jnp.linalg.norm(r) + 1e-300)
        return jnp.max(cosines) <= gtol

    # The loop's only evaluation is at the trial point (the first at theta0, which its infinite
    # starting cost accepts): one copy of the ODE solve's derivatives in the compiled program
    # instead of two, which halves what XLA compiles.
    def body(s: State):
        J_new, r_new, aux_new = value_and_jacobian(s.trial)
        cost_new = 0.5 * r_new @ r_new
        cost_new = jnp.where(jnp.isfinite(cost_new), cost_new, jnp.inf)
        first = s.iteration == 0
        accept = cost_new < s.cost
        ratio = (s.cost - cost_new) / jnp.maximum(s.predicted, 1e-300)
        damping = jnp.where(
            first,
            s.damping,
            jnp.where(
                accept,
                s.damping * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3),
                s.damping * 4.0,
            ),
        )
        step_taken = s.trial - s.theta
        small_decrease = (s.cost - cost_new <= ftol * s.cost) & (s.predicted <= ftol * s.cost)
        small_step = jnp.linalg.norm(step_taken) <= xtol * (jnp.linalg.norm(s.theta) + xtol)
        theta = jnp.where(accept, s.trial, s.theta)
        r = jnp.where(accept, r_new, s.r)
        J = jnp.where(accept, J_new, s.J)
        aux = jax.tree.map(lambda new, old: jnp.where(accept, new, old), aux_new, s.aux)
        cost = jnp.where(accept, cost_new, s.cost)
        converged = (accept & ~first & (small_decrease | small_step)) | (
            jnp.isfinite(cost) & gradient_small(J, r)
        )
        # the next trial, from the best point
        g = J.T @ r
        H = J.T @ J
        diag = jnp.maximum(jnp.diag(H), 1e-12 * jnp.max(jnp.diag(H)) + 1e-300)
        step = jnp.linalg.solve(H + damping * jnp.diag(diag), -g)
        return State(
            theta=theta,
            r=r,
            J=J,
            aux=aux,
            cost=cost,
            trial=theta + step,
            predicted=-(g @ step) - 0.5 * step @ (H @ step),
            damping=damping,
            iteration=s.iteration + 1,
            converged=converged,
            # damping blown up, or the start itself failed (nothing to step from)
            stalled=(damping > 1e12) | ~jnp.isfinite(cost),
        )

    one = theta0[0] if batched else theta0
    if like is None:  # the shapes only: tracing, no solve
        like = jax.eval_shape(residual_fn, one)
    r_shape, aux_shape = like if has_aux else (like, None)

    def start(theta):
        # No point evaluated yet: NaN residuals and Jacobian, so that a start whose evaluation
        # failed (never accepted) hands back no cost (0.5 |r|^2 of zeros would read as a
        # perfect fit, and the start screen would choose it first)
        return State(
            theta=theta,
            r=jnp.full(r_shape.shape, jnp.nan, theta.dtype),
            J=jnp.full((*r_shape.shape, theta.shape[0]), jnp.nan, theta.dtype),
            aux=jax.tree.map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype), aux_shape),
            cost=jnp.asarray(jnp.inf, theta.dtype),
            trial=theta,
            predicted=jnp.zeros((), theta.dtype),
            damping=jnp.asarray(damping0, theta.dtype),
            iteration=jnp.zeros((), jnp.int32),
            converged=jnp.zeros((), bool),
            stalled=jnp.zeros((), bool),
        )

    if batched:

        def batch_body(s: State):
            going = jax.vmap(cond)(s)
            new = jax.vmap(body)(s)
            # a start that has stopped keeps its state while the others go on
            return jax.tree.map(
                lambda n, o: jnp.where(going.reshape(-1, *[1] * (n.ndim - 1)), n, o), new, s
            )

        final = jax.lax.while_loop(
            lambda s: jnp.any(jax.vmap(cond)(s)), batch_body, jax.vmap(start)(theta0)
        )
    else:
        final = jax.lax.while_loop(cond, body, start(theta0))
    return LMResult(
        theta=final.theta,
        cost=final.cost,
        residuals=final.r,
        jacobian=final.J,
        iterations=final.iteration,
        converged=final.converged,
        stalled=final.stalled,
        aux=final.aux,
    )
