"""Which ODE solver and tolerance does a fit need? (issue 12: "use the accuracy each job needs")

A fit's data carry ~0.3 px of noise, so the simulations inside it need not be accurate to 1e-9.
For each recording the default fit is run with several diffrax solvers and tolerances; each
answer is compared with the reference (Dopri8 at rtol = atol = 1e-10) in units of the fit's own
standard errors, and timed: the first call (tracing and compiling included) and a second call
(compute only). The cheapest setting that moves no fitted value by more than 0.1 standard errors
is the one to use.

Recordings: two of ``data/videos`` (gyrofit's own renders, camera from the sidecar), the MuJoCo
clip in ``tests/data`` and, where present, MuJoCo clips from ``experiments/mujoco_recordings.py``
(the camera calibrated from the video itself, so the camera's unknowns are fitted too).

    python experiments/fit_ode_accuracy.py [--out experiments/out/fit_ode_accuracy.json]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from gyrofit._runtime.xla_flags import enable_quick_compiles

enable_quick_compiles()  # as the command compiles (before JAX starts its backend)

import diffrax  # noqa: E402
import numpy as np  # noqa: E402

import gyrofit  # noqa: E402
import gyrofit.vision as gv  # noqa: E402
from gyrofit import fit as gf  # noqa: E402
from gyrofit._runtime.io import write_json  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent
SETTINGS = {
    "dopri8 1e-10 (reference)": (diffrax.Dopri8(), 1e-10),
    "dopri8 1e-8 (old default)": (diffrax.Dopri8(), 1e-8),
    "dopri8 1e-6": (diffrax.Dopri8(), 1e-6),
    "tsit5 1e-8": (diffrax.Tsit5(), 1e-8),
    "tsit5 1e-7": (diffrax.Tsit5(), 1e-7),
    "tsit5 1e-6": (diffrax.Tsit5(), 1e-6),
    "tsit5 1e-5": (diffrax.Tsit5(), 1e-5),
    "dopri5 1e-7": (diffrax.Dopri5(), 1e-7),
    "dopri5 1e-6": (diffrax.Dopri5(), 1e-6),
}


def recordings() -> dict[str, pathlib.Path]:
    out = {
        "ccw_top (gyrofit, sidecar)": REPO / "data" / "videos" / "ccw_top.mp4",
        "ccw_iso (gyrofit, sidecar)": REPO / "data" / "videos" / "ccw_iso.mp4",
        "mujoco_top_tilted (self-calibrated)": REPO / "tests" / "data" / "mujoco_top_tilted.mp4",
    }
    independent = REPO / "experiments" / "out" / "independent"
    for name in ("oblique_30", "top_offcenter_wide"):
        if (independent / f"{name}.mp4").exists():
            out[f"mujoco {name} (self-calibrated)"] = independent / f"{name}.mp4"
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default=str(REPO / "experiments" / "out" / "fit_ode_accuracy.json")
    )
    args = parser.parse_args()
    params = gyrofit.load_params()
    observations = {}
    for name, path in recordings().items():
        # MuJoCo clips have no sidecar (only NAME.truth.json): the camera calibrates itself
        observations[name] = gv.extract(path, progress=False)
    rows: dict[str, dict] = {}
    for setting, (solver, tol) in SETTINGS.items():
        for name, obs in observations.items():
            start = time.perf_counter()
            result = gf.fit(obs, params, ode_solver=solver, rtol=tol, atol=tol, progress=False)
            first_s = time.perf_counter() - start
            start = time.perf_counter()
            result = gf.fit(obs, params, ode_solver=solver, rtol=tol, atol=tol, progress=False)
            rows.setdefault(name, {})[setting] = {
                "fitted": result.fitted,
                "stderr": result.stderr,
                "converged": result.converged,
                "first_call_s": first_s,
                "compute_s": time.perf_counter() - start,
            }
            print(setting, name, f"{first_s:.1f} s / {rows[name][setting]['compute_s']:.2f} s")
    reference = next(iter(SETTINGS))
    summary = {}
    for setting in SETTINGS:
        worst, compute, compile_s = 0.0, [], []
        for by_setting in rows.values():
            ref, got = by_setting[reference], by_setting[setting]
            for q, value in got["fitted"].items():
                worst = max(worst, abs(value - ref["fitted"][q]) / ref["stderr"][q])
            compute.append(got["compute_s"] / by_setting[reference]["compute_s"])
            # every recording's first call compiles (its length or its unknowns differ)
            compile_s.append(got["first_call_s"] - got["compute_s"])
        summary[setting] = {
            "worst_shift_in_stderr": worst,
            "compute_vs_reference": float(np.exp(np.mean(np.log(compute)))),
            "trace_and_compile_s": float(np.mean(compile_s)),
        }
    write_json(pathlib.Path(args.out), {"rows": rows, "summary": summary})
    ref_compile = summary[reference]["trace_and_compile_s"]
    print("\n| solver, rtol = atol | worst shift / stderr | compute (× reference) | compile s |")
    print("|---|---|---|---|")
    for setting, s in summary.items():
        print(
            f"| {setting} | {s['worst_shift_in_stderr']:.3f} | {s['compute_vs_reference']:.2f}× | "
            f"{s['trace_and_compile_s']:.1f} ({s['trace_and_compile_s'] / ref_compile:.2f}×) |"
        )
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
