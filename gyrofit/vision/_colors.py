"""Marker colours: OpenCV HSV boxes, from a marker's BGR colour, a spec, or found automatically.

A marker colour is an OpenCV HSV box (hue 0..180, saturation and value 0..255), written
``NAME=h1,s1,v1,h2,s2,v2``; ``h1 > h2`` wraps the hue through 0 (reds). The defaults are the
markers' own colours (:data:`gyrofit.markers.MARKER_COLORS`, or a sidecar's ``bgr``): their hue
+-12, saturation >= 100, value >= 50. :func:`auto_marker_colors` instead finds the dominant
saturated, compact blobs in a few frames and makes one range per hue cluster.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from .._constants import MARKER_COLORS
from .._errors import InputError

HUE_TOLERANCE = 12
SATURATION_MIN = 100
VALUE_MIN = 50
MIN_AREA_PX = 4


@dataclasses.dataclass(frozen=True)
class MarkerColor:
    """An HSV box identifying one marker's pixels.

    Attributes:
        name: the marker's name (``tip``, ``ring``, ``rim`` or any other).
        lower: ``(h, s, v)`` lower bounds (OpenCV units: hue 0..180).
        upper: ``(h, s, v)`` upper bounds; ``lower[0] > upper[0]`` wraps the hue through 0.
    """

    name: str
    lower: tuple
    upper: tuple

    def __post_init__(self):
        for bound, label in ((self.lower, "lower"), (self.upper, "upper")):
            if len(bound) != 3:
                raise InputError(
                    f"marker colour {self.name!r}: {label} bound needs h,s,v, got {bound!r}"
                )
            h, s, v = bound
            if not (0 <= h <= 180 and 0 <= s <= 255 and 0 <= v <= 255):
                raise InputError(
                    f"marker colour {self.name!r}: {label} bound {bound!r} is outside "
                    "hue 0..180, saturation 0..255, value 0..255"
                )
        if self.lower[1] > self.upper[1] or self.lower[2] > self.upper[2]:
            raise InputError(
                f"marker colour {self.name!r}: saturation and value need lower <= upper, "
                f"got {self.lower!r} .. {self.upper!r}"
            )
        lo, hi = np.array(self.lower, np.uint8), np.array(self.upper, np.uint8)
        if self.lower[0] > self.upper[0]:  # hue wraps through 0: two boxes
            boxes = (
                (lo, np.array([180, hi[1], hi[2]], np.uint8)),
                (np.array([0, lo[1], lo[2]], np.uint8), hi),
            )
        else:
            boxes = ((lo, hi),)
        object.__setattr__(self, "_boxes", boxes)
        s_lo = float(self.lower[1])
        object.__setattr__(self, "_ramp", (s_lo, max(1.0, 0.6 * (float(self.upper[1]) - s_lo))))

    @property
    def wraps(self) -> bool:
        return self.lower[0] > self.upper[0]

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """``uint8`` mask (255 inside the box) of an HSV image."""
        import cv2  # only where the pixels are looked at

        (lo, hi), *rest = self._boxes
        out = cv2.inRange(hsv, lo, hi)
        for lo2, hi2 in rest:
            out = cv2.bitwise_or(out, cv2.inRange(hsv, lo2, hi2))
        return out

    def weights(self, hsv: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Soft membership 0..1: saturation ramped up from the lower bound, hue and value inside."""
        s_lo, ramp = self._ramp
        w = (hsv[..., 1].astype(np.float32) - s_lo) * (1.0 / ramp)
        np.clip(w, 0.0, 1.0, out=w)
        inside = self.mask(hsv) if mask is None else mask
        w[inside == 0] = 0.0
        return w

    def spec(self) -> str:
        """The ``NAME=h1,s1,v1,h2,s2,v2`` form."""
        return f"{self.name}=" + ",".join(str(int(c)) for c in (*self.lower, *self.upper))


def parse_marker_hsv(text: str) -> MarkerColor:
    """Parse ``NAME=h1,s1,v1,h2,s2,v2`` (OpenCV HSV: hue 0..180; h1 > h2 wraps through red).

    Raises:
        InputError: not of that form, or values out of range.
    """
    name, sep, rest = str(text).partition("=")
    name = name.strip()
    fields = [f.strip() for f in rest.split(",")]
    if not sep or not name or len(fields) != 6:
        raise InputError(
            f"marker HSV {text!r} is not NAME=h1,s1,v1,h2,s2,v2 (e.g. tip=138,100,50,162,255,255)"
        )
    try:
        values = [int(f) for f in fields]
    except ValueError:
        raise InputError(f"marker HSV {text!r}: the six bounds must be integers") from None
    return MarkerColor(name=name, lower=tuple(values[:3]), upper=tuple(values[3:]))


