"""Names and values the whole package shares, in plain Python: importing this module imports no
JAX, OpenCV or matplotlib, so the command line can build its parser (and answer ``--help``) at
once. The modules that use them import them from here."""

from __future__ import annotations

import math

from ._errors import InputError
from .quantities import AXIS_NAMES, FITTABLE, FITTED_PARAMETER_NAMES, STATE_NAMES

# (until every module imports them from gyrofit.quantities)
PARAMETER_NAMES = FITTED_PARAMETER_NAMES
__all__ = ["FITTABLE", "PARAMETER_NAMES", "STATE_NAMES"]

DEFAULT_RTOL = 1e-9
DEFAULT_ATOL = 1e-9

# The study's Table 2.1 rows (data/presets.toml).
PRESET_NAMES = ("ccw_top", "cw_top", "ccw_front", "ccw_iso")

# Cameras: the study's views, the placements people use, the renderer's lightings.
VIEW_NAMES = ("top", "front", "iso", "custom")
CAMERA_PRESET_NAMES = ("tilted-top", "rolled-iso", "handheld-oblique", "low-front", "wide-close")
LIGHTING_NAMES = ("studio", "window", "warm", "dim")

# The default markers' colours (BGR): magenta tip, green ring, yellow rotor rim.
MARKER_COLORS = {"tip": (255, 0, 255), "ring": (0, 255, 0), "rim": (0, 255, 255)}

# The fit: what it adjusts by default, what it can adjust, how, and what it compares.
DEFAULT_FIT = ("beta", "gamma_dot", "delta_dot")  # the study's hand-tuned quantities
# The study tuned alpha_dot as well as beta, gamma_dot and delta_dot (its cw_top row starts at
# alpha_dot = 2 rad/s), so `gyrofit demo` fits it too; see the README on why it trades off with
# gamma_dot.
DEMO_FIT = ("beta", "alpha_dot", "gamma_dot", "delta_dot")
SOLVER_NAMES = ("lm", "optimistix-lm", "lbfgs")
RESIDUAL_KINDS = ("pixels", "angles")


def parse_fixed_item(item: str) -> tuple[str, float]:
    """``NAME=VALUE`` (SI; angles in radians) with NAME a fittable quantity.

    Raises:
        InputError: not of that form, an unknown name, a value that is not a finite number.
    """
    name, sep, value = str(item).partition("=")
    name = name.strip()
    if not sep or name not in FITTABLE:
        raise InputError(
            f"--fix {item!r}: expected NAME=VALUE with NAME one of {', '.join(FITTABLE)}"
        )
    try:
        number = float(value)
    except ValueError:
        raise InputError(f"--fix {item!r}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise InputError(f"--fix {item!r}: value is not finite")
    return name, number


def split_axis_spec(spec: str) -> tuple[str, float, float, int]:
    """``NAME:START:STOP:N`` (e.g. ``delta_dot:100:600:64``) as ``(name, start, stop, n)``.

    Raises:
        InputError: a malformed spec, an unknown name, a bad number.
    """
    parts = [p.strip() for p in str(spec).split(":")]
    if len(parts) != 4 or not parts[0]:
        raise InputError(
            f"axis spec {spec!r} must be NAME:START:STOP:N "
            "(e.g. delta_dot:100:600:64 or beta:0:30:32)"
        )
    name, start_text, stop_text, n_text = parts
    if name not in AXIS_NAMES:
        raise InputError(
            f"unknown sweep variable {name!r} in {spec!r} (choose from: {', '.join(AXIS_NAMES)})"
        )
    bounds = []
    for what, text in (("START", start_text), ("STOP", stop_text)):
        try:
            bounds.append(float(text))
        except ValueError:
            raise InputError(f"axis spec {spec!r}: {what} = {text!r} is not a number") from None
    try:
        n = int(n_text)
    except ValueError:
        raise InputError(f"axis spec {spec!r}: N = {n_text!r} is not an integer") from None
    return name, bounds[0], bounds[1], n


def check_bgr(bgr, where: str) -> tuple[int, int, int]:
    """Three integers 0..255 (B, G, R), or an InputError naming ``where``."""
    try:
        values = tuple(bgr)
        ok = len(values) == 3 and all(
            not isinstance(c, bool) and float(c).is_integer() and 0 <= c <= 255 for c in values
        )
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"{where}: colour must be three integers 0..255 (B, G, R), got {bgr!r}")
    return tuple(int(c) for c in values)
