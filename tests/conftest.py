import os
import pathlib

from gyrofit._runtime.xla_flags import enable_quick_compiles

enable_quick_compiles()  # as the command does, before JAX starts (its processes inherit it)

import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

import gyrofit  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent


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
    then starts as a user's would), plus ``settings``."""
    prefixes = ("GYROFIT_", "JAX_", "EQX_")
    return {**{k: v for k, v in os.environ.items() if not k.startswith(prefixes)}, **settings}
