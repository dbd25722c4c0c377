"""The study's Table 2.1 initial conditions (``data/presets.toml``)."""

from __future__ import annotations

import functools
import math
import tomllib
from typing import TYPE_CHECKING

from .._errors import InputError
from .._runtime.arrays import float64
from .._runtime.data import data_path

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float


@functools.cache
def _table() -> dict:
    with open(data_path("presets.toml"), "rb") as fh:
        return tomllib.load(fh)


def preset(name: str) -> Float[Array, "8"]:
    """The study's initial state for one of its videos, in SI (radians, rad/s).

    Arguments:
        name: ``ccw_top``, ``cw_top``, ``ccw_front`` or ``ccw_iso``.

    Returns:
        X0 = (alpha, beta, gamma, delta, alpha_dot, beta_dot, gamma_dot, delta_dot).
    """
    table = _table()
    if name not in table:
        raise InputError(f"unknown preset {name!r} (choose from {', '.join(table)})")
    entry = table[name]
    angles = [math.radians(a) for a in entry["angles_deg"]]
    return float64(angles + list(entry["rates_radps"]))


def preset_view(name: str) -> str:
    """The camera view of the study's video for a preset (``top``, ``front`` or ``iso``)."""
    preset(name)  # validates the name
    return _table()[name]["view"]
