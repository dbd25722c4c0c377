"""Compiled programs kept between runs of the ``gyrofit`` command.

The command keeps two things in its cache folder (``GYROFIT_CACHE_DIR``, default
``~/.cache/gyrofit``; set it empty for none):

- ``xla/``: JAX's persistent compilation cache. XLA's compilation of a program it has compiled
  before is read back.
- ``programs/``: the programs themselves. JAX's cache skips compiling, not tracing and lowering,
  which take most of a first fit's seconds. A :class:`Program` is therefore exported with
  :mod:`jax.export` the first time it runs, and a later process deserialises it (milliseconds)
  and compiles it, which the compilation cache answers.

A program's key is what it was traced from: gyrofit's installation (its version and a digest of
its files), the versions of the libraries traced through, the backend, the precision and the
arguments' structure, static parts, shapes, dtypes and devices. A change to any of them is a new
program, never a stale one. The :data:`KEEP` most recently used programs are kept.

Programs persist only where a folder is set (:func:`set_program_folder`, or the
``GYROFIT_PROGRAM_DIR`` environment variable, which the command sets) and equinox's runtime
checks are NaNs (``EQX_ON_ERROR=nan``, which the command sets too): its default checks are host
callbacks, which cannot be exported. Elsewhere a program is ``equinox.filter_jit`` of its
function, as a notebook user would write it.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import importlib.metadata
import os
import pathlib
import re
from collections.abc import Callable

import equinox as eqx
import jax
import numpy as np

from .. import __version__
from .io import forget_least_recent, keep_file, mark_used

KEEP = 40  # programs kept (up to 2 MB each); the least recently used go first
LIBRARIES = ("jax", "jaxlib", "equinox", "diffrax", "optimistix", "optax", "lineax")
PACKAGE = pathlib.Path(__file__).resolve().parent.parent
_FOLDER: list[pathlib.Path | None] = [None]
_ANNOUNCERS: list[Callable[[str], None]] = []
_XLA_STARTING: list[Callable[[], None]] = []

# Seconds spent making programs, from JAX's own events (jax.monitoring), summed per process.
_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "tracing",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
    "/jax/core/compile/backend_compile_duration": "compiling",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_loading",
}
_SPENT = dict.fromkeys(_EVENTS.values(), 0.0)


def _on_duration(event: str, duration: float, **_) -> None:
    if event in _EVENTS:
        _SPENT[_EVENTS[event]] += duration
    if _EVENTS.get(event) == "lowering":  # a program lowered: XLA compiles or loads it next
        while _XLA_STARTING:
            _XLA_STARTING.pop()()


jax.monitoring.register_event_duration_secs_listener(_on_duration)


def program_seconds() -> dict[str, float]:
    """Seconds this process has spent so far making programs: ``tracing``, ``lowering`` (to
    StableHLO), ``compiling`` (XLA) and ``cache_loading`` (from the compilation cache). The
    difference of two readings is what a piece of work spent."""
    spent = dict(_SPENT)
    # JAX times a cache hit inside its compile event: the parts must not count it twice
    spent["compiling"] = max(spent["compiling"] - spent["cache_loading"], 0.0)
    return spent


def set_program_folder(folder: str | os.PathLike | None) -> None:
    """Keep exported programs in ``folder`` (None: the ``GYROFIT_PROGRAM_DIR`` environment
    variable's, if set, else none)."""
    _FOLDER[0] = None if folder is None else pathlib.Path(folder)


def program_folder() -> pathlib.Path | None:
    """Where programs persist, or None (none set, or equinox's checks are host callbacks)."""
    folder = _FOLDER[0] or os.environ.get("GYROFIT_PROGRAM_DIR") or None
    if folder is None or os.environ.get("EQX_ON_ERROR") != "nan":
        return None
    return pathlib.Path(folder)


@contextlib.contextmanager
def announcing_new_programs(callback: Callable[[str], None]):
    """Within this context, ``callback(name)`` runs before a program is traced and compiled (a
    first run's wait of seconds, which a progress bar can name)."""
    _ANNOUNCERS.append(callback)
    try:
        yield
    finally:
        _ANNOUNCERS.remove(callback)


@contextlib.contextmanager
def when_xla_starts(callback: Callable[[], None]):
    """Within this context, ``callback()`` runs once, as soon as a program is lowered for XLA
    (to compile it, or to find it in the compilation cache), or not at all. XLA then works
    without holding the GIL, where JAX's tracing before it holds it throughout: work started
    on another thread then (the command's import of its plots' library) slows no tracing."""
    _XLA_STARTING.append(callback)
    try:
        yield
    finally:
        if callback in _XLA_STARTING:
            _XLA_STARTING.remove(callback)


@functools.cache
def installation_key() -> str:
    """gyrofit's version and files, the traced libraries' versions, the backend and the
    precision, hashed (once per process): what every program kept depends on beyond its
    arguments."""
    digest = hashlib.sha256(f"gyrofit={__version__};".encode())
    for path in sorted(PACKAGE.rglob("*.py")):
        digest.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
        digest.update(path.read_bytes())
    for name in LIBRARIES:
        try:
            version = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            version = "-"
        digest.update(f"{name}={version};".encode())
    digest.update(f"{jax.default_backend()};x64={jax.config.jax_enable_x64}".encode())
    return digest.hexdigest()


class Program:
    """A jitted function whose traced program a later process loads (see the module's notes).

    Arguments:
        name: a name for the program's files (``fit-refine``).
        fn: a pure function of pytrees; array leaves are its inputs, everything else (Python
            values, static fields) is baked into the program. It returns an array or a tuple
            of arrays.
        rebuild: turns that tuple (an array alone becomes a 1-tuple) into what callers expect
            (default: the tuple itself).

    Calling a program runs ``fn`` on the arguments (``equinox.filter_jit``'s semantics). Inside
    a transformation (its arguments are tracers) it is ``fn`` traced into that program.
    """

    def __init__(self, name: str, fn: Callable, rebuild: Callable = lambda out: out):
        self.name = name
        self.fn = fn
        self.rebuild = rebuild
        self._jitted = eqx.filter_jit(fn)
        self._loaded: dict[str, Callable] = {}  # key -> the program loaded or exported
        self._traced: set[str] = set()  # keys filter_jit has compiled (nothing persists)
        functools.update_wrapper(self, fn)

    def __call__(self, *args):
        leaves, treedef, static = _split(args)
        if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
            return self.rebuild(_as_tuple(self._jitted(*args)))
        key = self._key(treedef, static, leaves)
        program = self._persistent(key, leaves, treedef, static)
        if program is not None:
            return self.rebuild(tuple(program(*leaves)))
        if key not in self._traced:
            _announce(self.name)
            self._traced.add(key)
        return self.rebuild(_as_tuple(self._jitted(*args)))

    def ready(self, *args) -> bool:
        """Whether a call with ``args`` would run a program this process already holds."""
        leaves, treedef, static = _split(args)
        key = self._key(treedef, static, leaves)
        return key in self._loaded or key in self._traced

    def map(self, argument_lists) -> list:
        """``[self(*args) for args in argument_lists]``, computed side by side.

        One compiled solve runs on one processor and XLA releases the GIL while it runs, so
        independent calls (the fit's starts) go on threads, one a processor. A program not yet
        made is made by the first call, run alone (never by every thread at once).

        Returns:
            The results, in order, ready (computed).
        """
        argument_lists = list(argument_lists)

        def run(args):
            return jax.block_until_ready(self(*args))

        workers = min(processors(), len(argument_lists))
        if workers < 2:
            return [run(args) for args in argument_lists]
        done = [] if self.ready(*argument_lists[0]) else [run(argument_lists[0])]
        with concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix=self.name) as pool:
            return [*done, *pool.map(run, argument_lists[len(done) :])]

    def _key(self, treedef, static, leaves) -> str:
        digest = hashlib.sha256(f"{self.name}\0{_described(treedef, static)}\0".encode())
        for leaf in leaves:
            digest.update(f"{leaf.shape}{leaf.dtype}{_placement(leaf)};".encode())
        return digest.hexdigest()

    def _persistent(self, key, leaves, treedef, static) -> Callable | None:
        """The kept program for ``key``, loaded or exported first; None where programs do not
        persist (no folder, or a program spanning several processes, traced in each)."""
        if key in self._loaded:
            return self._loaded[key]
        folder = program_folder()
        if folder is None or jax.process_count() > 1:
            return None
        kept = hashlib.sha256(f"{installation_key()}{key}".encode()).hexdigest()
        path = folder / f"{self.name}-{kept[:32]}.jax"
        exported = _read_exported(path)
        if exported is None:
            _announce(self.name)
            exported = _export(jax.jit(self._flat(treedef, static)), [_spec(x) for x in leaves])
            keep_file(path, exported.serialize())
            forget_least_recent(folder, "*.jax", KEEP)
        self._loaded[key] = program = jax.jit(exported.call)
        return program

    def _flat(self, treedef, static) -> Callable:
        """``fn`` as a function of the arguments' array leaves alone, returning a tuple."""

        def flat(*flat_leaves):
            args = eqx.combine(jax.tree.unflatten(treedef, flat_leaves), static)
            return _as_tuple(self.fn(*args))

        return flat


