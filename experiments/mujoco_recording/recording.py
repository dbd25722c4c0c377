"""One recording: sub-frames averaged into frames, the video, and the truth file beside it.

Frame k shows t = k / fps, the exposure (half the frame interval) centred on it: S sub-frames
averaged in linear light, each with a mean-zero sub-pixel jitter of the principal point
(anti-aliasing without MSAA, which software OpenGL makes slow) and translucent copies of the
spokes spread over the rotor's turn during the sub-frame (a smooth spin blur); then a slight gain,
vignetting, an optional smooth handheld shake (whole-image sub-pixel shift, recorded), sensor
noise (Gaussian read noise + shot noise), mp4v.
"""

from __future__ import annotations

import json
import os
import pathlib
import time
from typing import TYPE_CHECKING

import cv2
import mujoco
import numpy as np
from tqdm import tqdm

from gyrofit._constants import STATE_NAMES  # (the truth file's column names)

from .camera import visibility
from .camera_paths import image_shake
from .exposure import SUBFRAME_SPACING_PX, choose_subframes, jitter_pattern
from .physics import MAX_STEP_S, run_physics
from .renderer import CaseRenderer
from .scene import PIVOT_HEIGHT_M

if TYPE_CHECKING:
    from .cases import Case
    from .toy import Toy


SRGB_TO_LINEAR = ((np.arange(256) / 255.0) ** 2.2).astype(np.float32)


def _round(x, digits):
    if isinstance(x, dict):
        return {k: _round(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_round(v, digits) for v in x]
    if isinstance(x, np.ndarray):
        return _round(x.tolist(), digits)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(f"{float(x):.{digits}g}")
    return x


def _atomic_write_text(path: pathlib.Path, text: str):
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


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
        margin, near = visibility(case, toy, renderer.camera, truth)
        if margin < 0:
            print(f"warning: {case.name}: the toy leaves the image by {-margin:.0f} px")
        rng = np.random.default_rng(case.seed)
        W, H = case.size
        n = len(plan.frame_times)
        shake = image_shake(rng, n, fps, case.shake_px)
        gain = float(rng.uniform(0.92, 1.12))
        read_sigma = float(rng.uniform(1.2, 2.4))
        shot_k = float(rng.uniform(0.15, 0.35))  # variance per DN of signal
        vignette = float(rng.uniform(0.08, 0.22))
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - (W - 1) / 2) ** 2 + (yy - (H - 1) / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        shade = (gain * (1 - vignette * r2))[..., None].astype(np.float32)
        bitrate = case.bitrate or (4_000_000 if W * H > 640 * 480 else 1_500_000)
        out_dir.mkdir(parents=True, exist_ok=True)
        video = out_dir / f"{case.name}.mp4"
        tmp_video = out_dir / f".{case.name}.partial.mp4"
        writer = cv2.VideoWriter(
            str(tmp_video),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*"mp4v"),
            fps,
            (W, H),
            [cv2.VIDEOWRITER_PROP_BITRATE, bitrate],
        )
        if not writer.isOpened():
            raise SystemExit(f"cannot open a video writer for {tmp_video}")
        counts, motion = choose_subframes(case, toy, renderer.camera, plan, qpos)
        shade = np.repeat(shade, 3, axis=2).astype(np.float32)
        noise = np.empty((H, W, 3), np.float32)
        cv2.setRNGSeed(case.seed)
        for k in tqdm(range(n), desc=case.name, unit="frame", leave=False):
            S = int(counts[k])
            acc = np.zeros((H, W, 3), np.float32)
            for idx, jitter in zip(plan.sub_index[S][k], jitter_pattern(S)):
                turn = float(qvel[idx, 3]) * plan.exposure / S
                acc += cv2.LUT(
                    renderer.render(qpos[idx], jitter=jitter, spoke_turn=turn), SRGB_TO_LINEAR
                )
            acc = cv2.multiply(acc, shade, scale=1.0 / S)
            np.clip(acc, 0.0, 1.0, out=acc)
            img = cv2.pow(acc, 1 / 2.2) * np.float32(255.0)  # gamma-encoded again
            if shake is not None:
                M = np.float32([[1, 0, shake[k, 0]], [0, 1, shake[k, 1]]])
                img = cv2.warpAffine(
                    img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
                )
            sigma = cv2.sqrt(img * np.float32(shot_k) + np.float32(read_sigma**2))
            cv2.randn(noise, 0.0, 1.0)
            img += sigma * noise + np.float32(0.5)
            np.clip(img, 0.0, 255.0, out=img)
            rgb = img.astype(np.uint8)
            bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            writer.write(bgr)
            if k in png:
                png_dir.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(png_dir / f"{case.name}_frame{k}.png"), bgr)
        writer.release()
        os.replace(tmp_video, video)
        doc = truth_document(case, toy, renderer, plan, truth, fps, shake, counts)
        doc["toy_motion_px_per_exposure"] = {
            "max": float(motion.max()),
            "median": float(np.median(motion)),
        }
        doc["image"] = {
            "gain": gain,
            "vignette": vignette,
            "read_noise_dn": read_sigma,
            "shot_noise_var_per_dn": shot_k,
            "gamma": 2.2,
            "codec": "mp4v",
            "bitrate": bitrate,
        }
        doc["checks"] = {"min_margin_px": margin, "nearest_toy_depth_m": near}
        _atomic_write_text(
            out_dir / f"{case.name}.truth.json", json.dumps(_round(doc, case.digits)) + "\n"
        )
    finally:
        renderer.close()
    seconds = time.perf_counter() - start
    return {
        "name": case.name,
        "seconds": seconds,
        "bytes": video.stat().st_size,
        "frames": n,
        "margin_px": margin,
    }


