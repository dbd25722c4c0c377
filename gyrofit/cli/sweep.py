"""``gyrofit sweep``: map which spins and tilts keep the gyroscope up (batched, sharded
simulation)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import textwrap

from .._errors import InputError
from ..quantities import split_axis_spec
from ._common import (
    add_state_arguments,
    import_in_background,
    initial_state,
    params_from_args,
    positive_float,
    positive_int,
)

EPILOG = """\
axis names (NAME in --x/--y; angles in DEGREES, rates in rad/s, parameters in SI):
  alpha beta gamma delta                 the study's angles (deg)
  alpha_dot beta_dot gamma_dot delta_dot their rates (rad/s)
  L_m m_frame_kg m_rotor_kg g_mps2       pivot-to-centre distance, masses, gravity
  I_frame_xx_kgm2 .. I_frame_zz_kgm2     frame's principal inertia about G
  I_rotor_xx_kgm2 .. I_rotor_zz_kgm2     rotor's principal inertia about G
  bearing_damping_Nms pivot_damping_Nms  friction coefficients

examples:
  gyrofit sweep --preset ccw_top --x delta_dot:50:600:128 --y beta:0:45:64 --out maps/
  gyrofit sweep --preset ccw_top --x delta_dot:-600:600:96 --y gamma_dot:-20:20:48 --out signs/

