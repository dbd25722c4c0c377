"""Residuals: the model against the recording, in angles or in the markers' pixels.

* **angles** -- wrapped differences between simulated and observed alpha, beta, gamma, masked
  and weighted by each angle's expected noise;
* **pixels** -- the markers' positions on the simulated toy, projected through the camera, against
  the pixels where they were seen (camera shake removed), weighted by each marker's expected pixel
  noise. A pixel has no front/back branches (unlike the angles a side view gives) and a frame
  where a marker was not found costs only itself. The camera's unknowns (``camera_*``) move the
  camera from its start: the dynamics, which know where down is, fix its tilt.

Either way each frame is the mean over its exposure (``exposure_offsets``): of the angles, or of
the projected pixels (a blurred marker's centre is the mean of where it was).

The ODE solve never sees a derivative with respect to time: the instants it saves at are held
(``stop_gradient``) and their derivatives (a fitted ``t_offset`` or ``time_shift``, the error
bars' shutter and timestamp terms) enter through the saved states' own rates, which the study's
state carries (alpha_dot, beta_dot, gamma_dot; the frame's body rates for the quaternion). The
values are exact and so are the first derivatives, and the program stays far smaller and
quicker to make than one that differentiates diffrax through its save times.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..camera import Camera, along_path, moved_camera, project_points, with_arrays
from ..model._rotation import (
    array_namespace,
    body_rates,
    quat_multiply,
    quat_rate,
    quat_to_matrix,
)
from ..model._simulate import simulate_held, solve_sensitivities, trajectory_from_body
from ..observations import ANGLE_NAMES, angle_difference
from ..quantities import FITTED_PARAMETER_NAMES, STATE_NAMES, TABLE_HEIGHT, TIME_SHIFT
from ._problem import FitProblem
from ._quantities import assemble, camera_offsets

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float


def _instants(theta, t_offset, problem: FitProblem):
    """Every frame's exposure instants since the release, ``(n * s)`` of them."""
    t_offset = jnp.maximum(t_offset, 0.0)  # a release after the first frame is not physical
    shift = problem.time_shift
    if TIME_SHIFT in problem.names:
        shift = shift + problem.values(theta)[problem.names.index(TIME_SHIFT)]
    frames = problem.t_rel + shift
    # Before the release the toy is held still at x0: the first exposure may start earlier.
    instants = (frames[:, None] + problem.exposure_offsets[None, :]).reshape(-1)
    ts = jnp.maximum(instants + t_offset, 0.0)
    # Padding frames (masked) repeat the last frame's time; their exposure instants would step
    # back in time, so every instant is held at the latest before it. The running maximum is of
    # the values alone (differentiated, forward mode under vmap, it would trace into a large
    # share of the program). An instant that is its own running maximum keeps its derivatives;
    # one held back (a masked frame's) has none.
    values = jax.lax.stop_gradient(ts)
    latest = jax.lax.cummax(values)
    return jnp.where(values < latest, latest, ts)


class Simulated(NamedTuple):
    """The simulation at the instants, and the instants' derivatives.

    Attributes:
        trajectory: the :class:`~gyrofit.Trajectory` at the (held) instants.
        moved: zero-valued, carrying the instants' derivatives: ``ts - stop_gradient(ts)``.
        fractions: each instant's place in its frame's exposure (a fraction of it).
        after_release: where an instant lies after the release (before it the toy is held).
        turn: zero-valued, carrying alpha0's derivative where the trajectory is held (see
            :func:`simulated`): the whole motion turned about the vertical.
    """

    trajectory: Any
    moved: jax.Array
    fractions: jax.Array
    after_release: jax.Array
    turn: jax.Array


