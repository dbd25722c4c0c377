"""Names and values the whole package shares, in plain Python: importing this module imports no
JAX, OpenCV or matplotlib, so the command line can build its parser (and answer ``--help``) at
once. The modules that use them import them from here."""

from __future__ import annotations

from ._errors import InputError

DEFAULT_RTOL = 1e-9
DEFAULT_ATOL = 1e-9

# The study's Table 2.1 rows (data/presets.toml).
PRESET_NAMES = ("ccw_top", "cw_top", "ccw_front", "ccw_iso")

# Cameras: the study's views, the placements people use, the renderer's lightings.
VIEW_NAMES = ("top", "front", "iso", "custom")
CAMERA_PRESET_NAMES = ("tilted-top", "rolled-iso", "handheld-oblique", "low-front", "wide-close")
LIGHTING_NAMES = ("studio", "window", "warm", "dim")
# How the camera moves over a recording (gyrofit.render's camera paths).
CAMERA_PATH_NAMES = ("still", "elbows", "free-hand", "walk-around")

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
# Where a frame's timestamp may lie in its exposure (the fit's --timestamps).
TIMESTAMPS = ("middle", "opening", "close")
# A moving camera's table below the pivot, m, where the toy has not told it yet (the study's
# stand holds the pivot 5-10 cm above the table).
DEFAULT_TABLE_HEIGHT_M = 0.06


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
