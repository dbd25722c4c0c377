"""Compiled programs that outlive the process: ``jax.export`` beside the compilation cache.

JAX's persistent compilation cache lets a later run skip XLA's compilation, but not the tracing
and lowering before it: on this project's machine those took 8 s of a 14 s fit, on every run. A
:class:`Kernel` is exported once -- traced, lowered to StableHLO, serialised into
``<cache>/kernels/`` -- and a later process deserialises it (milliseconds) and runs it, its
compiled form found in the compilation cache.

A program's key is everything its code depends on: the kernel's name, gyrofit's own source, the
versions of JAX and the libraries traced through, the backend, and the arguments' structure,
static parts, shapes and dtypes. A change to any of them is a new program, never a stale one.

Beside each exported program its compiled form is kept too, once XLA has compiled it in this
process (``jax.experimental.serialize_executable``, keyed further by this machine's processor and
XLA's flags): a later process loads that (a few tenths of a second) instead of lowering the
exported program and finding it in the compilation cache (a second or more). An executable that
calls LAPACK needs jaxlib's LAPACK table filled first (lowering does that; loading does not, and
the call would crash), so it is filled before such an executable is loaded; one that calls any
other foreign function is not kept.

A first run can skip tracing too: the fit's programs for the recordings most first runs see are
installed with gyrofit (:data:`SHIPPED`, made by experiments/ship_programs.py), exported and
compressed, and keyed as a kept program is but by the source files loaded when they were made.
Where those and the libraries' versions are this installation's, a kernel with no kept program
compiles the installed one (and keeps it, as it would its own).

A command's rerun finds its programs ready sooner: :func:`remember_programs` records which
programs a run used, and :func:`prepare_programs` loads their executables on a background thread
at the start of the next run, while the rest of it loads and the video is read.

Persistence is on only where a folder is set (:func:`set_kernel_folder`, or the
``GYROFIT_KERNEL_DIR`` environment variable, which the ``gyrofit`` command sets) and equinox's
runtime checks are NaNs (``EQX_ON_ERROR=nan``): its default checks are host callbacks, which
cannot be exported. Elsewhere a kernel is plain ``equinox.filter_jit``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import importlib.machinery
import importlib.metadata
import importlib.util
import json
import lzma
import os
import pathlib
import pickle
import platform
import re
import sys
import tempfile
import threading
import time
from collections.abc import Callable

import jax
import numpy as np

from . import arrays  # noqa: F401  (float64 before any array)
from .io import forget_least_recent, mark_used
from .module import combine, partition

_FOLDER: list[pathlib.Path | None] = [None]
LIBRARIES = ("jax", "jaxlib", "equinox", "diffrax", "optimistix", "optax", "lineax")
# JAX's own duration events, by what they measure (jax.monitoring; summed over the process).
_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "tracing",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
    "/jax/core/compile/backend_compile_duration": "compiling",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_loading",
}
# and "loading": a compiled executable kept from an earlier process; "waiting": for a program
# still being made ready on the other thread; "unpacking": an exported program installed with
# gyrofit (SHIPPED), read and decompressed
_SPENT = dict.fromkeys([*_EVENTS.values(), "loading", "waiting", "unpacking"], 0.0)
# the same, spent on the thread that makes programs ready ahead of their use (it never waits)
_SPENT_AHEAD = dict.fromkeys([*_EVENTS.values(), "loading"], 0.0)
_AHEAD_THREAD = "gyrofit-programs"
# programs kept of each kind (exported .jax, compiled .xla: up to 2 MB each); the least recently
# used go first
KEEP = 40
# kernel files this process ran from its folder (in order), and those being made ready ahead
_RAN: dict[str, None] = {}
_AHEAD: dict[pathlib.Path, concurrent.futures.Future] = {}
# called with a kernel's name before its program is made anew (announcing_new_programs)
_ANNOUNCERS: list[Callable[[str], None]] = []
# called once before XLA's first work within their context (before_xla)
_BEFORE_XLA: list[Callable[[], None]] = []


# compilation-cache hits on this thread: an executable loaded from that cache cannot be serialised
# again whole (XLA's CPU client drops parts of it), so only a fresh compilation is kept
_THREAD = threading.local()


def _tally(kind: str, duration: float) -> None:
    ahead = threading.current_thread().name == _AHEAD_THREAD
    (_SPENT_AHEAD if ahead else _SPENT)[kind] += duration


def _on_duration(event: str, duration: float, **_) -> None:
    if event in _EVENTS:
        _tally(_EVENTS[event], duration)


def _on_event(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _THREAD.cache_hits = getattr(_THREAD, "cache_hits", 0) + 1


jax.monitoring.register_event_duration_secs_listener(_on_duration)
jax.monitoring.register_event_listener(_on_event)


def program_seconds() -> dict[str, float]:
    """Seconds this process has spent so far making programs: ``tracing``, ``lowering`` (to
    StableHLO), ``compiling`` (XLA), ``cache_loading`` (from the compilation cache),
    ``loading`` (an executable kept by an earlier process), ``waiting`` (for one being made
    ready ahead, :func:`prepare_programs`) and ``unpacking`` (an exported program installed with
    gyrofit, :data:`SHIPPED`). The difference of two readings is what a piece of
    work spent."""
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


def prepare_programs(command: str) -> bool:
    """Start loading, on a background thread, the compiled programs that the last run of
    ``command`` ran (see :func:`remember_programs`), while this process does other work (its
    imports, reading a video), so that a rerun finds them ready. A program that is not wanted
    this time only cost the other core a few tenths of a second; one whose compiled form was not
    kept is made the usual way when it is called (never compiled here: a stale record would
    cost the other core a whole compilation).

    Returns:
        Whether the last run's programs are all kept compiled, so that a rerun will likely make
        none (False on a first run: its programs will be traced and compiled).
    """
    folder = kernel_folder()
    if folder is None:
        return False
    try:
        names = json.loads((folder / f"last-{command}.json").read_text())["kernels"]
        paths = [folder / pathlib.PurePath(name).name for name in names]
    except (OSError, ValueError, KeyError, TypeError):
        return False  # no record yet, or an unreadable one: nothing to prepare
    kept = bool(paths) and all(_executable_path(path).is_file() for path in paths)
    queued = []
    for path in paths:
        if path not in _AHEAD:  # (not already being made ready by an earlier call)
            _AHEAD[path] = concurrent.futures.Future()
            queued.append((path, _AHEAD[path]))
    if not queued:
        return kept

    def work():
        # from the last-used end: a caller reaching a program this thread has not begun loads
        # it itself (Kernel._load_or_export), so the two meet in the middle
        for path, future in reversed(queued):
            if not future.set_running_or_notify_cancel():
                continue  # taken by the caller
            try:
                future.set_result(_read_executable(path))
            except Exception:  # whatever went wrong: the caller makes it the usual way
                future.set_result(None)

    threading.Thread(target=work, name=_AHEAD_THREAD, daemon=True).start()
    return kept


def _read_exported(path: pathlib.Path):
    """The exported program in ``path``, or None (not there yet, or unreadable)."""
    try:
        serialized = path.read_bytes()
    except OSError:
        return None
    exported = _deserialize(serialized)
    if exported is not None:
        mark_used(path)
    return exported


def _deserialize(serialized: bytes):
    """The exported program ``serialized``, or None (not one this JAX can read)."""
    from jax import export

    try:
        return export.deserialize(bytearray(serialized))
    except ValueError:
        return None


def _compile(path: pathlib.Path, exported, specs) -> Callable:
    """The exported program lowered and compiled for ``specs``, the arguments it was exported
    for (with their devices), or found in the compilation cache; a fresh compilation is kept
    beside it (:func:`_write_executable`)."""

    def program(*args):
        return exported.call(*args)

    # named for the program's own key: the compilation cache's key covers the module's name, so
    # a program traced anew (gyrofit changed) is compiled anew, and kept, rather than found in
    # the compilation cache under an older program's entry, which could not be kept
    program.__name__ = path.stem.replace("-", "_")
    hits = getattr(_THREAD, "cache_hits", 0)
    lowered = jax.jit(program).lower(*specs)
    _xla_begins()
    compiled = lowered.compile()
    if getattr(_THREAD, "cache_hits", 0) == hits:
        _write_executable(path, exported, compiled)
    return compiled


@functools.cache
def machine_fingerprint() -> str:
    """What a compiled executable depends on beyond its program: the processor (its model and
    instruction-set flags) and XLA's flags."""
    digest = hashlib.sha256(f"{platform.system()};{platform.machine()};".encode())
    try:
        cpuinfo = pathlib.Path("/proc/cpuinfo").read_text()
    except OSError:
        cpuinfo = platform.processor()
    for field in ("model name", "flags", "Features", "CPU part"):  # (x86 and ARM's names)
        found = re.search(rf"^{field}\s*:(.*)$", cpuinfo, re.MULTILINE)
        digest.update(f"{field}={found.group(1).strip() if found else ''};".encode())
    digest.update(os.environ.get("XLA_FLAGS", "").encode())
    return digest.hexdigest()


