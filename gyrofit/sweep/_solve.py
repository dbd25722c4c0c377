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
  and rates at ``SUBSTEPS + 1`` points of the step (error ~(h/4)^4): ``max_beta``, ``min_beta``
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
from ..model._rotation import quat_vertical as up_in_body
from ..model._rotation import wrap_angle
from ..model._simulate import body_state
from ._summaries import alpha_of

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Bool, Float, Int

# imported on first use: a sweep whose program is exported never needs them
diffrax = lazy_module("diffrax")
optx = lazy_module("optimistix")

sweep_vector_field = closed_form_vector_field  # gyrofit.sweep's name for it, kept

DEFAULT_RTOL = 1e-7
DEFAULT_ATOL = 1e-7
DEFAULT_MAX_STEPS = 50_000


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

    # (a diffrax solver: defining it imports diffrax, which a loaded program never needs)
    from ._summary_solver import SummarySolver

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
    alpha_event, usable_event = alpha_of(last)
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
