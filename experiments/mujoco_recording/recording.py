"""One recording: sub-frames averaged into frames, the video, and the truth file beside it.

Frame k shows its time t_k (k / fps, or a phone's jittered times with frames dropped:
``exposure.PhoneTiming``), the exposure (half the nominal frame interval) centred on it: S
sub-frames averaged in linear light, each with a mean-zero sub-pixel jitter of the principal
point (anti-aliasing without MSAA, which software OpenGL makes slow) and translucent copies of the
spokes spread over the rotor's turn during the sub-frame (a smooth spin blur); a moving camera
(a path whose ``moving`` is true) is re-placed at its pose for every sub-frame, so it blurs the
picture as it moves. Then the sensor (``sensor.py``: a slight gain, vignetting, an optional
smooth whole-image shake, recorded, sensor noise), and the video (``video.py``: mp4v, or H.264
with each frame's time stamp).
"""

from __future__ import annotations

import pathlib
import time
from typing import TYPE_CHECKING

import cv2
import numpy as np
from tqdm import tqdm

from .camera import path_cameras, visibility
from .camera_paths import image_shake
from .exposure import choose_subframes, jitter_pattern
from .physics import run_physics
from .renderer import CaseRenderer
from .sensor import Sensor, to_linear
from .truth import camera_frames_document, timing_document, truth_document, write_truth
from .video import default_bitrate, open_video, video_codec

if TYPE_CHECKING:
    from .cases import Case
    from .toy import Toy


def record(
    case: Case, toy: Toy, out_dir: pathlib.Path, texdir, fps=None, t_end=None, png=(), png_dir=None
):
    """Render one clip and write NAME.mp4 and NAME.truth.json; returns a summary dict."""
    png_dir = out_dir if png_dir is None else png_dir
    start = time.perf_counter()
    fps = case.fps if fps is None else fps
    t_end = case.t_end if t_end is None else t_end
    renderer = CaseRenderer(case, toy, texdir)
    try:
        plan, qpos, qvel, states = run_physics(
            case, toy, renderer.model, fps, t_end, case.subframes
        )
        truth = states[plan.frame_index]
        moving = case.camera_path.moving
        cameras, poses = path_cameras(case, plan.times) if moving else (None, None)
        seen = renderer.camera if cameras is None else [cameras[i] for i in plan.frame_index]
        margin, near = visibility(case, toy, seen, truth)
        if margin < 0:
            print(f"warning: {case.name}: the toy leaves the image by {-margin:.0f} px")
        rng = np.random.default_rng(case.seed)
        W, H = case.size
        n = len(plan.frame_times)
        shake = image_shake(rng, n, fps, case.shake_px)
        sensor = Sensor.draw(rng, case.size)
        bitrate = case.bitrate or default_bitrate(case.size, case.codec, fps)
        stamps = None if case.timing is None else case.timing.stamps(plan.frame_times)
        out_dir.mkdir(parents=True, exist_ok=True)
        video = open_video(case, out_dir / f"{case.name}.mp4", fps, bitrate)
        counts, motion = choose_subframes(case, toy, renderer.camera, plan, qpos, cameras)
        cv2.setRNGSeed(case.seed)  # the sensor's noise
        for k in tqdm(range(n), desc=case.name, unit="frame", leave=False):
            S = int(counts[k])
            acc = np.zeros((H, W, 3), np.float32)
            for idx, jitter in zip(plan.sub_index[S][k], jitter_pattern(S)):
                turn = float(qvel[idx, 3]) * plan.exposure / S
                cam = None if cameras is None else cameras[idx]
                acc += to_linear(
                    renderer.render(qpos[idx], jitter=jitter, spoke_turn=turn, camera=cam)
                )
            bgr = sensor.develop(acc, S, None if shake is None else shake[k])
            video.write(bgr, None if stamps is None else stamps[k])
            if k in png:
                png_dir.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(png_dir / f"{case.name}_frame{k}.png"), bgr)
        video.close()
        doc = truth_document(case, toy, renderer, plan, truth, fps, shake, counts)
        doc["toy_motion_px_per_exposure"] = {
            "max": float(motion.max()),
            "median": float(np.median(motion)),
        }
        doc["image"] = sensor.settings() | {"codec": video_codec(case), "bitrate": bitrate}
        doc["checks"] = {"min_margin_px": margin, "nearest_toy_depth_m": near}
        if case.timing is not None:
            doc["timing"] = timing_document(case.timing, fps, t_end, stamps)
        if moving:
            frames = plan.frame_index
            doc["camera_path"] = case.camera_path.describe()
            doc["camera_frames"] = camera_frames_document(
                [cameras[i] for i in frames], [poses[i] for i in frames]
            )
        write_truth(out_dir / f"{case.name}.truth.json", doc, case.digits)
    finally:
        renderer.close()
    seconds = time.perf_counter() - start
    return {
        "name": case.name,
        "seconds": seconds,
        "bytes": video.path.stat().st_size,
        "frames": n,
        "margin_px": margin,
    }