def _executable_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(f"{path.stem}-{machine_fingerprint()[:16]}.xla")


# foreign functions an executable may call, and what each needs done before it is loaded
def _fill_lapack_table() -> None:
    from jaxlib import lapack

    _load_scipy_lapack_tables()
    lapack._lapack.initialize()


def _load_scipy_lapack_tables() -> None:
    """Load SciPy's ``cython_blas`` and ``cython_lapack``, from which jaxlib fills its table,
    without the rest of ``scipy.linalg``: importing them the usual way runs all of it, 0.2-0.4 s
    holding the interpreter while the command loads. Anything amiss leaves it to jaxlib."""
    if "scipy.linalg" in sys.modules:
        return
    try:
        spec = importlib.util.find_spec("scipy")
        folder = pathlib.Path(spec.origin).parent / "linalg"
        for name in ("cython_blas", "cython_lapack"):
            full = f"scipy.linalg.{name}"
            if full in sys.modules:
                continue
            path = next(
                folder / f"{name}{suffix}"
                for suffix in importlib.machinery.EXTENSION_SUFFIXES
                if (folder / f"{name}{suffix}").is_file()
            )
            module_spec = importlib.util.spec_from_file_location(full, path)
            module = importlib.util.module_from_spec(module_spec)
            module_spec.loader.exec_module(module)
            sys.modules[full] = module
    except Exception:  # noqa: BLE001 - jaxlib's own import then does it
        return


