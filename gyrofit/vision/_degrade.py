"""Make a recording worse on purpose, to check the extractor's robustness.

:func:`degrade_video` rewrites a video with strong sensor noise, blur, heavy JPEG compression and
markers painted out (inpainted from their surroundings) in chosen frames, and copies the sidecar
beside it (noting what was done under ``degraded``), so that the ground truth still applies.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterable, Sequence

import cv2
import numpy as np

from .._constants import MARKER_COLORS
from .._errors import InputError
from .._runtime.io import atomic_path, read_json, write_json
from ..recording import sidecar_path
from ._colors import marker_color_from_bgr
from ._video_reader import VideoReader


def hide_markers(
    frame: np.ndarray, colors_bgr: Iterable[Sequence[int]], grow_px: int = 4
) -> np.ndarray:
    """The frame with every pixel of the given marker colours painted out from its surroundings."""
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    mask = np.zeros(frame.shape[:2], np.uint8)
    for i, bgr in enumerate(colors_bgr):
        mask |= marker_color_from_bgr(f"m{i}", bgr, hue_tolerance=20).mask(hsv)
    if not mask.any():
        return frame.copy()
    mask = cv2.dilate(
        mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1))
    )
    return cv2.inpaint(frame, mask, 5, cv2.INPAINT_TELEA)


def degrade_video(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    *,
    noise_std: float = 0.0,
    blur_px: float = 0.0,
    jpeg_quality: int = 0,
    hidden_frames: Sequence[int] = (),
    hidden_colors: Iterable[Sequence[int]] | None = None,
    blank_frames: Sequence[int] = (),
    seed: int = 0,
) -> pathlib.Path:
    """Write a degraded copy of a recording (``.mp4``) and its sidecar.

    Arguments:
        src: the recording (with its sidecar ``NAME.json``, copied if present).
        dst: the degraded ``.mp4``.
        noise_std: Gaussian noise, grey levels (0..255).
        blur_px: Gaussian blur sigma, pixels.
        jpeg_quality: JPEG round trip per frame at this quality (0: none).
        hidden_frames: frames whose markers are painted out.
        hidden_colors: the marker colours (BGR) to paint out; default the render's tip and ring.
        blank_frames: frames replaced by a uniform grey frame (a dropped or flashed frame).
        seed: seed of the noise.

    Returns:
        The path of the degraded video.
    """
    dst = pathlib.Path(dst)
    if dst.suffix.lower() != ".mp4":
        raise InputError(f"degraded copy must be an .mp4, got {str(dst)!r}")
    reader = VideoReader(src)
    info = reader.info
    colors = (
        list(hidden_colors)
        if hidden_colors is not None
        else [MARKER_COLORS["tip"], MARKER_COLORS["ring"]]
    )
    hidden = set(int(k) for k in hidden_frames)
    blank = set(int(k) for k in blank_frames)
    rng = np.random.default_rng(seed)
    with atomic_path(dst) as tmp:
        writer = cv2.VideoWriter(
            str(tmp),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*"mp4v"),
            info.fps,
            (info.width, info.height),
        )
        if not writer.isOpened():
            raise InputError(f"OpenCV cannot open an mp4v writer for {str(dst)!r}")
        try:
            for k, _, frame in reader.frames():
                img = hide_markers(frame, colors) if k in hidden else frame
                if k in blank:
                    img = np.full_like(frame, 128)
                out = img.astype(np.float32)
                if blur_px > 0:
                    out = cv2.GaussianBlur(out, (0, 0), blur_px)
                if noise_std > 0:
                    out += rng.normal(0.0, noise_std, out.shape).astype(np.float32)
                out = np.clip(np.rint(out), 0, 255).astype(np.uint8)
                if jpeg_quality:
                    ok, buf = cv2.imencode(
                        ".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
                    )
                    out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
                writer.write(out)
        finally:
            writer.release()
    side = sidecar_path(src)
    if side.is_file():
        doc = read_json(side, "sidecar")
        doc["degraded"] = {
            "noise_std": noise_std,
            "blur_px": blur_px,
            "jpeg_quality": jpeg_quality,
            "hidden_frames": sorted(hidden),
            "blank_frames": sorted(blank),
            "seed": seed,
        }
        write_json(sidecar_path(dst), doc)
    return dst
