"""Coloured markers, as a lab would stick on the real toy, with exact body-frame positions.

Each marker is a small ball of one saturated colour, lit mostly by ambient light (a matte sticker),
so its pixels keep their hue and a plain HSV threshold finds them. Its centre is the point the
video pipeline tracks, given in its body's frame ({3} for ``frame``, {4} for ``rotor``).

Default markers (BGR colours; OpenCV HSV hue in 0..180):

    tip    frame  (0, 0, h_rod)          magenta (255, 0, 255), hue 150: caps the top knob (axis tip)
    ring   frame  (0, R_maj_H_tor, L)    green   (0, 255, 0),   hue  60: a bead on the horizontal ring
    rim    rotor  (R_maj_rotor, 0, L + R_min_rotor)
                                         yellow  (0, 255, 255), hue  30: on top of the rotor's rim

The body is grey steel (saturation ~0), the rotor blue (hue ~105), the support dark grey and the
floor and backdrop neutral grey, so none of them falls in a marker's hue band at high saturation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import equinox as eqx
import numpy as np
from jaxtyping import Float

from .._errors import InputError
from .._params import GyroParams
from ._mesh import Part, make_part, sphere

MARKER_COLORS = {"tip": (255, 0, 255), "ring": (0, 255, 0), "rim": (0, 255, 255)}
MARKER_BODIES = ("frame", "rotor")
# Matte: mostly ambient, no specular highlight (which would wash the hue out to white).
_MARKER_SHADING = (0.68, 0.32, 0.0, 1.0)


class Marker(eqx.Module):
    """A ball-shaped marker fixed to the frame or the rotor.

    Attributes:
        name: the sidecar's key, e.g. ``tip``.
        body: ``frame`` (position in {3}) or ``rotor`` (position in {4}).
        position_m: the ball's centre in that body's frame, metres.
        radius_m: the ball's radius, metres.
        bgr: colour, three integers 0..255.
    """

    name: str = eqx.field(static=True)
    body: str = eqx.field(static=True)
    position_m: Float[np.ndarray, 3]
    radius_m: float = eqx.field(static=True)
    bgr: tuple = eqx.field(static=True)

    def __check_init__(self):
        if self.body not in MARKER_BODIES:
            raise InputError(
                f"marker {self.name!r}: body must be 'frame' or 'rotor', got {self.body!r}"
            )
        pos = np.asarray(self.position_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InputError(
                f"marker {self.name!r}: position_m must be three finite numbers, got {self.position_m!r}"
            )
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise InputError(
                f"marker {self.name!r}: radius_m must be positive, got {self.radius_m!r}"
            )
        check_bgr(self.bgr, f"marker {self.name!r}")

    def as_dict(self) -> dict:
        """The sidecar's entry: ``body``, ``position_m``, ``bgr`` (and ``radius_m``)."""
        return {
            "body": self.body,
            "position_m": [float(v) for v in np.asarray(self.position_m)],
            "bgr": [int(c) for c in self.bgr],
            "radius_m": float(self.radius_m),
        }


def check_bgr(bgr, where: str) -> None:
    if len(tuple(bgr)) != 3 or any(
        isinstance(c, bool) or not float(c).is_integer() or not 0 <= c <= 255 for c in bgr
    ):
        raise InputError(f"{where}: colour must be three integers 0..255 (B, G, R), got {bgr!r}")


def default_markers(
    params: GyroParams, colors: Mapping[str, tuple] | None = None, names=("tip", "ring", "rim")
) -> dict[str, Marker]:
    """The default markers for a toy's geometry (see the module docstring).

    Arguments:
        params: the gyroscope.
        colors: optional colour overrides by marker name (BGR).
        names: which of ``tip``, ``ring``, ``rim`` to include.

    Returns:
        Markers by name.
    """
    g = params.geometry
    L = float(params.L)
    layout = {
        "tip": ("frame", (0.0, 0.0, float(g.h_rod)), 1.35 * float(g.R_sph)),
        "ring": ("frame", (0.0, float(g.R_maj_H_tor), L), 2.5 * float(g.R_min_H_tor)),
        "rim": (
            "rotor",
            (float(g.R_maj_rotor), 0.0, L + float(g.R_min_rotor)),
            0.62 * float(g.R_min_rotor),
        ),
    }
    colors = dict(colors or {})
    unknown = [n for n in list(names) + list(colors) if n not in layout]
    if unknown:
        raise InputError(f"unknown marker {unknown[0]!r} (choose from {', '.join(layout)})")
    markers = {}
    for name in names:
        body, pos, radius = layout[name]
        markers[name] = Marker(
            name=name,
            body=body,
            position_m=np.asarray(pos),
            radius_m=radius,
            bgr=tuple(int(c) for c in colors.get(name, MARKER_COLORS[name])),
        )
    return markers


def marker_part(marker: Marker, detail: float = 1.0) -> Part:
    """The marker's ball as a mesh part named ``marker:NAME``."""
    n_lon, n_lat = max(8, int(round(20 * detail))), max(6, int(round(12 * detail)))
    verts, quads, normals = sphere(marker.radius_m, n_lon, n_lat)
    mesh = (verts + np.asarray(marker.position_m, dtype=float), quads, normals)
    return make_part(f"marker:{marker.name}", marker.body, mesh, (marker.bgr, *_MARKER_SHADING))
