"""Fit accuracy on rendered recordings from initial conditions that are not in Table 2.1.

Each case is rendered as a lab recording (recording preset: motion blur, noise, compression,
camera shake; 640x480, 30 fps), its angles extracted with OpenCV (camera from the sidecar, whose
truth is never shown to the fit), and fitted with the defaults (beta0, gamma_dot0, delta_dot0;
alpha0 and gamma0 as nuisance unknowns; alpha_dot0 = beta_dot0 = 0, as every case is released).
The cases cover the three views, both spin directions, other tilts and spins, and gamma_dot and
delta_dot of opposite signs.

Goals (issue 5): delta_dot0 within 1%, beta0 within 0.3 deg, gamma_dot0 within 10% in the top
view with a ring marker; delta_dot0 and beta0 to the same bounds in the front and iso views.

    python experiments/fit_accuracy.py            # 8 recordings, about 5 minutes on 2 cores
    python experiments/fit_accuracy.py --only top_opposite
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib
import time

import numpy as np

import gyrofit
import gyrofit.render as gr
from gyrofit import fit as gf
from gyrofit.recording import sidecar_path

REPO = pathlib.Path(__file__).resolve().parent.parent
OUT = REPO / "experiments" / "out" / "fit_accuracy"

# name: (view, beta0 deg, gamma_dot0 rad/s, delta_dot0 rad/s); alpha0, gamma0 arbitrary.
CASES = {
    "top_ccw_b7": ("top", 7.0, 3.0, 300.0),
    "top_cw_b5": ("top", 5.0, -5.0, -450.0),
    "top_opposite": ("top", 9.0, -4.0, 280.0),
    "top_opposite_cw": ("top", 4.5, 6.0, -350.0),
    "front_ccw_b8": ("front", 8.0, 3.0, 350.0),
    "front_opposite_cw": ("front", 6.0, 4.0, -320.0),
    "iso_cw_b6": ("iso", 6.0, -5.0, -420.0),
    "iso_opposite": ("iso", 10.0, -2.0, 260.0),
}
T_END = 5.0
DELTA_DOT_REL, BETA_DEG, GAMMA_DOT_REL = 0.01, 0.3, 0.10


def truth_state(name: str) -> np.ndarray:
    view, beta_deg, gamma_dot, delta_dot = CASES[name]
    alpha0 = math.radians(37.0 * (1 + list(CASES).index(name)))  # spread the starting azimuths
    return np.array([alpha0, math.radians(beta_deg), 0.7, 0.0, 0.0, 0.0, gamma_dot, delta_dot])


def render(name: str, params) -> pathlib.Path:
    path = OUT / f"{name}.mp4"
    if path.exists() and sidecar_path(path).exists():
        return path
    # Fewer exposure sub-frames than the preset's 96 keep the renders quick; the markers on the
    # frame (not the rotor) are what the extractor sees, and they blur smoothly.
    recording = gr.RECORDING.replace(max_subframes=8)
    shot = gr.make_shot(
        truth_state(name),
        view=CASES[name][0],
        t_end=T_END,
        recording=recording,
        seed=5,
        params=params,
        source={"fit_accuracy": name},
    )
    shot.write(path, progress=True)
    return path


def evaluate(name: str, params) -> dict:
    view = CASES[name][0]
    truth = truth_state(name)
    path = render(name, params)
    start = time.perf_counter()
    result, _ = gf.fit_video(path, params, progress=False)
    seconds = time.perf_counter() - start
    gf.write_fit_outputs(result, OUT / name)
    row = {
        "case": name,
        "view": view,
        "converged": result.converged,
        "beta_deg_true": math.degrees(truth[1]),
        "beta_err_deg": math.degrees(result.fitted["beta"] - truth[1]),
        "gamma_dot_true": truth[6],
        "gamma_dot_rel_err": result.fitted["gamma_dot"] / truth[6] - 1,
        "delta_dot_true": truth[7],
        "delta_dot_rel_err": result.fitted["delta_dot"] / truth[7] - 1,
        "alpha_rmse_deg": result.rmse_deg.get("alpha", float("nan")),
        "seconds": seconds,
    }
    misses = []
    if not result.converged:
        misses.append(f"not converged ({result.reason})")
    if abs(row["delta_dot_rel_err"]) > DELTA_DOT_REL:
        misses.append("delta_dot")
    if abs(row["beta_err_deg"]) > BETA_DEG:
        misses.append("beta")
    if view == "top" and abs(row["gamma_dot_rel_err"]) > GAMMA_DOT_REL:
        misses.append("gamma_dot")
    row["misses"] = "; ".join(misses)
    print(
        f"{name:18s} {view:5s} beta {row['beta_err_deg']:+.3f} deg  "
        f"gamma_dot {100 * row['gamma_dot_rel_err']:+6.2f}%  "
        f"delta_dot {100 * row['delta_dot_rel_err']:+.3f}%  "
        f"alpha RMS {row['alpha_rmse_deg']:.2f} deg  "
        f"{seconds:5.1f} s  {'ok' if not misses else 'MISS: ' + row['misses']}",
        flush=True,
    )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--only", nargs="*", choices=list(CASES), help="cases to run")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    params = gyrofit.load_params()
    rows = [evaluate(name, params) for name in (args.only or CASES)]
    table = OUT / "fit_accuracy.csv"
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (OUT / "fit_accuracy.json").write_text(json.dumps(rows, indent=2))
    print(f"\nwrote {table}\n")
    print("| case | view | β0 true | β0 error | γ̇0 true | γ̇0 error | δ̇0 true | δ̇0 error | α RMS |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['view']} | {r['beta_deg_true']:.1f}° | {r['beta_err_deg']:+.3f}° "
            f"| {r['gamma_dot_true']:+.1f} | {100 * r['gamma_dot_rel_err']:+.1f}% | "
            f"{r['delta_dot_true']:+.0f} | {100 * r['delta_dot_rel_err']:+.3f}% | "
            f"{r['alpha_rmse_deg']:.2f}° |"
        )
    misses = [f"{r['case']}: {r['misses']}" for r in rows if r["misses"]]
    print("\nall within the goals" if not misses else "\noutside the goals: " + "; ".join(misses))


if __name__ == "__main__":
    main()
