"""Stability maps by batched simulation: which spins and tilts keep the gyroscope up."""

from .._runtime.lazy import lazy_names

# Public name -> the module that defines it (loaded on first use).
_NAMES = {
    "analytic_on_grid": "._sweep",
    "axial_momentum": "._analytic",
    "AXIS_NAMES": "._grid",
    "axisymmetry_defect": "._analytic",
    "batch_inputs": "._grid",
    "batch_mesh": "._shard",
    "elliptic_f": "._analytic",
    "heavy_top": "._analytic",
    "HeavyTop": "._analytic",
    "initialize_distributed": "._shard",
    "make_axis": "._grid",
    "make_settings": "._solve",
    "maxwell_klein_rotor_spin": "._analytic",
    "parse_axis": "._grid",
    "plan_chunk": "._sweep",
    "plot_sweep": "._plot",
    "PointSummary": "._solve",
    "run_sweep": "._sweep",
    "sharded_solver": "._shard",
    "sleeping_top_margin": "._analytic",
    "solve_point": "._solve",
    "solve_points": "._solve",
    "SolveSettings": "._solve",
    "sweep_figure": "._plot",
    "sweep_vector_field": "._solve",
    "SweepAxis": "._grid",
    "SweepGrid": "._grid",
    "SweepResult": "._result",
    "transverse_inertia": "._analytic",
    "write_result_files": "._result",
}
__getattr__, __dir__ = lazy_names(__name__, _NAMES)
__all__ = sorted(_NAMES)
