"""``gyrofit demo``: the study's Stage 2, automated, on the four recordings in data/videos.

Each recording is extracted with OpenCV and fitted; the table sets the fitted initial conditions
(with standard errors) beside the study's hand-tuned Table 2.1 and the recordings' ground truth.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from .._constants import DEMO_FIT, PRESET_NAMES
from .._errors import InputError
from .._runtime.data import data_path
from .._runtime.io import check_output_folder

ROWS = (
    ("beta", "beta (deg)", math.degrees),
    ("alpha_dot", "alpha_dot (rad/s)", float),
    ("gamma_dot", "gamma_dot (rad/s)", float),
    ("delta_dot", "delta_dot (rad/s)", float),
)
INDEX = {"beta": 1, "alpha_dot": 4, "gamma_dot": 6, "delta_dot": 7}


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="extract and fit the study's four recordings; compare with Table 2.1",
        description="The study's Stage 2, automated: extract the angles from the four recordings "
        "in data/videos, fit beta, alpha_dot, gamma_dot and delta_dot, and print them with "
        "standard errors beside the study's Table 2.1 and the recordings' ground truth. Plots "
        "and fit.json files go to --out.",
    )
    parser.add_argument(
        "--out",
        default="gyrofit-demo",
        metavar="DIR",
        help="folder for the plots and fit.json files (default ./gyrofit-demo)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fit import fit_video, write_fit_outputs
    from ..model._params import load_params
    from ..model._presets import preset
    from ..recording import read_sidecar, sidecar_path

    out = check_output_folder(args.out)  # before the first fit: a bad folder fails at once
    params = load_params()
    rows, failed = [], []
    for name in PRESET_NAMES:
        video = data_path(f"videos/{name}.mp4")
        if not video.is_file():
            raise InputError(f"the demo recording {str(video)!r} is missing from the installation")
        print(f"{name}: extracting and fitting {video.name} ...", file=sys.stderr)
        result, _ = fit_video(video, params, fit_names=DEMO_FIT, progress=False)
        write_fit_outputs(result, out / name)
        truth = read_sidecar(sidecar_path(video)).truth[0]
        rows.append((name, result, np.asarray(preset(name)), truth))
        if not result.converged:
            failed.append(f"{name}: {result.reason}")

    header = (
        f"{'recording':<10} {'quantity':<18} {'fitted ± stderr':>22} {'Table 2.1':>10} "
        f"{'truth':>10}"
    )
    print(header)
    print("-" * len(header))
    for name, result, table, truth in rows:
        for key, label, to_unit in ROWS:
            value, err = to_unit(result.fitted[key]), result.stderr[key]
            err = math.degrees(err) if key == "beta" else err
            print(
                f"{name:<10} {label:<18} {value:>12.4f} ± {err:<7.2g} "
                f"{to_unit(table[INDEX[key]]):>10.4f} {to_unit(truth[INDEX[key]]):>10.4f}"
            )
        if result.residual_kind == "pixels":
            rmse = ", ".join(f"{k} {v:.2f} px" for k, v in result.rmse_px.items())
        else:
            rmse = ", ".join(f"{k} {v:.2f}°" for k, v in result.rmse_deg.items())
        status = "converged" if result.converged else "NOT converged"
        print(f"{'':<10} {'residual RMS':<18} {rmse}; {status}")
    print(f"plots and fit.json files in {out}/")
    print(
        "note: alpha_dot and gamma_dot trade off (the data fix alpha_dot cos(beta) + gamma_dot, "
        "the frame's axial spin, much better than each); see README"
    )
    if failed:
        for line in failed:
            print(f"gyrofit demo: not converged: {line}", file=sys.stderr)
        return 3
    return 0
