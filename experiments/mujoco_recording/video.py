"""Frames to an mp4 video, written beside its name and moved onto it when complete.

``VideoFile``: mp4v at a constant rate (OpenCV's writer). ``PhoneVideoFile``: H.264 as a phone
writes it (PyAV and libx264: the ``bench`` extra), each frame with its own time stamp (a variable
frame rate). ``open_video`` picks by the case's codec.
"""

from __future__ import annotations

import fractions
import os
import pathlib

import cv2

CODEC = "mp4v"
H264 = "h264"


def default_bitrate(size, codec=CODEC, fps=30.0) -> int:
    """Bits per second for a picture of ``size`` (W, H) in ``codec`` at ``fps``.

    H.264 gets a phone's rates: 8 Mbit/s for 1280x720 at 30 fps, 12 at 60, in proportion to the
    pixels.
    """
    W, H = size
    if codec == H264:
        return int(round(8_000_000 * (W * H) / (1280 * 720) * (1.0 if fps <= 30 else 1.5)))
    return 4_000_000 if W * H > 640 * 480 else 1_500_000


def _partial(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(f".{path.stem}.partial{path.suffix}")


class VideoFile:
    """An mp4v video being written at a constant rate: ``write`` each BGR frame, then ``close``."""

    def __init__(self, path: pathlib.Path, fps: float, size, bitrate: int):
        self.path = path
        self.partial = _partial(path)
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

    def write(self, bgr, stamp=None):
        """Append a frame (``stamp`` unused: frame k is at k / fps)."""
        self.writer.write(bgr)

    def close(self):
        """Finish the file and move it onto ``path``."""
        self.writer.release()
        os.replace(self.partial, self.path)


class PhoneVideoFile:
    """An H.264 mp4 as a phone writes it, each frame stamped on a ``clock_hz`` clock.

    High profile, 4:2:0, no B-frames (as phones' hardware encoders), a key frame every second,
    the bit rate held near ``bitrate``; one encoder thread, so the file is the same on any machine.
    """

    def __init__(self, path: pathlib.Path, fps: float, size, bitrate: int, clock_hz: int):
        import av  # the bench extra

        self.path = path
        self.partial = _partial(path)
        self.container = av.open(str(self.partial), "w", format="mp4")
        stream = self.container.add_stream(
            "libx264", rate=fractions.Fraction(fps).limit_denominator(1001)
        )
        stream.width, stream.height = (int(v) for v in size)
        stream.pix_fmt = "yuv420p"
        stream.time_base = fractions.Fraction(1, clock_hz)
        stream.codec_context.time_base = stream.time_base
        stream.codec_context.thread_count = 1
        stream.bit_rate = bitrate
        stream.options = {
            "preset": "veryfast",
            "profile": "high",
            "g": str(round(fps)),
            "bf": "0",
            "maxrate": str(int(1.5 * bitrate)),
            "bufsize": str(int(2 * bitrate)),
        }
        self.stream = stream
        self.av = av

    def write(self, bgr, stamp):
        """Append a frame stamped ``stamp`` ticks of the clock."""
        frame = self.av.VideoFrame.from_ndarray(bgr, format="bgr24")
        frame.pts = int(stamp)
        frame.time_base = self.stream.time_base
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def close(self):
        """Flush the encoder, finish the file and move it onto ``path``."""
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()
        os.replace(self.partial, self.path)


def video_codec(case) -> str:
    """The codec as the truth file names it."""
    return "h264 (libx264)" if case.codec == H264 else CODEC


def open_video(case, path: pathlib.Path, fps: float, bitrate: int):
    """The case's video file at ``path``: ``PhoneVideoFile`` for H.264, else ``VideoFile``."""
    if case.codec == H264:
        if case.timing is None:
            raise SystemExit(f"{case.name}: H.264 is written with a phone's timing (case.timing)")
        return PhoneVideoFile(path, fps, case.size, bitrate, case.timing.clock_hz)
    return VideoFile(path, fps, case.size, bitrate)