_FOREIGN_FUNCTIONS = {"lapack_": _fill_lapack_table}


def _write_executable(path: pathlib.Path, exported, compiled) -> None:
    """Keep ``compiled`` beside the exported program in ``path``, unless it calls a foreign
    function that loading could not prepare for, or it cannot be serialised."""
    from jax.experimental import serialize_executable

    targets = sorted(set(re.findall(r"custom_call @([\w.]+)", exported.mlir_module())))
    if not all(target.startswith(tuple(_FOREIGN_FUNCTIONS)) for target in targets):
        return
    try:
        payload, in_tree, out_tree = serialize_executable.serialize(compiled)
        # the devices it runs on, in its order (loaded, it would otherwise take every device)
        devices = [device.id for device in compiled.runtime_executable().local_devices()]
        document = pickle.dumps((payload, in_tree, out_tree, targets, devices))
    except (ValueError, NotImplementedError, TypeError, pickle.PicklingError):
        return
    _write_atomic(_executable_path(path), document)
    forget_least_recent(path.parent, "*.xla", KEEP)


def _read_executable(path: pathlib.Path) -> Callable | None:
    """The compiled form kept beside the exported program in ``path``, loaded, or None (not
    kept, for this machine, or unreadable)."""
    from jax.experimental import serialize_executable

    try:
        document = _executable_path(path).read_bytes()
    except OSError:
        return None
    started = time.perf_counter()
    try:
        # (the folder is trusted as JAX's own compilation cache is: both hold machine code)
        payload, in_tree, out_tree, targets, device_ids = pickle.loads(document)
        by_id = {device.id: device for device in jax.local_devices()}
        devices = [by_id[i] for i in device_ids]  # (a device gone: KeyError, compiled anew)
        for prefix, prepare in _FOREIGN_FUNCTIONS.items():
            if any(target.startswith(prefix) for target in targets):
                prepare()
        program = serialize_executable.deserialize_and_load(
            payload, in_tree, out_tree, execution_devices=devices
        )
    except Exception:  # an unreadable file or another jaxlib's: compile the usual way
        return None
    finally:
        _tally("loading", time.perf_counter() - started)
    mark_used(_executable_path(path))
    mark_used(path)  # (its exported form with it: the two are kept alike)
    return program


