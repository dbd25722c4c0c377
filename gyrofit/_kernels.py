"""Compiled programs that outlive the process: ``jax.export`` beside the compilation cache.

JAX's persistent compilation cache lets a later run skip XLA's compilation, but not the tracing
and lowering before it: on this project's machine those took 8 s of a 14 s fit, on every run. A
:class:`Kernel` is exported once -- traced, lowered to StableHLO, serialised into
``<cache>/kernels/`` -- and a later process deserialises it (milliseconds) and runs it, its
compiled form found in the compilation cache.

A program's key is everything its code depends on: the kernel's name, gyrofit's own source, the
versions of JAX and the libraries traced through, the backend, and the arguments' structure,
static parts, shapes and dtypes. A change to any of them is a new program, never a stale one.

A command's rerun finds its programs ready sooner: :func:`remember_programs` records which
programs a run used, and :func:`prepare_programs` makes them ready on a background thread at the
start of the next run, while the rest of it loads and the video is read.

Persistence is on only where a folder is set (:func:`set_kernel_folder`, or the
``GYROFIT_KERNEL_DIR`` environment variable, which the ``gyrofit`` command sets) and equinox's
runtime checks are NaNs (``EQX_ON_ERROR=nan``): its default checks are host callbacks, which
cannot be exported. Elsewhere a kernel is plain ``equinox.filter_jit``.
"""

from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import importlib.metadata
import json
import os
import pathlib
import tempfile
import threading
import time
from collections.abc import Callable

import equinox as eqx
import jax

from . import _jax  # noqa: F401  (float64 before any array)

_FOLDER: list[pathlib.Path | None] = [None]
LIBRARIES = ("jax", "jaxlib", "equinox", "diffrax", "optimistix", "optax", "lineax")
# JAX's own duration events, by what they measure (jax.monitoring; summed over the process).
_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "tracing",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
    "/jax/core/compile/backend_compile_duration": "compiling",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_loading",
}
# and "waiting": for a program still being made ready on the other thread
_SPENT = dict.fromkeys([*_EVENTS.values(), "waiting"], 0.0)
# the same, spent on the thread that makes programs ready ahead of their use (it never waits)
_SPENT_AHEAD = dict.fromkeys(_EVENTS.values(), 0.0)
_AHEAD_THREAD = "gyrofit-programs"
# kernel files this process ran from its folder (in order), and those being made ready ahead
_RAN: dict[str, None] = {}
_AHEAD: dict[pathlib.Path, concurrent.futures.Future] = {}


def _on_duration(event: str, duration: float, **_) -> None:
    if event in _EVENTS:
        ahead = threading.current_thread().name == _AHEAD_THREAD
        (_SPENT_AHEAD if ahead else _SPENT)[_EVENTS[event]] += duration


jax.monitoring.register_event_duration_secs_listener(_on_duration)


def program_seconds() -> dict[str, float]:
    """Seconds this process has spent so far making programs: ``tracing``, ``lowering`` (to
    StableHLO), ``compiling`` (XLA), ``cache_loading`` (from the compilation cache) and
    ``waiting`` (for one being made ready ahead, :func:`prepare_programs`). The difference of
    two readings is what a piece of work spent."""
    return _net(_SPENT)


def program_seconds_ahead() -> dict[str, float]:
    """:func:`program_seconds` spent on the background thread of :func:`prepare_programs`
    (beside other work, not on the way to an answer)."""
    return _net(_SPENT_AHEAD)


def _net(spent: dict[str, float]) -> dict[str, float]:
    spent = dict(spent)
    # JAX times a cache hit inside its compile event: the parts must not count it twice
    spent["compiling"] = max(spent["compiling"] - spent["cache_loading"], 0.0)
    return spent


def prepare_programs(command: str) -> None:
    """Start making ready, on a background thread, the exported programs that the last run of
    ``command`` ran (see :func:`remember_programs`): each is read, lowered and fetched from the
    compilation cache while this process does other work (reading a video), so that a rerun
    finds them ready. A program that is not wanted this time only cost the other core; one that
    cannot be made ready is made the usual way when it is called."""
    folder = kernel_folder()
    if folder is None:
        return
    try:
        names = json.loads((folder / f"last-{command}.json").read_text())["kernels"]
        paths = [folder / pathlib.PurePath(name).name for name in names]
    except (OSError, ValueError, KeyError, TypeError):
        return  # no record yet, or an unreadable one: nothing to prepare
    queued = []
    for path in paths:
        if path not in _AHEAD:  # (not already being made ready by an earlier call)
            _AHEAD[path] = concurrent.futures.Future()
            queued.append((path, _AHEAD[path]))
    if not queued:
        return

    def work():
        for path, future in queued:
            try:
                future.set_result(_ready_program(path))
            except Exception:  # whatever went wrong: the caller makes it the usual way
                future.set_result(None)

    threading.Thread(target=work, name=_AHEAD_THREAD, daemon=True).start()


def _read_exported(path: pathlib.Path):
    """The exported program in ``path``, or None (not there yet, or unreadable)."""
    from jax import export

    try:
        return export.deserialize(bytearray(path.read_bytes()))
    except (OSError, ValueError):
        return None


