"""Simulation: integrate a singularity-free attitude with diffrax, report the study's angles.

The solver state is ``(q, omega, delta, delta_dot, s)``: the frame's unit quaternion, its body rates
in {3}, the rotor's angle and rate relative to the frame, and ``s = alpha + gamma``. All are regular
at beta = 0, where the Euler angles alpha and gamma are not (only their sum is defined there); ``s``
rides along so that gamma stays continuous through near-vertical passages. The study's angles are
read off at the output times and unwrapped against the previous output.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from equinox import Module

from .._constants import DEFAULT_ATOL, DEFAULT_RTOL
from .._errors import InputError, SimulationError
from .._runtime.arrays import float64
from .._runtime.lazy import lazy_module
from .._runtime.programs import Program
from ..quantities import STATE_NAMES
from ._dynamics import newton_euler
from ._field import closed_form_vector_field
from ._invariants import Invariants, invariants_body
from ._params import GyroParams, load_params
from ._rotation import (
    body_rates,
    quat_from_euler,
    quat_rate,
    quat_to_matrix,
    quat_vertical,
    wrap_angle,
)

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Bool, Float, Int

# imported on first use: a run whose programs are exported never needs it
diffrax = lazy_module("diffrax")
optimistix = lazy_module("optimistix")  # (its rms_norm: the step controller's norm)

DEFAULT_MAX_STEPS = 100_000
# The longest span one solve of :func:`simulate_in_spans` covers, s: a few thousand steps and
# outputs for the study's toy, far inside the step budget and any memory.
SPAN_S = 60.0
# Outputs are unwrapped against the previous output; keep them this close internally (s) so that
# alpha never moves by more than pi between two of them, whatever spacing the caller asks for.
UNWRAP_SPACING = 0.01
_VERTICAL_SIN2 = 1e-24  # sin(beta)^2 below this: the axis is vertical and alpha is undefined


class Trajectory(Module):
    """A simulated trajectory in the study's coordinates.

    Attributes:
        ts: output times, s.
        ys: the study's state X = (alpha, beta, gamma, delta, alpha_dot, beta_dot, gamma_dot,
            delta_dot) at each time, radians and rad/s; angles unwrapped (continuous in time).
        quaternion: the frame's orientation at each time (unit, w-x-y-z), regular at beta = 0.
        energy: total energy, J.
        angular_momentum_z: angular momentum about the vertical through O, kg m^2/s.
        rotor_spin: rotor's axial angular velocity, rad/s.
        success: whether the solver reached the last time.
        num_steps: accepted plus rejected solver steps.
    """

    ts: Float[Array, " n"]
    ys: Float[Array, "n 8"]
    quaternion: Float[Array, "n 4"]
    energy: Float[Array, " n"]
    angular_momentum_z: Float[Array, " n"]
    rotor_spin: Float[Array, " n"]
    success: Bool[Array, ""]
    num_steps: Int[Array, ""]

    def __getattr__(self, name: str):
        # trajectory.alpha, trajectory.beta_dot, ...: columns of ys by the CSV names.
        if name in STATE_NAMES:
            return self.ys[..., STATE_NAMES.index(name)]
        raise AttributeError(name)


def body_state(x0: Float[Array, "8"]) -> Float[Array, "10"]:
    """Solver state ``(q, omega, delta, delta_dot, alpha + gamma)`` from a study state."""
    alpha, beta, gamma, delta = x0[0], x0[1], x0[2], x0[3]
    q = quat_from_euler(alpha, beta, gamma)
    omega = body_rates(beta, gamma, x0[4], x0[5], x0[6])
    return jnp.concatenate([q, omega, jnp.stack([delta, x0[7], alpha + gamma])])


def _sum_rate(omega, up):
    # d(alpha + gamma)/dt = omega_z + tan(beta/2) (omega_x sin g + omega_y cos g), written without
    # trigonometry: regular at beta = 0, singular only upside down (beta = pi).
    return omega[2] + (omega[0] * up[0] + omega[1] * up[1]) / (1.0 + up[2])


def body_vector_field(t, y: Float[Array, "10"], params: GyroParams) -> Float[Array, "10"]:
    """d/dt of the solver state (diffrax signature ``f(t, y, args)``), from the study's
    Newton–Euler equations (:func:`gyrofit.newton_euler`). :func:`simulate` integrates the same
    field in closed form (:func:`gyrofit.closed_form_vector_field`; equal to rounding, tested),
    which is cheaper to run and to compile."""
    q, omega, delta, delta_dot = y[0:4], y[4:7], y[7], y[8]
    up = quat_vertical(q)
    sol = newton_euler(params, up, omega, delta, delta_dot)
    q_dot = quat_rate(q, omega)
    return jnp.concatenate(
        [q_dot, sol.omega_dot, jnp.stack([delta_dot, sol.delta_ddot, _sum_rate(omega, up)])]
    )


def _study_state(alpha_prev, y):
    """One output: the study's X from the solver state, alpha unwrapped against ``alpha_prev``."""
    q, omega, delta, delta_dot, angle_sum = y[0:4], y[4:7], y[7], y[8], y[9]
    R = quat_to_matrix(q)
    up = R[2]
    sin2 = up[0] ** 2 + up[1] ** 2
    vertical = sin2 < _VERTICAL_SIN2
    safe_sin2 = jnp.where(vertical, 1.0, sin2)  # keeps gradients finite at beta = 0
    sin_beta = jnp.sqrt(safe_sin2)
    beta = jnp.arctan2(jnp.where(vertical, 0.0, sin_beta), up[2])
    axis_x = jnp.where(vertical, 0.0, R[0, 2])
    axis_y = jnp.where(vertical, -1.0, R[1, 2])
    alpha_raw = jnp.arctan2(axis_x, -axis_y)
    alpha = jnp.where(vertical, alpha_prev, alpha_prev + wrap_angle(alpha_raw - alpha_prev))
    gamma = angle_sum - alpha
    along = omega[0] * up[0] + omega[1] * up[1]
    alpha_dot = jnp.where(vertical, 0.0, along / safe_sin2)
    beta_dot = jnp.where(
        vertical,
        jnp.sqrt(omega[0] ** 2 + omega[1] ** 2 + 1e-300),
        (omega[0] * up[1] - omega[1] * up[0]) / sin_beta,
    )
    gamma_dot = _sum_rate(omega, up) - alpha_dot
    x = jnp.stack([alpha, beta, gamma, delta, alpha_dot, beta_dot, gamma_dot, delta_dot])
    return alpha, (x, R)


