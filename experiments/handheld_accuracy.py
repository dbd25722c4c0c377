"""Experiment: hand-held recordings, self-calibrated from nothing but the video.

MuJoCo's renders of a phone held in the hand (``experiments/mujoco_recordings.py --cases
tuning`` and ``--cases held-out``: 1280x720, 8 s, H.264 at a phone's timing with ~3% of the
frames dropped, 30 and 60 fps; each ``NAME.mp4`` with ``NAME.truth.json``, which only this script
reads). Two sets: ``tune_*``, the only ones tuned on, and ``held_*``, measured only.

``--poses``: the camera path alone (:mod:`gyrofit.vision._camera_path`), the reference frame's
true camera and the table's true height given, against the truth's ``camera_frames``: the
rotation's error, and the pixels of the pivot, the tip (4.2 cm above it) and the table below it
through each frame's estimated camera against the true one.

    python experiments/handheld_accuracy.py --poses [--recordings /work/handheld-recordings]
        [--set tuning|held-out|all]

The benchmark (the default): every recording of the set extracted from the video alone (no
camera given), then fitted in pixel space (``gyrofit.fit``'s defaults, friction ``auto``):
alpha RMS after its constant (the camera's unknown turn about the vertical), beta RMS, whether
the camera was seen to move, the fit's verdict, delta_dot0's and gamma_dot0's % error, beta0's
error, and whether friction was reported (the recordings have none); a refusal is reported
with its message. ``--timing`` (instead): the extraction time of each hand-held recording of
the set (the walk-arounds aside) against the same video extracted as a tripod's (the scene's
check answering 'still': the same pixels, decoding and marker tracking, without the scene's
tracking in every frame and the path's calibration rounds), in the same run.

    python experiments/handheld_accuracy.py --set held-out|tuning [--timing] [--json FILE]

``--test-clips``: the unit tests' hand-held clips (``tests/data/handheld_*``): the first
``CLIP_SECONDS`` of two tuning recordings, halved to 640x360 (``cv2.INTER_AREA``) and encoded
again as H.264 with the original frames' time stamps (the 60 fps one keeping every other frame),
with the truth of the frames kept (its cameras' intrinsics halved likewise).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time

import cv2
import numpy as np
from self_calibration_accuracy import angle_errors  # (this folder: the same measure)

import gyrofit
import gyrofit.vision as gv
from gyrofit import fit as gf
from gyrofit.camera import Camera, project_points
from gyrofit.model._params import load_params
from gyrofit.vision import _camera_path as paths
from gyrofit.vision._calibration import layout_from_params
from gyrofit.vision._extract import _marker_colors, _track_markers
from gyrofit.vision._video_reader import VideoReader, probe_video

SETS = {"tuning": ("tune_",), "held-out": ("held_",), "all": ("tune_", "held_")}
ELL_TIP = 0.042  # a point on the tip's sphere, m above O


class _NoBar:
    total = None

    def update(self, *_):
        pass


def recordings(folder: pathlib.Path, which: str) -> list[pathlib.Path]:
    """The set's videos in ``folder``, those with a truth file."""
    found = sorted(folder.glob("*.mp4"))
    return [
        p
        for p in found
        if p.name.startswith(SETS[which]) and p.with_suffix("").with_suffix(".truth.json").exists()
    ]


def truth_of(video: pathlib.Path) -> dict:
    return json.loads(video.with_suffix("").with_suffix(".truth.json").read_text())


def true_cameras(doc: dict) -> tuple[Camera, Camera]:
    """The reference (first) frame's true camera and every frame's, stacked."""
    frames = doc["camera_frames"]
    K, R, t = (np.asarray(frames[key], float) for key in ("K", "R", "t"))
    size = dict(width=int(doc["width"]), height=int(doc["height"]))
    every = Camera(K=K, R=R, t=t, dist=np.zeros((len(t), 5)), **size)
    return Camera(K=K[0], R=R[0], t=t[0], dist=np.zeros(5), **size), every


