"""gyrofit._runtime.programs: exported programs, and a rerun's programs made ready ahead of
their use."""

import concurrent.futures
import json
import subprocess
import sys
import threading
import time

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import fresh_env

from gyrofit._runtime import programs as _kernels
from gyrofit._runtime.programs import (
    Kernel,
    announcing_new_programs,
    before_xla,
    prepare_programs,
    remember_programs,
    set_kernel_folder,
)


@pytest.fixture
def kernel_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("EQX_ON_ERROR", "nan")  # as the command sets it: kernels persist
    monkeypatch.setattr(_kernels, "_RAN", {})
    monkeypatch.setattr(_kernels, "_AHEAD", {})
    set_kernel_folder(tmp_path)
    yield tmp_path
    set_kernel_folder(None)


def _scaled(x, factor):
    return x * factor


def test_a_rerun_finds_its_programs_ready(kernel_folder):
    x, factor = jnp.arange(3.0), jnp.asarray(2.5)
    first = Kernel("test-scaled", _scaled)
    np.testing.assert_array_equal(first(x, factor)[0], [0.0, 2.5, 5.0])
    (exported,) = kernel_folder.glob("test-scaled-*.jax")
    remember_programs("test")
    record = json.loads((kernel_folder / "last-test.json").read_text())
    assert record == {"kernels": [exported.name]}

    # the next process: the program is read and made ready on a thread, then found there
    _kernels._RAN.clear()
    prepare_programs("test")
    assert list(_kernels._AHEAD) == [exported]
    assert _kernels._AHEAD[exported].result(timeout=60) is not None  # made ready
    prepare_programs("test")  # again: the one being made ready is not queued twice
    assert list(_kernels._AHEAD) == [exported]
    again = Kernel("test-scaled", _scaled)
    np.testing.assert_array_equal(again(x, 4 * factor)[0], [0.0, 10.0, 20.0])
    assert _kernels._AHEAD == {}  # taken, not made a second time
    assert list(_kernels._RAN) == [exported.name]


def test_a_program_made_anew_is_announced_once(kernel_folder):
    """A progress bar is told when a program is traced and compiled (a first run's wait), not
    when it is loaded ready by a later process, nor called again; outside the context, never."""
    x, factor = jnp.arange(2.0), jnp.asarray(3.0)
    made = []
    with announcing_new_programs(made.append):
        first = Kernel("test-announced", _scaled)
        first(x, factor)
        first(x, 2 * factor)  # the same program, in memory
        assert made == ["test-announced"]
        Kernel("test-announced", _scaled)(x, factor)  # as a later process: loaded from the folder
        assert made == ["test-announced"]
        first(jnp.arange(4.0), factor)  # another shape: another program
        assert made == ["test-announced"] * 2
    Kernel("test-announced", _scaled)(jnp.arange(5.0), factor)  # made, but no one listens
    assert made == ["test-announced"] * 2 and _kernels._ANNOUNCERS == []


def test_before_xla_runs_once_after_tracing(kernel_folder, monkeypatch):
    """The command imports its plots' library once XLA's work begins: a first run's after the
    tracing (before XLA compiles), a rerun's before its loaded program runs; once per context.
    prepare_programs tells the command which it will be."""
    x, factor = jnp.arange(2.0), jnp.asarray(3.0)
    events = []
    original = _kernels._compile

    def compile_seen(*args):
        events.append("exported")  # (the exported program's compile: tracing is done)
        return original(*args)

    monkeypatch.setattr(_kernels, "_compile", compile_seen)
    assert prepare_programs("test") is False  # no record: this run makes its programs
    with before_xla(lambda: events.append("xla")):
        first = Kernel("test-xla", _scaled)
        first(x, factor)
        first(x, 2 * factor)
    assert events == ["exported", "xla"]
    remember_programs("test")
    _kernels._RAN.clear()
    assert prepare_programs("test") is True  # kept compiled: a rerun loads them
    with before_xla(lambda: events.append("rerun")):
        Kernel("test-xla", _scaled)(x, factor)  # loaded ready, as a later process
        Kernel("test-xla", _scaled)(x, factor)
    assert events == ["exported", "xla", "rerun"] and _kernels._BEFORE_XLA == []


