"""Writing clips: MP4 (OpenCV ``mp4v``), animated GIF, a PNG strip or a folder of PNG frames,
each with its sidecar ``NAME.json``; all written atomically (nothing is left behind on failure).

The kind of output follows the path: ``NAME.mp4``, ``NAME.gif``, ``NAME.png`` (a contact strip of
evenly spaced frames, labelled with their times) or ``NAME`` without a suffix (a new folder of
``frame_00000.png`` ...). The sidecar is ``NAME.json`` beside it.

A clip whose frames carry their own times (a phone's variable frame rate, :mod:`._timing`) is an
MP4 only, written through PyAV (``pip install av``) with the same MPEG-4 part 2 codec as
``mp4v``, each frame stamped with its time on a ``CLOCK_HZ`` clock, which OpenCV reads back.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import shutil
import tempfile
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .._errors import InputError
from .._runtime.io import atomic_path, check_writable, write_json
from ..recording import sidecar_path
from ._timing import CLOCK_HZ

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Int

OUTPUT_SUFFIXES = (".mp4", ".gif", ".png")
STRIP_FRAMES = 8
# mp4v bit budget: 1.5 Mbit/s at 640x480 and 30 fps (a 7 s clip is about 1.3 MB).
MP4_BITS_PER_PIXEL = 0.163
MP4_MIN_BITRATE = 200_000
STRIP_TILE_MAX_WIDTH = 480


def output_kind(path: str | os.PathLike) -> str:
    """``mp4``, ``gif``, ``strip`` or ``folder`` from the path's suffix."""
    suffix = pathlib.Path(path).suffix.lower()
    if suffix == "":
        return "folder"
    if suffix not in OUTPUT_SUFFIXES:
        raise InputError(
            f"cannot write {str(path)!r}: unknown output type {suffix!r} "
            "(use .mp4, .gif, .png for a strip, or a folder name without a suffix for PNG frames)"
        )
    return {".mp4": "mp4", ".gif": "gif", ".png": "strip"}[suffix]


def check_output(path: str | os.PathLike) -> str:
    """Fail before any work if ``path`` (or its sidecar) cannot be written; returns the kind."""
    kind = output_kind(path)
    path = pathlib.Path(path)
    if kind == "folder":
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise InputError(
                f"cannot write frames into {str(path)!r}: it exists and is not an empty folder"
            )
        check_writable(path.parent / "probe.png")
    else:
        check_writable(path)
    check_writable(sidecar_path(path))
    return kind


def check_stamped_output(path: str | os.PathLike) -> None:
    """Fail before any work if a clip with its own frame times cannot be written to ``path``
    (it must be an ``.mp4``, and PyAV must be installed)."""
    if output_kind(path) != "mp4":
        raise InputError(
            f"cannot write {str(path)!r} with dropped or jittered frames: only an .mp4 keeps "
            "each frame's time (a GIF, strip or frame folder has a constant rate)"
        )
    try:
        import av  # noqa: F401
    except ImportError:
        raise InputError(
            "dropped or jittered frames are written with each frame's time stamp, which needs "
            "PyAV (pip install av)"
        ) from None


def _mp4_bitrate(fps, width, height) -> int:
    return int(max(MP4_MIN_BITRATE, MP4_BITS_PER_PIXEL * width * height * fps))


class _Mp4:
    def __init__(self, path, fps, width, height):
        bitrate = _mp4_bitrate(fps, width, height)
        self.writer = cv2.VideoWriter(
            str(path),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*"mp4v"),
            float(fps),
            (width, height),
            [cv2.VIDEOWRITER_PROP_BITRATE, bitrate],
        )
        if not self.writer.isOpened():
            raise InputError(f"OpenCV cannot open an mp4v writer for {str(path)!r}")

    def write(self, k, frame):
        self.writer.write(frame)

    def close(self):
        self.writer.release()


class _StampedMp4:
    """MPEG-4 part 2 in MP4 through PyAV, frame k stamped ``stamps[k]`` ticks of ``CLOCK_HZ``."""

    def __init__(self, path, fps, width, height, stamps):
        import fractions

        import av

        self.av, self.stamps = av, np.asarray(stamps, np.int64)
        self.container = av.open(str(path), "w", format="mp4")
        try:
            stream = self.container.add_stream(
                "mpeg4", rate=fractions.Fraction(fps).limit_denominator(1001)
            )
            stream.width, stream.height = int(width), int(height)
            stream.pix_fmt = "yuv420p"
            stream.time_base = fractions.Fraction(1, CLOCK_HZ)
            stream.codec_context.time_base = stream.time_base
            stream.codec_context.thread_count = 1
            stream.bit_rate = _mp4_bitrate(fps, width, height)
        except BaseException:
            self.container.close()
            raise
        self.stream = stream

    def write(self, k, frame):
        if k >= len(self.stamps):
            raise InputError(f"frame {k} has no time stamp ({len(self.stamps)} given)")
        picture = self.av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="bgr24")
        picture.pts = int(self.stamps[k])
        picture.time_base = self.stream.time_base
        for packet in self.stream.encode(picture):
            self.container.mux(packet)

    def close(self):
        try:
            for packet in self.stream.encode():
                self.container.mux(packet)
        finally:
            self.container.close()