def simulated(
    theta, problem: FitProblem, adjoint=None, trajectory=None, sensitivities=None
) -> Simulated:
    """The simulation at every frame's exposure instants for scaled unknowns ``theta``.

    ``trajectory``: that simulation, already made at these instants, taken as it is: no
    derivatives through the solve (but those it carries: :func:`jacobian_by_parts` hands it
    linearised), and alpha0's, exactly. Gravity is vertical and the friction
    acts on body rates, so a release turned about the vertical by ``a`` moves as the same
    motion turned by ``a`` (alpha + a; the attitude's quaternion left-multiplied by the turn).

    ``sensitivities``: ``(states, through)``, the solve made at ``theta`` with its derivatives
    in ``theta[through]`` (:func:`solve_through`): the simulation is read off it, with those
    derivatives, and nothing is solved here.
    """
    x0, params, t_offset = assemble(
        problem.names, problem.values(theta), problem.x0, problem.params, problem.t_offset
    )
    ts = _instants(theta, t_offset, problem)
    held = jax.lax.stop_gradient(ts)
    if sensitivities is not None:
        states, through = sensitivities
        body = states.linearised(theta[through])
        trajectory = trajectory_from_body(
            params, x0, held, body, states.solved, states.num_steps, invariants=False
        )
        turn = jnp.zeros((), ts.dtype)
    elif trajectory is None:
        # (simulate's checks would refuse the padding frames' repeated instants in an eager
        # call)
        trajectory = simulate_held(x0, held, params, adjoint=adjoint, **_solving(problem))
        turn = jnp.zeros((), ts.dtype)
    else:
        turn = x0[0] - jax.lax.stop_gradient(x0[0])
    n = problem.t_rel.shape[0]
    return Simulated(
        trajectory=trajectory,
        moved=ts - held,
        fractions=jnp.tile(problem.exposure_fractions, n),
        after_release=held > 0,
        turn=turn,
    )


def moves_simulation(name: str) -> bool:
    """Whether an unknown changes the solve itself: the initial state but alpha0, the toy's
    parameters. alpha0 turns the whole motion about the vertical (:func:`simulated`); the
    others (the camera's, the release time, the frames' time shift) move only where the toy is
    seen from, or when: the simulation's instants, each followed along its own rate."""
    return (name in STATE_NAMES and name != "alpha") or name in FITTED_PARAMETER_NAMES


def held_changes(problem: FitProblem) -> int:
    """How many changes of what the fit holds :func:`jacobian_by_parts` differentiates in: the
    shutter time, a shift of the frames' times, in a pixel fit every marker's position on the
    toy (``x, y, z`` each), and where the camera moved, the frames' cameras' error at the toy (a
    shift of both markers' pixels, ``u`` and ``v``): the columns of its ``held`` derivatives,
    in this order."""
    if problem.kind != "pixels":
        return 2
    return 2 + problem.pixels.body.size + (0 if problem.pixels.path is None else 2)


def _changed(sim: Simulated, problem: FitProblem, change):
    """The instants' change of time, the markers' body positions and the frames' pixel shift
    for the changes ``change`` (:func:`held_changes`): the shutter time stretches each
    exposure's instants, the timestamps shift them; neither moves the toy before its release."""
    dt = sim.after_release * (change[0] * sim.fractions + change[1])
    body, shift = None, None
    if problem.kind == "pixels":
        size = problem.pixels.body.size
        body = problem.pixels.body + change[2 : 2 + size].reshape(problem.pixels.body.shape)
        if problem.pixels.path is not None:
            shift = change[2 + size : 4 + size]
    return dt, body, shift


def solve_through(theta, through, problem: FitProblem):
    """The simulation's solve at scaled unknowns ``theta`` with its derivatives in
    ``theta[through]``, at the held instants: forward sensitivities
    (:func:`gyrofit.model._simulate.solve_sensitivities`), for :func:`simulated`."""

    def release(part):
        values = problem.values(theta.at[through].set(part))
        x0, params, _ = assemble(problem.names, values, problem.x0, problem.params, 0.0)
        return x0, params

    _, _, t_offset = assemble(
        problem.names, problem.values(theta), problem.x0, problem.params, problem.t_offset
    )
    held = jax.lax.stop_gradient(_instants(theta, t_offset, problem))
    return solve_sensitivities(release, theta[through], held, **_solving(problem))


def _solving(problem: FitProblem) -> dict:
    """The fit's ODE settings, for its solves (released at time 0)."""
    return dict(
        t0=jnp.zeros((), problem.rtol.dtype),
        rtol=problem.rtol,
        atol=problem.atol,
        max_steps=problem.max_steps,
        solver=problem.ode_solver,
    )


