"""Independent test recordings: MuJoCo's physics and MuJoCo's OpenGL renderer, truth kept apart.

Videos of the toy gyroscope made without any of gyrofit's own drawing or vision code, so that
gyrofit's extractor and fit can be tried on pictures gyrofit did not draw. Only the toy's numbers
come from gyrofit (``gyrofit.load_params()``: masses, inertias, L, g and ``params.geometry``);
``--check`` also runs ``gyrofit.simulate`` once, to compare the physics. The parts (scene, camera,
physics, exposure, recording, cases) are the package ``experiments/mujoco_recording/``.

Outputs per case: ``NAME.mp4`` and ``NAME.truth.json`` (never ``NAME.json``, which gyrofit would
read as a camera sidecar).

    python experiments/mujoco_recordings.py --out experiments/out/independent [--cases A,B]
        [--check] [--check-only] [--list] [--t-end 7] [--fps 30] [--frames-png]
    python experiments/mujoco_recordings.py --test-clip     # tests/data/mujoco_top_tilted.*
    python experiments/mujoco_recordings.py --out /work/handheld-recordings --cases tuning

``--cases`` takes case names and set names (``tripod``, the still cameras, the default;
``tuning``; ``held-out``, never to be tuned on: see ``mujoco_recording/cases.py``; ``all``).

PNG frames (``--frames-png``, and the plain frames of ``--check-only``) always go to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

import numpy as np
from mujoco_recording.camera import camera_for, path_cameras, visibility
from mujoco_recording.cases import CASES, SETS, TRIPOD, Case, cases_in, test_clip_case
from mujoco_recording.checks import camera_motion, check_camera, check_physics, check_stamps
from mujoco_recording.exposure import choose_subframes
from mujoco_recording.mjcf import build_model
from mujoco_recording.physics import run_physics
from mujoco_recording.recording import record
from mujoco_recording.toy import Toy

REPO = pathlib.Path(__file__).resolve().parent.parent
TEST_CLIP = REPO / "tests" / "data" / "mujoco_top_tilted"


def describe(case: Case, toy: Toy, texdir, fps=None, t_end=None):
    cam, pose = camera_for(case)
    model = build_model(case, toy, texdir)
    plan, qpos, _, states = run_physics(
        case, toy, model, fps or case.fps, t_end or case.t_end, case.subframes
    )
    truth = states[plan.frame_index]
    cameras = path_cameras(case, plan.times)[0] if case.camera_path.moving else None
    seen = cam if cameras is None else [cameras[i] for i in plan.frame_index]
    margin, near = visibility(case, toy, seen, truth)
    counts, motion = choose_subframes(case, toy, cam, plan, qpos, cameras)
    W, H = case.size
    px = pose["pivot_px"]
    print(
        f"{case.name:<20} {case.set:<8} {case.view:<8} {W}x{H} f={case.focal_px / W:.2f}W "
        f"d={pose['distance_to_pivot_m'] * 100:.0f}cm h={pose['height_above_table_m'] * 100:.0f}cm "
        f"tilt={pose['tilt_from_vertical_deg']:.1f} elev={pose['elevation_deg']:.1f} "
        f"roll={pose['roll_deg']:g} "
        f"pivot=({px[0] - (W - 1) / 2:+.0f},{px[1] - (H - 1) / 2:+.0f})px from centre | "
        f"beta0={case.x0_deg[1]:g} dd={case.rates[3]:+g} gd={case.rates[2]:+g} | "
        f"beta {np.degrees(truth[:, 1].min()):.1f}..{np.degrees(truth[:, 1].max()):.1f} deg, "
        f"margin {margin:.0f}px, nearest {near * 100:.1f}cm | motion/exposure up to "
        f"{motion.max():.0f}px, sub-frames {counts.mean():.2f} on average | "
        f"{len(plan.frame_times)} frames, camera {case.camera_path.describe()['kind']}"
    )


def report_moving(case: Case, out_dir: pathlib.Path):
    """Print how OpenCV reads a phone case's time stamps and how far its camera moved."""
    doc = json.loads((out_dir / f"{case.name}.truth.json").read_text())
    if case.timing is not None:
        got = check_stamps(out_dir / f"{case.name}.mp4", doc)
        print(
            f"  time stamps: OpenCV reads {got['frames']} frames, within "
            f"{got['vs_stamps_s'] * 1e6:.1f} us of the stamps written and "
            f"{got['vs_true_s'] * 1e6:.1f} us of the true times "
            f"({len(doc['timing']['dropped_slots'])} slots dropped)"
        )
    if case.camera_path.moving:
        motion = camera_motion(doc)
        hand, mean = motion["hand"], motion["about_mean"]
        print(
            f"  camera: hand turn RMS {hand['turn_rms_deg']:.3f} peak {hand['turn_peak_deg']:.3f} "
            f"deg, shift RMS {hand['shift_rms_mm']:.2f} peak {hand['shift_peak_mm']:.2f} mm; "
            f"about the mean pose turn RMS {mean['turn_rms_deg']:.3f} peak "
            f"{mean['turn_peak_deg']:.3f} deg, shift RMS {mean['shift_rms_mm']:.2f} peak "
            f"{mean['shift_peak_mm']:.2f} mm; azimuth swept {motion['azimuth_swept_deg']:+.2f} deg"
        )


