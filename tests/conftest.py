import os
import pathlib
import shutil
import subprocess
import sys
from typing import NamedTuple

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


# The installed command's own entry point (run_command: main, then os._exit once the streams are
# flushed), reporting on its way out which of the libraries that only tracing needs were really
# imported (gyrofit imports them lazily: see gyrofit._runtime.lazy.lazy_module).
COMMAND_REPORTING_IMPORTS = """
import os
import sys
sys.argv[0] = "gyrofit"  # as the console script is named: the command's own settings
from gyrofit.cli import run_command
exit_now = os._exit


def report_and_exit(code):
    names = ("diffrax", "optimistix", "optax", "lineax", "equinox")
    loaded = [m for m in names if type(sys.modules.get(m)).__name__ == "module"]
    print("imported:", ",".join(loaded), flush=True)
    exit_now(code)


os._exit = report_and_exit
run_command()
"""


class Run(NamedTuple):
    done: subprocess.CompletedProcess
    imported: str  # the run's last line: which libraries of tracing it imported


def first_and_second_run(argv_of, folder, program: str) -> list[Run]:
    """Run the command twice on a cache folder of its own (``folder/cache``): the first run as
    ``python -m gyrofit`` (which keeps its programs as the console script does), the second
    reporting the libraries it imported. ``argv_of(run)`` gives each run's arguments. Checks
    that both succeed and that the second loads the one ``program-*.jax`` the first exported.
    """
    env = fresh_env(GYROFIT_CACHE_DIR=str(folder / "cache"))
    runs, made = [], []
    for run in range(2):
        command = ["-m", "gyrofit"] if run == 0 else ["-c", COMMAND_REPORTING_IMPORTS]
        done = subprocess.run(
            [sys.executable, *command, *argv_of(run)],
            cwd=folder, env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        kept = sorted((folder / "cache" / "programs").glob(f"{program}-*.jax"))
        assert len(kept) == 1, kept  # exported by the first run, found by the second
        made.append(kept[0].stat().st_ino)  # (its time is touched when used)
        runs.append(Run(done, done.stdout.splitlines()[-1]))
    assert made[0] == made[1]  # loaded, not exported again (a new file)
    return runs
