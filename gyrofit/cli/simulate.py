"""``gyrofit simulate``: integrate one initial state and write the trajectory as CSV."""

from __future__ import annotations

import argparse

import numpy as np

from .._constants import DEFAULT_ATOL, DEFAULT_RTOL
from .._errors import InputError
from .._runtime.io import check_writable, write_csv
from ._common import (
    add_state_arguments,
    check_output_times,
    initial_state,
    output_times,
    params_from_args,
    positive_float,
)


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
    check_writable(args.out)  # before the work, so a bad path fails fast and writes nothing
    from ..model._simulate import simulate, summarize, trajectory_dict

    x0, label = initial_state(args)
    params = params_from_args(args)
    ts = output_times(args.t_end, args.dt)
    traj = simulate(x0, ts, params, rtol=args.rtol, atol=args.atol)
    write_csv(args.out, trajectory_dict(traj))
    print(format_summary(label, summarize(traj)))
    print(f"wrote {len(np.asarray(traj.ts))} rows to {args.out}")
    return 0
