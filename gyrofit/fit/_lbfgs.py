"""optax L-BFGS on the scaled unknowns, as one jit-able, vmap-able ``lax.while_loop``.

Gradients come from reverse-mode autodiff through the ODE solve (diffrax's default
``RecursiveCheckpointAdjoint``); optax's zoom line search makes every step decrease the loss.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
import optax.tree


class LBFGSResult(NamedTuple):
    theta: jnp.ndarray
    loss: jnp.ndarray
    iterations: jnp.ndarray
    converged: jnp.ndarray


def lbfgs_minimize(
    loss_fn: Callable,
    theta0: jnp.ndarray,
    *,
    max_iterations: int = 60,
    gtol: float = 1e-6,
    ftol: float = 1e-12,
) -> LBFGSResult:
    """Minimise ``loss_fn`` (scalar) with ``optax.lbfgs``.

    Stops when the gradient norm falls below ``gtol * (1 + loss)`` or the loss changes by less than
    ``ftol * loss`` in one iteration; ``converged`` is False if the budget ran out first.
    """
    optimizer = optax.lbfgs()
    value_and_grad = optax.value_and_grad_from_state(loss_fn)

    class State(NamedTuple):
        theta: jnp.ndarray
        opt_state: optax.OptState
        loss: jnp.ndarray
        iteration: jnp.ndarray
        converged: jnp.ndarray

    def cond(s):
        return (~s.converged) & (s.iteration < max_iterations)

    def body(s):
        value, grad = value_and_grad(s.theta, state=s.opt_state)
        updates, opt_state = optimizer.update(
            grad, s.opt_state, s.theta, value=value, grad=grad, value_fn=loss_fn
        )
        theta = optax.apply_updates(s.theta, updates)
        new_loss = optax.tree.get(opt_state, "value")
        grad_norm = optax.tree.norm(optax.tree.get(opt_state, "grad"))
        converged = (grad_norm <= gtol * (1.0 + new_loss)) | (
            jnp.abs(value - new_loss) <= ftol * jnp.abs(value)
        ) & (s.iteration > 0)
        return State(theta, opt_state, new_loss, s.iteration + 1, converged)

    init = State(
        theta=theta0,
        opt_state=optimizer.init(theta0),
        loss=jnp.asarray(jnp.inf, theta0.dtype),
        iteration=jnp.zeros((), jnp.int32),
        converged=jnp.zeros((), bool),
    )
    final = jax.lax.while_loop(cond, body, init)
    return LBFGSResult(final.theta, loss_fn(final.theta), final.iteration, final.converged)