def jacobian_by_parts(theta, problem: FitProblem, adjoint=None):
    """The residuals and their Jacobian at scaled unknowns ``theta``, with the simulation they
    came from: the derivatives through the ODE solve taken for the unknowns that move the
    simulation alone (:func:`moves_simulation`), the others' beside it with the simulation held,
    and with them the residuals' derivatives in what the fit holds (:func:`held_changes`).

    One ``jax.jacfwd`` over every unknown would carry a tangent through the solve for each: in
    a pixel fit eight of its twelve (the camera's six, the time shift, alpha0) need none. The
    two parts give the same Jacobian (forward mode, exact) with fewer tangents through the
    solve. The residuals are differentiated once: one ``jacfwd`` over the held unknowns, the
    held changes and the solve's derivatives, which enter as a linearised trajectory
    (zero-valued steps along them), so the program holds one copy of the residuals; its solves
    compute no invariants (the fit reads none). The solve's derivatives are its forward
    sensitivities (:func:`solve_through`), integrated beside it: the same numbers to rounding
    as ``jax.jacfwd`` through diffrax, the solve's loop traced once, not transformed twice.

    Arguments:
        theta: scaled unknowns.
        problem: the data (its ``names`` decide the parts).
        adjoint: the plain solve's, where no unknown moves the simulation (as for
            :func:`simulated`; ``diffrax.ForwardMode()``).

    Returns:
        ``(jacobian, residuals, (angles, held))``: the Jacobian ``(m, k)`` in ``theta``'s
        order, the residuals ``(m,)``, the frames' simulated angles ``(3, n)`` and the
        residuals' derivatives in the held changes ``(m, held_changes(problem))``.
    """
    moving = np.array([moves_simulation(n) for n in problem.names], bool)
    through, beside = np.flatnonzero(moving), np.flatnonzero(~moving)

    if through.size:
        sensitivities = (solve_through(theta, through, problem), through)

        def solve(part):
            full = theta.at[through].set(part)
            trajectory = simulated(full, problem, sensitivities=sensitivities).trajectory
            return (trajectory.ys, trajectory.quaternion), trajectory

        # (through what is read off the solve's states: the solve is not differentiated)
        (d_ys, d_quaternion), trajectory = jax.jacfwd(solve, has_aux=True)(theta[through])
    else:
        trajectory = simulated(theta, problem, adjoint).trajectory
    changes = held_changes(problem)

    def held_solve(part):
        full = theta.at[beside].set(part[: beside.size])
        moved = part[beside.size + changes :]  # (zero-valued: the solve's derivatives)
        linearised = trajectory
        if through.size:
            linearised = dataclasses.replace(
                trajectory,
                ys=trajectory.ys + d_ys @ moved,
                quaternion=trajectory.quaternion + d_quaternion @ moved,
            )
        held = simulated(full, problem, trajectory=linearised)
        dt, body, shift = _changed(held, problem, part[beside.size : beside.size + changes])
        r, angles = model_residuals(full, held, problem, dt, body, shift)
        return r, (r, angles)

    start = jnp.concatenate([theta[beside], jnp.zeros(changes + through.size, theta.dtype)])
    J_all, (r, angles) = jax.jacfwd(held_solve, has_aux=True)(start)
    J_beside, J_changes = J_all[:, : beside.size], J_all[:, beside.size : beside.size + changes]
    order = np.argsort(np.concatenate([through, beside]))
    J = jnp.concatenate([J_all[:, beside.size + changes :], J_beside], axis=1)[:, order]
    return J, r, (angles, J_changes)


def _at_moved_instants(sim: Simulated, dt):
    """The angles and quaternions at the instants moved by ``dt`` (zero-valued; first order is
    exact for the derivatives): each moves along its own rate."""
    traj = sim.trajectory
    dt = sim.moved + dt
    angles = traj.ys[:, :3] + dt[:, None] * traj.ys[:, 4:7]
    omega = body_rates(traj.ys[:, 1], traj.ys[:, 2], traj.ys[:, 4], traj.ys[:, 5], traj.ys[:, 6])
    quaternion = traj.quaternion + dt[:, None] * quat_rate(traj.quaternion, omega)
    # the turn about the vertical (zero-valued: first order is exact for its derivative)
    angles = angles.at[:, 0].add(sim.turn)
    quaternion = quaternion + sim.turn * 0.5 * quat_multiply(_VERTICAL, quaternion)
    return angles, quaternion


_VERTICAL = np.array([0.0, 0.0, 0.0, 1.0])  # the pure quaternion of z0 (w, x, y, z)


def _frame_means(values, problem: FitProblem):
    """Per-instant values ``(..., n * s, d)`` as each frame's mean over its exposure."""
    samples = problem.exposure_offsets.shape[0]
    return values.reshape(*values.shape[:-2], -1, samples, values.shape[-1]).mean(axis=-2)


