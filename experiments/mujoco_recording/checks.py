"""Self-checks: MuJoCo's motion against ``gyrofit.simulate``, the camera against its pictures, the
video's time stamps as OpenCV reads them, and how far a moving camera moved."""

from __future__ import annotations

import colorsys
from typing import TYPE_CHECKING

import cv2
import mujoco
import numpy as np

import gyrofit

from .camera import camera_at
from .mjcf import build_model
from .physics import initial_qpos_qvel, run_physics
from .renderer import CaseRenderer
from .rotations import euler_matrix, matrix_rotvec

if TYPE_CHECKING:
    from .cases import Case
    from .toy import Toy


def check_physics(case: Case, toy: Toy, texdir, t_end=7.0) -> float:
    """Max |angle| difference between MuJoCo's truth and gyrofit.simulate over the clip's frames.

    The case's friction, if any, goes into gyrofit's parameters too (its bearing and pivot
    damping: the same viscous torques, -c delta_dot on the rotor and -c omega on the frame).
    """
    model = build_model(case, toy, texdir)
    plan, _, _, states = run_physics(case, toy, model, case.fps, t_end, case.subframes)
    truth = states[plan.frame_index]
    params = gyrofit.load_params().replace(
        bearing_damping=case.damping[0], pivot_damping=case.damping[1]
    )
    worst = 0.0
    for label, tol in (("default tolerances", {}), ("rtol=atol=1e-12", {"rtol": 1e-12})):
        if tol:
            tol["atol"] = tol["rtol"]
        ys = np.asarray(gyrofit.simulate(case.x0, plan.frame_times, params, **tol).ys)
        diff = np.abs(ys[:, :4] - truth[:, :4])
        rate = np.abs(ys[:, 4:] - truth[:, 4:])
        print(
            f"physics check ({case.name}, damping {list(case.damping)}, {t_end:g} s, "
            f"{len(plan.frame_times)} frames) vs gyrofit.simulate ({label}): max |angle| diff "
            f"{diff.max():.2e} rad (alpha {diff[:, 0].max():.1e}, beta {diff[:, 1].max():.1e}, "
            f"gamma {diff[:, 2].max():.1e}, delta {diff[:, 3].max():.1e}); "
            f"max rate diff {rate.max():.1e} rad/s"
        )
        worst = max(worst, float(diff.max()))
    return worst


def marker_centroid(bgr, rgb_float, max_hue_diff=14):
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    hue = colorsys.rgb_to_hsv(*rgb_float)[0] * 180
    dh = np.abs(((hsv[..., 0].astype(float) - hue + 90) % 180) - 90)
    mask = ((dh < max_hue_diff) & (hsv[..., 1] > 60) & (hsv[..., 2] > 40)).astype(np.uint8)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        return None, 0
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(labels == best)
    return np.array([xs.mean(), ys.mean()]), len(xs)