@contextlib.contextmanager
def announcing_new_programs(callback: Callable[[str], None]):
    """Within this context, ``callback(name)`` runs before a kept kernel's program is made anew
    (traced and compiled, or compiled from its exported form): a first run's wait of seconds,
    which a progress bar can name. A program loaded ready, or already made in this process, is
    not announced."""
    _ANNOUNCERS.append(callback)
    try:
        yield
    finally:
        _ANNOUNCERS.remove(callback)


@contextlib.contextmanager
def before_xla(callback: Callable[[], None]):
    """Within this context, ``callback()`` runs once, just before XLA's first work in it:
    compiling a kept kernel's program, or running one (loaded ready, or plain). XLA then holds
    the GIL no more for seconds, where JAX's tracing before it held it throughout; a thread
    started then (the command's import of its plots' library) takes no time from the tracing.
    """
    called = threading.Event()

    def once():
        if not called.is_set():
            called.set()
            callback()

    _BEFORE_XLA.append(once)
    try:
        yield
    finally:
        _BEFORE_XLA.remove(once)


def _xla_begins() -> None:
    for callback in list(_BEFORE_XLA):
        callback()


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


PACKAGE = pathlib.Path(__file__).resolve().parent.parent


@functools.cache
def code_fingerprint() -> str:
    """gyrofit's source and the traced libraries' versions, hashed (once per process)."""
    return source_fingerprint(
        path.relative_to(PACKAGE).as_posix() for path in PACKAGE.rglob("*.py")
    )


def source_fingerprint(files) -> str:
    """gyrofit's source files ``files`` (paths relative to the package, with forward slashes;
    one missing counts as such), the traced libraries' versions, the backend and the precision,
    hashed."""
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode())
        digest.update(b"\0")
        try:
            digest.update((PACKAGE / name).read_bytes())
        except OSError:
            digest.update(b"(missing)")
        digest.update(b"\0")
    for name, version in library_versions().items():
        digest.update(f"{name}={version};".encode())
    digest.update(jax.default_backend().encode())
    digest.update(str(jax.config.jax_enable_x64).encode())
    return digest.hexdigest()


def library_versions() -> dict[str, str]:
    """The installed versions of the libraries a kernel is traced through ('-': not installed)."""
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "-"
    return versions


