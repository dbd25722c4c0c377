"""The truth file beside each video: the case, its camera, the states at the frames, the scene.

A phone's timing adds ``timing`` (the nominal rate, the dropped slots, the file's time stamps);
a moving camera adds ``camera_path`` (what it is) and ``camera_frames`` (its pinhole camera at
every frame's time).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib

import mujoco
import numpy as np

from gyrofit.quantities import STATE_NAMES  # (the truth file's column names)

from .cases import TRIPOD
from .exposure import SUBFRAME_SPACING_PX
from .physics import MAX_STEP_S
from .scene import PIVOT_HEIGHT_M


def round_numbers(x, digits):
    """x with every float to ``digits`` significant digits, arrays as lists (for JSON)."""
    if isinstance(x, dict):
        return {k: round_numbers(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [round_numbers(v, digits) for v in x]
    if isinstance(x, np.ndarray):
        return round_numbers(x.tolist(), digits)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(f"{float(x):.{digits}g}")
    return x


def write_truth(path: pathlib.Path, doc: dict, digits: int):
    """Write ``doc`` as a line of JSON, floats to ``digits`` digits, replacing ``path`` at once."""
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(round_numbers(doc, digits)) + "\n")
    os.replace(tmp, path)


def truth_document(case, toy, renderer, plan, truth, fps, shake, counts):
    """The truth file's content: what the recording shows and how it was made."""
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
    if case.set != TRIPOD:
        doc["case"]["set"] = case.set
    if case.opening:
        doc["timestamps"] = "opening"
        doc["subframes_note"] = doc["subframes_note"].replace("- 0.5) ", ") ")
        doc["timestamps_note"] = "each frame's time t_k marks its exposure's opening"
    if case.sticker_scale != 1.0:
        doc["sticker_scale"] = case.sticker_scale
    if case.light is not None:
        doc["scene"]["key_light"] = dataclasses.asdict(case.light)
    if shake is not None:
        doc["shake_px"] = shake
        doc["shake_note"] = (
            "per frame (dx, dy): the whole image is shifted by it, a point's pixel is the "
            "camera's projection + (dx, dy)"
        )
        doc["shake_amplitude_px"] = case.shake_px
    return doc


def timing_document(timing, fps, t_end, stamps) -> dict:
    """A phone's frame clock as the truth file keeps it (the true times are the file's ``t``)."""
    _, slots, dropped = timing.frames(fps, t_end)
    return {
        "kind": "phone",
        "nominal_fps": fps,
        "slots": slots,
        "dropped_slots": dropped,
        "jitter_s": timing.jitter_s,
        "seed": timing.seed,
        "clock_hz": timing.clock_hz,
        "stamps": stamps,
        "note": "frame k is slot slots[k], exposed at t[k] (true); the file stamps it "
        "stamps[k] / clock_hz s; the dropped slots were never written",
    }


def camera_frames_document(cameras, poses) -> dict:
    """The camera at every frame (at the frame's true time, ``t``)."""
    return {
        "K": [cam.K for cam in cameras],
        "R": [cam.R for cam in cameras],
        "t": [cam.t for cam in cameras],
        "centre_m": [pose.centre() for pose in poses],
        "hand_turn_deg": [pose.turn_deg for pose in poses],
        "hand_shift_mm": [pose.shift_mm for pose in poses],
        "note": "frame k: x_cam = R[k] x_world + t[k], pixels K[k] (OpenCV, as 'camera', which "
        "is the camera at t = 0); the "
        "hand's turn (a rotation vector, deg) and shift (mm) in the axes of the pose it wanders "
        "about (camera_paths.Pose)",
    }
