"""Run a sweep: plan memory-bounded chunks, solve them (sharded), collect the metric grids."""

from __future__ import annotations

import math
import os
import sys
import time

import jax
import numpy as np
from tqdm.auto import tqdm

from .._errors import InputError
from .._runtime.programs import announcing_new_programs
from ..model._params import GyroParams, load_params
from ._analytic import (
    axial_momentum,
    axisymmetry_defect,
    heavy_top,
    is_frictionless,
    transverse_inertia,
)
from ._grid import SweepGrid, batch_inputs, check_grid_params
from ._result import SweepResult
from ._shard import batch_mesh, gather, sharded_solver, solve_sharded
from ._solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    METRIC_NAMES,
    make_settings,
    solve_points_program,
)

DEFAULT_MEMORY_LIMIT_MB = 1024.0  # device memory one chunk may use, all devices together
# the progress bar while a first run makes the sweep's program (as the fit's)
COMPILING = "compiling the sweep (a first run only: kept for the next)"

# Points per device and chunk: enough to fill the vector units; more only delays the progress bar.
_PER_DEVICE_CHUNK = {"cpu": 512, "gpu": 16384, "tpu": 16384}
# Device memory of one point in a chunk, generously: XLA's memory analysis of the CPU program gives
# ~4.7 kB (state, Dopri8's stages, dense info of the step and of the event's step, root find).
DEVICE_BYTES_PER_POINT = 16 * 1024
_HOST_BYTES_PER_POINT = 1024  # inputs, metric grids, CSV text: what the host keeps per point
AXISYMMETRY_TOL = 1e-9


