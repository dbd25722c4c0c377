"""Diagnostic overlays: what the extractor saw, for a person to check.

Both draw **the model reprojected through the camera** on the recording: the axis from the pivot
to the tip, the horizontal and vertical rings, the rotor's rim and where the markers should be
(small white circles), posed at each frame's measured angles and moved by that frame's camera
shake. Where it lies on the toy, the calibration fits; where it drifts off, it does not.

``NAME.png``: one figure -- a frame of the recording with the model drawn on it, every detected
tip and ring position (the traced paths) and the pivot, beside alpha(t), beta(t) and gamma(t)
with the frames where a marker was not found marked.

``NAME.mp4`` (or ``.avi``): the recording itself, each frame annotated with the model, the
detected markers (circles; a red cross where the tip was not found), the pivot, the tip's recent
trail, the angles' values and a strip chart of alpha(t) with the current time.

Both are written atomically.
"""

from __future__ import annotations

import os
import pathlib

import cv2
import numpy as np
from tqdm.auto import tqdm

from .._errors import InputError
from .._runtime.io import atomic_path, check_writable
from ..camera import project_points
from ..markers import marker_position
from ..model._params import GyroParams, load_params
from ..model._rotation import frame_matrix
from ..observations import Observations, shake_warp
from ._video_reader import VideoReader

OVERLAY_SUFFIXES = (".png", ".mp4", ".avi")
TIP_BGR, RING_BGR, PIVOT_BGR, MISS_BGR = (255, 0, 255), (0, 200, 0), (255, 255, 255), (0, 0, 255)
TRAIL_FRAMES = 30
MODEL_BGR, MODEL_MARKER_BGR = (0, 215, 255), (255, 255, 255)
CIRCLE_POINTS = 48


def model_outline(params: GyroParams) -> dict[str, np.ndarray]:
    """The toy's outline in the frame's body {3}: polylines ``(k, 3)`` by name."""
    g = params.geometry
    L, h = float(params.L), float(g.h_rod)
    phi = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS + 1)
    c, s = np.cos(phi), np.sin(phi)
    flat = np.zeros_like(phi)
    R_h, R_v, R_r = float(g.R_maj_H_tor), float(g.R_maj_v_tor), float(g.R_maj_rotor)
    return {
        "axis": np.array([[0.0, 0.0, 0.0], [0.0, 0.0, h]]),
        "horizontal_ring": np.stack([R_h * c, R_h * s, flat + L], 1),
        "rotor": np.stack([R_r * c, R_r * s, flat + L], 1),
        "vertical_ring": np.stack([R_v * c, flat, L + R_v * s], 1),
    }


def draw_model(img, obs: Observations, k: int, outline: dict, thickness: int = 1) -> None:
    """Draw the model at frame ``k``'s measured angles through the observations' camera."""
    if obs.camera is None or not obs.valid[k]:
        return
    has_gamma = bool(obs.valid_gamma[k])
    rotation = frame_matrix(obs.alpha[k], obs.beta[k], obs.gamma[k] if has_gamma else 0.0)
    center = (np.array([obs.camera.width, obs.camera.height], float) - 1.0) / 2.0

    def pixels(points_world):
        uv = project_points(obs.camera, points_world)
        return shake_warp(uv, obs.shake[k], center)  # the mean camera's pixel, moved as filmed

    for name, line in outline.items():
        if name == "vertical_ring" and not has_gamma:
            continue  # its turn about the axis is gamma
        uv = pixels(line @ rotation.T)
        if np.all(np.isfinite(uv)):
            cv2.polylines(
                img,
                [np.round(uv * 4).astype(np.int32)],
                False,
                MODEL_BGR,
                thickness,
                cv2.LINE_AA,
                shift=2,
            )
    for name, marker in (obs.markers or {}).items():
        if marker.body != "frame" or (name != "tip" and not has_gamma):
            continue
        at = marker_position(marker, obs.alpha[k], obs.beta[k], obs.gamma[k] if has_gamma else 0.0)
        uv = pixels(at[None, :])[0]
        if np.all(np.isfinite(uv)):
            cv2.circle(
                img,
                tuple(np.round(uv * 4).astype(int)),
                4 * 3,
                MODEL_MARKER_BGR,
                1,
                cv2.LINE_AA,
                shift=2,
            )


def check_overlay_path(path: str | os.PathLike) -> pathlib.Path:
    """Fail early on an overlay path that cannot be written or has an unknown suffix."""
    path = pathlib.Path(path)
    if path.suffix.lower() not in OVERLAY_SUFFIXES:
        raise InputError(
            f"cannot write overlay {str(path)!r}: use .png (a summary figure) or .mp4/.avi "
            "(a video)"
        )
    return check_writable(path)


def _pivot(obs: Observations):
    pivot = obs.metadata.get("pivot_px")
    if pivot is None:
        return None
    offset = (obs.metadata.get("centring") or {}).get("offset_px") or [0.0, 0.0]
    return np.asarray(pivot, float) + np.asarray(offset, float)


