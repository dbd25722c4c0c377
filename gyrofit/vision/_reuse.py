"""An extraction kept for its rerun: the same recording, read the same way, is read once.

Reading a 7 s recording takes 1.2-2 s (its self-calibration up to 7 s more), and a person who
fits a recording again -- another ``--fit``, ``--friction`` or ``--method`` -- reads the same
frames the same way. :func:`extract_reusing` keeps each extraction's result in a folder, under a
key made of everything that result depends on:

- the recording's bytes (every frame file of a frame folder), its path as given (it is the
  observations' ``source``), and its sidecar's bytes where one is used,
- every option of :func:`gyrofit.vision.extract` (a camera file by its bytes),
- the toy's parameters (the markers' layout), by value,
- gyrofit's installation and the versions of the libraries it runs on (OpenCV and NumPy
  included).

A change to any of them is another key: never a stale result. A kept result is a pickle in the
user's own cache folder, read back only under its own key.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import pickle
from collections.abc import Mapping

import numpy as np

from .._runtime.io import atomic_path, forget_least_recent, mark_used
from ..camera import Camera
from ..observations import Observations
from ..recording import sidecar_path

KEEP = 64  # results kept; the least recently used go first
_CHUNK = 1 << 20


def extraction_key(video_path: str | os.PathLike, options: Mapping, params=None) -> str:
    """The key of an extraction (see the module's notes): a hex digest.

    Arguments:
        video_path: the recording (a video file or a frame folder).
        options: the keyword arguments of :func:`gyrofit.vision.extract` (``progress`` aside).
        params: the toy, if given (None: the study's, part of gyrofit's source).
    """
    from .._runtime.programs import installation_key

    digest = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        digest.update(label.encode() + b"\0" + len(data).to_bytes(8, "little") + data)

    path = pathlib.Path(video_path)
    add("path", str(video_path).encode())
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    for file in files:
        add("file", file.name.encode())
        _add_file(digest, file)
    sidecar = sidecar_path(path)
    if options.get("use_sidecar", True) and sidecar.is_file():
        add("sidecar", b"")
        _add_file(digest, sidecar)
    for name in sorted(options):
        value = options[name]
        if name == "camera" and isinstance(value, (str, os.PathLike)):
            add("camera-file", b"")
            _add_file(digest, pathlib.Path(value))
        elif isinstance(value, Camera):
            add(name, _values(value))
        else:
            add(name, repr(value).encode())
    add("params", b"study" if params is None else _values(params))
    add("code", f"{installation_key()};cv2={_opencv_version()};numpy={np.__version__}".encode())
    return digest.hexdigest()


def _opencv_version() -> str:
    """OpenCV's version, from its package's metadata (importing it would take 0.1-0.2 s)."""
    import importlib.metadata

    for name in ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless",
                 "opencv-contrib-python"):  # fmt: skip
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    import cv2

    return cv2.__version__


def _add_file(digest, path: pathlib.Path) -> None:
    """The file's size, then its bytes (framed like every other part of the key)."""
    with open(path, "rb") as f:
        digest.update(os.fstat(f.fileno()).st_size.to_bytes(8, "little"))
        while chunk := f.read(_CHUNK):
            digest.update(chunk)


def _values(tree) -> bytes:
    """A pytree's structure and its leaves' values, as bytes."""
    import jax

    leaves, treedef = jax.tree.flatten(tree)
    parts = [str(treedef).encode()]
    for leaf in leaves:
        array = np.asarray(leaf)
        parts.append(f"{array.dtype}{array.shape}".encode() + array.tobytes())
    return b"\0".join(parts)


def extract_reusing(
    video_path: str | os.PathLike,
    folder: str | os.PathLike | None,
    *,
    params=None,
    progress: bool = True,
    **options,
) -> tuple[Observations, bool]:
    """:func:`gyrofit.vision.extract`, or the result of an identical earlier one.

    Arguments:
        video_path: the recording.
        folder: where results are kept (None: extract, keep nothing).
        params, progress, options: as for :func:`gyrofit.vision.extract`.

    Returns:
        ``(observations, reused)``: ``reused`` is True when they were read back.
    """

    def extract():  # (OpenCV and the readers load only for this)
        from ._extract import extract

        return extract(video_path, params=params, progress=progress, **options)

    if folder is None:
        return extract(), False
    try:
        key = extraction_key(video_path, options, params)
    except OSError:  # a file it reads is missing or unreadable: extract says which, as it does
        return extract(), False
    folder = pathlib.Path(folder)
    kept = folder / f"{key[:40]}.pickle"
    observations = _read(kept)
    if observations is not None:
        mark_used(kept)
        return observations, True
    observations = extract()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(kept) as tmp:
            tmp.write_bytes(pickle.dumps(observations, protocol=pickle.HIGHEST_PROTOCOL))
        forget_least_recent(folder, "*.pickle", KEEP)
    except Exception:  # keeping it is a courtesy: the next run then reads the video again
        pass
    return observations, False


def _read(path: pathlib.Path) -> Observations | None:
    try:
        observations = pickle.loads(path.read_bytes())
    except Exception:  # none kept, or unreadable: the video is read again
        return None
    return observations if isinstance(observations, Observations) else None
