"""gyrofit._runtime.programs: programs exported after their first run and loaded by the next.

Each test that touches kept programs has a folder of its own (``program_folder``), so none
depends on what an earlier test, or an earlier run of the suite, left behind.
"""

import json
import subprocess
import sys
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import fresh_env

from gyrofit._runtime import programs
from gyrofit._runtime.programs import Program, announcing_new_programs, set_program_folder


@pytest.fixture
def program_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("EQX_ON_ERROR", "nan")  # as the command sets it: programs persist
    set_program_folder(tmp_path)
    yield tmp_path
    set_program_folder(None)


def _counted(traces):
    def scaled(x, factor):
        traces.append(None)  # (runs when traced, not when a compiled program runs)
        return x * factor

    return scaled


def test_a_later_program_loads_what_the_first_exported(program_folder):
    traces = []
    x, factor = jnp.arange(3.0), jnp.asarray(2.5)
    first = Program("test-scaled", _counted(traces))
    np.testing.assert_array_equal(first(x, factor)[0], [0.0, 2.5, 5.0])
    (exported,) = program_folder.glob("test-scaled-*.jax")
    assert len(traces) == 1
    first(x, 2 * factor)  # the same shapes: the same program, in memory
    assert len(traces) == 1
    # as a later process would: a new Program of the same name finds the exported file
    later = Program("test-scaled", _counted(traces))
    np.testing.assert_array_equal(later(x, 4 * factor)[0], [0.0, 10.0, 20.0])
    assert len(traces) == 1 and list(program_folder.glob("*.jax")) == [exported]
    later(jnp.arange(4.0), factor)  # another shape: another program
    assert len(traces) == 2 and len(list(program_folder.glob("*.jax"))) == 2


def test_another_installation_makes_its_own_program(program_folder, monkeypatch):
    """The key covers gyrofit's installation: after an edit (or an upgrade) nothing old is
    run."""
    traces = []
    x, factor = jnp.arange(3.0), jnp.asarray(2.0)
    Program("test-scaled", _counted(traces))(x, factor)
    monkeypatch.setattr(programs, "installation_key", lambda: "another gyrofit")
    Program("test-scaled", _counted(traces))(x, factor)
    assert len(traces) == 2 and len(list(program_folder.glob("test-scaled-*.jax"))) == 2


def test_the_installation_key_follows_the_source(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "PACKAGE", tmp_path)
    (tmp_path / "a.py").write_text("x = 1\n")
    keys = [programs.installation_key.__wrapped__()]
    (tmp_path / "a.py").write_text("x = 2\n")
    keys.append(programs.installation_key.__wrapped__())
    assert keys[0] != keys[1]


def test_an_unreadable_program_is_made_again(program_folder):
    traces = []
    x, factor = jnp.arange(3.0), jnp.asarray(2.0)
    Program("test-scaled", _counted(traces))(x, factor)
    (exported,) = program_folder.glob("test-scaled-*.jax")
    exported.write_bytes(b"not a program")
    answer = Program("test-scaled", _counted(traces))(x, factor)
    np.testing.assert_array_equal(answer[0], [0.0, 2.0, 4.0])
    assert len(traces) == 2 and exported.read_bytes() != b"not a program"


def test_nothing_persists_without_a_folder_or_with_host_checks(tmp_path, monkeypatch):
    traces = []
    x, factor = jnp.arange(3.0), jnp.asarray(2.0)
    set_program_folder(None)
    monkeypatch.delenv("GYROFIT_PROGRAM_DIR", raising=False)
    program = Program("test-scaled", _counted(traces))
    np.testing.assert_array_equal(program(x, factor)[0], [0.0, 2.0, 4.0])
    set_program_folder(tmp_path)
    monkeypatch.setenv("EQX_ON_ERROR", "raise")  # equinox's checks would be host callbacks
    try:
        Program("test-scaled", _counted(traces))(x, factor)
    finally:
        set_program_folder(None)
    assert list(tmp_path.iterdir()) == []


def test_inside_a_transformation_it_is_traced_into_the_outer_program(program_folder):
    traces = []
    program = Program("test-scaled", _counted(traces))
    grad = jax.grad(lambda f: program(jnp.arange(3.0), f)[0].sum())(jnp.asarray(2.0))
    assert float(grad) == 3.0
    batched = jax.vmap(lambda f: program(jnp.ones(2), f)[0])(jnp.arange(3.0))
    np.testing.assert_array_equal(batched, [[0, 0], [1, 1], [2, 2]])
    assert list(program_folder.iterdir()) == []  # (part of those programs, not kept alone)


