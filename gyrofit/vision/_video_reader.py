"""Reading recordings: any video OpenCV reads (mp4, avi, mov, mkv, gif, ...) or a folder of frames.

Frame times come from the container: ``t_k = k / fps`` when the per-frame timestamps agree with
the nominal rate (constant frame rate, exact times), else the timestamps themselves (variable
frame rate). A folder of images (e.g. ``frame_00000.png`` ...) has no rate of its own: give
``fps`` (the sidecar's rate is used when there is one).

Bad input fails with one :class:`~gyrofit.InputError` naming the file: missing, not a video,
truncated or corrupt (fewer frames decode than the container promises), zero frames, no frame
rate. FFmpeg's and OpenCV's own console chatter is silenced so that the message stands alone.
"""

from __future__ import annotations

import contextlib
import math
import os
import pathlib
import queue
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING

import cv2
import numpy as np
from equinox import Module, field

from .._errors import InputError

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float, UInt8

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
# Timestamps within this fraction of a frame interval of k / fps count as constant frame rate.
CONSTANT_RATE_TOLERANCE = 0.25
# The container's frame count may be an estimate (duration x rate): allow this much shortfall.
FRAME_COUNT_SLACK = 1
# Frames decoded ahead of the one being measured, on a thread (OpenCV decodes without the GIL).
FRAMES_AHEAD = 4

os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET: no "moov atom not found" spam


@contextlib.contextmanager
def _quiet_stderr():
    """Silence C-level stderr (OpenCV's parsers print there directly) for the block."""
    try:
        fd = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(fd, 2)
    finally:
        os.close(fd)


def _set_opencv_quiet() -> None:
    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # pragma: no cover - very old OpenCV builds
        pass


class VideoInfo(Module):
    """What the container says about a recording.

    Attributes:
        path: the video file or frame folder.
        width, height: frame size, pixels.
        fps: nominal frames per second (the container's, or the one given).
        n_frames: frames the container promises (-1 when it does not say).
        kind: ``video`` (a file OpenCV decodes) or ``frames`` (a folder of images).
    """

    path: str = field(static=True)
    width: int = field(static=True)
    height: int = field(static=True)
    fps: float = field(static=True)
    n_frames: int = field(static=True)
    kind: str = field(static=True)


