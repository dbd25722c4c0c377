"""``gyrofit simulate``: integrate one initial state and write the trajectory as CSV."""

from __future__ import annotations

import argparse
import math

import numpy as np
from tqdm.auto import tqdm

from .._constants import DEFAULT_ATOL, DEFAULT_RTOL
from .._errors import InputError
from .._runtime.io import check_writable, write_csv_chunks
from ._common import (
    add_state_arguments,
    check_output_times,
    initial_state,
    output_times,
    params_from_args,
    positive_float,
    positive_int,
)

# (the simulation's own constants, without importing JAX to build the parser)
DEFAULT_MAX_STEPS = 100_000
SPAN_S = 60.0
CSV_ROW_BYTES = 170  # a row of nine numbers at 12 significant digits
MAX_CSV_BYTES = 2e9


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="simulate the gyroscope and write its trajectory (CSV)",
        description="Integrate the study's Newton-Euler equations from an initial state and "
        "write t,alpha,...,delta_dot (SI, radians) at every output time from 0 to --t-end.",
    )
    add_state_arguments(parser)
    parser.add_argument(
        "--t-end",
        type=positive_float,
        default=7.0,
        metavar="S",
        help="end time, s (default 7, as in the study)",
    )
    parser.add_argument(
        "--dt",
        type=positive_float,
        default=0.03,
        metavar="S",
        help="output spacing, s (default 0.03, the study's step)",
    )
    parser.add_argument(
        "--rtol",
        type=positive_float,
        default=DEFAULT_RTOL,
        help=f"relative tolerance (default {DEFAULT_RTOL:g})",
    )
    parser.add_argument(
        "--atol",
        type=positive_float,
        default=DEFAULT_ATOL,
        help=f"absolute tolerance (default {DEFAULT_ATOL:g})",
    )
    parser.add_argument(
        "--max-steps",
        type=positive_int,
        default=DEFAULT_MAX_STEPS,
        metavar="N",
        help=f"the solver's step budget for each {SPAN_S:g} s of simulated time (default "
        f"{DEFAULT_MAX_STEPS:,}); a long --t-end is simulated and written span by span",
    )
    parser.add_argument("--out", required=True, metavar="CSV", help="trajectory CSV to write")
    parser.set_defaults(func=run)


def format_summary(label: str, summary: dict) -> str:
    return (
        f"{label}: mean precession rate {summary['mean_precession_rate']:+.4f} rad/s, "
        f"beta {summary['beta_min_deg']:.3f}..{summary['beta_max_deg']:.3f} deg, "
        f"energy drift {summary['energy_drift']:.1e} (relative), {summary['num_steps']} steps"
    )


def run(args: argparse.Namespace) -> int:
    # The arguments are checked before JAX loads: a bad one answers at once.
    if args.preset and args.degrees:
        raise InputError("--degrees applies to --ic only, not to --preset")
    check_output_times(args.t_end, args.dt)
    rows = math.floor(args.t_end / args.dt + 1e-9) + 1
    if rows * CSV_ROW_BYTES > MAX_CSV_BYTES:
        raise InputError(
            f"--t-end {args.t_end:g} s at --dt {args.dt:g} s is {rows:,} rows (about "
            f"{rows * CSV_ROW_BYTES / 1e9:.1f} GB of CSV, more than {MAX_CSV_BYTES / 1e9:g} GB): "
            "choose a coarser --dt or a shorter --t-end"
        )
    check_writable(args.out)  # before the work, so a bad path fails fast and writes nothing
    from ..model._simulate import RunningSummary, simulate_in_spans, trajectory_dict

    x0, label = initial_state(args)
    params = params_from_args(args)
    ts = np.asarray(output_times(args.t_end, args.dt))
    spans = simulate_in_spans(
        x0, ts, params, span_s=SPAN_S, rtol=args.rtol, atol=args.atol, max_steps=args.max_steps
    )
    summary = RunningSummary()
    with tqdm(  # (in seconds simulated; a run within one span shows none)
        total=round(float(ts[-1])),
        desc="simulate",
        unit="s",
        disable=args.t_end <= SPAN_S,
        leave=False,
    ) as bar:

        def written():
            for traj in spans:
                summary.add(traj)
                bar.update(round(float(traj.ts[-1])) - bar.n)
                yield trajectory_dict(traj)

        rows = write_csv_chunks(args.out, written())
    print(format_summary(label, summary.result()))
    print(f"wrote {rows} rows to {args.out}")
    return 0