def model_residuals(theta, sim: Simulated, problem: FitProblem, dt=0.0, body=None, shift=None):
    """The weighted residuals and the frames' simulated angles ``(3, n)``, from a simulation.

    Arguments:
        theta: scaled unknowns (the camera's, in a pixel fit).
        sim: :func:`simulated` at ``theta``.
        problem: the data.
        dt: a change of every instant's time, s (zero-valued: for derivatives).
        body: the markers' positions on the toy (default the problem's).
        shift: a moving camera's error at the toy: every frame's predicted pixels moved by it,
            px (zero-valued: for derivatives).
    """
    angles, quaternion = _at_moved_instants(sim, dt)
    # Unwrapped angles: their means over the exposure are safe.
    frame_angles = _frame_means(angles, problem).T
    if problem.kind == "pixels":
        data = problem.pixels
        body = data.body if body is None else body
        world = jnp.einsum("nij,mj->mni", quat_to_matrix(quaternion), body)  # (2, n s, 3)
        camera = fitted_camera(theta, problem)
        if data.path is None:
            projected = project_points(camera, world)
        else:  # each frame through its own camera, over its exposure's instants
            samples = problem.exposure_offsets.shape[0]
            frames = _with_instants_axis(path_cameras(theta, problem, camera))
            each = world.reshape(world.shape[0], -1, samples, 3)
            projected = project_points(frames, each, broadcast=True).reshape(*world.shape[:2], 2)
        uv = _frame_means(projected, problem)
        if shift is not None:
            uv = uv + shift
        diff = (uv - data.observed) / data.sigma[:, None, None]
        r = jnp.where(data.mask[..., None], diff, 0.0).reshape(-1)
    else:
        blocks = [
            jnp.where(
                problem.mask[i],
                angle_difference(name, frame_angles[i], problem.observed[i]) / problem.sigma[i],
                0.0,
            )
            for i, name in enumerate(ANGLE_NAMES)
        ]
        r = jnp.concatenate(blocks)
    # A failed simulation (NaN) must read as a terrible fit, not poison the step logic.
    return jnp.where(jnp.isfinite(r), r, 1e6), frame_angles


def predict(theta, problem: FitProblem, adjoint=None) -> Float[Array, "3 n"]:
    """Simulated (alpha, beta, gamma) at the observation times for scaled unknowns ``theta``.

    The state ``x0`` holds at the release time ``t_first - t_offset`` (``t_offset >= 0``: released
    before the first frame). Each frame's angles are the mean over its ``exposure_offsets``.

    Arguments:
        theta: scaled unknowns.
        problem: the fit's data and fixed inputs.
        adjoint: diffrax adjoint (``ForwardMode`` for forward-mode Jacobians); default
            ``RecursiveCheckpointAdjoint`` (reverse mode).

    Returns:
        ``(3, n)``: alpha, beta, gamma per frame, radians, unwrapped.
    """
    return residuals_and_angles(theta, problem, adjoint)[1]


def residuals(theta, problem: FitProblem, adjoint=None):
    """The fit's weighted residual vector (``problem.kind``: pixels, tip then ring, u and v per
    frame, zero where not found; or angles, alpha, beta, gamma blocks, zero where not
    observed)."""
    return residuals_and_angles(theta, problem, adjoint)[0]


def residuals_and_angles(theta, problem: FitProblem, adjoint=None):
    """The weighted residuals and the simulated angles at the frames (as :func:`predict`), from
    one simulation."""
    return model_residuals(theta, simulated(theta, problem, adjoint), problem)


def path_cameras(theta, problem: FitProblem, camera: Camera) -> Camera:
    """A moving camera's camera per frame (padding frames included) at scaled unknowns
    ``theta``: the fitted reference ``camera`` along the problem's path, its translations scaled
    by the table's distance from the camera (``table_height`` fitted, or as posed) over the
    distance they were posed at."""
    path, start = problem.pixels.path, problem.pixels.camera
    table = path.table
    if TABLE_HEIGHT in problem.names:
        table = problem.values(theta)[problem.names.index(TABLE_HEIGHT)]
    posed = path.normal @ start.t + path.table
    scale = (path.normal @ camera.t + table) / posed
    return along_path(camera, path.rotations, scale * path.translations)


def _with_instants_axis(camera: Camera) -> Camera:
    """A camera per frame with a unit axis after the frames' (to broadcast over each frame's
    exposure instants)."""
    arrays = (camera.K, camera.R, camera.t, camera.dist)
    return with_arrays(camera, *(a[:, None] for a in arrays))


def fitted_camera(theta, problem: FitProblem) -> Camera:
    """The camera at scaled unknowns ``theta``: its start moved by the ``camera_*`` unknowns
    (:func:`~gyrofit.camera.moved_camera`); NumPy or JAX, like the problem's arrays."""
    base = problem.pixels.camera
    log_f, tilt_x, tilt_y, dx, dy, dz = camera_offsets(problem.names, problem.values(theta))
    xp = array_namespace(base.K)
    return moved_camera(
        base, zoom=xp.exp(log_f), tilt=(tilt_x, tilt_y), shift=xp.stack([dx, dy, dz])
    )
