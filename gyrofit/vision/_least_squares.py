"""Small nonlinear least squares on the host (NumPy): one Levenberg–Marquardt for every
refinement in extraction and calibration (circles, the ring's gamma, cameras).

Problems come one at a time (``x0`` of shape ``(k,)``, residuals ``(m,)``) or as a batch of
independent ones solved together (``x0`` of shape ``(b, k)``, residuals ``(b, m)``: each row its
own problem, with its own damping and stopping test). Jacobians are forward differences unless
given; a batch needs only ``k + 1`` residual evaluations per Jacobian (the residual function is
always called with the whole batch).

The stopping test, for each problem: the step is below ``xtol`` relative to ``|x|`` (plus
``xtol``), or an accepted step lowered the cost by less than ``ftol`` of it, or the gradient's
cosine with every Jacobian column is below ``gtol``. A problem whose damping grows beyond any use
has stalled: no step lowers its cost; it is reported as not converged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

MAX_DAMPING = 1e12


class LeastSquaresResult(NamedTuple):
    """The outcome of :func:`least_squares` (per problem, for a batch).

    Attributes:
        x: the solution.
        residuals: the residuals at ``x``.
        jacobian: the Jacobian at ``x`` (the last one computed at an accepted point).
        cost: ``1/2 |residuals|^2``.
        iterations: Jacobian evaluations used.
        converged: the stopping test passed (False: the budget ran out or no step helped).
    """

    x: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray
    cost: np.ndarray
    iterations: int
    converged: np.ndarray


def forward_jacobian(residual_fn: Callable, x: np.ndarray, r: np.ndarray, step: np.ndarray):
    """Forward-difference Jacobian of a batch: ``(b, m, k)`` from ``k`` evaluations."""
    columns = []
    for j in range(x.shape[1]):
        shifted = x.copy()
        shifted[:, j] += step[:, j]
        columns.append((residual_fn(shifted) - r) / step[:, j : j + 1])
    return np.stack(columns, axis=2)


def least_squares(
    residual_fn: Callable[[np.ndarray], np.ndarray],
    x0,
    *,
    jacobian_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    max_iterations: int = 50,
    xtol: float = 1e-10,
    ftol: float = 1e-14,
    gtol: float = 1e-12,
    max_step=None,
    relative_step: float = 1e-7,
    damping: float = 1e-3,
) -> LeastSquaresResult:
    """Minimise ``1/2 |residual_fn(x)|^2`` by Levenberg–Marquardt (Marquardt's scaling).

    Arguments:
        residual_fn: ``x -> residuals``; for a batch, ``(b, k) -> (b, m)``. Non-finite residuals
            count as an infinite cost (the step is rejected).
        x0: the start, ``(k,)`` or a batch ``(b, k)``.
        jacobian_fn: ``x -> (m, k)`` (batch: ``(b, m, k)``); default forward differences.
        max_iterations: Jacobian evaluations allowed.
        xtol, ftol, gtol: the stopping test (see the module docstring).
        max_step: optional cap on each unknown's change per step (a number or ``(k,)``).
        relative_step: forward-difference step relative to ``|x|`` (at least that, absolute).
        damping: the initial damping.

    Returns:
        A :class:`LeastSquaresResult` shaped like the input (a batch gives arrays per problem).
    """
    x = np.array(x0, dtype=float)
    single = x.ndim == 1
    if single:
        x = x[None, :]
        fn = lambda xb: np.asarray(residual_fn(xb[0]), float)[None, :]  # noqa: E731
        jac = None if jacobian_fn is None else (lambda xb: np.asarray(jacobian_fn(xb[0]))[None])
    else:
        fn = lambda xb: np.asarray(residual_fn(xb), float)  # noqa: E731
        jac = jacobian_fn
    cap = None if max_step is None else np.broadcast_to(np.asarray(max_step, float), x.shape[1:])

    def cost_of(r):
        c = 0.5 * np.sum(r * r, axis=1)
        return np.where(np.isfinite(c), c, np.inf)

    def jacobian_at(xb, rb):
        if jac is not None:
            return np.asarray(jac(xb), float)
        step = relative_step * np.maximum(np.abs(xb), 1.0)
        return forward_jacobian(fn, xb, rb, step)

    r = fn(x)
    cost = cost_of(r)
    J = jacobian_at(x, r)
    lam = np.full(x.shape[0], float(damping))
    done = np.zeros(x.shape[0], bool)
    converged = np.zeros(x.shape[0], bool)
    iterations = 1
    for _ in range(max_iterations - 1):
        active = ~done
        if not active.any():
            break
        Ja, ra = J[active], r[active]
        g = np.einsum("bmk,bm->bk", Ja, ra)
        H = np.einsum("bmk,bml->bkl", Ja, Ja)
        column = np.sqrt(np.einsum("bkk->bk", H))
        cosine = np.abs(g) / (column * np.linalg.norm(ra, axis=1, keepdims=True) + 1e-300)
        flat = np.max(cosine, axis=1) <= gtol
        diag = np.maximum(np.einsum("bkk->bk", H), 1e-12 * np.max(np.abs(H), axis=(1, 2))[:, None])
        A = H + lam[active, None, None] * (diag[:, :, None] * np.eye(x.shape[1]))
        try:
            step = -np.linalg.solve(A, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = -np.stack([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(A, g)])
        if cap is not None:
            step = np.clip(step, -cap, cap)
        # The residual function always sees the whole batch: rows that are done stay put.
        trial = x.copy()
        trial[active] += step
        r_trial = np.array(fn(trial))
        cost_trial = cost_of(r_trial)[active]
        accept = cost_trial < cost[active]
        idx = np.flatnonzero(active)
        size = np.linalg.norm(x[active], axis=1)
        small_step = np.linalg.norm(step, axis=1) <= xtol * (size + xtol)
        small_gain = accept & (cost[active] - cost_trial <= ftol * cost[active])
        good = idx[accept]
        if good.size:
            x[good], r[good], cost[good] = trial[good], r_trial[good], cost_trial[accept]
            lam[good] = np.maximum(lam[good] / 3.0, 1e-12)
            J[good] = jacobian_at(x, r)[good]
            iterations += 1
        lam[idx[~accept]] *= 4.0
        stop = flat | small_step | small_gain
        converged[idx[stop]] = True
        done[idx[stop]] = True
        done[idx[lam[idx] > MAX_DAMPING]] = True
    if single:
        return LeastSquaresResult(x[0], r[0], J[0], float(cost[0]), iterations, bool(converged[0]))
    return LeastSquaresResult(x, r, J, cost, iterations, converged)
