"""A finished sweep and the files people use: ``sweep.csv``, ``sweep.npz``, ``sweep.json``.

``sweep.csv``: one row per grid point (``y`` outer, ``x`` inner): the swept variables by their
names in SI (radians for angles, like ``gyrofit simulate``'s CSV) plus ``<angle>_deg`` for angle
axes, then ``fell`` (true/false), ``t_fall`` (s; empty when it did not fall), ``max_beta_deg``,
``min_beta_deg``, ``nutation_amplitude_deg``, ``mean_precession_rate`` (rad/s), ``num_steps``,
``success``; with the analytic columns ``analytic_fell``, ``analytic_t_fall``,
``analytic_max_beta_deg`` when the analytic model applies.

``sweep.npz``: ``x`` and ``x_name`` (and ``y``, ``y_name``) in the spec's units (degrees for
angles), ``x_si``/``y_si``, every metric as a grid of shape ``(nx,)`` or ``(ny, nx)``
(``grid[i, j]`` at ``y[i], x[j]``) in the CSV's units, and ``metadata`` (the JSON document as a
string).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any

import numpy as np

from .._runtime.io import atomic_path, write_csv, write_json
from ..model._params import GyroParams
from ..quantities import STATE_NAMES
from ._grid import SweepGrid

# metric -> (CSV / npz name, conversion from SI)
_COLUMNS = {
    "fell": ("fell", None),
    "t_fall": ("t_fall", None),
    "max_beta": ("max_beta_deg", np.degrees),
    "min_beta": ("min_beta_deg", np.degrees),
    "nutation_amplitude": ("nutation_amplitude_deg", np.degrees),
    "mean_precession_rate": ("mean_precession_rate", None),
    "num_steps": ("num_steps", None),
    "success": ("success", None),
}
ANALYTIC_COLUMNS = {
    "fell": ("analytic_fell", None),
    "t_fall": ("analytic_t_fall", None),
    "beta_max": ("analytic_max_beta_deg", np.degrees),
}


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes:
        grid: the swept axes.
        metrics: :class:`PointSummary` field -> array of ``grid.shape`` in SI (rad, s, rad/s).
        x0: the base initial state (SI); swept entries are overridden per point.
        params: the base parameters.
        t_end: simulated span, s.
        fall_angle: rad.
        rtol, atol, max_steps: solver settings.
        label: where the base state came from (a preset's name or ``ic``).
        n_devices, n_processes: how it ran.
        chunk_size: points per batched solve.
        elapsed_s: wall time of the solves (compilation included).
        analytic: :class:`HeavyTop` fields on the grid (``fell``, ``t_fall``, ``beta_max``, ...)
            when the analytic model applies, else ``None``.
        analytic_note: why it applies only approximately, or not at all (empty when exact).
    """

    grid: SweepGrid
    metrics: dict[str, np.ndarray]
    x0: np.ndarray
    params: GyroParams
    t_end: float
    fall_angle: float
    rtol: float
    atol: float
    max_steps: int
    label: str = "ic"
    n_devices: int = 1
    n_processes: int = 1
    chunk_size: int = 0
    elapsed_s: float = math.nan
    analytic: dict[str, np.ndarray] | None = None
    analytic_note: str = ""

    def __getitem__(self, name: str) -> np.ndarray:
        return self.metrics[name]

    @property
    def fell(self) -> np.ndarray:
        return self.metrics["fell"]

    def csv_columns(self) -> dict[str, np.ndarray]:
        """The CSV's columns, one entry per grid point (``y`` outer, ``x`` inner)."""
        values = self.grid.point_values()
        columns: dict[str, np.ndarray] = {}
        for k, axis in enumerate(self.grid.axes):
            columns[axis.name] = values[:, k]
            if axis.is_angle:
                columns[f"{axis.name}_deg"] = np.degrees(values[:, k])
        for name, (column, convert) in _COLUMNS.items():
            flat = self.metrics[name].reshape(-1)
            columns[column] = convert(flat) if convert else flat
        if self.analytic is not None:
            for name, (column, convert) in ANALYTIC_COLUMNS.items():
                flat = np.asarray(self.analytic[name]).reshape(-1)
                if name == "t_fall":
                    flat = np.where(np.isfinite(flat), flat, np.nan)
                columns[column] = convert(flat) if convert else flat
        return columns

    def metadata(self) -> dict[str, Any]:
        """Settings and provenance for ``sweep.json``."""
        axes = {}
        for key, axis in zip(("x", "y"), self.grid.axes):
            axes[key] = {
                "name": axis.name,
                "unit": axis.unit,
                "start": float(axis.spec_values[0]),
                "stop": float(axis.spec_values[-1]),
                "n": len(axis),
            }
        n_fell = int(np.sum(self.fell))
        return {
            "axes": axes,
            "base_state": {"label": self.label, **dict(zip(STATE_NAMES, map(float, self.x0)))},
            "params": self.params.as_dict(),
            "t_end_s": self.t_end,
            "fall_angle_deg": math.degrees(self.fall_angle),
            "rtol": self.rtol,
            "atol": self.atol,
            "max_steps": self.max_steps,
            "points": self.grid.size,
            "fell": n_fell,
            "failed": int(np.sum(~self.metrics["success"])),
            "devices": self.n_devices,
            "processes": self.n_processes,
            "chunk_size": self.chunk_size,
            "elapsed_s": self.elapsed_s,
            "analytic": (self.analytic_note or "not computed")
            if self.analytic is None
            else (self.analytic_note or "exact"),
        }

    def npz_arrays(self) -> dict[str, np.ndarray]:
        arrays: dict[str, np.ndarray] = {}
        for key, axis in zip(("x", "y"), self.grid.axes):
            arrays[key] = axis.spec_values
            arrays[f"{key}_si"] = axis.values
            arrays[f"{key}_name"] = np.asarray(axis.name)
            arrays[f"{key}_unit"] = np.asarray(axis.unit)
        for name, (column, convert) in _COLUMNS.items():
            grid = self.metrics[name]
            arrays[column] = convert(grid) if convert else grid
        if self.analytic is not None:
            for name, (column, convert) in ANALYTIC_COLUMNS.items():
                grid = np.asarray(self.analytic[name])
                arrays[column] = convert(grid) if convert else grid
        arrays["metadata"] = np.asarray(json.dumps(self.metadata(), default=float))
        return arrays


def write_npz(path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed`` through a temporary name (nothing left behind on failure)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def write_result_files(result: SweepResult, out_dir) -> dict[str, pathlib.Path]:
    """Write ``sweep.csv``, ``sweep.npz`` and ``sweep.json`` into ``out_dir`` (which must exist)."""
    out_dir = pathlib.Path(out_dir)
    paths = {
        "csv": out_dir / "sweep.csv",
        "npz": out_dir / "sweep.npz",
        "json": out_dir / "sweep.json",
    }
    write_csv(paths["csv"], result.csv_columns())
    write_npz(paths["npz"], result.npz_arrays())
    write_json(paths["json"], result.metadata())
    return paths
