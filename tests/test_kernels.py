"""gyrofit._kernels: exported programs, and a rerun's programs made ready ahead of their use."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from gyrofit import _kernels
from gyrofit._kernels import Kernel, prepare_programs, remember_programs, set_kernel_folder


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
