"""Pieces shared by the CLI commands: argument types, the initial-state options, the JAX cache.

Building the parsers imports nothing heavy (no JAX, OpenCV or matplotlib): ``--help`` and argument
errors answer at once, and a command imports what it uses when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import pathlib
import re
import sys
import threading
import time

from .._constants import PRESET_NAMES
from .._errors import InputError
from ..quantities import STATE_NAMES

PROCESS_STARTED = time.perf_counter()  # as the command's modules load (for run timings)

# A value that starts with a minus sign and is a number or a comma-separated list of numbers
# (``-30``, ``-1e-3``, ``-30,4,0``) is a value, not an option: argparse alone reads only plain
# negative numbers that way, and ``--ic -30,4,...`` would fail.
NEGATIVE_NUMBERS = re.compile(
    r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)*$"
)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (``gyrofit simulate: error: ... (see --help)``) and
    negative numbers read as written, lists included."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBERS

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def import_in_background(*modules: str) -> threading.Thread:
    """Start importing ``modules`` in a thread, to overlap work that releases the GIL (XLA's
    compute, video decoding); a later ``import`` of them waits for it (Python's import lock),
    and an import that fails there fails again, with its message, where it is used.

    Returns:
        The thread (join it before the process ends).
    """

    def load():
        for name in modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - reported by the import where the module is used
                return

    thread = threading.Thread(target=load, name="gyrofit-imports", daemon=True)
    thread.start()
    return thread


def cache_root() -> pathlib.Path | None:
    """The command's cache folder: ``GYROFIT_CACHE_DIR``, default ``~/.cache/gyrofit``; None
    when it is set empty (every cache off) or cannot be made (a read-only home: run without)."""
    folder = os.environ.get("GYROFIT_CACHE_DIR", str(pathlib.Path.home() / ".cache" / "gyrofit"))
    if not folder:
        return None
    try:
        pathlib.Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return pathlib.Path(folder)


def enable_compilation_cache() -> None:
    """The command's caches in :func:`cache_root`: JAX's persistent compilation cache
    (``xla/``) and the exported programs (``programs/``, :mod:`gyrofit._runtime.programs`), so
    that a second run skips tracing and compiling (``GYROFIT_CACHE_DIR=''``: neither)."""
    root = cache_root()
    if root is None:
        return
    xla = str(root / "xla")
    # Through JAX's own environment variables: JAX reads them when a command first imports it,
    # so a command that fails on its arguments never loads JAX at all.
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", xla)
    # every program, however quick to compile: a second run would compile twenty small ones
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    os.environ.setdefault("GYROFIT_PROGRAM_DIR", str(root / "programs"))
    if "jax" in sys.modules:  # already loaded (a command called from Python): set it directly
        import jax

        jax.config.update("jax_compilation_cache_dir", xla)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _number(text: str, cast, noun: str, accept, requirement: str):
    """``cast(text)``, or an argparse error naming the text: not a ``noun``, or not
    ``requirement``."""
    try:
        value = cast(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
    if not accept(value):
        raise argparse.ArgumentTypeError(f"{text!r} {requirement}")
    return value


def positive_float(text: str) -> float:
    return _number(
        text, float, "a number", lambda v: math.isfinite(v) and v > 0, "must be a positive number"
    )


def non_negative_float(text: str) -> float:
    return _number(
        text,
        float,
        "a number",
        lambda v: math.isfinite(v) and v >= 0,
        "must be a non-negative number",
    )


def finite_float(text: str) -> float:
    return _number(text, float, "a number", math.isfinite, "is not finite")


def positive_int(text: str) -> int:
    return _number(text, int, "an integer", lambda v: v > 0, "must be a positive integer")


def non_negative_int(text: str) -> int:
    return _number(text, int, "an integer", lambda v: v >= 0, "must be a non-negative integer")


def add_state_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """``--preset NAME | --ic a,b,g,d,ad,bd,gd,dd``, ``--degrees``, ``--params FILE``."""
    group = parser.add_mutually_exclusive_group(required=required)
    group.add_argument(
        "--preset",
        metavar="NAME",
        type=preset_name,
        help=f"the study's Table 2.1 initial conditions: {', '.join(PRESET_NAMES)}",
    )
    group.add_argument(
        "--ic",
        type=ic_values,
        metavar="A,B,G,D,AD,BD,GD,DD",
        help="initial state alpha,beta,gamma,delta,alpha_dot,beta_dot,gamma_dot,delta_dot "
        "(radians and rad/s; see --degrees)",
    )
    parser.add_argument(
        "--degrees", action="store_true", help="the four angles given in --ic are in degrees"
    )
    add_params_argument(parser)


def add_params_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--params",
        metavar="FILE",
        help="gyroscope parameters TOML (default: the study's toy, data/gyroscope.toml)",
    )


def preset_name(text: str) -> str:
    """``--preset``: one of the study's Table 2.1 rows (checked while parsing)."""
    if text not in PRESET_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown preset {text!r} (choose from {', '.join(PRESET_NAMES)})"
        )
    return text


def ic_values(text: str) -> tuple[float, ...]:
    """``--ic``: eight comma-separated finite numbers (checked while parsing the command line)."""
    fields = [f.strip() for f in text.split(",")]
    if len(fields) != 8:
        raise argparse.ArgumentTypeError(
            f"needs 8 comma-separated values ({','.join(STATE_NAMES)}), got {len(fields)}"
        )
    values = []
    for name, field in zip(STATE_NAMES, fields):
        try:
            value = float(field)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"the value for {name} is not a number: {field!r}"
            ) from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"the value for {name} is not finite: {field!r}")
        values.append(value)
    return tuple(values)


def parse_ic(values, degrees: bool):
    """The initial state from ``--ic``'s numbers (or its text); angles from degrees if asked."""
    values = list(ic_values(values) if isinstance(values, str) else values)
    if degrees:
        values[:4] = [math.radians(v) for v in values[:4]]
    from .._runtime.arrays import float64

    return float64(values)


def initial_state(args: argparse.Namespace):
    """The initial state from ``--preset`` or ``--ic`` and a label for it."""
    if getattr(args, "preset", None):
        if args.degrees:
            raise InputError("--degrees applies to --ic only, not to --preset")
        from ..model._presets import preset

        return preset(args.preset), args.preset
    return parse_ic(args.ic, args.degrees), "ic"


def params_from_args(args: argparse.Namespace):
    """The gyroscope from ``--params`` (default the study's toy)."""
    from ..model._params import load_params

    return load_params(getattr(args, "params", None))


def check_output_times(t_end: float, dt: float) -> None:
    """``--dt`` must not exceed ``--t-end``."""
    if dt > t_end:
        raise InputError(f"--dt {dt} is larger than --t-end {t_end}")


def output_times(t_end: float, dt: float):
    """0, dt, 2 dt, ..., t_end inclusive (the last step shorter if dt does not divide t_end)."""
    check_output_times(t_end, dt)
    n = int(math.floor(t_end / dt + 1e-9))
    ts = [k * dt for k in range(n + 1)]
    if t_end - ts[-1] > 1e-9 * t_end:
        ts.append(t_end)
    else:
        ts[-1] = t_end
    from .._runtime.arrays import float64

    return float64(ts)