def check_camera(case: Case, toy: Toy, texdir, out_dir=None) -> dict:
    """Render the start state; compare the markers' HSV centroids with the truth's projections.

    Two ways: the ball's silhouette from MuJoCo's segmentation render of the stickers alone
    (unshaded, unoccluded: this checks the exported camera) and an HSV threshold of the lit
    picture (what a tracker sees: shading thins the dark side, the rod or a ring may hide part of
    a ball). A moving camera is checked at its poses at t = 0, the middle and the end of the case
    (re-placed in the model as the recording does it).
    """
    renderer = CaseRenderer(case, toy, texdir)
    moving = case.camera_path.moving
    times = (0.0, case.t_end / 2, case.t_end) if moving else (0.0,)
    try:
        qpos0, _ = initial_qpos_qvel(case.x0)
        R = euler_matrix(*case.x0[:3])
        result = {}
        for t in times:
            camera = camera_at(case, case.camera_path(t)) if moving else renderer.camera
            placed = camera if moving else None
            bgr = np.ascontiguousarray(renderer.render(qpos0, camera=placed)[..., ::-1])
            seg = renderer.render(qpos0, segmentation=True, camera=placed)
            at = "" if t == 0 else f" at t={t:g}s"
            for name, m in renderer.scene["markers"].items():
                uv, _ = camera.project(R @ np.asarray(m["position_m"]))
                gid = mujoco.mj_name2id(renderer.model, mujoco.mjtObj.mjOBJ_GEOM, f"marker_{name}")
                ys, xs = np.nonzero(seg == gid)
                sil = np.array([xs.mean(), ys.mean()]) if len(xs) else None
                hsv, area = marker_centroid(bgr, m["rgb_float"])
                ellipse = camera.sphere_outline_centre(
                    R @ np.asarray(m["position_m"]), m["radius_m"]
                )
                for kind, found, n in (("silhouette", sil, len(xs)), ("hsv", hsv, area)):
                    err = None if found is None else float(np.linalg.norm(found - uv))
                    result[(name, kind + at)] = (err, n)
                if sil is not None:
                    err = float(np.linalg.norm(sil - ellipse))
                    result[(name, "silhouette vs outline ellipse" + at)] = (err, len(xs))
            if out_dir is not None and t == 0:
                out_dir.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(out_dir / f"{case.name}_plain.png"), bgr)
    finally:
        renderer.close()
    text = "; ".join(
        f"{name} {kind} {'not found' if e is None else f'{e:.3f} px'} ({a} px)"
        for (name, kind), (e, a) in result.items()
    )
    print(f"camera check {case.name}: HSV centroid vs projection: {text}")
    return result


def check_stamps(video_path, doc) -> dict:
    """Each frame's time as OpenCV reads it (``CAP_PROP_POS_MSEC``, as gyrofit's reader does)
    against the time stamps written and the true times; the largest differences, s."""
    cap = cv2.VideoCapture(str(video_path), cv2.CAP_FFMPEG)
    read = []
    try:
        while cap.grab():
            read.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
    finally:
        cap.release()
    read, true = np.asarray(read), np.asarray(doc["t"], float)
    timing = doc["timing"]
    stamps = np.asarray(timing["stamps"], float) / timing["clock_hz"]
    if len(read) != len(true):
        raise SystemExit(f"{video_path}: OpenCV reads {len(read)} frames, {len(true)} written")
    return {
        "frames": len(read),
        "vs_stamps_s": float(np.abs(read - stamps).max()),
        "vs_true_s": float(np.abs(read - true).max()),
    }


def camera_motion(doc) -> dict:
    """How a moving camera moved, from the truth file's ``camera_frames``; degrees and mm.

    ``hand``: RMS and peak of the hand's turn angle and shift distance (the stored wander about
    the path's pose); ``about_mean``: RMS and peak of each frame's rotation angle from the frames'
    mean rotation and of its centre's distance from their mean centre (from R and t alone);
    ``azimuth_swept_deg``: the turn of the camera's centre about the vertical through the pivot
    from the first frame to the last.
    """
    frames = doc["camera_frames"]
    R, t = np.asarray(frames["R"], float), np.asarray(frames["t"], float)
    centre = -np.einsum("nji,nj->ni", R, t)
    u, _, vt = np.linalg.svd(R.sum(axis=0))
    mean_R = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    angle = np.degrees(np.linalg.norm(matrix_rotvec(R @ mean_R.T), axis=-1))
    dist = 1000 * np.linalg.norm(centre - centre.mean(axis=0), axis=-1)
    turn = np.linalg.norm(np.asarray(frames["hand_turn_deg"], float), axis=-1)
    shift = np.linalg.norm(np.asarray(frames["hand_shift_mm"], float), axis=-1)
    azimuth = np.unwrap(np.arctan2(centre[:, 1], centre[:, 0]))
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    return {
        "hand": {
            "turn_rms_deg": rms(turn),
            "turn_peak_deg": float(turn.max()),
            "shift_rms_mm": rms(shift),
            "shift_peak_mm": float(shift.max()),
        },
        "about_mean": {
            "turn_rms_deg": rms(angle),
            "turn_peak_deg": float(angle.max()),
            "shift_rms_mm": rms(dist),
            "shift_peak_mm": float(dist.max()),
        },
        "azimuth_swept_deg": float(np.degrees(azimuth[-1] - azimuth[0])),
    }
