"""The ``gyrofit`` command: a thin layer over the Python API, one module per subcommand.

Each command module defines ``add_parser(subparsers)`` (which sets ``func`` on its parser) and does
its work through the public API. Errors from gyrofit become one line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback
import warnings

from .._errors import GyrofitError, ParamsWarning
from .._runtime.xla_flags import enable_quick_compiles
from ._common import ArgumentParser, enable_compilation_cache

# Subcommand modules, in the order --help lists them.
COMMAND_MODULES = ("simulate", "demo", "render", "extract", "fit", "sweep")


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="gyrofit",
        description="From a video of a spinning toy gyroscope to its physics: simulate the "
        "study's Newton-Euler model, render recordings, extract angles, fit initial "
        "conditions, map stability.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"gyrofit {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=ArgumentParser
    )
    for name in COMMAND_MODULES:
        importlib.import_module(f".{name}", __name__).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    enable_compilation_cache()
    enable_quick_compiles()
    try:
        with warnings.catch_warnings():
            # gyrofit's own warnings as one line each, as its errors are
            warnings.showwarning = _one_line(args.command)
            return int(args.func(args) or 0)
    except GyrofitError as err:
        print(f"gyrofit {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gyrofit {args.command}: interrupted", file=sys.stderr)
        return 130


def _one_line(command: str):
    """A ``warnings.showwarning`` that prints a gyrofit warning as one line on stderr, and any
    other warning as Python would."""
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, ParamsWarning):
            print(f"gyrofit {command}: warning: {message}", file=sys.stderr)
        else:
            shown(message, category, filename, lineno, file, line)

    return show


def run_command() -> None:
    """The ``gyrofit`` program: :func:`main`, then the process ends at once.

    Every output is written and closed by then (through temporary files), so what Python's
    exit would still do is tear down XLA's client and every loaded module, a third of a second
    of every run. Only the standard streams need flushing first. An unexpected error ends the
    same way, after its traceback.
    """
    try:
        code = main()
    except SystemExit as stop:  # argparse: --help, --version, an argument error (printed)
        code = stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 1
        if isinstance(stop.code, str):
            print(stop.code, file=sys.stderr)
    except BrokenPipeError:  # the reader went away (`gyrofit fit ... | head -1`): stop quietly
        code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:
        code = 1
    os._exit(code)


if __name__ == "__main__":
    run_command()
