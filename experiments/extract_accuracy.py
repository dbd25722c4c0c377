"""Extraction accuracy: alpha, beta, gamma RMS errors against the sidecar truth.

Over the study's four recordings in data/videos/ and fresh renders from other initial conditions
(both spin directions, other tilts and rates; recording preset, 640x480, 30 fps), each:

* as recorded, with the sidecar's camera;
* also without the sidecar (self-calibration: the camera from the video alone; alpha compared
  after its constant offset, the camera's unknown turn about the vertical);
* degraded copies (gyrofit.vision._degrade): strong noise (sigma 12 grey levels), blur (sigma
  2 px), heavy compression (JPEG quality 20 per frame, then mp4 again), the tip and ring markers
  painted out in 10% of the frames, a moderate combination of all four (noise 8, blur 1.5,
  JPEG 25, 10% hidden) and the strong combination (noise 12, blur 2, JPEG 20, 10% hidden).

Errors are RMS over the frames where the angle was measured (alpha and gamma wrapped to
+-180 deg first). The camera shake recorded in the sidecars is not used. Goals (issue 4): alpha
<= 0.5 deg top, <= 1.5 deg front and iso; beta <= 0.3 deg top; degraded within 2x with hidden
frames invalid and >= 90% of the others kept; self-calibration (issue 10): alpha <= 0.5 deg
top-like, <= 1.5 deg front and oblique; beta <= 0.3 deg top, <= 1 deg oblique.

    python experiments/extract_accuracy.py              # about 10 minutes on 2 cores (renders)
    python experiments/extract_accuracy.py --quick      # data/videos only, fewer degradations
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
import gyrofit.vision as gv
from gyrofit.model._rotation import wrap_angle
from gyrofit.observations import Observations
from gyrofit.recording import sidecar_path
from gyrofit.vision._degrade import degrade_video

REPO = pathlib.Path(__file__).resolve().parent.parent
VIDEOS = REPO / "data" / "videos"
OUT = REPO / "experiments" / "out" / "extract"
DEG = math.pi / 180

# Fresh initial conditions (alpha, beta, gamma, delta in degrees; rates rad/s) and their views.
FRESH = {
    "top_ccw_b12": ("top", [30, 12, 17, 0], [3.0, 0.0, 2.0, 300.0]),
    "top_cw_b8": ("top", [200, 8, 60, 0], [-2.5, 0.0, -3.0, -350.0]),
    "top_ccw_b20_slow": ("top", [-60, 20, 0, 0], [1.2, 0.0, 5.0, 250.0]),
    "front_ccw_b10": ("front", [120, 10, 30, 0], [2.5, 0.0, 3.0, 320.0]),
    "front_cw_b6": ("front", [10, 6, 80, 0], [-3.0, 0.0, -2.0, -300.0]),
    "iso_ccw_b15": ("iso", [45, 15, 0, 0], [2.0, 0.0, 4.0, 300.0]),
    "iso_cw_b6": ("iso", [250, 6, 10, 0], [-2.0, 0.0, -6.0, -450.0]),
}
FRESH_T_END = 4.0
LIMITS = {"top": (0.5, 0.3), "front": (1.5, None), "iso": (1.5, None)}


def rms_deg(err) -> float:
    err = np.asarray(err, float)
    err = err[np.isfinite(err)]
    return float(np.degrees(np.sqrt(np.mean(err * err)))) if err.size else float("nan")


def errors(obs: Observations, truth: np.ndarray) -> dict:
    ea = wrap_angle(obs.alpha - truth[:, 0])
    if obs.metadata.get("calibration") == "self-calibrated":  # the turn about the vertical
        ea = wrap_angle(ea - np.angle(np.nanmean(np.exp(1j * ea))))
    eb = obs.beta - truth[:, 1]
    eg = wrap_angle(obs.gamma - truth[:, 2])
    return {
        "alpha_rms_deg": rms_deg(ea),
        "beta_rms_deg": rms_deg(eb),
        "gamma_rms_deg": rms_deg(eg),
        "alpha_valid": float(obs.valid.mean()),
        "gamma_valid": float(obs.valid_gamma.mean()),
    }


def render_fresh(name: str, params) -> pathlib.Path:
    path = OUT / f"{name}.mp4"
    if path.exists() and sidecar_path(path).exists():
        return path
    view, angles, rates = FRESH[name]
    x0 = np.array([a * DEG for a in angles] + rates)
    # Fewer exposure sub-frames than the preset's 96 keep the renders quick; the markers on the
    # frame (not the 300 rad/s rotor) are what the extractor sees, and they blur smoothly.
    rec = gr.RECORDING.replace(max_subframes=8)
    shot = gr.make_shot(
        x0,
        view=view,
        t_end=FRESH_T_END,
        recording=rec,
        seed=11,
        params=params,
        source={"fresh": name},
    )
    shot.write(path, progress=True)
    return path


def degradations(n: int, quick: bool):
    hidden = np.sort(np.random.default_rng(0).choice(n, max(1, n // 10), replace=False)).tolist()
    table = {
        "noise12": dict(noise_std=12.0),
        "blur2": dict(blur_px=2.0),
        "jpeg20": dict(jpeg_quality=20),
        "hidden10%": dict(hidden_frames=hidden),
        "all_moderate": dict(noise_std=8.0, blur_px=1.5, jpeg_quality=25, hidden_frames=hidden),
        "all_strong": dict(noise_std=12.0, blur_px=2.0, jpeg_quality=20, hidden_frames=hidden),
    }
    if quick:
        table = {k: table[k] for k in ("noise12", "hidden10%", "all_moderate")}
    return table, hidden


def evaluate(name: str, path: pathlib.Path, quick: bool, rows: list) -> None:
    side = json.loads(sidecar_path(path).read_text())
    truth = np.asarray(side["truth"], float)
    view = side["view"]
    n = len(truth)

    def record(condition, obs, seconds, hidden=()):
        row = {
            "video": name,
            "view": view,
            "condition": condition,
            **errors(obs, truth),
            "frames_per_s": n / seconds,
        }
        if len(hidden):
            mask = np.zeros(n, bool)
            mask[list(hidden)] = True
            row["hidden_flagged"] = float((~obs.valid[mask]).mean())
            row["others_kept"] = float(obs.valid[~mask].mean())
        rows.append(row)
        hidden_text = ""
        if len(hidden):
            hidden_text = (
                f"  hidden flagged {row['hidden_flagged']:.2f} others kept {row['others_kept']:.3f}"
            )
        print(
            f"{name:18s} {view:5s} {condition:22s} alpha {row['alpha_rms_deg']:6.3f}  "
            f"beta {row['beta_rms_deg']:6.3f}  gamma {row['gamma_rms_deg']:6.3f}  "
            f"valid {row['alpha_valid']:.3f}{hidden_text}",
            flush=True,
        )

    start = time.perf_counter()
    record("sidecar", gv.extract(path, progress=False), time.perf_counter() - start)
    start = time.perf_counter()
    record(
        "self-calibrated",
        gv.extract(path, use_sidecar=False, progress=False),
        time.perf_counter() - start,
    )
    table, _ = degradations(n, quick)
    for label, kwargs in table.items():
        dst = OUT / f"{name}__{label}.mp4"
        degrade_video(path, dst, seed=3, **kwargs)
        start = time.perf_counter()
        obs = gv.extract(dst, progress=False)
        record(label, obs, time.perf_counter() - start, kwargs.get("hidden_frames", ()))
        if label == "all_moderate":
            start = time.perf_counter()
            obs = gv.extract(dst, use_sidecar=False, progress=False)
            record(
                label + " self-calibrated",
                obs,
                time.perf_counter() - start,
                kwargs.get("hidden_frames", ()),
            )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="data/videos only, three degradations")
    parser.add_argument("--only", nargs="*", help="names of videos to evaluate")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    params = gyrofit.load_params()
    videos = {p.stem: p for p in sorted(VIDEOS.glob("*.mp4"))}
    if not args.quick:
        for name in FRESH:
            if not args.only or name in args.only:
                videos[name] = render_fresh(name, params)
    rows: list = []
    for name, path in videos.items():
        if args.only and name not in args.only:
            continue
        evaluate(name, path, args.quick, rows)
    keys = sorted(
        {k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k) if k in rows[0] else 99
    )
    table = OUT / "extract_accuracy.csv"
    with open(table, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    print(f"\nwrote {table}")
    print(
        "\n| video | view | condition | alpha RMS deg | beta RMS deg | gamma RMS deg | alpha valid "
        "| hidden flagged | others kept |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['video']} | {r['view']} | {r['condition']} | {r['alpha_rms_deg']:.3f} | "
            f"{r['beta_rms_deg']:.3f} | {r['gamma_rms_deg']:.3f} | {r['alpha_valid']:.3f} | "
            f"{r.get('hidden_flagged', float('nan')):.2f} | "
            f"{r.get('others_kept', float('nan')):.3f} |"
        )
    failures = []
    for r in rows:
        a_lim, b_lim = LIMITS[r["view"]]
        factor = 1.0 if r["condition"] == "sidecar" else 2.0
        if r["alpha_rms_deg"] > factor * a_lim or (b_lim and r["beta_rms_deg"] > factor * b_lim):
            failures.append(f"{r['video']} {r['condition']}")
        if r.get("hidden_flagged", 1.0) < 1.0 or r.get("others_kept", 1.0) < 0.9:
            failures.append(f"{r['video']} {r['condition']} (validity)")
    print(
        "\nall within the goals" if not failures else "\noutside the goals: " + "; ".join(failures)
    )


if __name__ == "__main__":
    main()
