"""The sweep's running summaries of a solve, which :class:`._summary_solver.SummarySolver`
folds in step by step: the extremes of ``cos(beta)``, the precession angle turned so far, the
last angle and whether it was defined."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from ..model._rotation import quat_axis as axis_in_world
from ..model._rotation import quat_vertical as up_in_body

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float

_VERTICAL_SIN2 = 1e-20  # sin(beta)^2 below this: alpha is undefined, the step is not counted
N_SUMMARY = 5  # cos_min, cos_max, precession angle so far, last alpha, last alpha usable (0/1)
SUBSTEPS = 4  # Hermite sub-intervals per solver step for the tilt's extremes


def cos_beta_and_rate(y):
    """cos(beta) = R[2, 2] and its rate: d up/dt = up x omega in {3} (up is fixed in {0})."""
    up = up_in_body(y[0:4])
    return up[2], up[0] * y[5] - up[1] * y[4]


def alpha_of(y):
    """The precession angle of the axis, and whether it is defined (the axis not vertical)."""
    axis = axis_in_world(y[0:4])
    return jnp.arctan2(axis[0], -axis[1]), axis[0] ** 2 + axis[1] ** 2 > _VERTICAL_SIN2


def cos_beta_extremes(times, cosb, dcos):
    """Min and max of the cubic Hermite interpolant of ``cosb`` (values and rates at ``times``)."""
    h = times[1:] - times[:-1]
    ok = h > 0
    h_safe = jnp.where(ok, h, 1.0)
    u0, u1, m0, m1 = cosb[:-1], cosb[1:], dcos[:-1], dcos[1:]
    slope = (u1 - u0) / h_safe
    c2 = (3 * slope - 2 * m0 - m1) / h_safe
    c3 = (m0 + m1 - 2 * slope) / h_safe**2
    # p'(s) = m0 + 2 c2 s + 3 c3 s^2 = 0, roots by the stable quadratic formula.
    qa, qb, qc = 3 * c3, 2 * c2, m0
    disc = qb * qb - 4 * qa * qc
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    big = -0.5 * (qb + jnp.where(qb >= 0, sq, -sq))
    root1 = jnp.where(qa != 0, big / jnp.where(qa != 0, qa, 1.0), -qc / jnp.where(qb != 0, qb, 1.0))
    root2 = jnp.where(big != 0, qc / jnp.where(big != 0, big, 1.0), root1)

    def value_at(s):
        inside = ok & (disc >= 0) & (s > 0) & (s < h)
        s = jnp.where(inside, s, 0.0)
        return jnp.where(inside, u0 + s * (m0 + s * (c2 + s * c3)), u0)

    candidates = jnp.stack([u0, u1, value_at(root1), value_at(root2)])
    return jnp.min(candidates), jnp.max(candidates)


def initial_summary(y0: Float[Array, "10"]) -> Float[Array, "5"]:
    """Running summaries before the first step."""
    cos0, _ = cos_beta_and_rate(y0)
    alpha0, usable0 = alpha_of(y0)
    return jnp.stack([cos0, cos0, jnp.zeros_like(cos0), alpha0, usable0.astype(y0.dtype)])