def _frame_at(video: str | os.PathLike, index: int, fps: float | None) -> np.ndarray:
    for k, _, frame in VideoReader(video, fps).frames():
        if k == index:
            return frame
    raise InputError(f"video {str(video)!r} has no frame {index}")


def summary_figure(
    path: str | os.PathLike,
    video: str | os.PathLike,
    obs: Observations,
    fps: float | None = None,
    params: GyroParams | None = None,
) -> None:
    """Write the PNG summary (see the module docstring)."""
    from matplotlib.figure import Figure

    valid = np.flatnonzero(obs.valid & obs.valid_gamma)  # the whole model can be drawn there
    valid = valid if valid.size else np.flatnonzero(obs.valid)
    index = int(valid[len(valid) // 2]) if valid.size else 0
    frame = _frame_at(video, index, fps)
    img = frame.copy()
    outline = model_outline(params if params is not None else load_params())
    draw_model(img, obs, index, outline, thickness=2)
    for name, color in (("ring", RING_BGR), ("tip", TIP_BGR)):
        xy = obs.pixels.get(name)
        if xy is None:
            continue
        pts = xy[np.all(np.isfinite(xy), axis=1)]
        if len(pts) >= 2:
            cv2.polylines(
                img, [np.round(pts * 4).astype(np.int32)], False, color, 1, cv2.LINE_AA, shift=2
            )
        if np.all(np.isfinite(xy[index])):
            cv2.circle(
                img,
                tuple(np.round(xy[index] * 4).astype(int)),
                4 * 9,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
                shift=2,
            )
    pivot = _pivot(obs)
    if pivot is not None and np.all(np.isfinite(pivot)):
        cv2.drawMarker(
            img,
            tuple(int(round(c)) for c in pivot),
            PIVOT_BGR,
            cv2.MARKER_CROSS,
            16,
            1,
            cv2.LINE_AA,
        )

    fig = Figure(figsize=(13, 6.2), dpi=100)
    grid = fig.add_gridspec(3, 2, width_ratios=[1.25, 1.0], hspace=0.35, wspace=0.22)
    ax_img = fig.add_subplot(grid[:, 0])
    ax_img.imshow(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    ax_img.set_title(
        f"{pathlib.Path(video).name}: frame {index} (t = {obs.t[index]:.2f} s)\n"
        "traced tip (magenta) and ring (green), pivot +, model reprojected (orange)",
        fontsize=9,
    )
    ax_img.axis("off")
    t = obs.t
    missing = ~obs.valid
    for row, (name, values, ok) in enumerate(
        (
            ("alpha", obs.alpha, obs.valid_alpha),
            ("beta", obs.beta, obs.valid_beta),
            ("gamma", obs.gamma, obs.valid_gamma),
        )
    ):
        ax = fig.add_subplot(grid[row, 1])
        ax.plot(t, np.degrees(np.where(ok, values, np.nan)), lw=1.0, color="C0")
        bad = ~ok
        if bad.any():
            lo = np.nanmin(np.degrees(values)) if np.any(ok) else 0.0
            ax.plot(t[bad], np.full(bad.sum(), lo), "|", color="red", ms=6, label="not measured")
            ax.legend(loc="upper left", fontsize=7, frameon=False)
        ax.set_ylabel(f"{name} (deg)", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        if row == 2:
            ax.set_xlabel("t (s)", fontsize=9)
    fig.suptitle(
        f"gyrofit extract: {obs.summary()}; view {obs.view}, calibration "
        f"{obs.metadata.get('calibration', '?')}, {int(missing.sum())} frames without alpha/beta",
        fontsize=10,
    )
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def _strip_chart(width: int, height: int, t, alpha):
    """A static alpha(t) chart image and the mapping t -> x."""
    chart = np.full((height, width, 3), 30, np.uint8)
    ok = np.isfinite(alpha)
    t0, t1 = float(t[0]), float(t[-1]) if len(t) > 1 else float(t[0]) + 1.0
    x_of = lambda tt: 8 + (width - 16) * (np.asarray(tt) - t0) / max(t1 - t0, 1e-9)  # noqa: E731
    if ok.sum() >= 2:
        a = np.degrees(alpha[ok])
        lo, hi = float(a.min()), float(a.max())
        hi = hi if hi > lo else lo + 1.0
        ys = height - 6 - (height - 20) * (a - lo) / (hi - lo)
        pts = np.stack([x_of(t[ok]), ys], axis=1)
        # Break the line where frames are missing.
        idx = np.flatnonzero(ok)
        breaks = np.flatnonzero(np.diff(idx) > 1) + 1
        for seg in np.split(np.arange(len(idx)), breaks):
            if len(seg) >= 2:
                cv2.polylines(
                    chart,
                    [np.round(pts[seg] * 4).astype(np.int32)],
                    False,
                    (255, 200, 80),
                    1,
                    cv2.LINE_AA,
                    shift=2,
                )
        cv2.putText(
            chart,
            f"alpha {lo:.0f}..{hi:.0f} deg",
            (10, 12),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.38,
            (230, 230, 230),
            1,
            cv2.LINE_AA,
        )
    for k in np.flatnonzero(~ok):
        x = int(round(x_of(t[k])))
        cv2.line(chart, (x, height - 4), (x, height - 1), MISS_BGR, 1)
    return chart, x_of


def overlay_video(
    path: str | os.PathLike,
    video: str | os.PathLike,
    obs: Observations,
    fps: float | None = None,
    progress: bool = False,
    params: GyroParams | None = None,
) -> None:
    """Write the annotated video (see the module docstring)."""
    path = pathlib.Path(path)
    outline = model_outline(params if params is not None else load_params())
    reader = VideoReader(video, fps)
    width, height = reader.info.width, reader.info.height
    chart_h = max(40, height // 6)
    chart, x_of = _strip_chart(width, chart_h, obs.t, np.where(obs.valid_alpha, obs.alpha, np.nan))
    pivot = _pivot(obs)
    tip, ring = obs.pixels.get("tip"), obs.pixels.get("ring")
    scale = max(0.35, width / 1100)
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix.lower() == ".mp4" else "MJPG"))
    bar = tqdm(
        total=obs.n_frames,
        unit="frame",
        desc="overlay",
        disable=None if progress else True,
        leave=False,
    )
    with atomic_path(path) as tmp:
        writer = cv2.VideoWriter(
            str(tmp), cv2.CAP_FFMPEG, fourcc, float(reader.info.fps), (width, height + chart_h)
        )
        if not writer.isOpened():
            raise InputError(f"OpenCV cannot open a video writer for {str(path)!r}")
        try:
            for k, _, frame in reader.frames():
                if k >= obs.n_frames:
                    raise InputError(
                        f"video {str(video)!r} has more frames than the observations "
                        f"({obs.n_frames})"
                    )
                img = frame.copy()
                draw_model(img, obs, k, outline)
                if tip is not None:
                    lo = max(0, k - TRAIL_FRAMES)
                    trail = tip[lo : k + 1]
                    trail = trail[np.all(np.isfinite(trail), axis=1)]
                    if len(trail) >= 2:
                        cv2.polylines(
                            img,
                            [np.round(trail * 4).astype(np.int32)],
                            False,
                            TIP_BGR,
                            1,
                            cv2.LINE_AA,
                            shift=2,
                        )
                for xy, r in ((tip, 16), (ring, 12)):
                    if xy is not None and np.all(np.isfinite(xy[k])):
                        cv2.circle(
                            img,
                            tuple(np.round(xy[k] * 4).astype(int)),
                            4 * r,
                            (255, 255, 255),
                            1,
                            cv2.LINE_AA,
                            shift=2,
                        )
                if pivot is not None:
                    cv2.drawMarker(
                        img,
                        tuple(int(round(c)) for c in pivot),
                        PIVOT_BGR,
                        cv2.MARKER_CROSS,
                        14,
                        1,
                        cv2.LINE_AA,
                    )
                if obs.valid[k]:
                    text = (
                        f"t={obs.t[k]:.3f}s  alpha={np.degrees(obs.alpha[k]):.1f}  "
                        f"beta={np.degrees(obs.beta[k]):.2f}"
                    )
                    if obs.valid_gamma[k]:
                        text += f"  gamma={np.degrees(obs.gamma[k]):.1f} deg"
                    color = (255, 255, 255)
                else:
                    text, color = f"t={obs.t[k]:.3f}s  tip not found: frame invalid", MISS_BGR
                    if tip is not None and k > 0 and np.all(np.isfinite(tip[k - 1])):
                        cv2.drawMarker(
                            img,
                            tuple(int(round(c)) for c in tip[k - 1]),
                            MISS_BGR,
                            cv2.MARKER_TILTED_CROSS,
                            16,
                            2,
                        )
                (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
                cv2.rectangle(img, (0, 0), (tw + 16, th + 14), (25, 25, 25), -1)
                cv2.putText(
                    img, text, (8, th + 7), cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA
                )
                strip = chart.copy()
                x = int(round(x_of(obs.t[k])))
                cv2.line(strip, (x, 0), (x, chart_h - 1), (255, 255, 255), 1)
                writer.write(np.vstack([img, strip]))
                bar.update()
        finally:
            writer.release()
            bar.close()


def write_overlay(
    path: str | os.PathLike,
    video: str | os.PathLike,
    obs: Observations,
    *,
    fps: float | None = None,
    progress: bool = False,
    params: GyroParams | None = None,
) -> None:
    """Write a diagnostic overlay: ``.png`` summary figure or ``.mp4``/``.avi`` annotated video.

    Arguments:
        path: the output; its suffix picks the kind.
        video: the recording the observations came from.
        obs: the observations.
        fps: the frame rate if the video has none (a frame folder).
        progress: show a progress bar (video overlays).
        params: the toy whose outline is drawn; default the study's.

    Raises:
        InputError: unknown suffix, unwritable path, or a video that does not match ``obs``.
    """
    path = check_overlay_path(path)
    if fps is None and pathlib.Path(video).is_dir():
        fps = obs.metadata.get("fps")
    if path.suffix.lower() == ".png":
        summary_figure(path, video, obs, fps, params)
    else:
        overlay_video(path, video, obs, fps, progress, params)