def select(spec: str | None) -> list[Case]:
    """The cases named by ``spec``: comma-separated case and set names (None: the tripod set)."""
    names = (spec or TRIPOD).split(",")
    selected = []
    for name in (n.strip() for n in names):
        if name == "all":
            selected += list(CASES.values())
        elif name in SETS:
            selected += cases_in(name)
        elif name in CASES:
            selected.append(CASES[name])
        else:
            raise SystemExit(
                f"unknown case or set {name!r}; sets: {', '.join(SETS)}, all; "
                f"cases: {', '.join(CASES)}"
            )
    return list({c.name: c for c in selected}.values())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "experiments" / "out" / "independent"))
    parser.add_argument(
        "--cases",
        help=f"comma-separated case and set names ({', '.join(SETS)}, all; default: {TRIPOD})",
    )
    parser.add_argument("--list", action="store_true", help="describe the cases and exit")
    parser.add_argument("--check", action="store_true", help="run the self-checks first")
    parser.add_argument("--check-only", action="store_true", help="self-checks, no videos")
    parser.add_argument("--test-clip", action="store_true", help=f"write {TEST_CLIP}.*")
    parser.add_argument("--t-end", type=float)
    parser.add_argument("--fps", type=float)
    parser.add_argument("--frames-png", default="", help="frame numbers to save as PNG, e.g. 0,90")
    args = parser.parse_args(argv)

    toy = Toy.load()
    if args.test_clip:
        selected = [test_clip_case()]
        out_dir = TEST_CLIP.parent
    else:
        selected = select(args.cases)
        out_dir = pathlib.Path(args.out)
    png = tuple(int(v) for v in args.frames_png.split(",") if v.strip())
    png_dir = pathlib.Path(args.out)

    with tempfile.TemporaryDirectory(prefix="gyro_mj_") as tmp:
        texdir = pathlib.Path(tmp)
        if args.list:
            for case in selected:
                describe(case, toy, texdir, args.fps, args.t_end)
            return
        if args.check or args.check_only:
            plain = [c for c in selected if c.damping == (0.0, 0.0)] or [CASES["top_center_ccw"]]
            check_physics(plain[0], toy, texdir)
            check_physics(CASES["friction_oblique"], toy, texdir, t_end=10.0)
            worst = {}
            for case in selected:
                res = check_camera(case, toy, texdir, png_dir if args.check_only else None)
                for (name, kind), (err, _) in res.items():
                    if err is not None:
                        worst[(name, kind)] = max(worst.get((name, kind), 0.0), err)
            print(
                "camera check, worst over the cases: "
                + ", ".join(f"{n} ({k}) {e:.3f} px" for (n, k), e in sorted(worst.items()))
            )
            if args.check_only:
                return
        total = time.perf_counter()
        for case in selected:
            info = record(case, toy, out_dir, texdir, args.fps, args.t_end, png, png_dir)
            print(
                f"{info['name']}: {info['frames']} frames in {info['seconds']:.0f} s, "
                f"{info['bytes'] / 1e3:.0f} kB, toy margin {info['margin_px']:.0f} px",
                flush=True,
            )
            if case.timing is not None or case.camera_path.moving:
                report_moving(case, out_dir)
        print(f"total {time.perf_counter() - total:.0f} s for {len(selected)} clip(s) in {out_dir}")


if __name__ == "__main__":
    sys.exit(main())