def test_a_program_made_anew_is_announced_once(program_folder):
    """A progress bar is told when a program is traced and compiled (a first run's wait), not
    when it is loaded by a later process, nor called again; outside the context, never."""
    x, factor = jnp.arange(2.0), jnp.asarray(3.0)
    made = []
    with announcing_new_programs(made.append):
        first = Program("test-announced", lambda x, f: x * f)
        first(x, factor)
        first(x, 2 * factor)  # the same program, in memory
        assert made == ["test-announced"]
        Program("test-announced", lambda x, f: x * f)(x, factor)  # as a later process: loaded
        assert made == ["test-announced"]
        first(jnp.arange(4.0), factor)  # another shape: another program
        assert made == ["test-announced"] * 2
    Program("test-announced", lambda x, f: x * f)(jnp.arange(5.0), factor)  # no one listens
    assert made == ["test-announced"] * 2 and programs._ANNOUNCERS == []


def test_the_least_recently_used_programs_go_first(program_folder, monkeypatch):
    """The folder keeps KEEP programs; a program used is kept over one not."""
    monkeypatch.setattr(programs, "KEEP", 2)

    def run(n):  # a program of its own for each length n; returns the files it added
        before = set(program_folder.iterdir())
        Program("test-scaled", lambda x, f: x * f)(jnp.arange(float(n)), jnp.asarray(2.0))
        time.sleep(0.05)  # (apart in the files' times)
        return set(program_folder.iterdir()) - before

    one, two, three = run(1), run(2), run(3)
    assert set(program_folder.iterdir()) == two | three and len(one) == 1
    assert run(2) == set()  # loaded, not made again: and so the most recently used
    four = run(4)
    assert set(program_folder.iterdir()) == two | four


@pytest.mark.parametrize("persistent", [True, False])
def test_map_runs_side_by_side_and_makes_a_program_once(persistent, tmp_path, monkeypatch):
    # Program.map's answers are the plain calls', in order; a program not yet made is made by
    # the first call, run here alone, and the threads after it never trace it again
    monkeypatch.setattr(programs, "processors", lambda: 2)
    monkeypatch.setenv("EQX_ON_ERROR", "nan")
    set_program_folder(tmp_path if persistent else None)
    traces, callers = [], []

    class Watched(Program):
        def __call__(self, *args):
            callers.append(threading.current_thread() is threading.main_thread())
            return super().__call__(*args)

    factors = [jnp.asarray(float(f)) for f in range(6)]
    x = jnp.arange(3.0)
    try:
        program = Watched("test-map", _counted(traces))
        answers = program.map((x, factor) for factor in factors)
        assert len(traces) == 1 and callers == [True] + [False] * 5
        for factor, answer in zip(factors, answers, strict=True):
            np.testing.assert_array_equal(answer[0], x * factor)
        assert program.map([]) == []
        callers.clear()  # made already: every call goes to a thread, and none traces
        assert [a[0][1] for a in program.map((x, f) for f in factors[:2])] == [0.0, 1.0]
        assert len(traces) == 1 and callers == [False, False]
    finally:
        set_program_folder(None)


# A process that solves a least-squares problem by QR through a program (lineax calls LAPACK's
# ormqr, a custom call jax.export refuses by default) and reports whether it traced it.
QR_PROCESS = """
import json, os, sys
os.environ["EQX_ON_ERROR"] = "nan"
import jax.numpy as jnp
import lineax as lx
import numpy as np
from gyrofit._runtime.programs import Program, set_program_folder

traced = []

def least_squares(matrix, vector):
    traced.append(True)
    operator = lx.MatrixLinearOperator(matrix)
    return lx.linear_solve(operator, vector, lx.QR(), throw=False).value

set_program_folder(sys.argv[1])
matrix = np.random.default_rng(0).normal(size=(5, 3))
(x,) = Program("test-qr", least_squares)(matrix, matrix @ np.array([1.0, -2.0, 0.5]))
print(json.dumps({"x": np.asarray(x).tolist(), "traced": bool(traced)}))
"""


def test_a_later_process_runs_a_program_calling_lapack(tmp_path):
    reports = []
    for _ in range(2):
        done = subprocess.run(
            [sys.executable, "-c", QR_PROCESS, str(tmp_path)],
            env=fresh_env(), capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
        reports.append(json.loads(done.stdout.splitlines()[-1]))
    (exported,) = tmp_path.glob("test-qr-*.jax")
    assert "ormqr" in programs._read_exported(exported).mlir_module()
    assert [r["traced"] for r in reports] == [True, False]
    for report in reports:
        np.testing.assert_allclose(report["x"], [1.0, -2.0, 0.5], rtol=1e-12)


def test_when_xla_starts_runs_once_after_a_lowering():
    """The command starts importing its plots' library once XLA's work begins: after JAX has
    traced and lowered a program (which holds the GIL), once per context, never outside it."""
    events = []
    with programs.when_xla_starts(lambda: events.append("xla")):
        assert events == []  # nothing lowered yet
        jax.jit(lambda x: x * 3.0)(jnp.arange(4.0))  # traced, lowered, compiled
        jax.jit(lambda x: x - 1.0)(jnp.arange(4.0))
    assert events == ["xla"]
    jax.jit(lambda x: x + 5.0)(jnp.arange(4.0))  # outside the context
    assert events == ["xla"] and programs._XLA_STARTING == []
