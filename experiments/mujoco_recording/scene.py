"""What is in the room for one case: lights, sticker colours, pedestal, rotor spokes, walls.

The lights, sticker colours, pedestal and spokes are drawn from the case's seed, the table's wood,
the wall and the varnish are the case's; ``mjcf.py`` writes it all out for MuJoCo.
"""

from __future__ import annotations

import colorsys
import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .cases import Case
    from .toy import Toy

PIVOT_HEIGHT_M = 0.045  # the pedestal puts O this far above the table


WALLS = {
    "white": (0.86, 0.85, 0.82),
    "beige": (0.80, 0.74, 0.64),
    "grey": (0.62, 0.64, 0.67),
    "bluegrey": (0.60, 0.66, 0.74),
}


def marker_rgb(base_hue_deg, hue_shift_deg, saturation, value):
    r, g, b = colorsys.hsv_to_rgb(((base_hue_deg + hue_shift_deg) % 360) / 360, saturation, value)
    return r, g, b


def _light_rig(rng):
    """Headlight and one or two lights (spot with shadows, optional fill) with varied places."""
    warm = rng.uniform(-1, 1)
    tint = np.array([1.0 + 0.08 * warm, 1.0, 1.0 - 0.10 * warm])
    key_az, key_el = rng.uniform(0, 360), rng.uniform(40, 72)
    key_d = rng.uniform(0.7, 1.1)
    lights = [
        {
            "kind": "spot",
            "pos": _spherical(key_d, key_el, key_az),
            "diffuse": (rng.uniform(0.55, 0.8) * tint).tolist(),
            "specular": [0.35, 0.35, 0.35],
            "castshadow": True,
            "cutoff": 40.0,
        }
    ]
    if rng.uniform() < 0.7:
        fill_az = key_az + rng.uniform(120, 240)
        tint2 = np.array([1.0 - 0.06 * warm, 1.0, 1.0 + 0.06 * warm])
        lights.append(
            {
                "kind": "directional",
                "pos": _spherical(1.0, rng.uniform(25, 60), fill_az),
                "diffuse": (rng.uniform(0.15, 0.32) * tint2).tolist(),
                "specular": [0.1, 0.1, 0.1],
                "castshadow": False,
            }
        )
    head = {
        "ambient": float(rng.uniform(0.16, 0.26)),
        "diffuse": float(rng.uniform(0.18, 0.32)),
    }
    return head, lights


@dataclasses.dataclass(frozen=True)
class KeyLight:
    """One light that decides the look, placed by hand instead of drawn from the seed.

    A directional lamp (the sun through a window, a desk lamp far off) from azimuth
    ``azimuth_deg`` and ``elevation_deg`` above the table, casting shadows or not; ``fill``
    (0: none) is a second, shadowless lamp from the other side, and the headlight's ``ambient``
    lights every side alike. Hard light: no fill and little ambient, so each sticker is lit on
    one side; soft light: a strong fill and ambient, so it is lit nearly evenly.
    """

    azimuth_deg: float
    elevation_deg: float
    diffuse: float = 0.8
    fill: float = 0.0
    ambient: float = 0.1
    shadows: bool = True

    def rig(self):
        """``(headlight, lights)`` as :func:`_light_rig` gives them."""
        lights = [
            {
                "kind": "directional",
                "pos": _spherical(1.0, self.elevation_deg, self.azimuth_deg),
                "diffuse": [self.diffuse] * 3,
                "specular": [0.3, 0.3, 0.3],
                "castshadow": self.shadows,
            }
        ]
        if self.fill:
            lights.append(
                {
                    "kind": "directional",
                    "pos": _spherical(1.0, 45.0, self.azimuth_deg + 180.0),
                    "diffuse": [self.fill] * 3,
                    "specular": [0.1, 0.1, 0.1],
                    "castshadow": False,
                }
            )
        return {"ambient": self.ambient, "diffuse": 0.1}, lights


def _spherical(d, el_deg, az_deg):
    el, az = math.radians(el_deg), math.radians(az_deg)
    return [d * math.cos(el) * math.cos(az), d * math.cos(el) * math.sin(az), d * math.sin(el)]


def scene_setup(case: Case, toy: Toy):
    rng = np.random.default_rng(1000 + case.seed)
    head, lights = _light_rig(rng)
    if case.light is not None:  # (after the draws: the stickers' colours stay the seed's)
        head, lights = case.light.rig()
    glossy = case.glossy
    stickers = {}
    for name, base_hue in (("tip", 300.0), ("ring", 120.0)):
        shift = float(rng.uniform(2, 7) * rng.choice([-1, 1]))
        sat = float(rng.uniform(0.7, 1.0))
        val = float(rng.uniform(0.88, 1.0))
        rgb = marker_rgb(base_hue, shift, sat, val)
        pos, radius = toy.markers()[name]
        if case.sticker_scale != 1.0:
            radius *= case.sticker_scale
        stickers[name] = {
            "body": "frame",
            "position_m": list(pos),
            "bgr": [int(round(255 * c)) for c in rgb[::-1]],
            "radius_m": radius,
            "hue_shift_deg": shift,
            "saturation": sat,
            "glossy": glossy,
            "rgb_float": rgb,
        }
    return {
        "headlight": head,
        "lights": lights,
        "markers": stickers,
        "wood": case.wood,
        "wall": case.wall,
        "table_reflectance": case.varnish,
        "pedestal": str(rng.choice(["black", "chrome"])),
        "spokes": int(rng.choice([4, 5, 6])),
        "wood_seed": int(rng.integers(1 << 30)),
    }
