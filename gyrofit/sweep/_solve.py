"""One batched solve: integrate until the fall (a diffrax Event), keep running summaries only.

Each point is integrated from its initial state with the core's quaternion state (regular at
beta = 0) and the closed-form vector field (:func:`gyrofit.closed_form_vector_field`, which
:func:`gyrofit.simulate` integrates too). The solve stops early when the tilt beta reaches the
fall angle: a :class:`diffrax.Event` on ``cos(beta) - cos(fall)`` with ``cos(beta) = R[2, 2]``
read off the quaternion, located to ~1e-10 s by bisection on the solver's dense interpolant.

No trajectory is saved (``SaveAt(t1=True)`` and the final solver state only): five running
summaries ride in the solver state of ``SummarySolver`` (``_summary_solver.py``, a wrapper
around ``Dopri8``), which folds every accepted step into them from that step's dense
interpolant:

- the extremes of ``cos(beta)`` over the step, from the cubic Hermite interpolant of its values
  and rates at ``_SUBSTEPS + 1`` points of the step (error ~(h/4)^4): ``max_beta``, ``min_beta``
  and ``nutation_amplitude`` (half their difference),
- the precession angle alpha, unwrapped step by step from the axis direction (defined wherever
  the axis is not vertical, unlike the Euler rates): ``mean_precession_rate``.

Memory per point is a few kB whatever the span or the step count.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from equinox import Module, field

from .._runtime.arrays import float64
from .._runtime.lazy import lazy_module
from .._runtime.programs import Program
from ..model._field import closed_form_vector_field
from ..model._params import GyroParams
from ..model._rotation import quat_axis as axis_in_world
from ..model._rotation import quat_vertical as up_in_body
from ..model._rotation import wrap_angle
from ..model._simulate import body_state

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Bool, Float, Int

# imported on first use: a sweep whose program is exported never needs them
diffrax = lazy_module("diffrax")
optx = lazy_module("optimistix")

sweep_vector_field = closed_form_vector_field  # gyrofit.sweep's name for it, kept

DEFAULT_RTOL = 1e-7
DEFAULT_ATOL = 1e-7
DEFAULT_MAX_STEPS = 50_000
_VERTICAL_SIN2 = 1e-20  # sin(beta)^2 below this: alpha is undefined, the step is not counted


class SolveSettings(Module):
    """Everything but the points: tolerances and times as arrays (no recompiles per value).

    Attributes:
        t_end: end of the simulated span, s.
        cos_fall: cosine of the fall angle.
        rtol, atol: the step-size controller's tolerances.
        max_steps: solver step budget per point (static).
    """

    t_end: Float[Array, ""]
    cos_fall: Float[Array, ""]
    rtol: Float[Array, ""]
    atol: Float[Array, ""]
    max_steps: int = field(static=True)


def make_settings(
    t_end: float,
    fall_angle: float,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> SolveSettings:
    """Settings for :func:`solve_points`; ``fall_angle`` in radians."""
    f64 = float64
    return SolveSettings(
        t_end=f64(t_end),
        cos_fall=f64(np.cos(np.float64(fall_angle))),
        rtol=f64(rtol),
        atol=f64(atol),
        max_steps=int(max_steps),
    )


class PointSummary(Module):
    """Summaries of one point (or, batched, of many: every leaf gains a leading axis).

    Attributes:
        fell: whether beta reached the fall angle before t_end.
        t_fall: when it did, s (NaN when it did not fall).
        max_beta, min_beta: extremes of the tilt over the simulated span, rad.
        nutation_amplitude: half of max_beta - min_beta, rad.
        mean_precession_rate: the precession angle's change over the simulated span divided by
            its length, rad/s (NaN for a point that starts beyond the fall angle).
        num_steps: solver steps taken.
        success: whether the solver reached t_end or the fall.
    """

    fell: Bool[Array, ""]
    t_fall: Float[Array, ""]
    max_beta: Float[Array, ""]
    min_beta: Float[Array, ""]
    nutation_amplitude: Float[Array, ""]
    mean_precession_rate: Float[Array, ""]
    num_steps: Int[Array, ""]
    success: Bool[Array, ""]


METRIC_NAMES = tuple(f for f in PointSummary.__dataclass_fields__)


_N_SUMMARY = 5  # cos_min, cos_max, precession angle so far, last alpha, last alpha usable (0/1)
_SUBSTEPS = 4  # Hermite sub-intervals per solver step for the tilt's extremes


def _cos_beta_and_rate(y):
    """cos(beta) = R[2, 2] and its rate: d up/dt = up x omega in {3} (up is fixed in {0})."""
    up = up_in_body(y[0:4])
    return up[2], up[0] * y[5] - up[1] * y[4]


def _alpha_of(y):
    axis = axis_in_world(y[0:4])
    return jnp.arctan2(axis[0], -axis[1]), axis[0] ** 2 + axis[1] ** 2 > _VERTICAL_SIN2


def _cos_beta_extremes(times, cosb, dcos):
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
    cos0, _ = _cos_beta_and_rate(y0)
    alpha0, usable0 = _alpha_of(y0)
    return jnp.stack([cos0, cos0, jnp.zeros_like(cos0), alpha0, usable0.astype(y0.dtype)])


def solve_point(x0: Float[Array, "8"], params: GyroParams, settings: SolveSettings) -> PointSummary:
    """Integrate one point until the fall or t_end and reduce it to a :class:`PointSummary`."""
    cos_beta0 = jnp.cos(x0[1])
    fell_at_start = cos_beta0 <= settings.cos_fall
    # A point that starts beyond the fall angle is not integrated: it gets a resting upright
    # stand-in (an exact equilibrium, a handful of steps) and its summaries are set below.
    rest = jnp.zeros(8, x0.dtype)
    y0 = body_state(jnp.where(fell_at_start, rest, x0))

    def cond_fn(t, y, args, **kwargs):
        return up_in_body(y[0:4])[2] - settings.cos_fall

    from ._summary_solver import SummarySolver  # a diffrax solver: diffrax loads with it

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(closed_form_vector_field),
        SummarySolver(diffrax.Dopri8()),
        t0=0.0,
        t1=settings.t_end,
        dt0=None,
        y0=y0,
        args=params,
        saveat=diffrax.SaveAt(t1=True, solver_state=True),
        stepsize_controller=diffrax.PIDController(rtol=settings.rtol, atol=settings.atol),
        # Bisection on the dense interpolant of the last step: Newton can leave that step when
        # beta runs fast through the fall angle, bisection cannot. cond_fn only ever goes from
        # + to - (the first crossing stops the solve), hence flip=True; fixing it also skips a
        # bracket check that batch members without an event would fail under vmap.
        event=diffrax.Event(cond_fn, root_finder=optx.Bisection(rtol=1e-10, atol=1e-12, flip=True)),
        max_steps=settings.max_steps,
        throw=False,
    )
    last = sol.ys[0]
    _, summary_state = sol.solver_state
    event = jnp.asarray(sol.event_mask)
    # Without an event the span is exactly t_end (under vmap diffrax may still root-find the
    # last step's end for this member, which would move t by rounding).
    t_stop = jnp.where(event, sol.ts[0], settings.t_end)
    success = diffrax.is_okay(sol.result) & jnp.all(jnp.isfinite(last))
    cos_min, cos_max, precession = summary_state[0], summary_state[1], summary_state[2]
    # At an event the summaries run to the end of the step that holds it: take back the
    # precession after the event (the extremes there are beyond the fall angle, clipped below).
    alpha_event, usable_event = _alpha_of(last)
    overshoot = wrap_angle(summary_state[3] - alpha_event)
    precession = precession - jnp.where(
        event & usable_event & (summary_state[4] > 0), overshoot, 0.0
    )
    max_beta = jnp.arccos(jnp.clip(cos_min, -1.0, 1.0))
    min_beta = jnp.arccos(jnp.clip(cos_max, -1.0, 1.0))
    fall_angle = jnp.arccos(settings.cos_fall)
    max_beta = jnp.where(event, fall_angle, jnp.minimum(max_beta, fall_angle))
    rate = precession / jnp.where(t_stop > 0, t_stop, 1.0)

    nan = jnp.full((), jnp.nan)
    fell = fell_at_start | event
    beta0 = x0[1]
    summary = PointSummary(
        fell=fell,
        t_fall=jnp.where(fell_at_start, 0.0, jnp.where(event, t_stop, nan)),
        max_beta=jnp.where(fell_at_start, beta0, max_beta),
        min_beta=jnp.where(fell_at_start, beta0, min_beta),
        nutation_amplitude=jnp.where(fell_at_start, 0.0, 0.5 * (max_beta - min_beta)),
        mean_precession_rate=jnp.where(fell_at_start, nan, rate),
        num_steps=jnp.asarray(sol.stats["num_steps"]),
        success=success | fell_at_start,
    )
    # A failed solve reports NaN rather than numbers from a partial run.
    return jax.tree.map(
        lambda v: (
            jnp.where(summary.success, v, nan) if jnp.issubdtype(v.dtype, jnp.floating) else v
        ),
        summary,
    )


def solve_points(
    x0s: Float[Array, "n 8"], params: GyroParams, settings: SolveSettings
) -> PointSummary:
    """:func:`solve_point` over a batch (``jax.vmap``; every leaf of ``params`` batched)."""
    return jax.vmap(solve_point, in_axes=(0, 0, None))(x0s, params, settings)


def solve_points_leaves(x0s, params: GyroParams, settings: SolveSettings) -> tuple:
    """:func:`solve_points`, its summary as a tuple of arrays (a kernel's output)."""
    return tuple(jax.tree.leaves(solve_points(x0s, params, settings)))


# One device's sweep program, exported beside the compilation cache (gyrofit._runtime.programs)
# so that a second sweep of the same chunk size skips tracing and compiling (the sharded
# program, over several devices: gyrofit.sweep._shard).
solve_points_program = Program(
    "sweep", solve_points_leaves, rebuild=lambda leaves: PointSummary(*leaves)
)
