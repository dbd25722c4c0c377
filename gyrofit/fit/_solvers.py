"""The fit's least-squares solvers, chosen by object, and the one way the fit drives them.

A choice is a light Module of static settings; :func:`least_squares` builds its optimistix
solver where a program is traced and runs it with ``optimistix.least_squares``, the same call
for every choice:

* :class:`LevenbergMarquardt` (the default) -- gyrofit's own
  (:class:`~._levenberg_marquardt.LevenbergMarquardtSolver`), handed the problem's own
  forward-mode Jacobian through the ODE solve, its evaluation budget and tolerances possibly
  traced, its answer's Jacobian, residuals and aux kept.
* :class:`OptimistixLevenbergMarquardt` -- ``optimistix.LevenbergMarquardt``, forward-mode
  Jacobians (``diffrax.ForwardMode``).
* :class:`LBFGS` -- ``optax.lbfgs`` with its zoom line search on the cost
  (:class:`~._lbfgs.OptaxLBFGS`), gradients by reverse mode through the ODE solve (diffrax's
  ``RecursiveCheckpointAdjoint``).

The choices hold no optimistix object, so a run whose programs are loaded imports none of
optimistix, optax, lineax or diffrax. Each solve reports an ``optimistix.RESULTS`` code:
``successful``, or why not (``nonlinear_max_steps_reached``, ``nonlinear_divergence`` where no
step lowered the cost any more).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import jax.numpy as jnp
from equinox import Module, field

from .._constants import SOLVER_NAMES
from .._runtime.lazy import lazy_module

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

# imported on first use: a run whose programs are exported never needs them
diffrax = lazy_module("diffrax")
optx = lazy_module("optimistix")


class Outcome(NamedTuple):
    """Where a solve stopped: the scaled unknowns, its iterations and result code, and where the
    solver keeps them (:attr:`~LevenbergMarquardt.keeps_evaluation`) the Jacobian, residuals and
    aux there (``evaluation``: ``(jacobian, residuals, aux)``; None: evaluate them anew)."""

    theta: Float[Array, " k"]
    iterations: Int[Array, ""]
    result: Any  # optimistix.RESULTS
    evaluation: Any = None

    @property
    def succeeded(self) -> Bool[Array, ""]:
        """The stopping test passed."""
        return self.result == optx.RESULTS.successful

    @property
    def out_of_budget(self) -> Bool[Array, ""]:
        """The iteration budget ran out first."""
        return self.result == optx.RESULTS.nonlinear_max_steps_reached


def result_message(succeeded: bool, out_of_budget: bool) -> str:
    """A person's reading of a solver's result."""
    if succeeded:
        return "stopping test passed"
    if out_of_budget:
        return "the iteration budget ran out before the stopping test passed"
    return "no step lowered the cost any further before the stopping test passed"


class LevenbergMarquardt(Module):
    """gyrofit's Levenberg–Marquardt, forward-mode Jacobians.

    Attributes:
        max_iterations: Jacobian evaluations allowed per start, the start's included.
        ftol, xtol, gtol: the stopping tests on the cost, the step and the gradient
            (:class:`~._levenberg_marquardt.LevenbergMarquardtSolver`).
        damping0: the first step's damping, relative to the scaled Hessian's diagonal. Small:
            the fit's starts are screened, so a solve begins in its answer's basin, where a
            cautious damping costs an iteration for every threefold it sheds along a direction
            the data hardly fix (alpha_dot0 against gamma_dot0 from above), or stops short along
            it; a step that fails raises it fourfold.
    """

    max_iterations: int = field(static=True, default=40)
    ftol: float = field(static=True, default=1e-8)
    xtol: float = field(static=True, default=1e-8)
    gtol: float = field(static=True, default=1e-8)
    damping0: float = field(static=True, default=1e-6)

    name: ClassVar[str] = "lm"
    # takes the problem's Jacobian, and hands back the answer's Jacobian, residuals and aux
    keeps_evaluation: ClassVar[bool] = True

    @property
    def adjoint(self):
        """Forward-mode derivatives through the ODE solve (the Jacobian's columns)."""
        return diffrax.ForwardMode()

    def optimistix_solver(self, budget=None, tolerances=None):
        """The solver, within ``budget`` evaluations (an integer array, at most
        ``max_iterations``; None: ``max_iterations``) to ``tolerances`` (an array ``(ftol,
        xtol)``; None: the settings'). Both may be traced."""
        from ._levenberg_marquardt import LevenbergMarquardtSolver

        ftol, xtol = (self.ftol, self.xtol) if tolerances is None else tolerances
        limit = self.max_iterations
        return LevenbergMarquardtSolver(
            ftol=ftol,
            xtol=xtol,
            damping0=self.damping0,
            gtol=self.gtol,
            max_evaluations=limit if budget is None else jnp.minimum(budget, limit),
        )


class OptimistixLevenbergMarquardt(Module):
    """Levenberg–Marquardt (optimistix) with forward-mode Jacobians.

    Attributes:
        max_iterations: steps allowed per start.
        rtol, atol: optimistix's Cauchy test on the scaled unknowns and the cost.
    """

    max_iterations: int = field(static=True, default=40)
    # On the scaled unknowns (O(1)) and the cost (chi^2, O(n)): far below one standard error.
    rtol: float = field(static=True, default=1e-4)
    atol: float = field(static=True, default=1e-4)

    name: ClassVar[str] = "optimistix-lm"
    keeps_evaluation: ClassVar[bool] = False  # the caller evaluates the answer

    @property
    def adjoint(self):
        """Forward-mode derivatives through the ODE solve, for ``jax.linearize``."""
        return diffrax.ForwardMode()

    def optimistix_solver(self, budget=None, tolerances=None):
        """``optimistix.LevenbergMarquardt`` (its own limit and tolerances: ``budget`` and
        ``tolerances`` are not used)."""
        return optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol)