def _refine(ts, substeps: int):
    if substeps == 1:
        return ts
    frac = jnp.arange(substeps, dtype=ts.dtype) / substeps
    inner = ts[:-1, None] + jnp.diff(ts)[:, None] * frac[None, :]
    return jnp.concatenate([inner.reshape(-1), ts[-1:]])


def _diffeqsolve(field, y0, fine_ts, args, rtol, atol, max_steps, solver, adjoint, norm=None):
    """diffrax's solve of ``dy/dt = field(t, y, args)`` from ``fine_ts[0]``, saved at
    ``fine_ts``; ``norm`` (default the controller's own, ``optimistix.rms_norm``) measures the
    step's error.

    Integrated in the fraction tau = (t - t0) / (t1 - t0) of the span, from 0 to 1: with
    constant ends XLA folds what diffrax derives from t1 (a hundred nextafter steps) out of
    the compiled program; the controller sees the same errors, the span being in the vector
    field, though two spans' steps differ by rounding (runs of different lengths agree at
    shared times to within the tolerances, not to the bit)."""
    # the defaults are made here, where the program is traced: a run that loads the program
    # from a file needs no diffrax at all
    solver = diffrax.Dopri8() if solver is None else solver
    adjoint = diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint
    start, span = fine_ts[0], fine_ts[-1] - fine_ts[0]
    span = jnp.where(span > 0, span, 1.0)  # (every output at t0: the solve's span is idle)

    def in_fractions(tau, y, args):
        return jax.tree.map(lambda rate: span * rate, field(start + span * tau, y, args))

    norm = optimistix.rms_norm if norm is None else norm
    controller = diffrax.PIDController(rtol=rtol, atol=atol, norm=norm)
    return diffrax.diffeqsolve(
        diffrax.ODETerm(in_fractions),
        solver,
        t0=0.0,
        t1=1.0,
        dt0=None,
        y0=y0,
        args=args,
        saveat=diffrax.SaveAt(ts=(fine_ts - start) / span),
        stepsize_controller=controller,
        max_steps=max_steps,
        adjoint=adjoint,
        throw=False,
    )


