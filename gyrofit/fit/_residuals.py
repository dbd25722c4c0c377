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
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _jax  # noqa: F401  (float64 before any array)
from .._rotation import array_namespace, quat_to_matrix, rot_x, rot_y
from .._simulate import simulate
from ..camera import Camera, project_points
from ..observations import ANGLE_NAMES, angle_difference
from ._problem import FitProblem
from ._quantities import TIME_SHIFT, assemble, camera_offsets


def _trajectory(theta, problem: FitProblem, adjoint):
    """The simulation at every frame's exposure instants, ``(n * s)`` of them."""
    x0, params, t_offset = assemble(
        problem.names, problem.values(theta), problem.x0, problem.params, problem.t_offset
    )
    t_offset = jnp.maximum(t_offset, 0.0)  # a release after the first frame is not physical
    offsets = problem.exposure_offsets
    # Before the release the toy is held still at x0: the first exposure may start earlier.
    shift = problem.time_shift
    if TIME_SHIFT in problem.names:
        shift = shift + problem.values(theta)[problem.names.index(TIME_SHIFT)]
    frames = problem.t_rel + shift
    ts = jnp.maximum((frames[:, None] + offsets[None, :]).reshape(-1) + t_offset, 0.0)
    # Padding frames (masked) repeat the last frame's time; their exposure instants would step
    # back in time, so every instant is held at the latest before it.
    ts = jax.lax.cummax(ts)
    return simulate(
        x0,
        ts,
        params,
        t0=jnp.zeros((), ts.dtype),
        rtol=problem.rtol,
        atol=problem.atol,
        max_steps=problem.max_steps,
        solver=problem.ode_solver,
        adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
    )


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
    traj = _trajectory(theta, problem, adjoint)
    samples = problem.exposure_offsets.shape[0]
    # Unwrapped angles: their means over the exposure are safe.
    return traj.ys[:, :3].reshape(-1, samples, 3).mean(axis=1).T


def fitted_camera(theta, problem: FitProblem) -> Camera:
    """The camera at scaled unknowns ``theta`` (its start moved by the ``camera_*`` unknowns);
    NumPy or JAX, like the problem's arrays."""
    base = problem.pixels.camera
    log_f, tilt_x, tilt_y, dx, dy, dz = camera_offsets(problem.names, problem.values(theta))
    xp = array_namespace(base.K)
    zoom = xp.exp(log_f)
    focal_entries = np.diag([1.0, 1.0, 0.0])  # the zoom scales fx and fy, not the centre
    return Camera(
        K=base.K * (1.0 + (zoom - 1.0) * focal_entries),
        R=base.R @ rot_x(tilt_x) @ rot_y(tilt_y),
        t=base.t + xp.stack([dx, dy, dz]),
        dist=base.dist,
        width=base.width,
        height=base.height,
        view=base.view,
    )


def predict_pixels(theta, problem: FitProblem, adjoint=None) -> Float[Array, "2 n 2"]:
    """The tip's and the ring marker's pixels on the simulated toy, mean over each exposure."""
    traj = _trajectory(theta, problem, adjoint)
    rotations = quat_to_matrix(traj.quaternion)  # the frame {3} in {0}, regular at beta = 0
    world = jnp.einsum("nij,mj->mni", rotations, problem.pixels.body)  # (2, n s, 3)
    uv = project_points(fitted_camera(theta, problem), world)
    samples = problem.exposure_offsets.shape[0]
    return uv.reshape(2, -1, samples, 2).mean(axis=2)


def angle_residuals(theta, problem: FitProblem, adjoint=None) -> Float[Array, " 3n"]:
    """Weighted angle residuals (alpha, beta, gamma blocks); zero where not observed."""
    predicted = predict(theta, problem, adjoint)
    blocks = [
        jnp.where(
            problem.mask[i],
            angle_difference(name, predicted[i], problem.observed[i]) / problem.sigma[i],
            0.0,
        )
        for i, name in enumerate(ANGLE_NAMES)
    ]
    return jnp.concatenate(blocks)


def pixel_residuals(theta, problem: FitProblem, adjoint=None) -> Float[Array, " 4n"]:
    """Weighted pixel residuals (tip, then ring; u and v per frame); zero where not found."""
    data = problem.pixels
    diff = (predict_pixels(theta, problem, adjoint) - data.observed) / data.sigma[:, None, None]
    return jnp.where(data.mask[..., None], diff, 0.0).reshape(-1)


def residuals(theta, problem: FitProblem, adjoint=None):
    """The fit's weighted residual vector (``problem.kind``: pixels or angles)."""
    fn = pixel_residuals if problem.kind == "pixels" else angle_residuals
    r = fn(theta, problem, adjoint)
    # A failed simulation (NaN) must read as a terrible fit, not poison the step logic.
    return jnp.where(jnp.isfinite(r), r, 1e6)