def score_poses(video: pathlib.Path) -> dict:
    """The camera path of ``video`` against its truth, given the true reference camera and the
    table's true height (see the module docstring)."""
    doc = truth_of(video)
    info = probe_video(video, None)
    reader = VideoReader(video, None)
    colors, _ = _marker_colors(None, layout_from_params(load_params()))
    tracks, _, _, _, grays, _ = _track_markers(reader, colors, False, _NoBar())
    n = len(reader.times)
    if grays is None or len(grays) != n:
        grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for _, _, f in reader.frames()]
    toy = paths.toy_region(tracks, info.width, info.height)
    start = time.perf_counter()
    scene = paths.track_scene(enumerate(grays), toy, n)
    tracked = time.perf_counter()
    reference, true = true_cameras(doc)
    path = paths.solve_path(scene, reference)
    solved = time.perf_counter()
    table = float(doc["scene"]["pivot_height_above_table_m"])
    estimated = path.cameras(reference, table)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, ELL_TIP], [0.0, 0.0, -table]])
    errors = np.stack(
        [
            project_points(estimated, np.broadcast_to(p, (n, 3)), broadcast=True)
            - project_points(true, np.broadcast_to(p, (n, 3)), broadcast=True)
            for p in points
        ],
        axis=1,
    )
    rms = np.sqrt(np.mean(np.sum(errors**2, axis=-1), axis=0))
    relative = np.asarray(true.R) @ np.asarray(reference.R).T
    cosine = (np.trace(path.rotations @ np.swapaxes(relative, 1, 2), axis1=1, axis2=2) - 1) / 2
    turn_error = np.degrees(np.arccos(np.clip(cosine, -1, 1)))
    turn = np.degrees(np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return {
        "frames": n,
        "keyframes": int(len(np.unique(scene.keyframe[scene.keyframe >= 0]))),
        "points_median": int(np.median(scene.points)),
        "posed": int(path.posed.sum()),
        "turn_max_deg": float(turn.max()),
        "turn_error_median_deg": float(np.median(turn_error)),
        "turn_error_max_deg": float(turn_error.max()),
        "pivot_rms_px": float(rms[0]),
        "tip_rms_px": float(rms[1]),
        "table_rms_px": float(rms[2]),
        "track_ms_per_frame": 1000 * (tracked - start) / n,
        "solve_ms_per_frame": 1000 * (solved - tracked) / n,
    }


def measure(video: pathlib.Path, params) -> dict:
    """Extraction from the video alone and the pixel fit, against the truth (see the module
    docstring)."""
    doc = truth_of(video)
    truth = np.asarray(doc["truth"], float)
    start = time.perf_counter()
    try:
        obs = gv.extract(video, progress=False, use_sidecar=False)
    except gyrofit.InputError as err:
        return {"refused": str(err), "extract_s": time.perf_counter() - start}
    extract_s = time.perf_counter() - start
    if obs.n_frames != len(truth):
        raise SystemExit(f"{video}: {obs.n_frames} frames extracted, the truth has {len(truth)}")
    alpha, beta = angle_errors(obs, truth)
    record = obs.metadata.get("calibration_details", {}).get("camera_path") or {}
    row = {
        "view_tilt_deg": float(doc["camera_pose"]["tilt_from_vertical_deg"]),
        "moving": obs.frame_cameras is not None,
        "alpha_rms_deg": alpha,
        "beta_rms_deg": beta,
        "table_height_m": record.get("table_height_m"),
        "true_table_height_m": float(doc["scene"]["pivot_height_above_table_m"]),
        "extract_s": extract_s,
    }
    start = time.perf_counter()
    result = gf.fit(obs, params, progress=False)
    x0 = np.asarray(doc["x0"], float)
    row.update(
        {
            "fit_s": time.perf_counter() - start,
            "converged": result.converged,
            "reason": result.reason,
            "delta_dot_err_pct": 100 * (result.fitted["delta_dot"] / x0[7] - 1),
            "beta0_err_deg": math.degrees(result.fitted["beta"] - x0[1]),
            "gamma_dot_err_pct": 100 * (result.fitted["gamma_dot"] / x0[6] - 1),
            "friction": list(result.friction.fitted) if result.friction is not None else [],
            "stderr": result.stderr,
            "inside95": {
                name: bool(result.interval95[name][0] < x0[i] < result.interval95[name][1])
                for name, i in (("beta", 1), ("gamma_dot", 6), ("delta_dot", 7))
            },
        }
    )
    return row


def timing(videos: list[pathlib.Path]) -> dict:
    """Extraction seconds of each hand-held recording (8 s, 1280x720) against the same video
    extracted as a tripod's: the first pass's check of the scene answering 'still', so that the
    shake registration replaces the scene's tracking in every frame and the calibration is made
    once, without a path (the same pixels, decoding and marker tracking in both). Each is
    extracted once beforehand (the file cached)."""
    from unittest import mock

    from gyrofit.vision import _extract

    measured = _extract.scene_motion
    rows = {}
    for video in videos:
        gv.extract(video, progress=False, use_sidecar=False)
        start = time.perf_counter()
        try:
            gv.extract(video, progress=False, use_sidecar=False)
        except gyrofit.InputError:
            continue  # (refused: not timed)
        moving = time.perf_counter() - start
        still = lambda tracks: {**measured(tracks), "moving": False}  # noqa: E731
        with mock.patch.object(_extract, "scene_motion", still):
            start = time.perf_counter()
            try:
                gv.extract(video, progress=False, use_sidecar=False)
            except gyrofit.InputError:
                continue
            tripod = time.perf_counter() - start
        rows[video.stem] = {"hand_held_s": moving, "as_tripod_s": tripod, "ratio": moving / tripod}
    return rows


CLIP_SECONDS = 2.5
CLIP_BITRATE = 2_500_000
TEST_CLIPS = {  # test clip -> (tuning recording, keep every this many frames)
    "handheld_top_free": ("tune_top_free_60", 2),
    "handheld_oblique_free": ("tune_oblique55_free", 1),
}


def _halved(K) -> np.ndarray:
    """Intrinsics of a picture halved in each direction (pixel centres at integers)."""
    K = np.array(K, float)
    K[0, 0] /= 2
    K[1, 1] /= 2
    K[0, 2] = (K[0, 2] + 0.5) / 2 - 0.5
    K[1, 2] = (K[1, 2] + 0.5) / 2 - 0.5
    return K


def make_test_clip(source: pathlib.Path, out: pathlib.Path, every: int) -> None:
    """A short, small copy of a tuning recording for the unit tests (see the module
    docstring): ``out`` (.mp4) and its ``.truth.json``."""
    import fractions

    import av

    doc = truth_of(source)
    t = np.asarray(doc["t"], float)
    keep = np.flatnonzero(t <= t[0] + CLIP_SECONDS)[::every]
    stamps = np.asarray(doc["timing"]["stamps"])[keep]
    clock = int(doc["timing"]["clock_hz"])
    width, height = int(doc["width"]) // 2, int(doc["height"]) // 2
    fps = float(doc["fps"]) / every
    container = av.open(str(out), "w", format="mp4")
    stream = container.add_stream("libx264", rate=fractions.Fraction(fps).limit_denominator(1001))
    stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
    stream.time_base = fractions.Fraction(1, clock)
    stream.codec_context.time_base = stream.time_base
    stream.codec_context.thread_count = 1
    stream.bit_rate = CLIP_BITRATE
    stream.options = {"preset": "veryfast", "profile": "high", "g": str(round(fps)), "bf": "0"}
    capture = cv2.VideoCapture(str(source))
    stamp_of = dict(zip(keep.tolist(), stamps.tolist()))
    for k in range(int(keep[-1]) + 1):
        ok, frame = capture.read()
        if not ok:
            raise SystemExit(f"{source}: frame {k} does not decode")
        if k in stamp_of:
            small = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
            picture = av.VideoFrame.from_ndarray(small, format="bgr24")
            picture.pts, picture.time_base = int(stamp_of[k]), stream.time_base
            for packet in stream.encode(picture):
                container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    frames = doc["camera_frames"]
    camera = dict(doc["camera"], K=_halved(doc["camera"]["K"]).tolist())
    truth = {
        "note": (
            f"the first {CLIP_SECONDS:g} s of {source.name} (every {every} frame(s)), halved to "
            f"{width}x{height} and encoded again (experiments/handheld_accuracy.py --test-clips)"
        ),
        "case": doc["case"],
        "fps": fps,
        "n_frames": len(keep),
        "width": width,
        "height": height,
        "exposure_s": doc["exposure_s"],
        "camera": camera,
        "camera_pose": doc["camera_pose"],
        "markers": doc["markers"],
        "state_names": doc["state_names"],
        "x0": doc["x0"],
        "t": t[keep].tolist(),
        "truth": np.asarray(doc["truth"])[keep].tolist(),
        "damping": doc["damping"],
        "scene": doc["scene"],
        "params": doc["params"],
        "camera_frames": {
            "K": [_halved(K).tolist() for K in np.asarray(frames["K"])[keep]],
            "R": np.asarray(frames["R"])[keep].tolist(),
            "t": np.asarray(frames["t"])[keep].tolist(),
            "note": frames["note"],
        },
    }
    out.with_suffix("").with_suffix(".truth.json").write_text(json.dumps(truth))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", default="/work/handheld-recordings")
    parser.add_argument("--set", choices=tuple(SETS), default="tuning")
    parser.add_argument("--poses", action="store_true", help="score the camera path alone")
    parser.add_argument(
        "--timing", action="store_true", help="time hand-held against tripod extraction alone"
    )
    parser.add_argument("--json", default="", help="write the rows to this file")
    parser.add_argument(
        "--test-clips", action="store_true", help="write the unit tests' hand-held clips"
    )
    args = parser.parse_args()
    if args.test_clips:
        data = pathlib.Path(__file__).resolve().parent.parent / "tests" / "data"
        for name, (source, every) in TEST_CLIPS.items():
            make_test_clip(
                pathlib.Path(args.recordings) / f"{source}.mp4", data / f"{name}.mp4", every
            )
            print(f"wrote {data / name}.mp4 and its truth")
        return
    videos = recordings(pathlib.Path(args.recordings), args.set)
    if args.poses:
        print(
            "| recording | turn max | keyframes | points | rotation error median / max | "
            "pivot | tip | table (px RMS) | tracking + solving ms/frame |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for video in videos:
            r = score_poses(video)
            print(
                f"| {video.stem} | {r['turn_max_deg']:.2f}° | {r['keyframes']} | "
                f"{r['points_median']} | {r['turn_error_median_deg']:.3f}° / "
                f"{r['turn_error_max_deg']:.3f}° | {r['pivot_rms_px']:.2f} | "
                f"{r['tip_rms_px']:.2f} | {r['table_rms_px']:.2f} | "
                f"{r['track_ms_per_frame']:.0f} + {r['solve_ms_per_frame']:.1f} |",
                flush=True,
            )
        return
    if args.timing:
        rows = {"timing": timing([v for v in videos if "walk" not in v.stem])}
        print("\nextraction, hand-held against the same video extracted as a tripod's:")
        for name, t in rows["timing"].items():
            print(
                f"{name}: hand-held {t['hand_held_s']:.1f} s, as a tripod's "
                f"{t['as_tripod_s']:.1f} s ({t['ratio']:.2f}x)",
                flush=True,
            )
        if args.json:
            pathlib.Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
        return
    params = gyrofit.load_params()
    rows = {}
    for video in videos:
        rows[video.stem] = measure(video, params)
        print(video.stem, json.dumps(rows[video.stem], default=float), flush=True)
    print(
        f"\n{args.set} set: extraction from the video alone, then the pixel fit\n\n"
        "| recording | moving | alpha RMS | beta RMS | table cm (true) | converged | delta_dot0 | "
        "beta0 | gamma_dot0 | friction | extract s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        if "refused" in r:
            print(f"| {name} | refused: {r['refused']} |||||||||")
            continue
        table = "—" if r["table_height_m"] is None else f"{100 * r['table_height_m']:.1f}"
        print(
            f"| {name} | {'yes' if r['moving'] else 'no'} | {r['alpha_rms_deg']:.2f}° | "
            f"{r['beta_rms_deg']:.3f}° | {table} ({100 * r['true_table_height_m']:.1f}) | "
            f"{'yes' if r['converged'] else 'no: ' + r['reason']} | "
            f"{r['delta_dot_err_pct']:+.3f}% | {r['beta0_err_deg']:+.3f}° | "
            f"{r['gamma_dot_err_pct']:+.2f}% | {', '.join(r['friction']) or 'none'} | "
            f"{r['extract_s']:.0f} |"
        )
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