def bgr_hue(bgr: Sequence[int]) -> int:
    """OpenCV hue (0..180) of a BGR colour."""
    import cv2  # only where the pixels are looked at

    return int(cv2.cvtColor(np.uint8([[list(bgr)]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def marker_color_from_bgr(
    name: str, bgr: Sequence[int], hue_tolerance: int = HUE_TOLERANCE
) -> MarkerColor:
    """An HSV box around a saturated BGR colour's hue.

    Raises:
        InputError: the colour is not saturated enough to be told from grey.
    """
    import cv2  # only where the pixels are looked at

    hsv = cv2.cvtColor(np.uint8([[list(bgr)]]), cv2.COLOR_BGR2HSV)[0, 0]
    if hsv[1] < 1.5 * SATURATION_MIN:
        raise InputError(
            f"marker {name!r}: colour {tuple(bgr)!r} is too grey to find by its hue "
            "(give --marker-hsv)"
        )
    h = int(hsv[0])
    return MarkerColor(
        name=name,
        lower=((h - hue_tolerance) % 180, SATURATION_MIN, VALUE_MIN),
        upper=((h + hue_tolerance) % 180, 255, 255),
    )


def default_marker_colors(
    bgr_by_name: Mapping[str, Sequence[int]] | None = None,
) -> dict[str, MarkerColor]:
    """HSV boxes for the default markers (tip magenta, ring green, rim yellow) or given colours."""
    colors = MARKER_COLORS if bgr_by_name is None else bgr_by_name
    return {name: marker_color_from_bgr(name, bgr) for name, bgr in colors.items()}


def auto_marker_colors(
    samples: Sequence[np.ndarray],
    max_markers: int = 3,
    min_area: int = MIN_AREA_PX,
    max_area_fraction: float = 0.01,
) -> list[MarkerColor]:
    """Find the dominant saturated compact blobs in a few frames and one HSV range per hue.

    Saturated pixels (S >= 100, V >= 50) are histogrammed by hue; each histogram peak is a
    candidate colour. A candidate is kept when, in most sampled frames, its largest blob is
    marker-like: compact (fills at least half its bounding circle) and small (under
    ``max_area_fraction`` of the frame; a saturated body such as a blue rotor is not a marker).

    Arguments:
        samples: BGR frames spread over the recording.
        max_markers: keep at most this many colours (the most consistent first).

    Returns:
        Unnamed colours (``name`` = ``hue<H>``), most consistently found first.

    Raises:
        InputError: no marker-like saturated blob in the frames.
    """
    import cv2  # only where the pixels are looked at

    if not samples:
        raise InputError("no frames to look for markers in")
    hsvs = [cv2.cvtColor(f, cv2.COLOR_BGR2HSV) for f in samples]
    hist = np.zeros(180)
    for hsv in hsvs:
        sat = (hsv[..., 1] >= SATURATION_MIN) & (hsv[..., 2] >= VALUE_MIN)
        hist += np.bincount(hsv[..., 0][sat].ravel(), minlength=180)[:180]
    # Circular smoothing, then peaks separated by at least 2 tolerances.
    kernel = np.exp(-0.5 * (np.arange(-6, 7) / 2.5) ** 2)
    smooth = np.convolve(np.concatenate([hist[-6:], hist, hist[:6]]), kernel, mode="same")[6:-6]
    candidates, taken = [], np.zeros(180, bool)
    for h in np.argsort(-smooth):
        if smooth[h] <= 0 or taken[h]:
            continue
        if smooth[h] < 3 * min_area:
            break
        candidates.append(int(h))
        for d in range(-2 * HUE_TOLERANCE, 2 * HUE_TOLERANCE + 1):
            taken[(h + d) % 180] = True
        if len(candidates) >= 4 * max_markers:
            break
    image_area = samples[0].shape[0] * samples[0].shape[1]
    scored = []
    for h in candidates:
        color = MarkerColor(
            name=f"hue{h}",
            lower=((h - HUE_TOLERANCE) % 180, SATURATION_MIN, VALUE_MIN),
            upper=((h + HUE_TOLERANCE) % 180, 255, 255),
        )
        hits = 0
        for hsv in hsvs:
            mask = color.mask(hsv)
            n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            if n <= 1:
                continue
            i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            area = stats[i, cv2.CC_STAT_AREA]
            if area < min_area or area > max_area_fraction * image_area:
                continue
            pts = np.column_stack(np.nonzero(labels == i)).astype(np.float32)
            (_, _), r = cv2.minEnclosingCircle(pts)
            if area >= 0.5 * np.pi * max(r, 0.5) ** 2:
                hits += 1
        if hits >= max(1, int(np.ceil(0.6 * len(hsvs)))):
            scored.append((hits, h, color))
    if not scored:
        raise InputError(
            "found no marker: no small saturated blob of one colour in the sampled frames "
            "(give the marker colours with --marker-hsv)"
        )
    scored.sort(key=lambda s: (-s[0], -smooth[s[1]]))
    return [c for _, _, c in scored[:max_markers]]