class LBFGS(Module):
    """optax's L-BFGS on the cost, reverse-mode gradients.

    Attributes:
        max_iterations: iterations allowed per start.
        gtol: stop when the gradient's norm falls below ``gtol * (1 + cost)``.
        ftol: or when the cost changes by less than ``ftol`` of itself in one iteration.
    """

    max_iterations: int = field(static=True, default=60)
    gtol: float = field(static=True, default=1e-6)
    ftol: float = field(static=True, default=1e-12)

    name: ClassVar[str] = "lbfgs"
    keeps_evaluation: ClassVar[bool] = False  # the caller evaluates the answer

    @property
    def adjoint(self):
        """Reverse-mode derivatives through the ODE solve (the cost's gradient)."""
        return diffrax.RecursiveCheckpointAdjoint()

    def optimistix_solver(self, budget=None, tolerances=None):
        """:class:`~._lbfgs.OptaxLBFGS` (its own limit and tolerances: ``budget`` and
        ``tolerances`` are not used)."""
        from ._lbfgs import OptaxLBFGS

        return OptaxLBFGS(gtol=self.gtol, ftol=self.ftol)


SOLVERS = dict(zip(SOLVER_NAMES, (LevenbergMarquardt, OptimistixLevenbergMarquardt, LBFGS)))


def least_squares(
    solver,
    theta0: Float[Array, " k"],
    residual_fn: Callable,
    evaluation: Callable | None = None,
    budget=None,
    tolerances=None,
) -> Outcome:
    """Minimise ``1/2 |residual_fn(theta)|^2`` from ``theta0`` with ``solver``'s optimistix
    solver (``optimistix.least_squares``; jit-able and vmap-able: one start a call).

    Arguments:
        solver: :class:`LevenbergMarquardt`, :class:`OptimistixLevenbergMarquardt` or
            :class:`LBFGS`.
        theta0: ``(k,)`` the start (scaled unknowns, O(1) entries).
        residual_fn: ``theta -> (m,)`` residuals, differentiable the way ``solver.adjoint``
            says (what solvers that differentiate it themselves minimise).
        evaluation: ``theta -> (jacobian (m, k), residuals (m,), aux)`` computed together, for
            a problem that knows a cheaper way than ``jax.jacfwd``; what a solver that keeps
            its evaluation minimises instead (``residual_fn`` is then not called). None:
            ``jax.jacfwd`` of ``residual_fn``, aux None.
        budget, tolerances: as :meth:`LevenbergMarquardt.optimistix_solver` takes them (other
            solvers run to their own limit and tolerances); may be traced.

    Returns:
        An :class:`Outcome`.
    """
    takes_evaluation = solver.keeps_evaluation and evaluation is not None
    if takes_evaluation:

        def fn(theta, _):
            jacobian, residuals, aux = evaluation(theta)
            return residuals, (jacobian, aux)

    else:

        def fn(theta, _):
            return residual_fn(theta), None

    solution = optx.least_squares(
        fn,
        solver.optimistix_solver(budget, tolerances),
        theta0,
        options={"jac": "aux" if takes_evaluation else "fwd"},
        has_aux=True,
        max_steps=solver.max_iterations,
        throw=False,
    )
    kept = None
    if solver.keeps_evaluation:
        aux = solution.aux[1] if takes_evaluation else solution.aux
        kept = (solution.stats["jacobian"], solution.stats["residuals"], aux)
    return Outcome(solution.value, solution.stats["num_steps"], solution.result, kept)
