"""gyrofit's Levenberg–Marquardt, an ``optimistix.AbstractLeastSquaresSolver``.

Each iteration evaluates the residuals and their Jacobian once, at a trial point, and accepts it
where it lowers the cost; the next trial is the damped Gauss–Newton step from the best point so
far. Marquardt's diagonal scaling makes the steps invariant to the units of the unknowns; the
damping shrinks after a step that did what the linear model promised and grows fourfold after a
rejected one. The Jacobian comes from forward mode: ``jax.jacfwd`` of the residual function, or
the residual function hands it over itself (``options={"jac": "aux"}``: the fit's
:func:`~gyrofit.fit._residuals.jacobian_by_parts`, forward sensitivities beside the ODE solve).
With a handful of unknowns that is far cheaper than reverse mode.

The loop evaluates in one place only (the first trial is the start, which its infinite starting
cost accepts), so a compiled program holds one copy of the differentiated residuals. The
evaluation budget and the tolerances are fields that may be traced: one compiled program serves
every budget (1: the start's cost and Jacobian alone) and a loose stage as well as a tight one.
The answer's Jacobian and residuals come back in ``solution.stats`` (``jacobian``,
``residuals``) and its aux as ``solution.aux``, taken from the evaluation that found it.

This module imports optimistix: it is imported where a program is traced, never on the way to
one loaded (:mod:`gyrofit.fit._solvers`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

JACOBIANS = ("fwd", "aux")  # options["jac"]: jax.jacfwd of fn, or fn's aux carries it first


class LevenbergMarquardtState(eqx.Module):
    """Between iterations: the best point's residuals, Jacobian, aux and cost (the point itself
    is optimistix's ``y``), and the next trial.

    Attributes:
        residuals: ``(m,)`` at the best point (NaN before any point was accepted).
        jacobian: ``(m, k)`` at the best point (NaN before any point was accepted).
        aux: the residual function's aux at the best point (without the Jacobian).
        cost: ``1/2 |residuals|^2`` (infinite before any point was accepted).
        trial: ``(k,)`` the point the next iteration evaluates.
        predicted: the decrease the linear model promised for it.
        damping: the damping the trial was made with.
        evaluations: the evaluations so far.
        converged: a stopping test passed.
        stalled: the damping blew up (no step lowers the cost), or the start itself failed.
    """

    residuals: Float[Array, " m"]
    jacobian: Float[Array, "m k"]
    aux: Any
    cost: Float[Array, ""]
    trial: Float[Array, " k"]
    predicted: Float[Array, ""]
    damping: Float[Array, ""]
    evaluations: Int[Array, ""]
    converged: Bool[Array, ""]
    stalled: Bool[Array, ""]


class LevenbergMarquardtSolver(optx.AbstractLeastSquaresSolver):
    """gyrofit's Levenberg–Marquardt (see the module's notes).

    Attributes:
        ftol: stop when a trial changes the cost by less than ``ftol * cost`` either way and
            the linear model promised no more (a trial rejected there stops it too: the answer
            is the best point); may be traced.
        xtol: stop when an accepted step is below ``xtol * (|theta| + xtol)``; may be traced.
        gtol: stop when every Jacobian column is orthogonal to the residuals to within ``gtol``
            (the cosine, as in MINPACK: free of the unknowns' units).
        max_evaluations: evaluations allowed, the start's included; may be traced (at most
            ``optimistix.least_squares``'s ``max_steps``, which bounds the loop).
        damping0: the first step's damping, relative to the scaled Hessian's diagonal.

    ``options["jac"]``: ``"fwd"`` (default), the Jacobian by ``jax.jacfwd`` of the residual
    function; ``"aux"``, the residual function returns ``(residuals, (jacobian, aux))``.
    """

    ftol: float | Float[Array, ""] = 1e-8
    xtol: float | Float[Array, ""] = 1e-8
    gtol: float = 1e-8
    max_evaluations: int | Int[Array, ""] = 40
    damping0: float = 1e-3

    @property
    def rtol(self):
        """optimistix's relative tolerance: the test on the cost's decrease (``ftol``)."""
        return self.ftol

    @property
    def atol(self):
        """optimistix's absolute tolerance: the test on the step (``xtol``)."""
        return self.xtol

    @property
    def norm(self) -> Callable:
        """The step's length: the two-norm."""
        return jnp.linalg.norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> LevenbergMarquardtState:
        """No point evaluated yet: NaN residuals and Jacobian and an infinite cost, so that a
        start whose evaluation fails (never accepted) hands back no cost (0.5 |r|^2 of zeros
        would read as a perfect fit, and the start screen would choose it first)."""
        if _jacobian_kind(options) == "aux":
            aux_struct = aux_struct[1]
        return LevenbergMarquardtState(
            residuals=jnp.full(f_struct.shape, jnp.nan, y.dtype),
            jacobian=jnp.full((*f_struct.shape, y.shape[0]), jnp.nan, y.dtype),
            aux=jax.tree.map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype), aux_struct),
            cost=jnp.asarray(jnp.inf, y.dtype),
            trial=y,
            predicted=jnp.zeros((), y.dtype),
            damping=jnp.asarray(self.damping0, y.dtype),
            evaluations=jnp.zeros((), jnp.int32),
            converged=jnp.zeros((), bool),
            stalled=jnp.zeros((), bool),
        )

    def step(self, fn, y: Float[Array, " k"], args, options, state: LevenbergMarquardtState, tags):
        """Evaluate the trial, keep it where it lowers the cost, and make the next trial from
        the best point: ``(best point, state, aux at the best point)``."""
        jacobian, residuals, aux = _evaluated(fn, state.trial, args, options)
        cost = 0.5 * residuals @ residuals
        cost = jnp.where(jnp.isfinite(cost), cost, jnp.inf)
        first = state.evaluations == 0
        accept = cost < state.cost
        ratio = (state.cost - cost) / jnp.maximum(state.predicted, 1e-300)
        damping = jnp.where(
            first,
            state.damping,
            jnp.where(
                accept,
                state.damping * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3),
                state.damping * 4.0,
            ),
        )
        # As MINPACK's test, on a rejected trial too: at the answer the cost's own rounding (the
        # ODE solves' tolerances) can hide the last decrease the linear model promises, and no
        # trial is then accepted; the damping would otherwise blow up there, at the answer.
        small_change = (jnp.abs(state.cost - cost) <= self.ftol * state.cost) & (
            state.predicted <= self.ftol * state.cost
        )
        small_step = self.norm(state.trial - y) <= self.xtol * (self.norm(y) + self.xtol)

        def kept(new, old):
            return jax.tree.map(lambda n, o: jnp.where(accept, n, o), new, old)

        theta, residuals, jacobian, aux, cost = kept(
            (state.trial, residuals, jacobian, aux, cost),
            (y, state.residuals, state.jacobian, state.aux, state.cost),
        )
        converged = (~first & (small_change | (accept & small_step))) | (
            jnp.isfinite(cost) & _gradient_small(jacobian, residuals, self.gtol)
        )
        step, predicted = _damped_step(jacobian, residuals, damping)
        new_state = LevenbergMarquardtState(
            residuals=residuals,
            jacobian=jacobian,
            aux=aux,
            cost=cost,
            trial=theta + step,
            predicted=predicted,
            damping=damping,
            evaluations=state.evaluations + 1,
            converged=converged,
            # damping blown up, or the start itself failed (nothing to step from)
            stalled=(damping > 1e12) | ~jnp.isfinite(cost),
        )
        return theta, new_state, _as_returned(options, jacobian, aux)

    def terminate(self, fn, y, args, options, state: LevenbergMarquardtState, tags):
        """Done once a stopping test passed, the damping blew up or the budget is spent."""
        done = state.converged | state.stalled | (state.evaluations >= self.max_evaluations)
        failed = optx.RESULTS.where(
            state.stalled,
            optx.RESULTS.nonlinear_divergence,
            optx.RESULTS.nonlinear_max_steps_reached,
        )
        return done, optx.RESULTS.where(done & ~state.converged, failed, optx.RESULTS.successful)

    def postprocess(self, fn, y, aux, args, options, state: LevenbergMarquardtState, tags, result):
        """The best point and its aux, with its Jacobian and residuals in the stats."""
        return y, aux, {"jacobian": state.jacobian, "residuals": state.residuals}