def test_a_bad_record_prepares_nothing(kernel_folder):
    (kernel_folder / "last-test.json").write_text("{not json")
    prepare_programs("test")
    assert _kernels._AHEAD == {}
    # a record naming a program that is gone: its call makes it the usual way
    (kernel_folder / "last-test.json").write_text(json.dumps({"kernels": ["gone.jax"]}))
    prepare_programs("test")
    assert list(_kernels._AHEAD) == [kernel_folder / "gone.jax"]
    _kernels._AHEAD[kernel_folder / "gone.jax"].result(timeout=60)  # made None, not raised
    kernel = Kernel("test-scaled", _scaled)
    np.testing.assert_array_equal(kernel(jnp.ones(2), jnp.asarray(3.0))[0], [3.0, 3.0])


# A process that solves a linear system through a kernel (LAPACK's getrf and trsm on the CPU)
# and reports the answer, the seconds it spent making programs, and the files it kept.
SOLVING_PROCESS = """
import json, os, pathlib, sys
os.environ["EQX_ON_ERROR"] = "nan"
import jax.numpy as jnp
import numpy as np
from gyrofit._runtime.programs import Kernel, program_seconds, set_kernel_folder

set_kernel_folder(sys.argv[1])
kernel = Kernel("test-solve", lambda a, b: jnp.linalg.solve(a, b))
(x,) = kernel(np.array([[4.0, 1.0], [2.0, 3.0]]), np.array([1.0, 2.0]))
files = sorted(p.suffix for p in pathlib.Path(sys.argv[1]).iterdir())
print(json.dumps({"x": np.asarray(x).tolist(), "spent": program_seconds(), "files": files}))
"""


