"""Coloured markers on the toy: where each one sits, what colour it is, where it is at a pose.

A marker is a small ball of one saturated colour stuck on the frame or the rotor; its centre is
the point the video pipeline tracks, given in its body's frame ({3} for ``frame``, {4} for
``rotor``). The default layout, as a lab would stick them (BGR colours; OpenCV hue in 0..180):

    tip    frame  (0, 0, h_rod)                 magenta (255, 0, 255), hue 150: caps the top knob
    ring   frame  (0, R_maj_H_tor, L)           green   (0, 255, 0),   hue  60: on the
                                                horizontal ring
    rim    rotor  (R_maj_rotor, 0, L + R_min_rotor)
                                                yellow  (0, 255, 255), hue  30: on the rotor's rim

The tip marker must sit on the axis: its distance from O, ``ell_tip``, turns its pixel into the
axis direction. The ring marker gives the frame's spin gamma. The rim marker smears into nothing
at a real rotor's speed and is for rendering only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from ._constants import MARKER_COLORS as MARKER_COLORS
from ._constants import check_bgr as check_bgr
from ._errors import InputError
from .model._params import GyroParams
from .model._rotation import array_namespace, frame_matrix, rot_z

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Array, Float

MARKER_BODIES = ("frame", "rotor")
AXIS_TOLERANCE = 1e-3  # the tip marker's distance from the axis, relative to its height


class Marker(Module):
    """A ball-shaped marker fixed to the frame or the rotor.

    Attributes:
        name: the marker's name, e.g. ``tip``.
        body: ``frame`` (position in {3}) or ``rotor`` (position in {4}).
        position_m: the ball's centre in that body's frame, metres.
        radius_m: the ball's radius, metres (0 if unknown).
        bgr: colour, three integers 0..255.
    """

    name: str = field(static=True)
    body: str = field(static=True)
    position_m: Float[np.ndarray, "3"]
    radius_m: float = field(static=True)
    bgr: tuple = field(static=True)

    def __check_init__(self):
        if self.body not in MARKER_BODIES:
            raise InputError(
                f"marker {self.name!r}: body must be 'frame' or 'rotor', got {self.body!r}"
            )
        pos = np.asarray(self.position_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InputError(
                f"marker {self.name!r}: position_m must be three finite numbers, "
                f"got {self.position_m!r}"
            )
        if not (math.isfinite(self.radius_m) and self.radius_m >= 0):
            raise InputError(
                f"marker {self.name!r}: radius_m must be a non-negative number, "
                f"got {self.radius_m!r}"
            )
        check_bgr(self.bgr, f"marker {self.name!r}")

    def as_dict(self) -> dict:
        """The sidecar's entry: ``body``, ``position_m``, ``bgr``, ``radius_m``."""
        return {
            "body": self.body,
            "position_m": [float(v) for v in np.asarray(self.position_m)],
            "bgr": [int(c) for c in self.bgr],
            "radius_m": float(self.radius_m),
        }


def marker_from_dict(name: str, doc, where: str) -> Marker:
    """A :class:`Marker` from a sidecar entry (``body``, ``position_m``, ``bgr``, ``radius_m``)."""
    if not isinstance(doc, Mapping):
        raise InputError(f"{where}: marker {name!r} must be an object with position_m and bgr")
    try:
        position = np.asarray(doc["position_m"], float)
        bgr = check_bgr(doc["bgr"], f"{where}: marker {name!r}")
        radius = float(doc.get("radius_m", 0.0))
    except KeyError as key:
        raise InputError(f"{where}: marker {name!r} lacks {key}") from None
    except (TypeError, ValueError):
        raise InputError(
            f"{where}: marker {name!r} needs position_m (3 numbers), bgr and radius_m"
        ) from None
    return Marker(
        name=str(name),
        body=str(doc.get("body", "frame")),
        position_m=position,
        radius_m=radius,
        bgr=bgr,
    )


def default_markers(
    params: GyroParams,
    colors: Mapping[str, tuple] | None = None,
    names=("tip", "ring", "rim"),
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
            bgr=check_bgr(colors.get(name, MARKER_COLORS[name]), f"marker {name!r}"),
        )
    return markers


def tip_length(markers: Mapping[str, Marker]) -> float:
    """``ell_tip``: the tip marker's distance from O (it must sit on the frame's axis).

    Raises:
        InputError: no tip marker, or one off the axis, on the rotor or below the pivot.
    """
    if "tip" not in markers:
        raise InputError(
            "no 'tip' marker: the tip's colour and position are needed to measure the axis"
        )
    tip = markers["tip"]
    pos = np.asarray(tip.position_m, float)
    ell = float(np.linalg.norm(pos))
    off_axis = math.hypot(pos[0], pos[1]) > AXIS_TOLERANCE * ell
    if tip.body != "frame" or ell <= 0 or off_axis or pos[2] <= 0:
        raise InputError(
            "the tip marker must sit on the frame's axis above the pivot, "
            f"got {tip.body} {pos.tolist()}"
        )
    return ell


def marker_position(marker: Marker, alpha, beta, gamma, delta=0.0) -> Float[Array, "*batch 3"]:
    """The marker centre in {0} with the frame at Euler angles (alpha, beta, gamma) and the rotor
    turned by delta; NumPy or JAX, broadcasting over the angles."""
    xp = array_namespace(alpha, beta, gamma, delta)
    rotation = frame_matrix(alpha, beta, gamma)
    if marker.body == "rotor":
        rotation = rotation @ rot_z(xp.asarray(delta) + xp.zeros_like(xp.asarray(alpha)))
    return rotation @ xp.asarray(np.asarray(marker.position_m, float))
