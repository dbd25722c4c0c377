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
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import cv2
import numpy as np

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
    tracks, _, _, _, grays = _track_markers(reader, colors, False, _NoBar())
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", default="/work/handheld-recordings")
    parser.add_argument("--set", choices=tuple(SETS), default="tuning")
    parser.add_argument("--poses", action="store_true", help="score the camera path alone")
    args = parser.parse_args()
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
    raise SystemExit("give --poses (the full benchmark is not written yet)")


if __name__ == "__main__":
    main()