def trajectory_from_body(
    params: GyroParams, x0, ts, body_ys, solved, num_steps, substeps: int = 1, invariants=True
) -> Trajectory:
    """The :class:`Trajectory` at ``ts`` from the solver's states ``body_ys`` on the refined
    grid (``t0`` first, then ``substeps`` per output); ``solved``: whether the solver reached
    the end. Without ``invariants`` (for a caller that reads none of them: the fit, whose
    program is smaller without them) they are NaN."""
    _, (xs, Rs) = jax.lax.scan(_study_state, x0[0], body_ys)
    keep = slice(substeps, None, substeps)
    xs, Rs, ys_body = xs[keep], Rs[keep], body_ys[keep]
    if invariants:
        inv = jax.vmap(lambda R, y: invariants_body(params, R, y[4:7], y[7], y[8]))(Rs, ys_body)
    else:
        nan = jnp.full(ts.shape, jnp.nan, ts.dtype)
        inv = Invariants(energy=nan, angular_momentum_z=nan, rotor_spin=nan)
    q = ys_body[:, 0:4] / jnp.linalg.norm(ys_body[:, 0:4], axis=1, keepdims=True)
    return Trajectory(
        ts=ts,
        ys=xs,
        quaternion=q,
        energy=inv.energy,
        angular_momentum_z=inv.angular_momentum_z,
        rotor_spin=inv.rotor_spin,
        success=solved & jnp.all(jnp.isfinite(xs)),
        num_steps=num_steps,
    )


def _solve_impl(params, x0, t0, ts, rtol, atol, substeps, max_steps, solver, adjoint, invariants):
    # The initial time leads the grid (it may repeat ts[0]; diffrax allows equal save times), so
    # the unwrapping also covers the gap from t0 to the first output; its output is dropped.
    fine_ts = _refine(jnp.concatenate([t0[None], ts]), substeps)
    sol = _diffeqsolve(
        closed_form_vector_field,  # = body_vector_field, to rounding
        body_state(x0),
        fine_ts,
        params,
        rtol,
        atol,
        max_steps,
        solver,
        adjoint,
    )
    solved = sol.result == diffrax.RESULTS.successful
    traj = trajectory_from_body(
        params, x0, ts, sol.ys, solved, sol.stats["num_steps"], substeps, invariants
    )
    return (*jax.tree.leaves(traj), sol.result == diffrax.RESULTS.max_steps_reached)


class Sensitivities(Module):
    """Solver states and their derivatives in some unknowns (:func:`solve_sensitivities`).

    Attributes:
        ys: the solver's states ``(q, omega, delta, delta_dot, alpha + gamma)`` at ``t0`` and
            then at each output time.
        tangents: their derivatives in the unknowns, ``d ys / d unknowns``.
        solved: whether the solver reached the last time.
        num_steps: accepted plus rejected solver steps.
    """

    ys: Float[Array, "n 10"]
    tangents: Float[Array, "n 10 k"]
    solved: Bool[Array, ""]
    num_steps: Int[Array, ""]

    def linearised(self, unknowns: Float[Array, " k"]) -> Float[Array, "n 10"]:
        """The states, equal to ``ys``, whose derivatives in ``unknowns`` are ``tangents``:
        for forward-mode derivatives of what is computed from them."""
        change = unknowns - jax.lax.stop_gradient(unknowns)
        return jax.lax.stop_gradient(self.ys) + self.tangents @ change