def _solving_process(folder, env_extra=None):
    env = fresh_env(**(env_extra or {}))
    done = subprocess.run(
        [sys.executable, "-c", SOLVING_PROCESS, str(folder)],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    # (a negative status is a signal: an executable loaded without its LAPACK table crashes)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    return json.loads(done.stdout.splitlines()[-1])


def test_a_later_process_loads_the_compiled_program(tmp_path):
    """The process that compiles a kernel keeps its executable; the next process loads it (no
    tracing, lowering or compiling) and gets the same numbers, LAPACK calls included."""
    first = _solving_process(tmp_path)
    assert first["files"] == [".jax", ".xla"]
    assert first["spent"]["compiling"] > 0 and first["spent"]["loading"] == 0
    second = _solving_process(tmp_path)
    assert second["x"] == first["x"]
    np.testing.assert_allclose(second["x"], np.linalg.solve([[4, 1], [2, 3]], [1, 2]))
    spent = second["spent"]
    assert spent["tracing"] == spent["lowering"] == spent["compiling"] == 0, spent
    assert spent["loading"] > 0


def test_an_executable_from_the_compilation_cache_is_not_kept(tmp_path):
    """XLA's CPU client cannot serialise again, whole, an executable it read from the
    compilation cache: only a fresh compilation is kept."""
    kernels, cache = tmp_path / "kernels", tmp_path / "xla"
    env = {
        "JAX_COMPILATION_CACHE_DIR": str(cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
    }
    first = _solving_process(kernels, env)
    (executable,) = kernels.glob("*.xla")
    executable.unlink()  # (as if it had never been written)
    second = _solving_process(kernels, env)
    assert second["spent"]["cache_loading"] > 0  # found in the compilation cache
    assert second["files"] == [".jax"]
    assert second["x"] == first["x"]


def test_an_unreadable_executable_is_compiled_again(kernel_folder):
    x, factor = jnp.arange(3.0), jnp.asarray(2.0)
    Kernel("test-scaled", _scaled)(x, factor)
    (executable,) = kernel_folder.glob("test-scaled-*.xla")
    executable.write_bytes(b"not an executable")
    np.testing.assert_array_equal(Kernel("test-scaled", _scaled)(x, factor)[0], [0.0, 2.0, 4.0])
    assert executable.read_bytes() != b"not an executable"  # compiled and kept anew


def test_an_executable_calling_an_unknown_foreign_function_is_not_kept(tmp_path):
    class Exported:  # a program calling a foreign function that loading cannot prepare for
        def mlir_module(self):
            return "stablehlo.custom_call @some_library_kernel(%arg0) : ..."

    path = tmp_path / "test-foreign-0123.jax"
    _kernels._write_executable(path, Exported(), compiled=None)
    assert list(tmp_path.iterdir()) == []


def test_a_program_the_other_thread_has_not_begun_is_loaded_by_its_caller(kernel_folder):
    x, factor = jnp.arange(3.0), jnp.asarray(2.0)
    Kernel("test-scaled", _scaled)(x, factor)
    (exported,) = kernel_folder.glob("test-scaled-*.jax")
    pending = concurrent.futures.Future()  # queued, not yet begun on the other thread
    _kernels._AHEAD[exported] = pending
    np.testing.assert_array_equal(Kernel("test-scaled", _scaled)(x, factor)[0], [0.0, 2.0, 4.0])
    assert pending.cancelled()  # taken by the caller: the other thread skips it
    assert _kernels._AHEAD == {}


def test_the_least_recently_used_programs_go_first(kernel_folder, monkeypatch):
    """The folder keeps KEEP programs of each kind; a program used is kept over one not."""
    monkeypatch.setattr(_kernels, "KEEP", 2)

    def run(n):  # a program of its own for each length n; returns the files it added
        before = set(kernel_folder.iterdir())
        Kernel("test-scaled", _scaled)(jnp.arange(float(n)), jnp.asarray(2.0))
        time.sleep(0.05)  # (apart in the files' times)
        return {p.suffix: p for p in set(kernel_folder.iterdir()) - before}

    one, two, three = run(1), run(2), run(3)
    left = set(kernel_folder.iterdir())
    assert left == {*two.values(), *three.values()} and not left & set(one.values())
    assert run(2) == {}  # loaded, not made again: and so the most recently used
    four = run(4)
    assert set(kernel_folder.iterdir()) == {*two.values(), *four.values()}


def test_map_runs_side_by_side_and_makes_a_program_ready_once(kernel_folder, monkeypatch):
    # Kernel.map's answers are the plain calls', in order, and the program is made ready once:
    # a persistent one before any call (every call then runs on a thread), a plain-jit one by
    # its first call, run here alone; the threads after it never trace it again
    monkeypatch.setattr(_kernels, "processors", lambda: 2)
    traces, callers = [], []

    def scaled(x, factor):
        traces.append(None)
        return x * factor

    class Watched(Kernel):
        def __call__(self, *args):
            callers.append(threading.current_thread() is threading.main_thread())
            return super().__call__(*args)

    factors = [jnp.asarray(float(f)) for f in range(6)]
    x = jnp.arange(3.0)
    for folder in (kernel_folder, None):
        set_kernel_folder(folder)
        traces.clear(), callers.clear()
        kernel = Watched("test-map", scaled)
        answers = kernel.map((x, factor) for factor in factors)
        assert len(traces) == 1
        assert callers == [folder is None] + [False] * 5
        for factor, answer in zip(factors, answers, strict=True):
            np.testing.assert_array_equal(answer[0], x * factor)
        assert kernel.map([]) == []
        # made ready already: every call goes to a thread, and none traces
        callers.clear()
        assert [a[0][1] for a in kernel.map((x, f) for f in factors[:2])] == [0.0, 1.0]
        assert len(traces) == 1 and callers == [False, False]


def _least_squares_by_qr(matrix, vector):
    import lineax as lx

    # (throw=False: no runtime check, which is a host callback under equinox's default)
    return lx.linear_solve(lx.MatrixLinearOperator(matrix), vector, lx.QR(), throw=False).value


def test_a_program_calling_lapack_without_a_stability_promise_is_kept(kernel_folder):
    # lineax's QR solve calls LAPACK's ormqr, a custom call jax.export refuses by default
    # (`gyrofit fit --method optimistix-lm` failed so); a kept program runs only beside the JAX
    # that made it, so it is exported and kept all the same, and a later process loads it
    matrix = jnp.asarray(np.random.default_rng(0).normal(size=(5, 3)))
    vector = matrix @ jnp.asarray([1.0, -2.0, 0.5])
    first = Kernel("test-qr", _least_squares_by_qr)
    np.testing.assert_allclose(first(matrix, vector)[0], [1.0, -2.0, 0.5], rtol=1e-12)
    (exported,) = kernel_folder.glob("test-qr-*.jax")
    assert "ormqr" in _kernels._read_exported(exported).mlir_module()
    assert list(kernel_folder.glob("test-qr-*.xla"))  # its compiled form kept beside it
    later = Kernel("test-qr", _least_squares_by_qr)
    np.testing.assert_allclose(later(matrix, 2 * vector)[0], [2.0, -4.0, 1.0], rtol=1e-12)