def host_memory_bytes() -> int:
    """Memory available to this process (``MemAvailable``, else physical memory)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def plan_chunk(
    n_points: int,
    n_devices: int,
    *,
    memory_limit_mb: float = DEFAULT_MEMORY_LIMIT_MB,
    chunk_size: int | None = None,
    platform: str = "cpu",
) -> int:
    """Points per batched solve: a multiple of ``n_devices`` within the memory limit.

    Raises:
        InputError: the grid's results would not fit in host memory, or one point per device
            would not fit in ``memory_limit_mb``.
    """
    host_need = n_points * _HOST_BYTES_PER_POINT
    host_have = host_memory_bytes()
    if host_need > host_have // 2:
        raise InputError(
            f"a grid of {n_points} points needs about {host_need / 2**30:.1f} GiB on the host "
            f"for its results, more than half the {host_have / 2**30:.1f} GiB available; "
            "use fewer points"
        )
    if not (math.isfinite(memory_limit_mb) and memory_limit_mb > 0):
        raise InputError(f"memory limit {memory_limit_mb!r} MiB must be a positive number")
    fits = int(memory_limit_mb * 2**20 // DEVICE_BYTES_PER_POINT)
    if fits < n_devices:
        raise InputError(
            f"the memory limit of {memory_limit_mb:g} MiB holds {fits} point(s), "
            f"fewer than one per device ({n_devices} devices at about "
            f"{DEVICE_BYTES_PER_POINT // 1024} KiB a point); "
            "raise it"
        )
    if chunk_size is not None:
        if chunk_size < 1:
            raise InputError(f"chunk size {chunk_size} must be >= 1")
        wanted = chunk_size
    else:
        wanted = _PER_DEVICE_CHUNK.get(platform, 512) * n_devices
    # Never more than the grid needs (rounded up to whole devices), never over the memory limit.
    needed = math.ceil(n_points / n_devices) * n_devices
    chunk = min(wanted, fits, needed)
    return max(n_devices, (chunk // n_devices) * n_devices)


def run_sweep(
    grid: SweepGrid,
    x0,
    params: GyroParams | None = None,
    *,
    t_end: float = 7.0,
    fall_deg: float = 60.0,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int = DEFAULT_MAX_STEPS,
    chunk_size: int | None = None,
    memory_limit_mb: float = DEFAULT_MEMORY_LIMIT_MB,
    devices=None,
    progress: bool = True,
    label: str = "ic",
    analytic: bool = True,
) -> SweepResult:
    """Simulate every grid point until it falls or ``t_end`` and summarise each.

    Arguments:
        grid: the swept axes (:func:`parse_axis`, :class:`SweepGrid`).
        x0: the base initial state (SI: radians, rad/s); swept entries are set per point.
        params: the base gyroscope (default :func:`gyrofit.load_params`).
        t_end: simulated span, s.
        fall_deg: the tilt beta that counts as fallen, degrees (0 < fall_deg < 180).
        rtol, atol: step-size tolerances (1e-7 keeps t_fall within ~1e-6 s and max_beta within
            ~1e-3 deg of the core's 1e-9 solve: plenty for a map).
        max_steps: solver step budget per point.
        chunk_size: points per batched solve (default: by platform and memory limit).
        memory_limit_mb: device memory one chunk may use (all devices together), MiB.
        devices: devices to shard over (default all; a single device runs unsharded).
        progress: show a progress bar over chunks (on process 0).
        label: the base state's name, for the metadata.
        analytic: also evaluate the heavy-top prediction on the grid when it applies.

    Returns:
        A :class:`SweepResult`.

    Raises:
        InputError: a bad setting, or a grid too large for memory.
        ParamsError: an unphysical parameter value on the grid.
    """
    params = load_params() if params is None else params
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (8,) or not np.all(np.isfinite(x0)):
        raise InputError(f"the base state must be 8 finite numbers, got {x0.tolist()}")
    for name, value in (("t_end", t_end), ("rtol", rtol), ("atol", atol)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"{name} = {value!r} must be a positive number")
    if not (math.isfinite(fall_deg) and 0 < fall_deg < 180):
        raise InputError(f"fall angle {fall_deg!r} deg must lie strictly between 0 and 180")
    if max_steps < 1:
        raise InputError(f"max_steps = {max_steps} must be >= 1")
    check_grid_params(grid, params)
    fall_angle = math.radians(fall_deg)
    settings = make_settings(t_end, fall_angle, rtol=rtol, atol=atol, max_steps=max_steps)

    devices = jax.devices() if devices is None else list(devices)
    n_devices = len(devices)
    chunk = plan_chunk(
        grid.size,
        n_devices,
        memory_limit_mb=memory_limit_mb,
        chunk_size=chunk_size,
        platform=devices[0].platform,
    )
    if n_devices > 1:
        mesh = batch_mesh(devices)
        solver = sharded_solver(mesh)

        def solve(x0s, batch):
            return solve_sharded(solver, x0s, batch, settings, mesh)
    else:
        device = devices[0]

        def solve(x0s, batch):
            x0s, batch = jax.device_put((x0s, batch), device)  # (host arrays)
            return gather(solve_points_program(x0s, batch, settings))

    # A vmapped adaptive solve runs until its slowest member is done: batch points of similar
    # cost together (cost ~ fastest frequency x time until the fall), then put results back.
    all_values = grid.point_values()
    show = progress and jax.process_index() == 0
    if show and grid.size > chunk:  # (a long sweep says what it takes before it starts)
        tqdm.write(
            f"sweep: {grid.size:,} points in {math.ceil(grid.size / chunk):,} chunks of {chunk:,} "
            f"on {n_devices} device(s); results {results_bytes(grid.size) / 2**20:,.0f} MiB, "
            f"each chunk at most {memory_limit_mb:,.0f} MiB of device memory; the time to go "
            "follows the first chunk",
            file=sys.stderr,
        )
    # (the cost estimate in pieces: every parameter batched over a huge grid at once would
    # hold gigabytes before the first point is solved)
    costs = in_pieces(
        lambda values: estimated_cost(grid, values, x0, params, fall_angle, t_end),
        all_values,
        "sweep: ordering points" if show else None,
    )
    order = np.argsort(costs, kind="stable")
    flat = {name: None for name in METRIC_NAMES}
    started = time.perf_counter()
    bar = tqdm(
        total=grid.size,
        unit="pt",
        desc="sweep",
        disable=not show,
        dynamic_ncols=True,
    )
    made = []  # a first run's wait named while the program is made (traced, compiled), once

    def compiling(_name):
        made.append(True)
        bar.set_postfix_str(COMPILING)

    with bar, announcing_new_programs(compiling):
        for start in range(0, grid.size, chunk):
            indices = order[start : start + chunk]
            values = all_values[indices]
            real = len(values)
            if real < chunk:  # pad with the last point so that every chunk compiles alike
                values = np.concatenate([values, np.repeat(values[-1:], chunk - real, axis=0)])
            out = solve(*batch_inputs(grid.axes, values, x0, params))
            for name in METRIC_NAMES:
                part = np.asarray(getattr(out, name))[:real]
                if flat[name] is None:
                    flat[name] = np.empty(grid.size, dtype=part.dtype)
                flat[name][indices] = part
            bar.update(real)
            if made:
                bar.set_postfix_str("")
                made.clear()
    elapsed = time.perf_counter() - started
    metrics = {name: values.reshape(grid.shape) for name, values in flat.items()}

    analytic_grid, note = None, ""
    if analytic:
        analytic_grid, note = analytic_on_grid(grid, x0, params, fall_angle, t_end)
    return SweepResult(
        grid=grid,
        metrics=metrics,
        x0=x0,
        params=params,
        t_end=float(t_end),
        fall_angle=fall_angle,
        rtol=float(rtol),
        atol=float(atol),
        max_steps=int(max_steps),
        label=label,
        n_devices=n_devices,
        n_processes=jax.process_count(),
        chunk_size=chunk,
        elapsed_s=elapsed,
        analytic=analytic_grid,
        analytic_note=note,
    )


PIECE = 1 << 16  # points whose cost or heavy-top prediction is worked out at once


def in_pieces(fn, values, desc: str | None = None):
    """``fn(values)`` worked out ``PIECE`` rows at a time and joined (an array, or a tuple of
    arrays field by field): host memory bounded whatever the grid; with ``desc``, a progress
    bar where there are several pieces."""
    starts = range(0, len(values), PIECE)
    pieces = [
        fn(values[i : i + PIECE])
        for i in tqdm(starts, desc=desc, unit="piece", disable=desc is None or len(starts) < 2)
    ]
    if isinstance(pieces[0], tuple):
        return type(pieces[0])(*(np.concatenate(field) for field in zip(*pieces)))
    return np.concatenate(pieces)


def results_bytes(n_points: int) -> int:
    """The host memory a sweep's results take: every metric for every point (plus the order)."""
    return n_points * (8 * len(METRIC_NAMES) + 16)


def estimated_cost(
    grid: SweepGrid, values, x0, params: GyroParams, fall_angle: float, t_end: float
):
    """A proxy for each point's solver steps: its fastest frequency times its simulated span.

    The frequency is the largest of the nutation rate ``|L3| / I1``, the frame's angular speed and
    the pendulum rate ``sqrt(m g L / I1)``; the span is the heavy-top estimate of the time to fall
    (xx and yy moments averaged), or ``t_end``. Only the order matters.
    """
    x0s, batch = batch_inputs(grid.axes, values, np.asarray(x0), params)
    I1 = transverse_inertia(batch)
    m = np.asarray(batch.m_frame) + np.asarray(batch.m_rotor)
    pendulum = np.sqrt(np.abs(m * np.asarray(batch.g) * np.asarray(batch.L) / I1))
    frame_speed = np.sqrt(np.sum(x0s[:, 4:7] ** 2, axis=1))
    frequency = np.maximum.reduce([np.abs(axial_momentum(x0s, batch)) / I1, frame_speed, pendulum])
    span = np.full(len(values), float(t_end))
    if is_frictionless(batch):
        with np.errstate(all="ignore"):
            t_fall = heavy_top(x0s, batch, fall_angle, t_end).t_fall
        span = np.where(np.isfinite(t_fall), np.minimum(t_fall, t_end), span)
    cost = frequency * span
    return np.where(np.isfinite(cost), cost, np.inf)


def analytic_note(params: GyroParams) -> tuple[bool, str]:
    """Whether the heavy-top model applies to ``params`` and, if only approximately, why."""
    return _note(is_frictionless(params), axisymmetry_defect(params))


def _note(frictionless: bool, defect: float) -> tuple[bool, str]:
    if not frictionless:
        return False, "not applicable: friction (the heavy-top constants of motion decay)"
    if defect > AXISYMMETRY_TOL:
        return True, (
            f"approximate: x and y moments about O differ by {100 * defect:.1f}%, their mean used"
        )
    return True, ""


def analytic_on_grid(grid: SweepGrid, x0, params: GyroParams, fall_angle: float, t_end: float):
    """The heavy-top prediction at every grid point, or ``(None, reason)`` when it does not apply.

    Returns:
        ``({field: array of grid.shape}, note)``.
    """
    values = grid.point_values()
    frictionless, defect = True, 0.0  # over the grid, a piece at a time (memory)
    for i in range(0, len(values), PIECE):
        _, batch = batch_inputs(grid.axes, values[i : i + PIECE], np.asarray(x0), params)
        frictionless = frictionless and is_frictionless(batch)
        defect = max(defect, axisymmetry_defect(batch))
    applies, note = _note(frictionless, defect)
    if not applies:
        return None, note

    def predicted(piece):
        x0s, batch = batch_inputs(grid.axes, piece, np.asarray(x0), params)
        return heavy_top(x0s, batch, fall_angle, t_end)

    top = in_pieces(predicted, values)
    return {
        name: np.asarray(value).reshape(grid.shape) for name, value in top._asdict().items()
    }, note