def solve_sensitivities(
    release, unknowns, ts, *, t0, rtol, atol, max_steps: int, solver=None
) -> Sensitivities:
    """The solver's states at ``t0`` and ``ts``, with their derivatives in ``unknowns``: forward
    sensitivities, the variational equations integrated beside the motion in one solve.

    The step-size controller measures the motion alone, so the steps are the plain solve's and
    the derivatives are those of its discrete solution: what ``jax.jacfwd`` through the solve
    (``diffrax.ForwardMode``, whose controller holds its error estimates) gives, to rounding.
    The program is cheaper to make: ``jax.jacfwd`` transforms diffrax's whole loop twice
    (forward mode, then a batch of tangents), where this traces the loop once and
    differentiates only the vector field.

    Arguments:
        release: ``unknowns -> (x0, params)``, the study state at ``t0`` and the gyroscope.
        unknowns: ``(k,)``.
        ts: output times, not decreasing (repeats allowed), none before ``t0``.
        t0, rtol, atol, max_steps, solver: as for :func:`simulate`.

    Returns:
        :class:`Sensitivities`; nothing is checked and a failure raises nothing (``solved``).
    """
    directions = jnp.eye(unknowns.shape[0], dtype=unknowns.dtype)

    def start(direction):
        return jax.jvp(lambda u: body_state(release(u)[0]), (unknowns,), (direction,))

    y0, tangents0 = jax.vmap(start, out_axes=(None, 1))(directions)

    def field(t, state, at):
        y, tangents = state

        def along(tangent, direction):
            return jax.jvp(
                lambda y, u: closed_form_vector_field(t, y, release(u)[1]),
                (y, at),
                (tangent, direction),
            )

        return jax.vmap(along, in_axes=(1, 0), out_axes=(None, 1))(tangents, directions)

    sol = _diffeqsolve(
        field,
        (y0, tangents0),
        jnp.concatenate([t0[None], ts]),
        unknowns,
        rtol,
        atol,
        max_steps,
        solver,
        diffrax.ForwardMode(),  # (a plain loop: nothing differentiates this solve)
        norm=lambda state: optimistix.rms_norm(state[0]),
    )
    ys, tangents = sol.ys
    return Sensitivities(
        ys=ys,
        tangents=tangents,
        solved=sol.result == diffrax.RESULTS.successful,
        num_steps=sol.stats["num_steps"],
    )


# One program per output grid and settings, kept across processes by the gyrofit command.
_solve = Program("simulate", _solve_impl, rebuild=lambda out: (Trajectory(*out[:-1]), out[-1]))


def _is_concrete(*values) -> bool:
    return not any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(values))


def _check_ts(ts_np: np.ndarray) -> None:
    if ts_np.ndim != 1 or ts_np.size < 2:
        raise InputError(f"ts must be a 1-D array of at least two times, got shape {ts_np.shape}")
    if not np.all(np.isfinite(ts_np)):
        raise InputError("ts contains a non-finite time")
    if np.any(np.diff(ts_np) <= 0):
        bad = int(np.argmax(np.diff(ts_np) <= 0))
        raise InputError(
            f"ts must be strictly increasing: ts[{bad + 1}] = {ts_np[bad + 1]} "
            f"<= ts[{bad}] = {ts_np[bad]}"
        )


