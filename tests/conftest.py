import os
import pathlib
import shutil
import sys

from gyrofit._runtime.xla_flags import enable_quick_compiles

enable_quick_compiles()  # as the command does, before JAX starts (its processes inherit it)

import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

import gyrofit  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent
# the installed console script, as a user runs it (beside this Python)
GYROFIT = shutil.which("gyrofit", path=str(pathlib.Path(sys.executable).parent)) or "gyrofit"
# the settings through which a run finds a cache folder (the command's, JAX's, gyrofit's)
CACHE_SETTINGS = ("GYROFIT_CACHE_DIR", "GYROFIT_PROGRAM_DIR", "JAX_COMPILATION_CACHE_DIR")


@pytest.fixture(scope="session", autouse=True)
def suite_cache(tmp_path_factory):
    """The suite's own cache folder, empty when it starts: every command the tests run, in
    this process or another, keeps its programs here, never in the user's ``~/.cache/gyrofit``
    (nor wherever the user's environment points). A test about kept programs makes a folder
    of its own."""
    folder = tmp_path_factory.mktemp("cache")
    saved = {name: os.environ.pop(name, None) for name in CACHE_SETTINGS}
    os.environ["GYROFIT_CACHE_DIR"] = str(folder)
    yield folder
    for name, value in saved.items():
        os.environ.pop(name, None)
        if value is not None:
            os.environ[name] = value


@pytest.fixture(scope="session")
def params():
    return gyrofit.load_params()


# One output grid shape for the whole suite: simulate compiles once per (len(ts), substeps), so
# tests vary the horizon through the values of a 701-point grid, never its length.
N_OUT = 701


def grid(t_end: float):
    """701 output times from 0 to t_end (spacing <= 0.01 s for t_end <= 7 s)."""
    return jnp.linspace(0.0, t_end, N_OUT)


def fresh_env(**settings: str) -> dict[str, str]:
    """This process's environment without its gyrofit, JAX and equinox settings (a subprocess
    then starts as a user's would), but for the suite's cache folder, plus ``settings``."""
    prefixes = ("GYROFIT_", "JAX_", "EQX_")
    kept = {k: v for k, v in os.environ.items() if not k.startswith(prefixes)}
    return {**kept, "GYROFIT_CACHE_DIR": os.environ["GYROFIT_CACHE_DIR"], **settings}
