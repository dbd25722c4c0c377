"""Extraction speed: frames per second at 640x480, the whole of ``gyrofit.vision.extract``.

Goal (issue 4): >= 200 frames/s at 640x480 on the 2-core development machine.
Peers, in the same run and on the same file:

* ``decode``: OpenCV decoding every frame and nothing else (a floor no extractor can beat; the
  extractor decodes twice: once for the markers, once for the camera shake);
* ``naive``: the obvious per-frame loop -- full-frame HSV, one threshold and moments per marker.

The extractor does more than the naive loop (tracking windows, outline centres in side views,
background registration, calibration, the sphere geometry), so the ratio to ``naive`` says
what that costs.

Self-calibration (issue 10's goal: it adds at most 2 s to a 7 s 720p recording): each recording
is also extracted without its camera (the camera estimated from the video), and the seconds that
adds over the extraction with the camera given are reported -- for the study's recordings and,
where ``experiments/mujoco_recordings.py`` has made them, MuJoCo's 1280x720 clips (their camera
from ``NAME.truth.json``).

    python experiments/bench_extract.py               # the study's recordings, about 30 s
    python experiments/bench_extract.py --repeat 5
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

import cv2

import gyrofit
import gyrofit.render as gr
import gyrofit.vision as gv
from gyrofit.camera import camera_from_dict
from gyrofit.observations import Observations
from gyrofit.recording import sidecar_path

REPO = pathlib.Path(__file__).resolve().parent.parent
VIDEOS = REPO / "data" / "videos"
OUT = REPO / "experiments" / "out"


def decode_fps(path) -> float:
    cap = cv2.VideoCapture(str(path))
    n, start = 0, time.perf_counter()
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    return n / (time.perf_counter() - start)


def naive_fps(path) -> float:
    colors = gv.default_marker_colors()
    cap = cv2.VideoCapture(str(path))
    n, start = 0, time.perf_counter()
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        for name in ("tip", "ring"):
            m = cv2.moments(colors[name].mask(hsv), binaryImage=True)
            _ = (m["m10"] / m["m00"], m["m01"] / m["m00"]) if m["m00"] else None
        n += 1
    cap.release()
    return n / (time.perf_counter() - start)


def extract_fps(path, **kwargs) -> tuple[float, Observations]:
    start = time.perf_counter()
    obs = gv.extract(path, progress=False, **kwargs)
    return obs.n_frames / (time.perf_counter() - start), obs


def recordings() -> dict[str, pathlib.Path]:
    found = {p.stem: p for p in sorted(VIDEOS.glob("*.mp4")) if sidecar_path(p).exists()}
    if found:
        return found
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "bench_extract_top.mp4"
    if not path.exists():
        shot = gr.make_shot(
            gyrofit.preset("ccw_top"), view="top", t_end=3.0, recording=gr.RECORDING, seed=1
        )
        shot.write(path, progress=True)
    return {"ccw_top (rendered)": path}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--repeat", type=int, default=3, help="runs per measurement (the median is reported)"
    )
    args = parser.parse_args()
    videos = recordings()
    first = next(iter(videos.values()))
    gv.extract(first, progress=False)  # warm-up: imports, first-call allocations
    print(
        f"{'video':22s} {'size':>9s} {'decode':>8s} {'naive':>8s} {'extract':>8s} {'no-shake':>9s} "
        f"{'auto':>8s}   extract/decode  extract/naive   (frames/s, median of {args.repeat})"
    )
    all_fps = []
    for name, path in videos.items():
        info = gv.probe_video(path)
        dec = statistics.median(decode_fps(path) for _ in range(args.repeat))
        nai = statistics.median(naive_fps(path) for _ in range(args.repeat))
        ext = statistics.median(extract_fps(path)[0] for _ in range(args.repeat))
        nos = statistics.median(extract_fps(path, stabilize=False)[0] for _ in range(args.repeat))
        auto = statistics.median(
            extract_fps(path, use_sidecar=False)[0] for _ in range(args.repeat)
        )  # self-calibrated
        all_fps.append(ext)
        print(
            f"{name:22s} {info.width:4d}x{info.height:<4d} {dec:8.0f} {nai:8.0f} {ext:8.0f} "
            f"{nos:9.0f} {auto:8.0f}"
            f"   {ext / dec:14.2f}  {ext / nai:13.2f}"
        )
    worst = min(all_fps)
    print(
        f"\nslowest full extraction: {worst:.0f} frames/s "
        f"({'meets' if worst >= 200 else 'misses'} the 200 frames/s goal)"
    )
    print("\nself-calibration: seconds it adds to the extraction (camera given), per recording")
    columns = ("size", "frames", "given s", "self-cal s", "adds s")
    print(f"{'video':22s} " + " ".join(f"{c:>10s}" for c in columns))
    clips = dict(videos)
    for truth in sorted((OUT / "independent").glob("*.truth.json")):
        video = truth.with_name(truth.name.replace(".truth.json", ".mp4"))
        if video.exists() and gv.probe_video(video).height >= 720:
            clips[f"mujoco {video.stem}"] = video
    for name, path in clips.items():
        camera = None
        truth = path.with_name(path.stem + ".truth.json")
        if truth.exists():
            doc = json.loads(truth.read_text())
            camera = camera_from_dict(doc["camera"], doc["width"], doc["height"])
        given = statistics.median(timed(path, camera=camera) for _ in range(args.repeat))
        try:
            auto = statistics.median(timed(path, use_sidecar=False) for _ in range(args.repeat))
        except gyrofit.InputError as err:
            print(f"{name:22s} refused: {err}")
            continue
        info = gv.probe_video(path)
        size = f"{info.width}x{info.height}"
        print(
            f"{name:22s} {size:>10s} {info.n_frames:10d} {given:10.2f} {auto:10.2f} "
            f"{auto - given:10.2f}"
        )


def timed(path, **kwargs) -> float:
    start = time.perf_counter()
    gv.extract(path, progress=False, **kwargs)
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