def simulate(
    x0,
    ts,
    params: GyroParams | None = None,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int = DEFAULT_MAX_STEPS,
    solver: diffrax.AbstractSolver | None = None,
    adjoint: diffrax.AbstractAdjoint | None = None,
    t0=None,
) -> Trajectory:
    """Simulate the gyroscope from the study's state ``x0`` at time ``ts[0]``.

    Works eagerly and under ``jax.jit``, ``jax.vmap`` and ``jax.grad``. Called eagerly, a solver
    failure raises :class:`SimulationError`; under a transformation the failing outputs are
    non-finite and ``Trajectory.success`` is false.

    Arguments:
        x0: initial state (alpha, beta, gamma, delta, alpha_dot, beta_dot, gamma_dot, delta_dot),
            radians and rad/s, at time ``t0``; beta = 0 (a vertical axis) is allowed.
        ts: increasing output times, s.
        params: the gyroscope; default :func:`load_params` ().
        rtol, atol: the step-size controller's tolerances (the defaults keep the study's
            presets within 1e-6 rad over 7 s; a top that falls amplifies errors as it goes
            over: docs/accuracy.md). Runs over different spans take steps that differ by
            rounding: they agree at shared times to within these, not to the bit.
        max_steps: solver step budget.
        solver: a diffrax solver; default ``diffrax.Dopri8()``.
        adjoint: a diffrax adjoint; default ``RecursiveCheckpointAdjoint`` (reverse mode). Use
            ``diffrax.ForwardMode()`` for forward-mode Jacobians (least squares).
        t0: the initial time, ``<= ts[0]``; default ``ts[0]``.

    Returns:
        A :class:`Trajectory`.

    Raises:
        SimulationError: the solver stopped early (step budget, non-finite state); the message
            names the time it reached.
    """
    params = load_params() if params is None else params
    x0 = float64(x0)
    if x0.shape != (8,):
        raise InputError(f"x0 must have 8 entries (the study's state), got shape {x0.shape}")
    ts = float64(ts)
    ts_np = np.asarray(ts) if _is_concrete(ts) else None  # (on the host, once)
    if t0 is None:  # (from the host where it can be: indexing the device array is a program)
        t0 = float64(ts_np[0]) if ts_np is not None and ts_np.ndim == 1 else ts[0]
    else:
        t0 = float64(t0)
    substeps = 1
    if ts_np is not None and _is_concrete(t0):
        _check_ts(ts_np)
        if float(t0) > ts_np[0]:
            raise InputError(f"t0 = {float(t0)} is after the first output time ts[0] = {ts_np[0]}")
        spacing = max(float(np.max(np.diff(ts_np))), ts_np[0] - float(t0))
        substeps = max(1, math.ceil(spacing / UNWRAP_SPACING - 1e-9))
    traj, hit_max_steps = _solve(
        params,
        x0,
        t0,
        ts,
        float64(rtol),
        float64(atol),
        substeps,
        max_steps,
        solver,
        adjoint,
        True,
    )
    if _is_concrete(x0, params, traj.success) and not bool(traj.success):
        raise _failure(traj, bool(hit_max_steps), max_steps)
    return traj