def _jacobian_kind(options: dict) -> str:
    kind = options.get("jac", "fwd")
    if kind not in JACOBIANS:
        raise ValueError(f"options['jac'] must be one of {', '.join(JACOBIANS)}, got {kind!r}")
    return kind


def _evaluated(fn: Callable, theta: Float[Array, " k"], args, options: dict):
    """``(jacobian, residuals, aux)`` of ``fn`` at ``theta``, from one forward-mode pass."""
    if _jacobian_kind(options) == "aux":
        residuals, (jacobian, aux) = fn(theta, args)
        return jacobian, residuals, aux

    def with_value(theta):
        residuals, aux = fn(theta, args)
        return residuals, (residuals, aux)

    jacobian, (residuals, aux) = jax.jacfwd(with_value, has_aux=True)(theta)
    return jacobian, residuals, aux


def _as_returned(options, jacobian, aux):
    """The aux as the residual function returns it (with the Jacobian first, where it hands
    that over)."""
    return (jacobian, aux) if _jacobian_kind(options) == "aux" else aux


def _gradient_small(
    jacobian: Float[Array, "m k"], residuals: Float[Array, " m"], gtol
) -> Bool[Array, ""]:
    """Every Jacobian column orthogonal to the residuals to within ``gtol`` (cosines)."""
    norms = jnp.linalg.norm(jacobian, axis=0) * jnp.linalg.norm(residuals) + 1e-300
    return jnp.max(jnp.abs(jacobian.T @ residuals) / norms) <= gtol


def _damped_step(
    jacobian: Float[Array, "m k"], residuals: Float[Array, " m"], damping: Float[Array, ""]
) -> tuple[Float[Array, " k"], Float[Array, ""]]:
    """The Levenberg–Marquardt step with Marquardt's scaling, and the decrease the linear model
    promises for it."""
    g = jacobian.T @ residuals
    H = jacobian.T @ jacobian
    diag = jnp.maximum(jnp.diag(H), 1e-12 * jnp.max(jnp.diag(H)) + 1e-300)
    step = jnp.linalg.solve(H + damping * jnp.diag(diag), -g)
    return step, -(g @ step) - 0.5 * step @ (H @ step)