multi-host: run one process per host with JAX_COORDINATOR_ADDRESS=host:port, JAX_NUM_PROCESSES
and JAX_PROCESS_ID set (or under SLURM / Open MPI); process 0 writes the files.
"""


def axis_spec(text: str) -> str:
    """An axis spec, checked while parsing (the sweep itself builds the axis)."""
    try:
        split_axis_spec(text)
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="stability map: simulate a grid of initial states or parameters (CSV, NPZ, PNG)",
        description=textwrap.fill(
            "Simulate every point of a 1-D or 2-D grid over entries of the initial state or of the "
            "parameters (the rest fixed from --preset or --ic) until the gyroscope falls (beta "
            "reaches --fall-deg) or --t-end, batched with jax.vmap and sharded over all devices. "
            "Writes sweep.csv (one row per point: the swept variables, fell, t_fall, max_beta_deg, "
            "min_beta_deg, nutation_amplitude_deg, mean_precession_rate, ...), sweep.npz (axes and "
            "metric grids), sweep.json (settings) and heatmap.png (with the heavy-top "
            "turning-point boundary and the Maxwell-Klein sleeping-top bound) into --out.",
            width=92,
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_state_arguments(parser)
    parser.add_argument(
        "--x",
        required=True,
        type=axis_spec,
        metavar="NAME:START:STOP:N",
        help="first axis, e.g. delta_dot:50:600:128",
    )
    parser.add_argument(
        "--y", type=axis_spec, metavar="NAME:START:STOP:N", help="second axis, e.g. beta:0:45:64"
    )
    parser.add_argument(
        "--t-end",
        type=positive_float,
        default=7.0,
        metavar="S",
        help="simulated span, s (default 7, as in the study)",
    )
    parser.add_argument(
        "--fall-deg",
        type=positive_float,
        default=60.0,
        metavar="DEG",
        help="tilt beta that counts as fallen, degrees (default 60)",
    )
    parser.add_argument(
        "--rtol",
        type=positive_float,
        default=1e-7,
        help="relative tolerance (default 1e-7: plenty for a map)",
    )
    parser.add_argument(
        "--atol", type=positive_float, default=1e-7, help="absolute tolerance (default 1e-7)"
    )
    parser.add_argument(
        "--max-steps",
        type=positive_int,
        default=50_000,
        metavar="N",
        help="solver step budget per point (default 50000)",
    )
    parser.add_argument(
        "--chunk",
        type=positive_int,
        metavar="N",
        help="points per batched solve (default: by device type and --max-memory-mb)",
    )
    parser.add_argument(
        "--max-memory-mb",
        type=positive_float,
        default=1024.0,
        metavar="MB",
        help="device memory one chunk may use, all devices together (default 1024)",
    )
    parser.add_argument(
        "--cpu-devices",
        type=positive_int,
        metavar="N",
        help="split the CPU into N JAX devices and shard over them (e.g. the core "
        "count; default: JAX's single CPU device)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder (created if missing; its parent must exist)",
    )
    parser.set_defaults(func=run)


def _split_cpu(n: int) -> None:
    """Ask XLA for ``n`` CPU devices; only possible before a JAX backend starts."""
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        raise InputError("--cpu-devices must take effect before JAX starts, and it already has")
    flags = [
        f
        for f in os.environ.get("XLA_FLAGS", "").split()
        if not f.startswith("--xla_force_host_platform_device_count")
    ]
    os.environ["XLA_FLAGS"] = " ".join(flags + [f"--xla_force_host_platform_device_count={n}"])


def run(args: argparse.Namespace) -> int:
    # Both must happen before anything touches a JAX backend.
    if args.cpu_devices:
        _split_cpu(args.cpu_devices)
    from ..sweep import initialize_distributed

    initialize_distributed()
    import jax

    from .._runtime.io import check_output_folder, check_writable
    from ..sweep import SweepGrid, parse_axis, run_sweep, write_result_files
    from ..sweep._plot import plot_sweep

    x_axis = parse_axis(args.x)
    y_axis = parse_axis(args.y) if args.y else None
    grid = SweepGrid(x_axis, y_axis)
    if not args.fall_deg < 180:
        raise InputError(f"--fall-deg {args.fall_deg:g} must be below 180")
    out = check_output_folder(args.out)
    x0, label = initial_state(args)
    params = params_from_args(args)
    writer = jax.process_index() == 0
    created = writer and not out.exists()
    try:
        if writer:
            out.mkdir(exist_ok=True)
            for name in ("sweep.csv", "sweep.npz", "sweep.json", "heatmap.png"):
                check_writable(out / name)  # before the work: a bad folder fails fast
        # the plot's library loads while the sweep computes (XLA releases the GIL)
        plotting = import_in_background(
            "matplotlib.figure", "matplotlib.backends.backend_agg", "matplotlib.colors"
        )
        try:
            result = run_sweep(
                grid,
                x0,
                params,
                t_end=args.t_end,
                fall_deg=args.fall_deg,
                rtol=args.rtol,
                atol=args.atol,
                max_steps=args.max_steps,
                chunk_size=args.chunk,
                memory_limit_mb=args.max_memory_mb,
                progress=not args.no_progress,
                label=label,
            )
        finally:
            plotting.join()
        if not writer:
            return 0
        paths = write_result_files(result, out)
        png = plot_sweep(result, out / "heatmap.png")
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # leave nothing behind, not even the empty folder
        raise
    n_fell = int(result.fell.sum())
    n_failed = int((~result["success"]).sum())
    rate = grid.size / result.elapsed_s if result.elapsed_s > 0 else math.nan
    print(
        f"{label}: {grid.size} points, {n_fell} fell (beta >= {args.fall_deg:g} deg within "
        f"{args.t_end:g} s), {grid.size - n_fell} stayed up; {result.elapsed_s:.1f} s on "
        f"{result.n_devices} device(s) ({rate:.0f} points/s, compilation included)"
    )
    if result.analytic is not None:
        agree = float((result.analytic["fell"] == result.fell).mean())
        note = f" ({result.analytic_note})" if result.analytic_note else ""
        print(f"heavy-top prediction agrees at {100 * agree:.1f}% of points{note}")
    if n_failed:
        print(
            f"gyrofit sweep: warning: the solver failed at {n_failed} point(s) (success = false, "
            "metrics empty); raise --max-steps or loosen --rtol/--atol",
            file=sys.stderr,
        )
    print(f"wrote {paths['csv']}, {paths['npz']}, {paths['json']}, {png}")
    return 0