def _announce(name: str) -> None:
    for callback in list(_ANNOUNCERS):
        callback(name)


_DESCRIBED: dict = {}


def _described(treedef, static) -> str:
    """The arguments' structure and static parts in words, for a key, written once per process
    for each (equinox's printer takes milliseconds, and a fit calls its programs twenty times);
    static parts that cannot be hashed are written every time."""
    try:
        known = _DESCRIBED.get((treedef, static))
    except TypeError:
        return f"{treedef}\0{static}"
    if known is None:
        known = _DESCRIBED[(treedef, static)] = f"{treedef}\0{static}"
    return known


def _read_exported(path: pathlib.Path):
    """The exported program in ``path``, or None (not there yet, or not one this JAX reads)."""
    try:
        serialized = path.read_bytes()
    except OSError:
        return None
    try:
        exported = jax.export.deserialize(bytearray(serialized))
    except Exception:  # (a damaged file fails anywhere in the flatbuffer's decoding)
        return None
    mark_used(path)
    return exported


def _export(jitted, specs):
    """``jax.export`` of ``jitted`` for ``specs``, custom calls that JAX does not promise to keep
    stable across its versions included (LAPACK's ``ormqr``, which lineax's QR solve calls
    under ``--method optimistix-lm``): a kept program runs only beside the JAX that made it (its
    version is in the key), so that promise is not needed."""
    try:
        return jax.export.export(jitted)(*specs)
    except ValueError as err:
        if "custom calls whose targets have no compatibility guarantees" not in str(err):
            raise
    targets = sorted(set(re.findall(r"custom_call @([\w.]+)", jitted.lower(*specs).as_text())))
    checks = [jax.export.DisabledSafetyCheck.custom_call(target) for target in targets]
    return jax.export.export(jitted, disabled_checks=checks)(*specs)


def processors() -> int:
    """The processors this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # (not Linux)
        return os.cpu_count() or 1


def _split(args) -> tuple:
    """A program's arguments as ``(array leaves, their tree, the static rest)``."""
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    return leaves, treedef, static


def _spread(leaf):
    """The sharding of a leaf spread over several devices, else None (on one, or the host)."""
    sharding = getattr(leaf, "sharding", None)
    return sharding if sharding is not None and len(sharding.device_set) > 1 else None


def _placement(leaf) -> str:
    """For a program's key: the devices of a leaf spread over several, in their mesh's order (a
    program compiled for them runs on them only); '' otherwise."""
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
