"""Experiment: self-calibration and the pixel-space fit on recordings whose camera is unknown.

Every recording is extracted without its camera (no sidecar: the camera comes from the video
alone), then fitted in pixel space with the camera's unknowns. Measured against the truth the
code never saw:

* extraction: alpha RMS after its constant offset (the camera's unknown turn about the
  vertical), beta RMS, the focal length's error, the camera's tilt from the vertical, the
  pivot's pixel; and the time self-calibration added (extraction with the camera given, same run);
* fit: delta_dot0, beta0, gamma_dot0 against the truth, and the refined camera's focal length
  and tilt.

Recordings:

* gyrofit's renderer from cameras people hold (the presets tilted-top, rolled-iso,
  handheld-oblique, low-front, wide-close, and placed cameras: a top view 10 deg off vertical
  turned 120 deg with the pivot a quarter of the width off-centre, a front view at 15 cm with a
  wide lens, an oblique one at 60 cm with a long lens), both spins, all four lightings, glossy
  stickers, the recording preset (blur, noise, JPEG, shake); 7 s at 30 fps;
* a few of them degraded as experiments/extract_accuracy.py does (noise 12, blur 2 px, JPEG 20,
  10% of the frames with the markers painted out, and all four together);
* MuJoCo's physics and OpenGL renderer: every ``NAME.mp4`` with ``NAME.truth.json`` in
  ``--independent`` (experiments/mujoco_recordings.py writes them).

    python experiments/self_calibration_accuracy.py [--out experiments/out/selfcal]
        [--independent experiments/out/independent] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time

import numpy as np

import gyrofit
import gyrofit.render as gr
import gyrofit.vision as gv
from gyrofit import fit as gf
from gyrofit._runtime.io import write_json
from gyrofit.camera import camera_from_dict
from gyrofit.model._rotation import wrap_angle
from gyrofit.vision import degrade_video

REPO = pathlib.Path(__file__).resolve().parent.parent
H = 0.088  # the study's toy's height h_rod, m

# name: (x0: alpha0 deg, beta0 deg, gamma_dot0, delta_dot0; camera; lighting; glossy stickers)
CASES = {
    "tilted_top_ccw": ((20, 6, 3, 380), {"camera_preset": "tilted-top"}, "window", False),
    "tilted_top_cw": ((-50, 5, -4, -420), {"camera_preset": "tilted-top"}, "studio", True),
    "rolled_iso_cw": ((100, 8, 2, -350), {"camera_preset": "rolled-iso"}, "warm", False),
    "oblique_ccw": ((0, 7, -3, 380), {"camera_preset": "handheld-oblique"}, "dim", True),
    "low_front_cw": ((60, 6, 3, -400), {"camera_preset": "low-front"}, "warm", False),
    "wide_close_ccw": ((-120, 9, 5, 300), {"camera_preset": "wide-close"}, "window", True),
    "top_10deg_offcentre": (
        (30, 4, 4, 400),
        {
            # 10 deg off vertical, the pivot 2.5 cm off the picture's centre, turned 120 deg
            "camera_pos_m": (0.025 + 2.9 * H * math.sin(math.radians(10)), 0.015, 2.9 * H),
            "look_at_m": (0.025, 0.015, 0.0),
            "roll_deg": 120.0,
            "focal_px": 1.3 * 640,
        },
        "studio",
        False,
    ),
    "front_15cm_wide": (
        (45, 6, -2, -380),
        # 15 cm away, a wide lens, 11 deg above the horizontal ring (so its sticker shows)
        {
            "camera_pos_m": (0.0, -0.15, 0.075),
            "look_at_m": (0.0, 0.0, 0.045),
            "focal_px": 0.8 * 640,
        },
        "window",
        False,
    ),
    "oblique_60cm_long": (
        (-10, 7, 3, 360),
        {
            "camera_pos_m": (0.3, -0.45, 0.3),
            "look_at_m": (0.0, 0.0, 0.04),
            "roll_deg": -4.0,
            "focal_px": 2.0 * 640,
        },
        "studio",
        False,
    ),
}
DEGRADED = ("tilted_top_ccw", "oblique_ccw", "low_front_cw")
DEGRADATIONS = {
    "noise12": dict(noise_std=12.0),
    "blur2": dict(blur_px=2.0),
    "jpeg20": dict(jpeg_quality=20),
    "hidden10": dict(hidden=0.1),
    "strong": dict(noise_std=12.0, blur_px=2.0, jpeg_quality=20, hidden=0.1),
}
BARS = {
    "alpha_top": 0.5,
    "alpha_side": 1.5,
    "beta_top": 0.3,
    "beta_side": 1.0,
    "focal": 0.03,
    "tilt": 0.5,
    "delta_dot": 0.01,
    "beta0": 0.3,
    "gamma_dot": 0.10,
}


def render(name: str, out: pathlib.Path) -> tuple[pathlib.Path, dict]:
    (a0, b0, gd, dd), camera, lighting, glossy = CASES[name]
    x0 = np.array([math.radians(a0), math.radians(b0), 0.3, 0.0, 0.0, 0.0, gd, dd])
    path = out / f"{name}.mp4"
    truth_path = out / f"{name}.truth.json"
    if not (path.exists() and truth_path.exists()):
        shot = gr.make_shot(
            x0,
            lighting=lighting,
            glossy_markers=glossy,
            recording=gr.RECORDING.replace(max_subframes=8),  # the markers blur smoothly
            seed=7,
            **camera,
        )
        shot.write(path, progress=True)
        side = path.with_suffix(".json")
        side.replace(truth_path)  # hidden from the extractor: not NAME.json
    return path, json.loads(truth_path.read_text())


def degraded(src: pathlib.Path, label: str, out: pathlib.Path, truth: dict) -> pathlib.Path:
    dst = out / f"{src.stem}_{label}.mp4"
    if not dst.exists():
        options = dict(DEGRADATIONS[label])
        hidden = options.pop("hidden", 0.0)
        rng = np.random.default_rng(3)
        frames = np.flatnonzero(rng.random(truth["n_frames"]) < hidden)
        colors = [m["bgr"] for n, m in truth["markers"].items() if n in ("tip", "ring")]
        degrade_video(src, dst, hidden_frames=frames, hidden_colors=colors, seed=3, **options)
    return dst


def angle_errors(obs, truth) -> tuple[float, float]:
    """alpha RMS after its constant offset (the camera's turn about the vertical, which a video
    alone cannot see) and beta RMS, degrees."""
    d = wrap_angle(obs.alpha - truth[:, 0])
    ok = np.isfinite(d)
    offset = np.angle(np.mean(np.exp(1j * d[ok])))
    alpha = math.degrees(np.sqrt(np.mean(wrap_angle(d[ok] - offset) ** 2)))
    beta = math.degrees(np.sqrt(np.nanmean((obs.beta - truth[:, 1]) ** 2)))
    return alpha, beta


def measure(path: pathlib.Path, truth_doc: dict, params) -> dict:
    truth = np.asarray(truth_doc["truth"], float)
    true = camera_from_dict(truth_doc["camera"], truth_doc["width"], truth_doc["height"])
    start = time.perf_counter()
    given = gv.extract(path, camera=true, progress=False, use_sidecar=False)
    given_s = time.perf_counter() - start
    start = time.perf_counter()
    try:
        obs = gv.extract(path, progress=False, use_sidecar=False)
    except gyrofit.InputError as err:
        return {"error": str(err)}
    self_s = time.perf_counter() - start
    alpha_rms, beta_rms = angle_errors(obs, truth)
    row = {
        "view_tilt_deg": true.tilt_from_vertical_deg,
        "alpha_rms_deg": alpha_rms,
        "beta_rms_deg": beta_rms,
        "alpha_rms_given_camera_deg": math.degrees(
            np.sqrt(np.nanmean(wrap_angle(given.alpha - truth[:, 0]) ** 2))
        ),
        "focal_err": obs.camera.focal_px / true.focal_px - 1,
        "tilt_err_deg": obs.camera.tilt_from_vertical_deg - true.tilt_from_vertical_deg,
        "pivot_err_px": float(np.linalg.norm(obs.camera.pivot_px - true.pivot_px)),
        "self_calibration_s": self_s - given_s,
        "extract_given_s": given_s,
    }
    start = time.perf_counter()
    result = gf.fit(obs, params, progress=False)
    x0 = truth_doc.get("x0", truth[0])
    row.update(
        {
            "fit_s": time.perf_counter() - start,
            "fit_converged": result.converged,
            "fit_reason": result.reason,
            "delta_dot_err": result.fitted["delta_dot"] / x0[7] - 1,
            "beta0_err_deg": math.degrees(result.fitted["beta"] - x0[1]),
            "gamma_dot_err_radps": result.fitted["gamma_dot"] - x0[6],  # x0[6] may be 0
            "fit_focal_err": result.camera.focal_px / true.focal_px - 1,
            "fit_tilt_err_deg": result.camera.tilt_from_vertical_deg - true.tilt_from_vertical_deg,
            "rmse_px": result.rmse_px,
        }
    )
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "experiments" / "out" / "selfcal"))
    parser.add_argument("--independent", default=str(REPO / "experiments" / "out" / "independent"))
    parser.add_argument("--quick", action="store_true", help="three renders, no degradations")
    parser.add_argument(
        "--only",
        default="",
        help="comma-separated parts of row names to (re)measure, e.g. 'front_15cm,mujoco'; the "
        "other rows are kept from the last run's JSON",
    )
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = gyrofit.load_params()
    saved = out / "self_calibration_accuracy.json"
    only = [part for part in args.only.split(",") if part]
    rows = json.loads(saved.read_text()) if only and saved.exists() else {}
    wanted = lambda row: not only or any(part in row for part in only)  # noqa: E731

    def record(row, path, truth):
        rows[row] = measure(path, truth, params)
        print(row, json.dumps(rows[row], default=float), flush=True)

    for name in list(CASES)[:3] if args.quick else list(CASES):
        labels = [] if args.quick or name not in DEGRADED else list(DEGRADATIONS)
        if not any(wanted(f"gyrofit {name} {label}".strip()) for label in ["", *labels]):
            continue
        path, truth = render(name, out)
        if wanted(f"gyrofit {name}"):
            record(f"gyrofit {name}", path, truth)
        for label in labels:
            if wanted(f"gyrofit {name} {label}"):
                record(f"gyrofit {name} {label}", degraded(path, label, out, truth), truth)
    independent = pathlib.Path(args.independent)
    for truth_path in sorted(independent.glob("*.truth.json")):
        path = truth_path.with_name(truth_path.name.replace(".truth.json", ".mp4"))
        if path.exists() and wanted(f"mujoco {path.stem}"):
            record(f"mujoco {path.stem}", path, json.loads(truth_path.read_text()))
    write_json(out / "self_calibration_accuracy.json", rows)
    print(
        "\n| recording | tilt | alpha RMS | beta RMS | focal | tilt err | fit delta_dot0 | "
        "beta0 | gamma_dot0 (rad/s) | camera after fit: focal / tilt | self-cal s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        if "error" in r:
            print(f"| {name} | — | {r['error']} |")
            continue
        print(
            f"| {name} | {r['view_tilt_deg']:.0f}° | {r['alpha_rms_deg']:.2f}° | "
            f"{r['beta_rms_deg']:.2f}° | {100 * r['focal_err']:+.1f}% | "
            f"{r['tilt_err_deg']:+.2f}° | {100 * r['delta_dot_err']:+.3f}% | "
            f"{r['beta0_err_deg']:+.3f}° | {r['gamma_dot_err_radps']:+.3f} | "
            f"{100 * r['fit_focal_err']:+.1f}% / {r['fit_tilt_err_deg']:+.2f}° | "
            f"{r['self_calibration_s']:.2f} |"
            + ("" if r["fit_converged"] else f" not converged: {r['fit_reason']}")
        )


if __name__ == "__main__":
    main()