def _ready_program(path: pathlib.Path) -> Callable | None:
    exported = _read_exported(path)
    if exported is None:
        return None
    program = jax.jit(exported.call)
    # lowered and compiled (found in the compilation cache) for the arguments it was exported
    # for: a call with them then runs at once
    program.lower(*exported.in_avals).compile()
    return program


def remember_programs(command: str) -> None:
    """Record which exported programs this process ran, for :func:`prepare_programs` in the
    next run of ``command`` (``<kernels>/last-<command>.json``)."""
    folder = kernel_folder()
    if folder is not None and _RAN:
        document = json.dumps({"kernels": list(_RAN)}, indent=1) + "\n"
        _write_atomic(folder / f"last-{command}.json", document.encode())


def set_kernel_folder(folder: str | os.PathLike | None) -> None:
    """Keep exported kernels in ``folder`` (None: the ``GYROFIT_KERNEL_DIR`` environment
    variable's, if set, else none: every process traces anew)."""
    _FOLDER[0] = None if folder is None else pathlib.Path(folder)


def kernel_folder() -> pathlib.Path | None:
    """Where kernels persist, or None (not set, or equinox's checks are host callbacks)."""
    folder = _FOLDER[0] or os.environ.get("GYROFIT_KERNEL_DIR") or None
    if folder is None or os.environ.get("EQX_ON_ERROR") != "nan":
        return None
    return pathlib.Path(folder)


@functools.cache
def code_fingerprint() -> str:
    """gyrofit's source and the traced libraries' versions, hashed (once per process)."""
    digest = hashlib.sha256()
    package = pathlib.Path(__file__).resolve().parent
    for path in sorted(package.rglob("*.py")):
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    for name in LIBRARIES:
        try:
            version = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            version = "-"
        digest.update(f"{name}={version};".encode())
    digest.update(jax.default_backend().encode())
    digest.update(str(jax.config.jax_enable_x64).encode())
    return digest.hexdigest()


class Kernel:
    """A jitted function whose compiled program persists across processes.

    Arguments:
        name: a name for the cache files (``fit-refine``).
        fn: a pure function of pytrees; array leaves are its inputs, everything else (Python
            values, static fields) is baked into the program. It returns an array or a tuple
            of arrays.
        rebuild: turns that tuple (an array alone becomes a 1-tuple) into what callers expect
            (default: the tuple itself).

    Calling a kernel runs ``fn`` on the arguments (``equinox.filter_jit`` semantics). Called
    inside a transformation (its arguments are tracers) it is ``fn`` traced into that program.
    """

    def __init__(self, name: str, fn: Callable, rebuild: Callable = lambda out: out):
        self.name = name
        self.fn = fn
        self.rebuild = rebuild
        self._jitted = eqx.filter_jit(fn)
        self._programs: dict[str, Callable] = {}
        functools.update_wrapper(self, fn)

    def __call__(self, *args):
        folder = kernel_folder()
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree.flatten(dynamic)
        # Inside another transformation (jit, vmap, grad) the kernel is part of that program.
        if folder is None or any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
            return self.rebuild(_as_tuple(self._jitted(*args)))
        key = self._key(treedef, static, leaves)
        program = self._programs.get(key)
        if program is None:
            program = self._load_or_export(
                folder / f"{self.name}-{key[:32]}.jax", leaves, treedef, static
            )
            self._programs[key] = program
        return self.rebuild(tuple(program(*leaves)))

    def _key(self, treedef, static, leaves) -> str:
        digest = hashlib.sha256()
        for part in (self.name, code_fingerprint(), str(treedef), str(static)):
            digest.update(part.encode())
            digest.update(b"\0")
        for leaf in leaves:
            digest.update(f"{leaf.shape}{leaf.dtype};".encode())
        return digest.hexdigest()

    def _load_or_export(self, path: pathlib.Path, leaves, treedef, static) -> Callable:
        from jax import export

        _RAN[path.name] = None
        ahead = _AHEAD.pop(path, None)
        if ahead is not None:
            started = time.perf_counter()
            program = ahead.result()
            _SPENT["waiting"] += time.perf_counter() - started
            if program is not None:
                return program  # made ready beside other work (prepare_programs)
        exported = _read_exported(path)
        if exported is None:  # export it anew

            def flat(*flat_leaves):
                return _as_tuple(
                    self.fn(*eqx.combine(jax.tree.unflatten(treedef, flat_leaves), static))
                )

            specs = [jax.ShapeDtypeStruct(leaf.shape, leaf.dtype) for leaf in leaves]
            exported = export.export(jax.jit(flat))(*specs)
            _write_atomic(path, exported.serialize())
        # jit: the wrapper around the exported program is traced once per process, not per call
        return jax.jit(exported.call)


def _as_tuple(out) -> tuple:
    return tuple(out) if isinstance(out, tuple) else (out,)


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file (never a half-written kernel); a
    folder that cannot be written only means the next process traces again."""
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