def truth_document(case, toy, renderer, plan, truth, fps, shake, counts):
    W, H = case.size
    cam = renderer.camera
    markers = {
        name: {k: m[k] for k in ("body", "position_m", "bgr", "radius_m", "glossy")}
        | {"hue_shift_deg": m["hue_shift_deg"], "saturation": m["saturation"]}
        for name, m in renderer.scene["markers"].items()
    }
    doc = {
        "generator": f"mujoco {mujoco.__version__}",
        "generator_detail": {
            "physics": "MuJoCo RK4, ball joint at O + hinge at G, contacts/constraints off",
            "max_step_s": MAX_STEP_S,
            "renderer": f"MuJoCo OpenGL ({os.environ.get('MUJOCO_GL', 'default')})",
            "script": "experiments/mujoco_recordings.py",
        },
        "case": {
            "name": case.name,
            "description": case.description,
            "view": case.view,
            "seed": case.seed,
        },
        "fps": fps,
        "n_frames": len(plan.frame_times),
        "width": W,
        "height": H,
        "exposure_s": plan.exposure,
        "subframes": int(counts.max()),
        "subframes_per_frame": counts,
        "subframes_note": "frame k averages S_k = subframes_per_frame[k] renders at t_k + "
        "exposure_s * ((j + 0.5) / S_k - 0.5), j = 0 .. S_k - 1 (S_k: the toy moves at most "
        f"{SUBFRAME_SPACING_PX:g} px between two), in linear light, each with a mean-zero "
        "sub-pixel jitter (anti-aliasing)",
        "camera": {
            "K": cam.K,
            "R": cam.R,
            "t": cam.t,
            "dist": [0.0] * 5,
            "convention": "OpenCV: x_cam = R x_world + t, x right, y down, z forward; pixel "
            "centres at integers, principal point ((W-1)/2, (H-1)/2)",
        },
        "camera_pose": renderer.pose,
        "markers": markers,
        "state_names": list(STATE_NAMES),
        "x0": case.x0,
        "t": plan.frame_times,
        "truth": truth,
        "damping": {"bearing_Nms": case.damping[0], "pivot_Nms": case.damping[1]},
        "scene": {
            "pivot_height_above_table_m": PIVOT_HEIGHT_M,
            "table": case.wood,
            "wall": case.wall,
            "table_reflectance": renderer.scene["table_reflectance"],
            "pedestal": renderer.scene["pedestal"],
            "rotor_spokes": renderer.scene["spokes"],
            "headlight": renderer.scene["headlight"],
            "lights": renderer.scene["lights"],
        },
        "world": "metres, origin at the pivot O, z up; R_frame = Rz(alpha) Rx(beta) Rz(gamma)",
        "params": toy.params,
    }
    if shake is not None:
        doc["shake_px"] = shake
        doc["shake_note"] = (
            "per frame (dx, dy): the whole image is shifted by it, a point's pixel is the "
            "camera's projection + (dx, dy)"
        )
        doc["shake_amplitude_px"] = case.shake_px
    return doc
