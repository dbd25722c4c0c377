"""Markers as drawn: each marker of :mod:`gyrofit.markers` is a small matte ball.

A matte sticker is lit mostly by ambient light, so its pixels keep their hue and a plain HSV
threshold finds them; ``glossy`` stickers add a specular highlight (which washes the hue out to
white where it falls), as real vinyl stickers do.
"""

from __future__ import annotations

import numpy as np

from ..markers import Marker
from ._mesh import Part, make_part, sphere

# (ambient, diffuse, specular, shininess): mostly ambient, no highlight.
MATTE_SHADING = (0.68, 0.32, 0.0, 1.0)
GLOSSY_SHADING = (0.55, 0.4, 0.6, 40.0)


def marker_part(marker: Marker, detail: float = 1.0, glossy: bool = False) -> Part:
    """The marker's ball as a mesh part named ``marker:NAME``."""
    n_lon, n_lat = max(8, int(round(20 * detail))), max(6, int(round(12 * detail)))
    verts, quads, normals = sphere(marker.radius_m, n_lon, n_lat)
    mesh = (verts + np.asarray(marker.position_m, dtype=float), quads, normals)
    shading = GLOSSY_SHADING if glossy else MATTE_SHADING
    return make_part(f"marker:{marker.name}", marker.body, mesh, (marker.bgr, *shading))
