"""Experiment: do the fit's error bars hold on recordings whose truth the code never saw?

Every recording is extracted and fitted as a user would (``gyrofit.vision.extract`` without the
truth; ``gyrofit.fit.fit`` with its defaults: self-calibrated videos in pixel space with the
camera's unknowns, the shutter time unknown unless a sidecar gives it), and the fitted beta0,
gamma_dot0 and delta_dot0 are compared with the truth:

* z = error / reported standard error; the share within 3 standard errors (bar: 90%);
* the share of 68% and 95% intervals that hold the truth (bar for 95%: 85%);
* each interval's half width against the RMS of the actual errors of that quantity over all
  cases (bar: no 95% interval wider than 3x that RMS);
* the same for the white-noise standard errors s^2 (J^T J)^-1, for comparison.

Recordings (all held out: their truth lives in files the code under test does not read):

* MuJoCo's physics and renderer: every ``NAME.mp4`` with ``NAME.truth.json`` in
  ``--independent`` (``experiments/mujoco_recordings.py``), self-calibrated (the camera from the
  truth file where self-calibration refuses the video);
* gyrofit's renderer from cameras people hold, some degraded five ways
  (``experiments/self_calibration_accuracy.py``'s cases, rendered there if missing);
* gyrofit renders made here: friction (bearing and ball joint) from above and from iso, 10 s;
  a short (0.1 frame interval) and a full (1.0) shutter;
* the study's four recordings in ``data/videos`` with their sidecars (camera and shutter known).

``--camera-known`` gives each MuJoCo recording's extraction its exact camera from its truth file
(``--camera FILE``) instead of calibrating it from the video. ``--shutter-known`` gives each
MuJoCo recording's fit its shutter time and where its timestamps lie in the exposure, from its
truth file, as a user who knows them would (``--exposure-ms``, ``--timestamps``): whether the
bars still hold, and how much narrower they are, when the shutter is no longer among the
unknowns.

Both spins, both signs of the frame's spin, every view.

    python experiments/coverage.py [--out experiments/out/coverage] [--only NAME,..] [--quick]
        [--camera-known] [--shutter-known]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import time

import numpy as np

import gyrofit
import gyrofit.render as gr
import gyrofit.vision as gv
from gyrofit import fit as gf
from gyrofit._runtime.io import write_json
from gyrofit.camera import camera_from_dict
from gyrofit.fit._uncertainty import t_quantile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import self_calibration_accuracy as selfcal  # noqa: E402  (its cases and renders)

REPO = pathlib.Path(__file__).resolve().parent.parent
QUANTITIES = {"beta": 1, "gamma_dot": 6, "delta_dot": 7}  # index in the state
RELEASE = {"alpha_dot": 4, "beta_dot": 5}  # fitted where the fit frees them
DAMPING = ("bearing_damping", "pivot_damping")
FRICTION = (2.7e-7, 1e-5)  # bearing, ball joint, N m s: the rotor loses ~10% of its spin in 10 s
# name: (x0: alpha0 deg, beta0 deg, gamma_dot0, delta_dot0; make_shot options; damping; exposure)
OWN_CASES = {
    "friction_top_ccw": ((40, 5, 3, 400), {"view": "top"}, FRICTION, 0.5),
    "friction_iso_cw": ((-70, 7, -2, -380), {"view": "iso"}, FRICTION, 0.5),
    "short_shutter_iso_cw": ((10, 6, -3, -420), {"view": "iso"}, (0.0, 0.0), 0.1),
    "full_shutter_oblique_ccw": (
        (150, 8, 2, 360),
        {"camera_preset": "handheld-oblique"},
        (0.0, 0.0),
        1.0,
    ),
}
BARS = {"within_3_stderr": 0.90, "coverage95": 0.85, "width_over_rms": 3.0}


def own_render(name: str, out: pathlib.Path) -> tuple[pathlib.Path, dict]:
    (a0, b0, gd, dd), camera, damping, exposure = OWN_CASES[name]
    x0 = np.array([math.radians(a0), math.radians(b0), 0.3, 0.0, 0.0, 0.0, gd, dd])
    path, truth_path = out / f"{name}.mp4", out / f"{name}.truth.json"
    if not (path.exists() and truth_path.exists()):
        params = gyrofit.load_params().replace(bearing_damping=damping[0], pivot_damping=damping[1])
        recording = dataclasses.replace(gr.RECORDING, max_subframes=8, exposure=exposure)
        t_end = 10.0 if any(damping) else 7.0
        shot = gr.make_shot(x0, params=params, recording=recording, seed=5, t_end=t_end, **camera)
        shot.write(path, progress=True)
        path.with_suffix(".json").replace(truth_path)  # hidden from the extractor
    return path, json.loads(truth_path.read_text())


def cases(args) -> list[tuple[str, pathlib.Path, dict | None]]:
    """(row name, video, how to find its truth)."""
    rows = []
    for truth in sorted(pathlib.Path(args.independent).glob("*.truth.json")):
        video = truth.with_name(truth.name.replace(".truth.json", ".mp4"))
        if video.exists():
            rows.append((f"mujoco {video.stem}", video, None))
    if args.mujoco_only:
        return rows
    names = list(selfcal.CASES)[:2] if args.quick else list(selfcal.CASES)
    selfcal_out = pathlib.Path(args.selfcal)
    selfcal_out.mkdir(parents=True, exist_ok=True)
    for name in names:
        rows.append((f"gyrofit {name}", None, ("selfcal", name, "")))
        if not args.quick and name in selfcal.DEGRADED:
            rows += [
                (f"gyrofit {name} {lab}", None, ("selfcal", name, lab))
                for lab in selfcal.DEGRADATIONS
            ]
    for name in list(OWN_CASES)[:1] if args.quick else OWN_CASES:
        rows.append((f"gyrofit {name}", None, ("own", name, "")))
    for video in sorted((REPO / "data" / "videos").glob("*.mp4")):
        rows.append((f"study {video.stem} (sidecar)", video, "sidecar"))
    return rows


def resolve(entry, args):
    """The video and its truth document (None: the sidecar is the truth)."""
    name, video, how = entry
    if how is None:
        return video, json.loads(video.with_name(video.stem + ".truth.json").read_text())
    if how == "sidecar":
        return video, json.loads(video.with_suffix(".json").read_text())
    source, case, label = how
    if source == "own":
        return own_render(case, pathlib.Path(args.out))
    out = pathlib.Path(args.selfcal)
    path, truth = selfcal.render(case, out)
    if label:
        path = selfcal.degraded(path, label, out, truth)
    return path, truth


def true_x0(truth: dict) -> np.ndarray:
    if "x0" in truth:
        return np.asarray(truth["x0"], float)
    return np.asarray(truth["truth"], float)[0]


def true_damping(truth: dict) -> list[float]:
    """The bearing's and the ball joint's damping (MuJoCo's truth names them apart)."""
    if "damping" in truth:
        return [truth["damping"]["bearing_Nms"], truth["damping"]["pivot_Nms"]]
    return [truth["params"]["bearing_damping"], truth["params"]["pivot_damping"]]


def measure(entry, args, params) -> dict:
    name, _, how = entry
    video, truth = resolve(entry, args)
    sidecar = how == "sidecar"
    calibration = "sidecar" if sidecar else "self-calibrated"

    def with_true_camera():  # as a user's --camera FILE gives it
        camera = camera_from_dict(truth["camera"], truth["width"], truth["height"])
        return gv.extract(video, camera=camera, progress=False, use_sidecar=False)

    start = time.perf_counter()
    try:
        if args.camera_known and not sidecar:
            obs, calibration = with_true_camera(), "camera given"
        else:
            obs = gv.extract(video, progress=False, use_sidecar=sidecar)
    except gyrofit.InputError as err:
        obs = with_true_camera()
        calibration = f"camera given (self-calibration refused: {err})"
    extract_s = time.perf_counter() - start
    x0 = true_x0(truth)
    # A release with a push (alpha_dot0 or beta_dot0 not 0): the default fit decides from the
    # data whether to fit it (as a user's would, without the truth).
    pushed = tuple(n for n, i in (("alpha_dot", 4), ("beta_dot", 5)) if abs(x0[i]) > 1e-9)
    shutter = {}
    if args.shutter_known and "exposure_s" in truth:  # as --exposure-ms and --timestamps give it
        shutter = dict(
            exposure_s=float(truth["exposure_s"]), timestamps=truth.get("timestamps") or "middle"
        )
    start = time.perf_counter()
    result = gf.fit(obs, params, progress=False, **shutter)
    row = {
        "calibration": calibration,
        "extract_s": extract_s,
        "fit_s": time.perf_counter() - start,
        "converged": result.converged,
        "reason": result.reason,
        "names": list(result.names),
        "shutter": result.shutter.as_dict(),
        "shutter_given": bool(shutter),
        "bandwidth_frames": result.uncertainty.bandwidth_frames,
        "dof": result.uncertainty.dof,
        "n_frames": obs.n_frames,
        "pushed": list(pushed),
        "freed": list(result.release.freed),
        "trusted": result.trusted,
        "untrusted": list(result.untrusted),
        "widened_by_halves": bool(result.adequacy is not None and result.adequacy.widened),
        "confounded": result.confounded,
        "friction": result.friction.as_dict(),
        "true_damping": true_damping(truth),
        "quantities": {},
    }
    for q, i in {**QUANTITIES, **RELEASE}.items():
        if q not in result.fitted:
            continue
        row["quantities"][q] = {
            "truth": float(x0[i]),
            "value": result.fitted[q],
            "error": result.fitted[q] - float(x0[i]),
            "stderr": result.stderr[q],
            "stderr_white": result.uncertainty.stderr_white[q],
            "stderr_noise": result.uncertainty.stderr_noise[q],
            "interval95": result.interval95[q],
        }
    state = {**QUANTITIES, **RELEASE}
    for pair in result.confounded:  # the combination the fit says the data fix, against the truth
        a, b = pair["names"]
        if pair["label"] is not None and a in state and b in state:
            truth_value = float(x0[state[a]] + pair["sign"] * x0[state[b]])
            row["combinations"] = row.get("combinations", {})
            row["combinations"][pair["label"]] = {
                "truth": truth_value,
                "value": pair["value"],
                "error": pair["value"] - truth_value,
                "stderr": pair["stderr"],
                "interval95": pair["interval95"],
            }
    for j, q in enumerate(DAMPING):
        if q in result.fitted:
            row["quantities"][q] = {
                "truth": float(row["true_damping"][j]),
                "value": result.fitted[q],
                "error": result.fitted[q] - float(row["true_damping"][j]),
                "stderr": result.stderr[q],
                "stderr_white": result.uncertainty.stderr_white[q],
                "stderr_noise": result.uncertainty.stderr_noise[q],
                "interval95": result.interval95[q],
            }
    return row


def group_of(name: str, row: dict) -> str:
    """Recordings alike in how well they can be measured: released with a push (alpha_dot0
    fitted, which trades off with gamma_dot0), from above, from the side, or oblique."""
    if row.get("pushed"):
        return "pushed"
    if "front" in name:
        return "side"
    return "top" if "top" in name else "oblique"


def summarise(rows: dict) -> dict:
    """Coverage per quantity over the converged fits, for the reported and white errors; the
    widest interval against the RMS error of all fits and of the fits in its group."""
    summary = {}
    for q in (*QUANTITIES, *RELEASE, *DAMPING):
        named = [(n, r) for n, r in rows.items() if r.get("converged") and q in r["quantities"]]
        if not named:
            continue
        entries = [r for _, r in named]
        groups = np.array([group_of(n, r) for n, r in named])
        err = np.array([r["quantities"][q]["error"] for r in entries])
        rms = float(np.sqrt(np.mean(err**2)))
        group_rms = {g: float(np.sqrt(np.mean(err[groups == g] ** 2))) for g in set(groups)}
        out = {"n": len(entries), "rms_error": rms, "rms_error_by_group": group_rms}
        for kind in ("stderr", "stderr_white"):
            se = np.array([r["quantities"][q][kind] for r in entries])
            dof = np.array([r["dof"] for r in entries])
            z = np.abs(err) / se
            t68 = np.array([t_quantile(0.84134, d) for d in dof])
            t95 = np.array([t_quantile(0.975, d) for d in dof])
            out[kind] = {
                "within_3_stderr": float(np.mean(z <= 3)),
                "coverage68": float(np.mean(z <= t68)),
                "coverage95": float(np.mean(z <= t95)),
                "median_abs_z": float(np.median(z)),
                "max_width_over_rms": float(np.max(t95 * se) / rms),
                "median_width_over_rms": float(np.median(t95 * se) / rms),
                "max_width_over_group_rms": float(
                    np.max(t95 * se / np.array([group_rms[g] for g in groups]))
                ),
            }
        summary[q] = out
    return summary


def print_tables(rows: dict, summary: dict) -> None:
    print(
        "\n| recording | calibration | converged | "
        + " | ".join(f"{q}: error / stderr (z)" for q in QUANTITIES)
        + " |"
    )
    print("|---|---|---|" + "---|" * len(QUANTITIES))
    for name, r in rows.items():
        if "error" in r:
            print(f"| {name} | refused: {r['error']} |")
            continue
        cells = []
        for q in QUANTITIES:
            v = r["quantities"].get(q)
            if v is None:
                cells.append("—")
                continue
            scale = math.degrees(1) if q == "beta" else 1.0
            cells.append(
                f"{scale * v['error']:+.3g} / {scale * v['stderr']:.2g} "
                f"({v['error'] / v['stderr']:+.1f})"
            )
        cal = (
            "sidecar"
            if r["calibration"] == "sidecar"
            else ("self" if r["calibration"] == "self-calibrated" else "camera given")
        )
        print(
            f"| {name} | {cal} | {'yes' if r['converged'] else 'no'}"
            f"{'' if r.get('trusted', True) else ' (untrusted)'}"
            f"{' freed ' + ','.join(r['freed']) if r.get('freed') else ''} | "
            + " | ".join(cells)
            + " |"
        )
    print(
        "\n| quantity | fits | RMS error | within 3 stderr (≥ 90%) | 68% interval holds | "
        "95% interval holds (≥ 85%) | widest 95% interval / RMS error (≤ 3): of all (median); "
        "of its group | white: within 3 / 95% holds |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for q, s in summary.items():
        rep, white = s["stderr"], s["stderr_white"]
        scale, unit = (math.degrees(1), "°") if q == "beta" else (1.0, " rad/s")
        label = f"{q}0" if q in QUANTITIES else q
        unit = " N m s" if q in DAMPING else unit
        print(
            f"| {label} | {s['n']} | {scale * s['rms_error']:.3g}{unit} | "
            f"{100 * rep['within_3_stderr']:.0f}% | {100 * rep['coverage68']:.0f}% | "
            f"{100 * rep['coverage95']:.0f}% | {rep['max_width_over_rms']:.1f} (median "
            f"{rep['median_width_over_rms']:.1f}); {rep['max_width_over_group_rms']:.1f} | "
            f"{100 * white['within_3_stderr']:.0f}% / {100 * white['coverage95']:.0f}% |"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "experiments" / "out" / "coverage"))
    parser.add_argument("--selfcal", default=str(REPO / "experiments" / "out" / "selfcal"))
    parser.add_argument("--independent", default=str(REPO / "experiments" / "out" / "independent"))
    parser.add_argument("--quick", action="store_true", help="a few cases of each kind")
    parser.add_argument(
        "--mujoco-only", action="store_true", help="only the MuJoCo recordings in --independent"
    )
    parser.add_argument(
        "--camera-known",
        action="store_true",
        help="give each MuJoCo recording's extraction its exact camera from its truth (as a "
        "user's --camera FILE would) instead of calibrating it from the video",
    )
    parser.add_argument(
        "--shutter-known",
        action="store_true",
        help="give the fit each recording's shutter time and timestamps from its truth (as a "
        "user's --exposure-ms and --timestamps would): the bars where the user knows them",
    )
    parser.add_argument("--only", default="", help="comma-separated parts of row names to (re)run")
    parser.add_argument("--summary-only", action="store_true", help="print the last run's tables")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    saved = out / "coverage.json"
    only = [part for part in args.only.split(",") if part]
    rows = (
        json.loads(saved.read_text())["rows"]
        if saved.exists() and (only or args.summary_only)
        else {}
    )
    if not args.summary_only:
        params = gyrofit.load_params()
        entries = cases(args)
        # a recording no longer there (removed, or renamed) leaves no row behind
        present = {entry[0] for entry in entries}
        rows = {name: row for name, row in rows.items() if name in present}
        for entry in entries:
            if only and not any(part in entry[0] for part in only):
                continue
            try:
                rows[entry[0]] = measure(entry, args, params)
            except gyrofit.GyrofitError as err:  # refused: by the extraction, or the fit's start
                rows[entry[0]] = {"error": str(err)}
            print(entry[0], json.dumps(rows[entry[0]], default=float), flush=True)
            write_json(saved, {"rows": rows, "summary": summarise(rows), "bars": BARS})
    summary = summarise(rows)
    write_json(saved, {"rows": rows, "summary": summary, "bars": BARS})
    print_tables(rows, summary)


if __name__ == "__main__":
    main()
