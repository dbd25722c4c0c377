"""Stability maps by batched simulation: which spins and tilts keep the gyroscope up."""

from ._analytic import (
    HeavyTop,
    axial_momentum,
    axisymmetry_defect,
    elliptic_f,
    heavy_top,
    maxwell_klein_rotor_spin,
    sleeping_top_margin,
    transverse_inertia,
)
from ._field import sweep_vector_field
from ._grid import AXIS_NAMES, SweepAxis, SweepGrid, batch_inputs, make_axis, parse_axis
from ._plot import plot_sweep, sweep_figure
from ._result import SweepResult, write_result_files
from ._shard import batch_mesh, initialize_distributed, sharded_solver
from ._solve import PointSummary, SolveSettings, make_settings, solve_point, solve_points
from ._sweep import analytic_on_grid, plan_chunk, run_sweep

__all__ = [
    "plot_sweep",
    "sweep_figure",
    "analytic_on_grid",
    "axial_momentum",
    "AXIS_NAMES",
    "axisymmetry_defect",
    "batch_inputs",
    "batch_mesh",
    "elliptic_f",
    "heavy_top",
    "HeavyTop",
    "initialize_distributed",
    "make_axis",
    "make_settings",
    "maxwell_klein_rotor_spin",
    "parse_axis",
    "plan_chunk",
    "PointSummary",
    "run_sweep",
    "sharded_solver",
    "sleeping_top_margin",
    "solve_point",
    "solve_points",
    "SolveSettings",
    "sweep_vector_field",
    "SweepAxis",
    "SweepGrid",
    "SweepResult",
    "transverse_inertia",
    "write_result_files",
]
