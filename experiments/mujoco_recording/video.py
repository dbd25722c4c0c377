"""Frames to an mp4 video (mp4v), written beside its name and moved onto it when complete."""

from __future__ import annotations

import os
import pathlib

import cv2

CODEC = "mp4v"


def default_bitrate(size) -> int:
    """Bits per second for a picture of ``size`` (W, H)."""
    W, H = size
    return 4_000_000 if W * H > 640 * 480 else 1_500_000


class VideoFile:
    """An mp4 video being written: ``write`` each BGR frame, then ``close``."""

    def __init__(self, path: pathlib.Path, fps: float, size, bitrate: int):
        self.path = path
        self.partial = path.with_name(f".{path.stem}.partial{path.suffix}")
        self.writer = cv2.VideoWriter(
            str(self.partial),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*CODEC),
            fps,
            tuple(size),
            [cv2.VIDEOWRITER_PROP_BITRATE, bitrate],
        )
        if not self.writer.isOpened():
            raise SystemExit(f"cannot open a video writer for {self.partial}")

    def write(self, bgr):
        self.writer.write(bgr)

    def close(self):
        """Finish the file and move it onto ``path``."""
        self.writer.release()
        os.replace(self.partial, self.path)