def simulate_in_spans(
    x0,
    ts,
    params: GyroParams | None = None,
    *,
    span_s: float = SPAN_S,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> Iterator[Trajectory]:
    """:func:`simulate` over the output times ``ts`` in consecutive spans of at most ``span_s``
    seconds, each from the state the one before ended in: the memory and the steps of each
    solve are bounded, whatever the whole span (a long simulation is written out span by span).

    Each span after the first starts at the last output time of the one before, whose row it
    does not repeat. The spans' joins cost nothing in accuracy beyond the tolerances (a restart
    of the step-size controller).

    Arguments:
        x0, ts, params, rtol, atol, max_steps: as for :func:`simulate` (``max_steps`` per span).
        span_s: the longest span a solve covers, s.

    Yields:
        Each span's :class:`Trajectory`, in order.

    Raises:
        SimulationError: a span's solve stopped early (its message names the time reached).
    """
    ts = np.asarray(ts, dtype=np.float64)
    _check_ts(ts)
    start, state, first = 0, x0, True
    while start < len(ts) - 1 or first:
        stop = int(np.searchsorted(ts, ts[start] + span_s, side="right"))
        stop = min(max(stop, start + 2), len(ts))  # (at least one step on)
        traj = simulate(state, ts[start:stop], params, rtol=rtol, atol=atol, max_steps=max_steps)
        traj = jax.tree.map(np.asarray, traj)
        state = traj.ys[-1]
        yield traj if first else _without_first_row(traj)
        start, first = stop - 1, False


def _without_first_row(traj: Trajectory) -> Trajectory:
    """``traj`` without its first output (the leaves that are not per output as they are)."""
    n = np.shape(traj.ts)[0]
    return jax.tree.map(lambda leaf: leaf[1:] if np.ndim(leaf) and len(leaf) == n else leaf, traj)


def simulate_held(
    x0, ts, params: GyroParams, *, t0, rtol, atol, max_steps: int, solver=None, adjoint=None
) -> Trajectory:
    """:func:`simulate` for a caller that owns its output times and its failures (the fit):
    ``ts`` need only not decrease (repeats allowed), nothing is checked, a failure raises
    nothing (``Trajectory.success`` says), and no output substeps are added (the caller's outputs
    lie close enough to unwrap the angles). The same program eagerly and under a transformation.
    Its invariants (``energy``, ``angular_momentum_z``, ``rotor_spin``) are not computed: NaN.
    """
    traj, _ = _solve(params, x0, t0, ts, rtol, atol, 1, max_steps, solver, adjoint, False)
    return traj


def _failure(traj: Trajectory, hit_max_steps: bool, max_steps: int) -> SimulationError:
    finite = np.all(np.isfinite(np.asarray(traj.ys)), axis=1)
    ts = np.asarray(traj.ts)
    reached = float(ts[finite][-1]) if finite.any() else float(ts[0])
    if hit_max_steps:
        why = (
            f"the step budget (max_steps={max_steps}) ran out; raise max_steps (--max-steps) or "
            "loosen rtol/atol"
        )
    elif not np.all(np.isfinite(np.asarray(traj.ys))) and finite.any():
        why = "the state became non-finite (the axis reached the upside-down pose or blew up)"
    else:
        why = "the step size fell below what float64 resolves"
    return SimulationError(
        f"simulation failed: the solver reached t = {reached:.6g} s of {float(ts[-1]):.6g} s: {why}"
    )


def summarize(*trajectories: Trajectory) -> dict[str, float]:
    """Numbers a person checks first: mean precession rate, tilt range, invariant drifts.

    Arguments:
        trajectories: one trajectory, or consecutive spans of one (:func:`simulate_in_spans`),
            summarised as a whole.

    Returns:
        ``mean_precession_rate`` (rad/s, from the unwrapped alpha), ``beta_min_deg``,
        ``beta_max_deg``, ``energy_drift`` (relative, max over time), ``angular_momentum_drift``
        (relative), ``rotor_spin_drift`` (relative), ``num_steps`` (over every span).
    """
    running = RunningSummary()
    for traj in trajectories:
        running.add(traj)
    return running.result()


class RunningSummary:
    """:func:`summarize` folded in span by span, holding a few numbers, not the spans."""

    INVARIANTS = ("energy", "angular_momentum_z", "rotor_spin")

    def __init__(self):
        self.first = None  # (t, alpha, invariants) at the first output
        self.deviation = [0.0] * len(self.INVARIANTS)
        self.beta = [np.inf, -np.inf]
        self.steps = 0
        self.last = None  # (t, alpha) at the last output

    def add(self, traj: Trajectory) -> None:
        """Fold in the next span."""
        ts, ys = np.asarray(traj.ts), np.asarray(traj.ys)
        values = [np.asarray(getattr(traj, name)) for name in self.INVARIANTS]
        if self.first is None:
            self.first = (ts[0], ys[0, 0], [v[0] for v in values])
        for i, value in enumerate(values):
            change = float(np.max(np.abs(value - self.first[2][i])))
            self.deviation[i] = max(self.deviation[i], change)
        self.beta = [min(self.beta[0], ys[:, 1].min()), max(self.beta[1], ys[:, 1].max())]
        self.steps += int(traj.num_steps)
        self.last = (ts[-1], ys[-1, 0])

    def result(self) -> dict[str, float]:
        """:func:`summarize`'s numbers for the spans added so far."""
        (t0, alpha0, start), (t1, alpha1) = self.first, self.last
        drift = [d / max(abs(float(f)), 1e-300) for d, f in zip(self.deviation, start)]
        return {
            "mean_precession_rate": float((alpha1 - alpha0) / (t1 - t0)),
            "beta_min_deg": float(np.degrees(self.beta[0])),
            "beta_max_deg": float(np.degrees(self.beta[1])),
            "energy_drift": drift[0],
            "angular_momentum_drift": drift[1],
            "rotor_spin_drift": drift[2],
            "num_steps": self.steps,
        }


def trajectory_dict(traj: Trajectory) -> dict[str, Any]:
    """Columns by their CSV names (``t`` and the study's state) as NumPy arrays."""
    ys = np.asarray(traj.ys)
    return {"t": np.asarray(traj.ts), **{n: ys[:, i] for i, n in enumerate(STATE_NAMES)}}
