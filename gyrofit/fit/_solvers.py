"""The fit's optimisers, chosen by object: each turns a residual function into a minimum.

* :class:`LevenbergMarquardt` (the default) -- gyrofit's own Levenberg–Marquardt
  (:mod:`._levenberg_marquardt`) with forward-mode Jacobians through the ODE solve
  (``diffrax.ForwardMode``).
* :class:`OptimistixLevenbergMarquardt` -- ``optimistix.LevenbergMarquardt``, forward mode too:
  the same answers from the same starts, but slower to compile and to run on these problems (the
  README gives the benchmark), which is why gyrofit keeps its own as the default.
* :class:`LBFGS` -- ``optax.lbfgs`` with its zoom line search on the cost, gradients by
  reverse-mode autodiff through the ODE solve (diffrax's ``RecursiveCheckpointAdjoint``), as one
  ``lax.while_loop`` of optax's pure ``init``/``update``.

All are jit-able and vmap-able, and ``minimise_starts`` solves every start together in one
compiled program (gyrofit's as one batched loop, the others under ``jax.vmap``). Each reports an
``optimistix.RESULTS`` code: ``successful``, or why not (``nonlinear_max_steps_reached``,
``nonlinear_divergence`` where no step lowered the cost any more).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from equinox import Module, field

from .._constants import SOLVER_NAMES
from .._runtime.lazy import lazy_module
from ._levenberg_marquardt import levenberg_marquardt

# imported on first use: a run whose programs are exported never needs them
diffrax = lazy_module("diffrax")
optax = lazy_module("optax")
optx = lazy_module("optimistix")


class Outcome(NamedTuple):
    """Where a solver stopped: the scaled unknowns, its iterations and result code, and where
    the solver has them (gyrofit's Levenberg–Marquardt) the Jacobian, residuals and aux there
    (``evaluation``: ``(jacobian, residuals, aux)``; None: evaluate them anew)."""

    theta: jax.Array
    iterations: jax.Array
    result: optx.RESULTS
    evaluation: Any = None

    @property
    def succeeded(self) -> jax.Array:
        """The stopping test passed."""
        return self.result == optx.RESULTS.successful

    @property
    def out_of_budget(self) -> jax.Array:
        """The iteration budget ran out first."""
        return self.result == optx.RESULTS.nonlinear_max_steps_reached


def result_message(succeeded: bool, out_of_budget: bool) -> str:
    """A person's reading of a solver's result."""
    if succeeded:
        return "stopping test passed"
    if out_of_budget:
        return "the iteration budget ran out before the stopping test passed"
    return "no step lowered the cost any further before the stopping test passed"


class LevenbergMarquardt(Module):
    """gyrofit's Levenberg–Marquardt (:func:`levenberg_marquardt`), forward-mode Jacobians.

    Attributes:
        max_iterations: Jacobian evaluations allowed per start.
        ftol, xtol, gtol: the stopping tests on the cost, the step and the gradient.
    """

    max_iterations: int = field(static=True, default=40)
    ftol: float = field(static=True, default=1e-8)
    xtol: float = field(static=True, default=1e-8)
    gtol: float = field(static=True, default=1e-8)

    name = "lm"
    keeps_evaluation = True  # Outcome.evaluation: the answer's Jacobian, residuals and aux

    @property
    def adjoint(self):
        """Forward-mode derivatives through the ODE solve (the Jacobian's columns)."""
        return diffrax.ForwardMode()

    def minimise(
        self,
        residual_fn: Callable,
        theta0,
        has_aux: bool = False,
        like=None,
        budget=None,
        jacobian_fn: Callable | None = None,
        tolerances=None,
    ) -> Outcome:
        """Minimise ``1/2 |residual_fn(theta)|^2`` from ``theta0`` (``has_aux``: residual_fn
        returns ``(residuals, aux)``; ``like``: its output's shapes, if known; ``budget``: a
        traced integer, Jacobian evaluations allowed within ``max_iterations``;
        ``jacobian_fn``: the residuals with their Jacobian, as :func:`levenberg_marquardt`
        takes it; ``tolerances``: ``(ftol, xtol)`` instead of the solver's own, may be traced:
        one compiled program for a stage fitted loosely and the last, fitted tightly)."""
        return self._minimise(
            residual_fn,
            theta0,
            has_aux,
            like,
            False,
            budget=budget,
            jacobian_fn=jacobian_fn,
            tolerances=tolerances,
        )

    def minimise_starts(
        self,
        residual_fn: Callable,
        thetas,
        has_aux: bool = False,
        like=None,
        jacobian_fn: Callable | None = None,
    ) -> Outcome:
        """:meth:`minimise` from every row of ``thetas`` (as ``jax.vmap`` of it, but one loop:
        cheaper to trace)."""
        return self._minimise(
            residual_fn, thetas, has_aux, like, batched=True, jacobian_fn=jacobian_fn
        )

    def _minimise(
        self,
        residual_fn,
        theta0,
        has_aux,
        like,
        batched,
        budget=None,
        jacobian_fn=None,
        tolerances=None,
    ) -> Outcome:
        limit = self.max_iterations
        ftol, xtol = (self.ftol, self.xtol) if tolerances is None else tolerances
        out = levenberg_marquardt(
            residual_fn,
            theta0,
            max_iterations=limit if budget is None else jnp.minimum(budget, limit),
            ftol=ftol,
            xtol=xtol,
            gtol=self.gtol,
            has_aux=has_aux,
            like=like,
            batched=batched,
            jacobian_fn=jacobian_fn,
        )
        code = jax.vmap(_lm_result) if batched else _lm_result
        result = code(out.converged, out.stalled)
        return Outcome(out.theta, out.iterations, result, (out.jacobian, out.residuals, out.aux))


def _lm_result(converged, stalled) -> optx.RESULTS:
    return optx.RESULTS.where(
        converged,
        optx.RESULTS.successful,
        optx.RESULTS.where(
            stalled, optx.RESULTS.nonlinear_divergence, optx.RESULTS.nonlinear_max_steps_reached
        ),
    )


class _EachStart:
    """``minimise_starts`` as ``jax.vmap`` of ``minimise`` (solvers without a batched loop)."""

    keeps_evaluation = False  # Outcome.evaluation is None: the caller evaluates the answer

    def minimise_starts(self, residual_fn: Callable, thetas) -> Outcome:
        """:meth:`minimise` from every row of ``thetas``, under ``jax.vmap``."""
        return jax.vmap(lambda theta: self.minimise(residual_fn, theta))(thetas)


class OptimistixLevenbergMarquardt(_EachStart, Module):
    """Levenberg–Marquardt (optimistix) with forward-mode Jacobians.

    Attributes:
        max_iterations: steps allowed per start.
        rtol, atol: optimistix's Cauchy test on the scaled unknowns and the cost.
    """

    max_iterations: int = field(static=True, default=40)
    # On the scaled unknowns (O(1)) and the cost (chi^2, O(n)): far below one standard error.
    rtol: float = field(static=True, default=1e-4)
    atol: float = field(static=True, default=1e-4)

    name = "optimistix-lm"

    @property
    def adjoint(self):
        """Forward-mode derivatives through the ODE solve, for ``jax.linearize``."""
        return diffrax.ForwardMode()

    def minimise(self, residual_fn: Callable, theta0) -> Outcome:
        """Minimise ``1/2 |residual_fn(theta)|^2`` from ``theta0``."""
        solver = optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol)
        solution = optx.least_squares(
            lambda theta, _: residual_fn(theta),
            solver,
            theta0,
            options={"jac": "fwd"},
            max_steps=self.max_iterations,
            throw=False,
        )
        return Outcome(solution.value, solution.stats["num_steps"], solution.result)


class LBFGS(_EachStart, Module):
    """optax's L-BFGS on the cost, reverse-mode gradients.

    Attributes:
        max_iterations: iterations allowed per start.
        gtol: stop when the gradient's norm falls below ``gtol * (1 + cost)``.
        ftol: or when the cost changes by less than ``ftol`` of itself in one iteration.
    """

    max_iterations: int = field(static=True, default=60)
    gtol: float = field(static=True, default=1e-6)
    ftol: float = field(static=True, default=1e-12)

    name = "lbfgs"

    @property
    def adjoint(self):
        """Reverse-mode derivatives through the ODE solve (the cost's gradient)."""
        return diffrax.RecursiveCheckpointAdjoint()

    def minimise(self, residual_fn: Callable, theta0) -> Outcome:
        """Minimise ``1/2 |residual_fn(theta)|^2`` from ``theta0``."""

        def loss(theta):
            r = residual_fn(theta)
            return 0.5 * r @ r

        optimizer = optax.lbfgs()
        value_and_grad = optax.value_and_grad_from_state(loss)

        class State(NamedTuple):
            theta: jax.Array
            opt_state: optax.OptState
            iteration: jax.Array
            converged: jax.Array

        def cond(s):
            return (~s.converged) & (s.iteration < self.max_iterations)

        def body(s):
            value, grad = value_and_grad(s.theta, state=s.opt_state)
            updates, opt_state = optimizer.update(
                grad, s.opt_state, s.theta, value=value, grad=grad, value_fn=loss
            )
            theta = optax.apply_updates(s.theta, updates)
            new_loss = optax.tree.get(opt_state, "value")
            grad_norm = optax.tree.norm(optax.tree.get(opt_state, "grad"))
            small_gradient = grad_norm <= self.gtol * (1.0 + new_loss)
            small_change = jnp.abs(value - new_loss) <= self.ftol * jnp.abs(value)
            converged = small_gradient | (small_change & (s.iteration > 0))
            return State(theta, opt_state, s.iteration + 1, converged)

        start = State(theta0, optimizer.init(theta0), jnp.zeros((), jnp.int32), jnp.zeros((), bool))
        final = jax.lax.while_loop(cond, body, start)
        result = optx.RESULTS.where(
            final.converged, optx.RESULTS.successful, optx.RESULTS.nonlinear_max_steps_reached
        )
        return Outcome(final.theta, final.iteration, result)


SOLVERS = dict(zip(SOLVER_NAMES, (LevenbergMarquardt, OptimistixLevenbergMarquardt, LBFGS)))