class Kernel:
    """A jitted function whose compiled program persists across processes.

    Arguments:
        name: a name for the cache files (``fit-refine``).
        fn: a pure function of pytrees; array leaves are its inputs, everything else (Python
            values, static fields) is baked into the program. It returns an array or a tuple
            of arrays.
        rebuild: turns that tuple (an array alone becomes a 1-tuple) into what callers expect
            (default: the tuple itself).

    Calling a kernel runs ``fn`` on the arguments (``equinox.filter_jit`` semantics; equinox
    is imported only where a kernel runs through it, not to load a kept program). Called
    inside a transformation (its arguments are tracers) it is ``fn`` traced into that program.
    """

    def __init__(self, name: str, fn: Callable, rebuild: Callable = lambda out: out):
        self.name = name
        self.fn = fn
        self.rebuild = rebuild
        self._jitted = None  # equinox.filter_jit(fn), made on first use (importing equinox)
        self._programs: dict[str, Callable] = {}
        self._mapped: set[str] = set()  # plain-jit programs map() has traced and compiled
        functools.update_wrapper(self, fn)

    def __call__(self, *args):
        leaves, treedef, static = _split(args)
        program = self._program(leaves, treedef, static)
        if program is None:
            if self._jitted is None:
                import equinox

                self._jitted = equinox.filter_jit(self.fn)
            if not any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
                _xla_begins()  # (traced, compiled and run by the one call)
            return self.rebuild(_as_tuple(self._jitted(*args)))
        _xla_begins()
        return self.rebuild(tuple(program(*leaves)))

    def _program(self, leaves, treedef, static) -> Callable | None:
        """The persistent program for these arguments, made ready first if need be (loaded, or
        exported and compiled); None where programs do not persist: no folder, inside another
        transformation (jit, vmap, grad: the kernel is part of that program), or a program
        spanning several processes (traced in each)."""
        folder = kernel_folder()
        if (
            folder is None
            or any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)
            or jax.process_count() > 1
        ):
            return None
        key = self._key(treedef, static, leaves)
        program = self._programs.get(key)
        if program is None:
            program = self._load_or_export(
                folder / f"{self.name}-{key[:32]}.jax", leaves, treedef, static
            )
            self._programs[key] = program
        return program

    def map(self, argument_lists) -> list:
        """``[self(*args) for args in argument_lists]``, computed side by side.

        One compiled solve runs on one processor, and XLA releases the GIL while it runs, so
        independent calls (the fit's starts) go on threads, one a processor. The program is
        made ready here first, once, not by every thread at the same time: a persistent one is
        loaded (or exported and compiled) before any call runs; a plain ``filter_jit`` one is
        traced and compiled by the first call, run here alone.

        Returns:
            The results, in order, ready (computed).
        """
        argument_lists = list(argument_lists)

        def run(args):
            return jax.block_until_ready(self(*args))

        workers = min(processors(), len(argument_lists))
        if workers < 2:
            return [run(args) for args in argument_lists]
        done = []
        leaves, treedef, static = _split(argument_lists[0])
        if self._program(leaves, treedef, static) is None:
            key = self._key(treedef, static, leaves)
            if key not in self._mapped:
                done.append(run(argument_lists[0]))
                self._mapped.add(key)
        with concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix=self.name) as pool:
            return [*done, *pool.map(run, argument_lists[len(done) :])]

    def _key(self, treedef, static, leaves) -> str:
        return _program_key(self.name, code_fingerprint(), _described(treedef, static), leaves)

    def _load_or_export(self, path: pathlib.Path, leaves, treedef, static) -> Callable:
        _RAN[path.name] = None
        ahead = _AHEAD.pop(path, None)
        if ahead is not None and not ahead.cancel():  # begun on the other thread: wait for it
            started = time.perf_counter()
            program = ahead.result()
            _SPENT["waiting"] += time.perf_counter() - started
        else:
            program = _read_executable(path)
        if program is not None:
            return program  # compiled by an earlier process
        if _STOPPING:
            raise NewProgram(self, leaves, treedef, static)
        for announce in list(_ANNOUNCERS):
            announce(self.name)
        specs = [_spec(leaf) for leaf in leaves]
        exported = _read_exported(path)
        if exported is None:  # installed with gyrofit, else exported anew
            serialized = _shipped_program(self.name, _described(treedef, static), specs)
            if serialized is not None:
                exported = _deserialize(serialized)
            if exported is None:
                exported = _export(jax.jit(self._flat(treedef, static)), specs)
                serialized = exported.serialize()
            _write_atomic(path, serialized)
            forget_least_recent(path.parent, "*.jax", KEEP)
        return _compile(path, exported, specs)

    def _flat(self, treedef, static) -> Callable:
        """``fn`` as a function of the arguments' array leaves alone, returning a tuple."""

        def flat(*flat_leaves):
            return _as_tuple(self.fn(*combine(jax.tree.unflatten(treedef, flat_leaves), static)))

        return flat