def _frame_files(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


def _open_capture(path: pathlib.Path) -> cv2.VideoCapture:
    _set_opencv_quiet()
    with _quiet_stderr():
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
        if not cap.isOpened():
            cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(
            f"cannot read video {str(path)!r}: OpenCV cannot open it (not a video, an unsupported "
            "codec, or a truncated/corrupt file)"
        )
    return cap


def _valid_fps(value) -> bool:
    return value is not None and math.isfinite(value) and value > 0


def probe_video(path: str | os.PathLike, fps: float | None = None) -> VideoInfo:
    """Open a recording and read its size, rate and length, without decoding it all.

    Arguments:
        path: a video file, or a folder of frame images (read in name order).
        fps: frames per second to use instead of the container's (needed for a frame folder).

    Returns:
        A :class:`VideoInfo`.

    Raises:
        InputError: missing path, a single image, not a video, no frame rate, zero frames.
    """
    path = pathlib.Path(path)
    if fps is not None and not _valid_fps(fps):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    if not path.exists():
        raise InputError(f"cannot read video {str(path)!r}: no such file")
    if path.is_dir():
        files = _frame_files(path)
        if not files:
            raise InputError(
                f"cannot read video {str(path)!r}: the folder holds no frame images (zero frames)"
            )
        first = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
        if first is None:
            raise InputError(
                f"cannot read video {str(path)!r}: {files[0].name!r} is not an image OpenCV reads"
            )
        if fps is None:
            raise InputError(
                f"video {str(path)!r} has no frame rate (a folder of frames); give the frame rate "
                "(--fps) or keep its sidecar JSON beside it"
            )
        return VideoInfo(
            str(path), int(first.shape[1]), int(first.shape[0]), float(fps), len(files), "frames"
        )
    if path.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError(
            f"cannot read video {str(path)!r}: it is a single image, not a video "
            "(give a video file or a folder of frames)"
        )
    if path.stat().st_size == 0:
        raise InputError(f"cannot read video {str(path)!r}: the file is empty")
    cap = _open_capture(path)
    try:
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        container_fps = float(cap.get(cv2.CAP_PROP_FPS))
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
    finally:
        cap.release()
    n_frames = int(count) if math.isfinite(count) and count >= 0 else -1
    if n_frames == 0:
        raise InputError(f"cannot read video {str(path)!r}: it has zero frames")
    if fps is None:
        if not _valid_fps(container_fps):
            raise InputError(
                f"video {str(path)!r} has no frame rate (the container reports "
                f"{container_fps:g} fps); "
                "give the frame rate (--fps)"
            )
        fps = container_fps
    if width <= 0 or height <= 0:
        raise InputError(
            f"cannot read video {str(path)!r}: OpenCV reports a {width}x{height} frame size"
        )
    return VideoInfo(str(path), width, height, float(fps), n_frames, "video")


class VideoReader:
    """Iterate over a recording's frames with their times; checks it was read to its end.

    Use as ``for k, t, frame in VideoReader(path).frames(): ...``. Each call of :meth:`frames`
    decodes the recording again from its start (the extractor makes more than one pass).
    """

    def __init__(self, path: str | os.PathLike, fps: float | None = None):
        self.info = probe_video(path, fps)
        self._fps_given = fps is not None
        self.times: Float[np.ndarray, " n"] | None = None  # filled by the first complete pass

    @property
    def path(self) -> str:
        return self.info.path

    def frames(self, stride: int = 1) -> Iterator[tuple[int, float, UInt8[np.ndarray, "h w 3"]]]:
        """Yield ``(k, t_k, frame)`` for every ``stride``-th frame (BGR ``uint8``).

        Raises:
            InputError: the recording holds zero frames, decodes fewer frames than its container
                promises (truncated or corrupt), or a frame's size changes.
        """
        folder = self.info.kind == "frames"
        yield from read_ahead(self._folder_frames(stride) if folder else self._decode(stride))

    def _decode(self, stride: int):
        cap = _open_capture(pathlib.Path(self.path))
        stamps, k = [], 0
        try:
            while True:
                with _quiet_stderr() if k == 0 else contextlib.nullcontext():
                    grabbed = cap.grab()
                if not grabbed:
                    break
                stamp = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                stamps.append(stamp)
                if k % stride == 0:
                    ok, frame = cap.retrieve()
                    if not ok or frame is None:
                        break
                    self._check_frame(k, frame)
                    yield k, self._time(k, stamps), frame
                k += 1
        finally:
            cap.release()
        self._finish(k, np.asarray(stamps, dtype=float))

    def _time(self, k: int, stamps: list[float]) -> float:
        if self.times is not None and k < len(self.times):
            return float(self.times[k])
        return k / self.info.fps  # provisional on the first pass; exact for constant frame rate

    def _check_frame(self, k: int, frame: np.ndarray) -> None:
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise InputError(
                f"video {self.path!r}: frame {k} is {frame.shape} {frame.dtype}, expected "
                "colour uint8"
            )
        if frame.shape[:2] != (self.info.height, self.info.width):
            raise InputError(
                f"video {self.path!r}: frame {k} is {frame.shape[1]}x{frame.shape[0]}, "
                f"the video is {self.info.width}x{self.info.height}"
            )

    def _finish(self, count: int, stamps: Float[np.ndarray, " n"]) -> None:
        if count == 0:
            raise InputError(
                f"cannot read video {self.path!r}: no frame decodes (zero frames, or a corrupt "
                "file)"
            )
        promised = self.info.n_frames
        if promised > 0 and count < promised - FRAME_COUNT_SLACK:
            raise InputError(
                f"video {self.path!r} is truncated or corrupt: only {count} of its "
                f"{promised} frames decode"
            )
        if self.times is not None and len(self.times) != count:
            raise InputError(
                f"video {self.path!r} changed while being read ({count} frames now, "
                f"{len(self.times)} before)"
            )
        self.times = frame_times(stamps, self.info.fps, use_stamps=not self._fps_given)

    def _folder_frames(self, stride: int):
        files = _frame_files(pathlib.Path(self.path))
        for k, name in enumerate(files):
            if k % stride:
                continue
            frame = cv2.imread(str(name), cv2.IMREAD_COLOR)
            if frame is None:
                raise InputError(
                    f"video {self.path!r}: {name.name!r} is not an image OpenCV reads "
                    "(corrupt frame)"
                )
            self._check_frame(k, frame)
            yield k, k / self.info.fps, frame
        self.times = np.arange(len(files)) / self.info.fps

    def read_all_times(self) -> Float[np.ndarray, " n"]:
        """Every frame's time, s (decodes the whole recording once if not done yet)."""
        if self.times is None:
            for _ in self.frames(stride=1 << 30):
                pass
        return self.times


def read_ahead(items: Iterator, depth: int = FRAMES_AHEAD) -> Iterator:
    """Yield what ``items`` yields, produced on a thread up to ``depth`` items ahead.

    The next frame then decodes (OpenCV releases the GIL) while the caller measures this one. An
    exception in ``items`` is raised here, where the item would have come; closing this iterator
    early stops the thread and closes ``items`` (its ``finally`` releases the decoder).
    """
    slots: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                slots.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce():
        try:
            for item in items:
                if not put((item, None)):
                    return
            put((end, None))
        except BaseException as error:  # noqa: BLE001 - raised again in the caller's thread
            put((end, error))
        finally:
            items.close()

    thread = threading.Thread(target=produce, name="gyrofit-decode", daemon=True)
    thread.start()
    try:
        while True:
            item, error = slots.get()
            if item is end:
                if error is not None:
                    raise error
                return
            yield item
    finally:
        stop.set()
        thread.join()


def frame_times(
    stamps: Float[np.ndarray, " n"], fps: float, use_stamps: bool = True
) -> Float[np.ndarray, " n"]:
    """Frame times from the container's per-frame timestamps, or ``k / fps``.

    Arguments:
        stamps: each frame's presentation time, s, as the decoder reports it.
        fps: the nominal rate.
        use_stamps: False to ignore the timestamps (a rate was given explicitly).

    Returns:
        ``k / fps`` (exact) when the timestamps agree with it to a quarter frame or are unusable;
        else the timestamps (variable frame rate), shifted so the first frame is at 0.
    """
    n = len(stamps)
    nominal = np.arange(n) / fps
    if not use_stamps or n < 2 or not np.all(np.isfinite(stamps)):
        return nominal
    rel = stamps - stamps[0]
    if np.all(np.abs(rel - nominal) <= CONSTANT_RATE_TOLERANCE / fps):
        return nominal
    if np.all(np.diff(rel) > 0):
        return rel
    return nominal
