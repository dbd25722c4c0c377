"""Residuals: wrapped differences between simulated and observed angles, masked and weighted."""

from __future__ import annotations

import diffrax
import jax.numpy as jnp
import numpy as np

from .._rotation import wrap_angle, wrap_angle_np
from .._simulate import simulate
from ._parameters import assemble

DEFAULT_SIGMA_DEG = {"alpha": 0.5, "beta": 0.3, "gamma": 2.0}  # typical extraction noise


def predict(theta, space, problem, adjoint=None):
    """Simulated (alpha, beta, gamma) at the observation times for scaled parameters ``theta``.

    ``problem`` holds the arrays of the fit (built by ``_fit._problem``); the state x0 holds at
    the release time ``t_first - t_offset`` (t_offset >= 0: release before the first frame).
    Each frame's angles are the mean over its ``exposure_offsets`` (one zero: the instant).
    """
    x0, params, t_offset = assemble(
        space.names, space.values(theta), problem["x0"], problem["params"], problem["t_offset"]
    )
    t_offset = jnp.maximum(t_offset, 0.0)  # a release after the first frame is not physical
    offsets = problem["exposure_offsets"]  # instants across each frame's exposure
    # Before the release the toy is held still at x0: the first exposure may start earlier.
    ts = jnp.maximum((problem["t_rel"][:, None] + offsets[None, :]).reshape(-1) + t_offset, 0.0)
    traj = simulate(
        x0,
        ts,
        params,
        t0=jnp.zeros((), ts.dtype),
        rtol=problem["rtol"],
        atol=problem["atol"],
        max_steps=problem["max_steps"],
        adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
    )
    angles = (
        traj.ys[:, :3].reshape(-1, offsets.shape[0], 3).mean(axis=1)
    )  # unwrapped: means are safe
    return angles[:, 0], angles[:, 1], angles[:, 2]


def residuals(theta, space, problem, adjoint=None):
    """Weighted residual vector (alpha, beta, gamma blocks); zero where not observed."""
    alpha, beta, gamma = predict(theta, space, problem, adjoint)
    blocks = []
    for name, simulated, wrap in (
        ("alpha", alpha, True),
        ("beta", beta, False),
        ("gamma", gamma, True),
    ):
        observed = problem[name]
        mask = problem[f"mask_{name}"]
        diff = simulated - jnp.where(mask, observed, 0.0)
        diff = wrap_angle(diff) if wrap else diff
        blocks.append(jnp.where(mask, diff / problem[f"sigma_{name}"], 0.0))
    r = jnp.concatenate(blocks)
    # A failed simulation (NaN) must read as a terrible fit, not poison the step logic.
    return jnp.where(jnp.isfinite(r), r, 1e6)


def angle_difference(name: str, predicted, observed) -> np.ndarray:
    """``predicted - observed`` in radians (NumPy), wrapped to (-pi, pi] for alpha and gamma."""
    diff = np.asarray(predicted, float) - np.asarray(observed, float)
    return diff if name == "beta" else wrap_angle_np(diff)