_DESCRIBED: dict = {}


def _program_key(name: str, fingerprint: str, described: tuple[str, str], leaves) -> str:
    """A program's key: the kernel's ``name``, the ``fingerprint`` of the code it is traced
    from, its arguments' structure and static parts (``described``, :func:`_described`'s) and
    each array leaf's shape, dtype and placement."""
    digest = hashlib.sha256()
    for part in (name, fingerprint, *described):
        digest.update(part.encode())
        digest.update(b"\0")
    for leaf in leaves:
        digest.update(f"{leaf.shape}{leaf.dtype}{_placement(leaf)};".encode())
    return digest.hexdigest()


# Programs made before the first run and installed with gyrofit: the fit's, for the recordings
# most first runs see (experiments/ship_programs.py makes them, the manifest says which). A first
# run then compiles its program without tracing and lowering it first (3-4 s of a 12 s fit on
# this project's machine). They are keyed as a kept program is, but by a fingerprint of the
# source files loaded when they were made, not of every file: a change elsewhere in gyrofit (its
# command, vision, renderer) leaves them usable.
SHIPPED = PACKAGE / "_programs"
SHIPPED_MANIFEST = "manifest.json"


@functools.cache
def shipped_manifest() -> dict | None:
    """The manifest of the programs installed with gyrofit (:data:`SHIPPED`), where they serve
    this installation: the source files they were made from are this installation's, and so
    are the libraries' versions. None otherwise, and where ``GYROFIT_SHIPPED_PROGRAMS=0``."""
    if os.environ.get("GYROFIT_SHIPPED_PROGRAMS", "1") == "0":
        return None
    try:
        manifest = json.loads((SHIPPED / SHIPPED_MANIFEST).read_text())
        current = source_fingerprint(manifest["files"]) == manifest["fingerprint"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return manifest if current else None


def shipped_file_name(name: str, described: tuple[str, str], leaves) -> str:
    """The file name of an installed program: :func:`_program_key`'s without the code's
    fingerprint, which the manifest holds for them all (:func:`shipped_manifest`), so that
    programs made again unchanged are the same files."""
    return f"{name}-{_program_key(name, 'installed', described, leaves)[:32]}.jax.xz"


def _shipped_path(name: str, described: tuple[str, str], leaves) -> pathlib.Path | None:
    """Where the program installed with gyrofit for these arguments is, or None (none is, or
    the installed ones do not serve this installation)."""
    manifest = shipped_manifest()
    if manifest is None:
        return None
    file_name = shipped_file_name(name, described, leaves)
    return SHIPPED / file_name if file_name in manifest.get("programs", {}) else None


def _shipped_program(name: str, described: tuple[str, str], leaves) -> bytes | None:
    """The serialised program installed with gyrofit for these arguments, or None."""
    started = time.perf_counter()
    try:
        path = _shipped_path(name, described, leaves)
        return None if path is None else lzma.decompress(path.read_bytes())
    except (OSError, lzma.LZMAError):
        return None
    finally:
        _tally("unpacking", time.perf_counter() - started)


def loaded_sources() -> list[str]:
    """The gyrofit source files (relative to the package) of the modules this process has
    loaded: what a program traced now can depend on."""
    sources = set()
    for module in list(sys.modules.values()):
        file = getattr(module, "__file__", None)
        if file and file.endswith(".py"):
            path = pathlib.Path(file).resolve()
            if path.is_relative_to(PACKAGE):
                sources.add(path.relative_to(PACKAGE).as_posix())
    return sorted(sources)


_STOPPING: list[bool] = []


class NewProgram(Exception):
    """Raised, within :func:`stopping_at_new_programs`, where a kernel would make a program
    (nothing kept for its arguments): what it would make, and whether one is installed.

    Attributes:
        kernel: the kernel's name.
        described: its arguments' structure and static parts, for the program's key.
        specs: its array arguments' shapes and dtypes.
        installed: whether a program for them is installed with gyrofit and serves this
            installation (:func:`shipped_manifest`).
    """

    def __init__(self, kernel: Kernel, leaves, treedef, static):
        self.kernel = kernel.name
        self.described = _described(treedef, static)
        self.specs = [_spec(leaf) for leaf in leaves]
        self._flat = kernel._flat(treedef, static)
        path = _shipped_path(self.kernel, self.described, self.specs)
        self.installed = path is not None and path.is_file()
        super().__init__(f"kernel {self.kernel!r} needs a program for {len(self.specs)} arrays")

    def export(self):
        """The program exported (traced and lowered, not compiled): a ``jax.export.Exported``."""
        return _export(jax.jit(self._flat), self.specs)


@contextlib.contextmanager
def stopping_at_new_programs():
    """Within this context a kernel raises :class:`NewProgram` where it would make a program,
    instead of making it (nothing traced, lowered or compiled): how experiments/ship_programs.py
    collects the programs a fit needs, and how a test checks that they are installed."""
    _STOPPING.append(True)
    try:
        yield
    finally:
        _STOPPING.pop()


def _described(treedef, static) -> tuple[str, str]:
    """``(str(treedef), str(static))`` for a kernel's key, each pair written once per process:
    a module's static half printed (its repr) on every call of the kernel would repeat work
    (twenty calls in a fit; equinox's pretty-printer took 7 ms a call). Static parts that
    cannot be hashed are printed each time."""
    try:
        known = _DESCRIBED.get((treedef, static))
    except TypeError:  # (an unhashable static value)
        return str(treedef), str(static)
    if known is None:
        known = _DESCRIBED[(treedef, static)] = (str(treedef), str(static))
    return known


def _split(args) -> tuple:
    """A kernel's arguments as ``(array leaves, their tree, the static rest)``."""
    dynamic, static = partition(args)
    leaves, treedef = jax.tree.flatten(dynamic)
    return leaves, treedef, static


def _export(jitted, specs):
    """``jax.export`` of ``jitted`` for ``specs``, custom calls that JAX does not promise to keep
    stable across its versions included (LAPACK's ``ormqr``, which lineax's QR solve calls
    under ``--method optimistix-lm``): a kept program is keyed by the exact JAX and jaxlib that
    made it and runs only beside them, so that promise is not needed. The programs that need
    no such exception are exported with every check."""
    from jax import export

    try:
        return export.export(jitted)(*specs)
    except ValueError as err:
        if "custom calls whose targets have no compatibility guarantees" not in str(err):
            raise
    targets = sorted(set(re.findall(r"custom_call @([\w.]+)", jitted.lower(*specs).as_text())))
    checks = [export.DisabledSafetyCheck.custom_call(target) for target in targets]
    return export.export(jitted, disabled_checks=checks)(*specs)


def processors() -> int:
    """The processors this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # (not Linux)
        return os.cpu_count() or 1


def _spread(leaf):
    """The sharding of a leaf spread over several devices, else None (on one, or the host)."""
    sharding = getattr(leaf, "sharding", None)
    return sharding if sharding is not None and len(sharding.device_set) > 1 else None


def _placement(leaf) -> str:
    """For a kernel's key: the devices of a leaf spread over several, in their mesh's order
    (a program compiled for them runs on them only); '' otherwise."""
    sharding = _spread(leaf)
    if sharding is None:
        return ""
    mesh = getattr(sharding, "mesh", None)
    order = sorted(d.id for d in sharding.device_set) if mesh is None else mesh.device_ids
    return f"{sharding!r}{list(np.ravel(order))}"


def _spec(leaf) -> jax.ShapeDtypeStruct:
    return jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=_spread(leaf))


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
