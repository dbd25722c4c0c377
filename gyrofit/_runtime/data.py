"""Where the packaged data files live (``data/`` in the source tree, ``gyrofit/data`` installed)."""

from __future__ import annotations

import pathlib

_PACKAGE_DIR = pathlib.Path(__file__).resolve().parent.parent


def data_dir() -> pathlib.Path:
    """The folder holding ``gyroscope.toml``, ``presets.toml`` and ``videos/``.

    Returns:
        The installed ``gyrofit/data`` folder, or the source tree's ``data/`` when running from a
        checkout (the installed copy is the same files, mapped by ``pyproject.toml``).
    """
    installed = _PACKAGE_DIR / "data"
    if (installed / "gyroscope.toml").is_file():
        return installed
    return _PACKAGE_DIR.parent / "data"


def data_path(name: str) -> pathlib.Path:
    """Path of one packaged data file, e.g. ``data_path("presets.toml")``."""
    return data_dir() / name
