"""Experiment: estimate bearing friction from a long video where precession speeds up as the \
rotor slows.

The study names friction as its main discrepancy, growing with time. Bearing friction alone only
moves spin from the rotor to the frame (the axial momentum is conserved, so the precession keeps
its rate); it is the ball joint's friction that drains the axial momentum, and then the
precession speeds up as the rotor slows. Here a 30 s top-view recording is rendered with both,
extracted with OpenCV, and fitted twice: with the frictionless model (the study's) and with
``bearing_damping`` and ``pivot_damping`` as extra unknowns. Prints both fits against the truth
and writes their plots.

    python experiments/fit_dissipation.py [--out experiments/out/dissipation] [--seconds 30]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import time

import gyrofit
import gyrofit.render as gr
from gyrofit import fit as gf
from gyrofit.vision import extract

BEARING_DAMPING = 2.7e-7  # N m s: the rotor loses ~25% of its spin in 30 s ...
PIVOT_DAMPING = 1e-5  # N m s: ... because the ball joint drains what the bearing passes on
TRUTH = [1.0, math.radians(4.0), 0.5, 0.0, 0.0, 0.0, 4.0, 400.0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/out/dissipation")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--fps", type=float, default=15.0)
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = gyrofit.load_params().replace(
        bearing_damping=BEARING_DAMPING, pivot_damping=PIVOT_DAMPING
    )
    video = out / "friction_top.mp4"
    # A real camera's noise and compression, with a short exposure (a few sub-frames) to keep
    # a 450-frame render quick.
    recording = dataclasses.replace(gr.RECORDING, max_subframes=6)
    start = time.perf_counter()
    gr.make_shot(
        TRUTH,
        params=params,
        view="top",
        fps=args.fps,
        t_end=args.seconds,
        recording=recording,
        seed=11,
    ).write(video)
    print(f"rendered {video} in {time.perf_counter() - start:.0f} s")
    observations = extract(video, params=params)
    data = observations

    frictionless = gyrofit.load_params()
    report = {
        "truth": {
            "beta": TRUTH[1],
            "gamma_dot": TRUTH[6],
            "delta_dot": TRUTH[7],
            "bearing_damping": BEARING_DAMPING,
            "pivot_damping": PIVOT_DAMPING,
        }
    }
    for label, names in (
        ("frictionless", gf.DEFAULT_FIT),
        ("with_friction", gf.DEFAULT_FIT + ("bearing_damping", "pivot_damping")),
    ):
        result = gf.fit(data, frictionless, fit_names=names, progress=False)
        gf.write_fit_outputs(result, out / label)
        report[label] = {
            "fitted": result.fitted,
            "stderr": result.stderr,
            "rmse_deg": result.rmse_deg,
            "converged": result.converged,
            "reason": result.reason,
        }
        values = ", ".join(f"{n} = {result.fitted[n]:.5g} ± {result.stderr[n]:.2g}" for n in names)
        print(
            f"{label:>22}: {values}; alpha RMS {result.rmse_deg['alpha']:.3f} deg, "
            f"converged {result.converged}"
        )
    (out / "dissipation.json").write_text(json.dumps(report, indent=2))
    for name, truth in (("bearing_damping", BEARING_DAMPING), ("pivot_damping", PIVOT_DAMPING)):
        fitted = report["with_friction"]["fitted"][name]
        print(
            f"{name}: fitted {fitted:.3g} N m s, truth {truth:.3g} "
            f"({100 * (fitted / truth - 1):+.1f}%)"
        )


if __name__ == "__main__":
    main()
