"""optax's L-BFGS (with its zoom line search) as an ``optimistix.AbstractMinimiser``.

``optimistix.least_squares`` hands a minimiser the cost ``1/2 |r|^2``; each step is one
``optax.lbfgs`` update, its gradient by reverse mode (through the ODE solve: diffrax's
``RecursiveCheckpointAdjoint``). optimistix's own ``OptaxMinimiser`` cannot drive it: the line
search needs the cost's value, gradient and function beside the gradient.

This module imports optax and optimistix: it is imported where a program is traced, never on the
way to one loaded (:mod:`gyrofit.fit._solvers`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
import optimistix as optx

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Int


class LBFGSState(eqx.Module):
    """Between iterations.

    Attributes:
        opt_state: optax's L-BFGS state (it holds the last cost and gradient).
        iterations: the updates so far.
        converged: a stopping test passed.
        aux: zeros of the cost function's aux (the minimiser does not follow it).
    """

    opt_state: Any
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    aux: Any


class OptaxLBFGS(optx.AbstractMinimiser):
    """``optax.lbfgs`` with the stopping tests below.

    Attributes:
        gtol: stop when the gradient's norm falls below ``gtol * (1 + cost)``.
        ftol: or when the cost changes by less than ``ftol`` of itself in one iteration (not
            the first).
    """

    gtol: float = 1e-6
    ftol: float = 1e-12

    @property
    def rtol(self):
        """optimistix's relative tolerance: the test on the cost's change (``ftol``)."""
        return self.ftol

    @property
    def atol(self):
        """optimistix's absolute tolerance: the test on the gradient (``gtol``)."""
        return self.gtol

    @property
    def norm(self) -> Callable:
        """The gradient's size: optax's tree norm (the two-norm)."""
        return optax.tree.norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> LBFGSState:
        return LBFGSState(
            opt_state=optax.lbfgs().init(y),
            iterations=jnp.zeros((), jnp.int32),
            converged=jnp.zeros((), bool),
            aux=jax.tree.map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype), aux_struct),
        )

    def step(self, fn, y, args, options, state: LBFGSState, tags):
        """One L-BFGS update from ``y``: ``(new point, state, aux zeros)``."""

        def cost(theta):
            return fn(theta, args)[0]

        optimizer = optax.lbfgs()
        value, grad = optax.value_and_grad_from_state(cost)(y, state=state.opt_state)
        updates, opt_state = optimizer.update(
            grad, state.opt_state, y, value=value, grad=grad, value_fn=cost
        )
        theta = optax.apply_updates(y, updates)
        new_cost = optax.tree.get(opt_state, "value")
        small_gradient = self.norm(optax.tree.get(opt_state, "grad")) <= self.gtol * (
            1.0 + new_cost
        )
        small_change = jnp.abs(value - new_cost) <= self.ftol * jnp.abs(value)
        converged = small_gradient | (small_change & (state.iterations > 0))
        new_state = LBFGSState(opt_state, state.iterations + 1, converged, state.aux)
        return theta, new_state, state.aux

    def terminate(self, fn, y, args, options, state: LBFGSState, tags):
        """Done once a stopping test passed (optimistix's ``max_steps`` bounds the rest)."""
        return state.converged, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}
