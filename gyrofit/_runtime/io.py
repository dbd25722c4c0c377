"""Files people use: CSV tables and JSON written atomically (a temp name, then a rename)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import pathlib
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from .._errors import InputError


def check_writable(path: str | os.PathLike) -> pathlib.Path:
    """Fail early, before any work, when ``path`` cannot be written (missing folder, read-only)."""
    path = pathlib.Path(path)
    folder = path.parent if str(path.parent) else pathlib.Path(".")
    if path.is_dir():
        raise InputError(f"output path {str(path)!r} is a folder, not a file")
    if not folder.is_dir():
        raise InputError(f"cannot write {str(path)!r}: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise InputError(f"cannot write {str(path)!r}: folder {str(folder)!r} is not writable")
    return path


def check_output_folder(path: str | os.PathLike, option: str = "--out") -> pathlib.Path:
    """Fail before any work where the folder ``path`` cannot be made or written in: it exists
    and is not a folder, its parent does not exist, or that folder refuses a file (read-only,
    no permission). Nothing is made here.

    Raises:
        InputError: one line naming ``option``, the path and why.
    """
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {str(path)!r} exists and is not a folder")
    existing = path if path.is_dir() else path.parent if str(path.parent) else pathlib.Path(".")
    if not existing.is_dir():
        raise InputError(f"{option} {str(path)!r}: folder {str(existing)!r} does not exist")
    try:  # (a probe: permission bits do not say whether a file system is mounted read-only)
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as err:
        raise InputError(
            f"{option} {str(path)!r}: cannot write in {str(existing)!r} ({err.strerror})"
        ) from None
    return path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[pathlib.Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` only if the block succeeds.

    A failure leaves nothing behind: no partial file under the final name, no temp file.
    """
    path = check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = pathlib.Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def mark_used(path: str | os.PathLike) -> None:
    """Mark a cache's file recently used, for :func:`forget_least_recent` (its modification
    time)."""
    with contextlib.suppress(OSError):  # (a read-only cache: still read, never refreshed)
        os.utime(path)


def forget_least_recent(folder: str | os.PathLike, pattern: str, keep: int) -> None:
    """Delete all but the ``keep`` most recently used files matching ``pattern`` in ``folder``
    (a cache's files, touched when used: by modification time)."""

    def used(path: pathlib.Path) -> int:
        try:
            return path.stat().st_mtime_ns
        except OSError:  # (gone meanwhile: another process pruning)
            return 0

    kept = sorted(pathlib.Path(folder).glob(pattern), key=used, reverse=True)
    for path in kept[keep:]:
        with contextlib.suppress(OSError):
            path.unlink()


def keep_file(path: str | os.PathLike, data: bytes) -> None:
    """Write a cache's file whole, through a temporary name, or not at all: a cache folder that
    cannot be written only means that the next process makes the file again."""
    path = pathlib.Path(path)
    temporary = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, delete=False, suffix=".tmp") as f:
            temporary = f.name
            f.write(data)
        os.replace(temporary, path)
    except OSError:
        if temporary is not None:
            pathlib.Path(temporary).unlink(missing_ok=True)


def write_csv(path: str | os.PathLike, columns: Mapping[str, Any], float_format: str = "%.12g"):
    """Write equal-length columns as a CSV with a header row, atomically.

    Booleans are written ``true``/``false``; NaN as an empty field.
    """
    write_csv_chunks(path, [columns], float_format)


def write_csv_chunks(
    path: str | os.PathLike, chunks: Iterable[Mapping[str, Any]], float_format: str = "%.12g"
) -> int:
    """Write a CSV whose rows come in chunks (each a mapping of equal-length columns, the same
    names in every chunk, the header from the first), atomically: the file appears whole once
    every chunk is written, or not at all. Booleans are written ``true``/``false``; NaN as an
    empty field.

    Returns:
        The rows written.
    """

    def fmt(value) -> str:
        if isinstance(value, (bool, np.bool_)):
            return "true" if value else "false"
        if isinstance(value, (int, np.integer)):
            return str(int(value))
        value = float(value)
        return "" if np.isnan(value) else float_format % value

    rows, names = 0, None
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            for columns in chunks:
                if names is None:
                    names = list(columns)
                    writer.writerow(names)
                arrays = [np.asarray(columns[n]) for n in names]
                lengths = {len(a) for a in arrays}
                if len(lengths) > 1:
                    raise ValueError(
                        f"columns differ in length: {dict(zip(names, map(len, arrays)))}"
                    )
                for row in zip(*arrays):
                    writer.writerow([fmt(v) for v in row])
                rows += lengths.pop() if lengths else 0
    return rows


def plain(obj: Any) -> Any:
    """``obj`` with NumPy arrays and scalars (nested in dicts, lists, tuples) turned into Python
    lists and numbers: JSON-ready, and safe in a module's static fields."""
    if isinstance(obj, dict):
        return {k: plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def write_json(path: str | os.PathLike, document: Any) -> None:
    """Write a JSON document atomically (NumPy arrays and scalars become lists and numbers)."""

    def default(obj):
        if isinstance(obj, np.ndarray):
            return obj.tolist()
        if isinstance(obj, np.generic):
            return obj.item()
        if hasattr(obj, "__array__"):
            return np.asarray(obj).tolist()
        raise TypeError(f"not JSON serialisable: {type(obj).__name__}")

    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(document, fh, indent=2, default=default)
            fh.write("\n")


def read_json(path: str | os.PathLike, what: str) -> dict:
    """Read a JSON object from a file.

    Arguments:
        path: the file.
        what: what the file is (``camera file``, ``sidecar``), for error messages.

    Raises:
        InputError: a missing or unreadable file, invalid JSON, or not a JSON object.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"cannot read {what} {str(path)!r}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        why = getattr(err, "strerror", None) or err
        raise InputError(f"cannot read {what} {str(path)!r}: {why}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(
            f"{what} {str(path)!r} is not valid JSON ({err.msg} at line {err.lineno})"
        ) from None
    if not isinstance(doc, dict):
        raise InputError(f"{what} {str(path)!r} must hold a JSON object")
    return doc


def read_csv(path: str | os.PathLike, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read a CSV with a header into float columns (``true``/``false`` -> 1/0, empty -> NaN).

    Raises:
        InputError: unreadable file, no header, a missing required column, a non-numeric field.
    """
    path = pathlib.Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise InputError(f"cannot read {str(path)!r}: {err.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{str(path)!r} is not a text CSV file") from None
    if not rows or not rows[0]:
        raise InputError(f"{str(path)!r} is empty (expected a CSV header row)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(
            f"{str(path)!r} lacks column(s) {', '.join(missing)} (has: {', '.join(header)})"
        )
    body = [r for r in rows[1:] if r]
    words = {"true": 1.0, "false": 0.0, "": np.nan, "nan": np.nan}
    columns: dict[str, list[float]] = {h: [] for h in header}
    for line_no, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise InputError(
                f"{str(path)!r} line {line_no}: {len(row)} fields, header has {len(header)}"
            )
        for name, field in zip(header, row):
            text = field.strip()
            try:
                columns[name].append(words[text.lower()] if text.lower() in words else float(text))
            except ValueError:
                raise InputError(
                    f"{str(path)!r} line {line_no}: {name} = {text!r} is not a number"
                ) from None
    return {name: np.asarray(values, dtype=float) for name, values in columns.items()}
