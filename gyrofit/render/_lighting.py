"""How the scene is lit and what it stands on: lights, colour cast, floor and backdrop tones.

Lights are directions in the world frame {0} (towards the light). The key light gives the
diffuse shading and the highlights; a weaker fill light from elsewhere lifts the shadows. The
colour cast multiplies the whole picture (a tungsten lamp is warm: more red, less blue). Presets:

    studio   key above, in front and to the left, fill from the opposite side; neutral (default)
    window   a low key from one side, little fill, slightly cool daylight
    warm     a desk lamp overhead, warm cast, a brown wooden table
    dim      an evening room: everything darker, a soft key, grey table
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from .._constants import LIGHTING_NAMES
from .._errors import InputError

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float


class Lighting(Module):
    """Lights, colour cast and the floor's and backdrop's tones.

    Attributes:
        key: direction towards the key light, world (any length).
        fill: direction towards the fill light, world.
        fill_strength: the fill light's strength relative to the key's.
        gain: brightness multiplier per BGR channel (a colour cast).
        floor_bgr: the two tones of the floor's tiles.
        backdrop_bgr: the backdrop's top and bottom colours.
    """

    key: Float[np.ndarray, "3"]
    fill: Float[np.ndarray, "3"]
    fill_strength: float = field(static=True)
    gain: tuple = field(static=True)
    floor_bgr: tuple = field(static=True)
    backdrop_bgr: tuple = field(static=True)

    def __check_init__(self):
        for name in ("key", "fill"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
                raise InputError(f"lighting {name} must be a non-zero direction of 3 numbers")
        if not 0 <= self.fill_strength <= 2:
            raise InputError(f"lighting fill_strength must lie in 0..2, got {self.fill_strength}")
        if len(self.gain) != 3 or not all(0 < g <= 2 for g in self.gain):
            raise InputError(f"lighting gain must be three numbers in (0, 2], got {self.gain}")

    def as_dict(self) -> dict:
        return {
            "key": np.asarray(self.key, float).tolist(),
            "fill": np.asarray(self.fill, float).tolist(),
            "fill_strength": self.fill_strength,
            "gain": list(self.gain),
            "floor_bgr": [list(c) for c in self.floor_bgr],
            "backdrop_bgr": [list(c) for c in self.backdrop_bgr],
        }


LIGHTINGS = {
    "studio": Lighting(
        key=np.array([-0.45, -0.75, 1.4]),
        fill=np.array([0.7, 0.6, 0.5]),
        fill_strength=0.35,
        gain=(1.0, 1.0, 1.0),
        floor_bgr=((150, 154, 158), (141, 145, 149)),
        backdrop_bgr=((205, 203, 200), (175, 172, 170)),
    ),
    "window": Lighting(
        key=np.array([1.0, -0.3, 0.45]),
        fill=np.array([-0.6, 0.4, 0.8]),
        fill_strength=0.12,
        gain=(1.06, 1.0, 0.95),
        floor_bgr=((168, 170, 172), (158, 160, 162)),
        backdrop_bgr=((220, 215, 205), (180, 176, 170)),
    ),
    "warm": Lighting(
        key=np.array([0.2, 0.1, 1.0]),
        fill=np.array([-0.5, -0.8, 0.3]),
        fill_strength=0.25,
        gain=(0.78, 0.95, 1.12),
        floor_bgr=((70, 105, 150), (60, 92, 135)),
        backdrop_bgr=((150, 170, 190), (110, 125, 145)),
    ),
    "dim": Lighting(
        key=np.array([-0.3, 0.5, 1.0]),
        fill=np.array([0.5, -0.5, 0.6]),
        fill_strength=0.3,
        gain=(0.62, 0.62, 0.62),
        floor_bgr=((120, 120, 120), (110, 110, 110)),
        backdrop_bgr=((140, 140, 140), (100, 100, 100)),
    ),
}
assert tuple(LIGHTINGS) == LIGHTING_NAMES


def lighting_preset(name: str) -> Lighting:
    """A lighting by name (see the module docstring)."""
    if name not in LIGHTINGS:
        raise InputError(f"unknown lighting {name!r} (choose from {', '.join(LIGHTINGS)})")
    return LIGHTINGS[name]