class _Gif:
    def __init__(self, path, fps, width, height):
        self.path, self.fps, self.frames = path, fps, []

    def write(self, k, frame):
        self.frames.append(frame)

    def close(self):
        animation = cv2.Animation()
        animation.frames = self.frames
        # GIF stores centiseconds; keep the running time right by rounding cumulatively.
        ends = np.rint(np.arange(1, len(self.frames) + 1) * 100.0 / self.fps) * 10
        animation.durations = np.diff(np.concatenate([[0], ends])).astype(int).tolist()
        animation.loop_count = 0
        if not cv2.imwriteanimation(str(self.path), animation):
            raise InputError(f"OpenCV could not write the GIF {str(self.path)!r}")


class _Strip:
    def __init__(self, path, fps, width, height, n_frames, n_tiles=STRIP_FRAMES):
        self.path, self.fps = path, fps
        self.wanted = set(
            np.unique(
                np.rint(np.linspace(0, n_frames - 1, min(n_tiles, n_frames))).astype(int)
            ).tolist()
        )
        self.tiles = []
        self.scale = min(1.0, STRIP_TILE_MAX_WIDTH / width)

    def write(self, k, frame):
        if k not in self.wanted:
            return
        tile = (
            frame
            if self.scale == 1
            else cv2.resize(frame, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_AREA)
        )
        tile = tile.copy()
        size = max(0.4, tile.shape[1] / 640)
        cv2.putText(
            tile,
            f"t = {k / self.fps:.2f} s",
            (8, int(24 * size)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6 * size,
            (20, 20, 20),
            max(1, int(round(1.5 * size))),
            cv2.LINE_AA,
        )
        self.tiles.append(tile)

    def close(self):
        cols = min(4, len(self.tiles))
        rows = -(-len(self.tiles) // cols)
        h, w = self.tiles[0].shape[:2]
        sheet = np.full((rows * h, cols * w, 3), 255, np.uint8)
        for i, tile in enumerate(self.tiles):
            r, c = divmod(i, cols)
            sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = tile
        if not cv2.imwrite(str(self.path), sheet):
            raise InputError(f"OpenCV could not write the PNG {str(self.path)!r}")


class _Folder:
    def __init__(self, path, fps, width, height):
        self.path = pathlib.Path(path)

    def write(self, k, frame):
        name = self.path / f"frame_{k:05d}.png"
        if not cv2.imwrite(str(name), frame):
            raise InputError(f"OpenCV could not write {str(name)!r}")

    def close(self):
        pass


@contextlib.contextmanager
def _atomic_folder(path: pathlib.Path):
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        if path.is_dir():
            path.rmdir()  # empty (checked); os.replace cannot rename onto a folder
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_clip(
    path: str | os.PathLike,
    frames: Iterable[np.ndarray],
    *,
    fps: float,
    width: int,
    height: int,
    n_frames: int,
    sidecar: Callable[[int], dict] | dict,
    strip_frames: int = STRIP_FRAMES,
    stamps: Int[np.ndarray, " n"] | None = None,
) -> pathlib.Path:
    """Write frames and the sidecar atomically.

    Arguments:
        path: ``.mp4``, ``.gif``, ``.png`` (strip) or a folder name.
        frames: BGR ``uint8`` images of ``height x width``, ``n_frames`` of them.
        fps: frames per second (the nominal rate where ``stamps`` are given).
        width, height, n_frames: the clip's size and length.
        sidecar: the sidecar document, or a function of the number of frames written giving it.
        strip_frames: frames in a PNG strip.
        stamps: each frame's time stamp, ticks of ``CLOCK_HZ`` (an ``.mp4`` only, through
            PyAV); None for a constant rate.

    Returns:
        The sidecar's path.

    Raises:
        InputError: unwritable path, unknown suffix, or a frame count or size other than promised.
    """
    kind = check_output(path)
    if stamps is not None:
        check_stamped_output(path)
    path = pathlib.Path(path)
    side = sidecar_path(path)
    target = _atomic_folder(path) if kind == "folder" else atomic_path(path)
    with target as tmp, atomic_path(side) as tmp_side:
        if stamps is not None:
            sink = _StampedMp4(tmp, fps, width, height, stamps)
        elif kind == "strip":
            sink = _Strip(tmp, fps, width, height, n_frames, strip_frames)
        else:
            sink = {"mp4": _Mp4, "gif": _Gif, "folder": _Folder}[kind](tmp, fps, width, height)
        count = 0
        try:
            for frame in frames:
                if frame.shape != (height, width, 3) or frame.dtype != np.uint8:
                    raise InputError(
                        f"frame {count} is {frame.shape} {frame.dtype}, "
                        f"expected ({height}, {width}, 3) uint8"
                    )
                sink.write(count, frame)
                count += 1
        except BaseException:
            if isinstance(sink, (_Mp4, _StampedMp4)):
                with contextlib.suppress(Exception):
                    sink.close()  # release the file before the temp name is removed
            raise
        sink.close()
        if count != n_frames:
            raise InputError(f"expected {n_frames} frames, got {count}")
        write_json(tmp_side, sidecar(count) if callable(sidecar) else sidecar)
    return side
