"""The sweep's solver: a diffrax solver that folds every accepted step into running summaries.

A module of its own because defining it imports diffrax, which a sweep whose program is loaded
(``gyrofit._runtime.programs``) never needs: :func:`._solve.solve_point` imports it when it is
traced.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp

from ..model._rotation import wrap_angle
from ._summaries import SUBSTEPS, alpha_of, cos_beta_and_rate, cos_beta_extremes, initial_summary


class SummarySolver(diffrax.AbstractAdaptiveSolver, diffrax.AbstractWrappedSolver):
    """Wraps a diffrax solver and folds every accepted step into running summaries.

    The summaries live in the solver state, next to the wrapped solver's own: diffrax keeps a
    step's new solver state only when it accepts the step, so rejected steps never count, and
    the state the solve ends with (``SaveAt(solver_state=True)``) holds the summaries of every
    accepted step. Per step, from its dense interpolant: the extremes of ``cos(beta)`` (cubic
    Hermite on ``SUBSTEPS`` sub-intervals, values and rates from the interpolant) and the change
    of the precession angle. Memory is O(1) per point; the ODE state is the core's.
    """

    solver: diffrax.AbstractSolver

    @property
    def term_structure(self):
        return self.solver.term_structure

    @property
    def interpolation_cls(self):  # pyright: ignore
        return self.solver.interpolation_cls

    @property
    def term_compatible_contr_kwargs(self):
        return self.solver.term_compatible_contr_kwargs

    def order(self, terms):
        return self.solver.order(terms)

    def error_order(self, terms):
        return self.solver.error_order(terms)

    def init(self, terms, t0, t1, y0, args):
        return self.solver.init(terms, t0, t1, y0, args), initial_summary(y0)

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        inner_state, summary = solver_state
        y1, y_error, dense_info, inner_state, result = self.solver.step(
            terms, t0, t1, y0, args, inner_state, made_jump
        )
        interpolation = self.solver.interpolation_cls(t0=t0, t1=t1, **dense_info)
        fractions = jnp.arange(1, SUBSTEPS) / SUBSTEPS
        inner = jax.vmap(lambda f: interpolation.evaluate(t0 + f * (t1 - t0)))(fractions)
        states = jnp.concatenate([y0[None], inner, y1[None]])
        times = t0 + (t1 - t0) * jnp.concatenate([jnp.zeros(1), fractions, jnp.ones(1)])
        cosb, dcos = jax.vmap(cos_beta_and_rate)(states)
        low, high = cos_beta_extremes(times, cosb, dcos)
        alpha1, usable1 = alpha_of(y1)
        turned = jnp.where((summary[4] > 0) & usable1, wrap_angle(alpha1 - summary[3]), 0.0)
        summary = jnp.stack(
            [
                jnp.minimum(summary[0], low),
                jnp.maximum(summary[1], high),
                summary[2] + turned,
                alpha1,
                usable1.astype(y1.dtype),
            ]
        )
        return y1, y_error, dense_info, (inner_state, summary), result
