"""Coloured markers in video frames: HSV ranges, blobs, sub-pixel centroids, tracking.

A marker colour is an OpenCV HSV box (hue 0..180, saturation and value 0..255), written
``NAME=h1,s1,v1,h2,s2,v2``; ``h1 > h2`` wraps the hue through 0 (reds). The defaults are the
render's marker colours (:data:`gyrofit.render.MARKER_COLORS`, or a sidecar's ``bgr``): their hue
+-12, saturation >= 100, value >= 50. :func:`auto_marker_colors` instead finds the dominant
saturated, compact blobs in a few frames and makes one range per hue cluster.

Centroids are image moments of a soft weight (the pixel's saturation ramped above the range's
lower bound, inside the blob's dilated mask), which follow the colour's edge smoothly instead of
snapping to the threshold's pixel grid (about 0.05 px on the rendered markers).

Tracking (:class:`MarkerTracker`): each frame searches a window around the constant-velocity
prediction and takes the blob nearest to it; a blob outside the gate, far smaller or larger than
the marker's recent size (partly hidden, merged), or absent marks the frame invalid. After a few
misses the search widens to the whole frame. :func:`reject_jumps` then drops isolated detections
that leave the smooth path their neighbours trace. Nothing is ever interpolated: an invalid frame
keeps NaN coordinates.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import cv2
import equinox as eqx
import numpy as np
from jaxtyping import Bool, Float

from .._errors import InputError

HUE_TOLERANCE = 12
SATURATION_MIN = 100
VALUE_MIN = 50
MIN_AREA_PX = 4
# A blob this much smaller / larger than the marker's recent median size is not trusted.
AREA_LOW, AREA_HIGH = 0.45, 2.5
SEARCH_RADII = 2.5  # search window half-size in blob radii, on top of the predicted motion
REACQUIRE_AFTER = 3  # misses in a row before the whole frame is searched again
AREA_HISTORY = 15
UNKNOWN_MOTION = 0.08  # per frame, in image diagonals, while a marker's velocity is unknown
MAX_VELOCITY_GAP = 6  # frames between two sightings that still give a velocity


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
    return int(cv2.cvtColor(np.uint8([[list(bgr)]]), cv2.COLOR_BGR2HSV)[0, 0, 0])


def marker_color_from_bgr(
    name: str, bgr: Sequence[int], hue_tolerance: int = HUE_TOLERANCE
) -> MarkerColor:
    """An HSV box around a saturated BGR colour's hue.

    Raises:
        InputError: the colour is not saturated enough to be told from grey.
    """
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
    """HSV boxes for the render's markers (tip magenta, ring green, rim yellow) or given colours."""
    from ..render import MARKER_COLORS

    colors = MARKER_COLORS if bgr_by_name is None else bgr_by_name
    return {name: marker_color_from_bgr(name, bgr) for name, bgr in colors.items()}


_DILATE = np.ones((5, 5), np.uint8)


class Blob(NamedTuple):
    """A connected patch of a marker's colour: centroid ``(u, v)`` (sub-pixel), area, radius."""

    centroid: Float[np.ndarray, 2]
    area: float
    radius: float


def find_blobs(
    hsv: np.ndarray, color: MarkerColor, offset=(0, 0), min_area: int = MIN_AREA_PX
) -> list[Blob]:
    """Blobs of one colour in an HSV image (or a window of one at ``offset`` = its top-left).

    Returns:
        Blobs, largest first, centroids in full-image pixels (OpenCV's centres-at-integers).
    """
    mask = color.mask(hsv)
    if cv2.countNonZero(mask) < min_area:  # hidden: skip the labelling
        return []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return []
    order = 1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA])
    blobs = []
    for i in order:
        area = int(stats[i, cv2.CC_STAT_AREA])
        if area < min_area:
            break
        x, y, w, h = (int(v) for v in stats[i, :4])
        pad = 2
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(mask.shape[1], x + w + pad), min(mask.shape[0], y + h + pad)
        weights = color.weights(hsv[y0:y1, x0:x1], mask[y0:y1, x0:x1])
        own = cv2.dilate((labels[y0:y1, x0:x1] == i).astype(np.uint8), _DILATE)
        wgt = weights * own
        m = cv2.moments(wgt, binaryImage=False)
        if m["m00"] <= 0:
            continue
        c = np.array([m["m10"] / m["m00"] + x0 + offset[0], m["m01"] / m["m00"] + y0 + offset[1]])
        blobs.append(Blob(c, float(area), float(np.sqrt(area / np.pi))))
    return blobs


OUTLINE_RAY_STEP_DEG = 7.5
OUTLINE_EXCLUDE_DEG = 50.0  # rays this close to the rod's direction are not used
OUTLINE_MIN_CONTRAST = 15.0  # grey levels between a ball and its surroundings
# Gaussian smoothing of the grey image before the edge search: noise moves each crossing, a
# symmetric blur moves none of a round ball's (front-view alpha RMS: strongly degraded 2.9 -> 2.1
# deg; clean recordings 0.65-0.96 -> 0.66-0.83 deg).
OUTLINE_SMOOTH_PX = 2.0


def outline_centre(
    gray: np.ndarray, blob: Blob, away_from: Float[np.ndarray, 2] | None
) -> Float[np.ndarray, 2] | None:
    """The centre of a ball marker from its outline in the grey image (full resolution).

    Colour (chroma) is stored at half resolution by video codecs, so the ball's edge is sharper in
    brightness. In the grey image, smoothed by ``OUTLINE_SMOOTH_PX``, rays from the blob's
    centroid find where the brightness crosses halfway between
    the ball's and the surroundings' levels; a circle fitted through those points gives the centre.
    Rays within ``OUTLINE_EXCLUDE_DEG`` of the direction to ``away_from`` (the pivot: the rod
    that carries the ball leaves it that way, and may hide or merge with that side) are not used.

    Returns:
        The centre ``(u, v)``, or None when too few rays find a clear edge.
    """
    from ._calibration import fit_circle

    cx, cy = blob.centroid
    radius = blob.radius
    angles = np.arange(0.0, 360.0, OUTLINE_RAY_STEP_DEG)
    if away_from is not None:
        toward = np.degrees(np.arctan2(away_from[1] - cy, away_from[0] - cx))
        angles = angles[np.abs((angles - toward + 180.0) % 360.0 - 180.0) > OUTLINE_EXCLUDE_DEG]
    rad = np.radians(angles)
    step = 0.25
    r = np.arange(0.0, 2.0 * radius + 3.0, step)
    # Smooth only the patch the rays cover (plus the kernel's reach).
    reach = r[-1] + 3.0 * OUTLINE_SMOOTH_PX + 2.0
    x0, y0 = max(0, int(cx - reach)), max(0, int(cy - reach))
    x1, y1 = min(gray.shape[1], int(cx + reach) + 2), min(gray.shape[0], int(cy + reach) + 2)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    patch = cv2.GaussianBlur(gray[y0:y1, x0:x1].astype(np.float32), (0, 0), OUTLINE_SMOOTH_PX)
    xs = (cx - x0 + np.outer(np.cos(rad), r)).astype(np.float32)
    ys = (cy - y0 + np.outer(np.sin(rad), r)).astype(np.float32)
    vals = cv2.remap(patch, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(
        np.float64
    )
    inner = np.median(vals[:, r < 0.6 * radius], axis=1)
    outer = np.median(vals[:, (r > 1.4 * radius) & (r < 1.9 * radius)], axis=1)
    contrast = inner - outer
    good = np.abs(contrast) >= OUTLINE_MIN_CONTRAST
    level = (vals - outer[:, None]) / np.where(good, contrast, 1.0)[:, None]
    above = level >= 0.5
    crossing = above[:, :-1] & ~above[:, 1:]
    has = crossing.any(axis=1) & good
    if has.sum() < max(8, 0.5 * len(angles)):
        return None
    last = crossing.shape[1] - 1 - np.argmax(crossing[:, ::-1], axis=1)
    rows = np.flatnonzero(has)
    i = last[rows]
    v0, v1 = level[rows, i], level[rows, i + 1]
    rr = r[i] + step * (v0 - 0.5) / np.maximum(v0 - v1, 1e-9)
    pts = np.stack([cx + rr * np.cos(rad[rows]), cy + rr * np.sin(rad[rows])], axis=1)
    try:
        centre, fitted_r, rms, _ = fit_circle(pts)
    except InputError:
        return None
    if rms > 0.5 or not (0.5 * radius < fitted_r < 2.0 * radius):
        return None
    return centre


class MarkerTrack(eqx.Module):
    """One marker's detections over a recording.

    Attributes:
        name: the marker.
        xy: ``(u, v)`` per frame, pixels; NaN where not found.
        area: blob area per frame, pixels; NaN where not found.
        valid: found and trusted in that frame.
    """

    name: str = eqx.field(static=True)
    xy: Float[np.ndarray, "n 2"]
    area: Float[np.ndarray, " n"]
    valid: Bool[np.ndarray, " n"]


class MarkerTracker:
    """Follows one marker frame by frame (see the module docstring for the rules).

    Arguments:
        color: the marker's HSV box.
        image_size: ``(width, height)``.
        min_area: smallest blob, pixels.
        outline_away_from: if given (the pivot's pixel), the reported position is the ball's
            outline centre (:func:`outline_centre`) ignoring the side facing this point; a frame
            where the outline is unclear is invalid. Default: the blob's moment centroid.

    Call :meth:`update` with each frame in order.
    """

    def __init__(
        self,
        color: MarkerColor,
        image_size: tuple[int, int],
        min_area: int = MIN_AREA_PX,
        outline_away_from=None,
    ):
        self.color = color
        self.width, self.height = image_size
        self.min_area = min_area
        self.outline_away_from = (
            None if outline_away_from is None else np.asarray(outline_away_from, float)
        )
        self.xy: list = []
        self.areas: list = []
        self.valid: list = []
        self._last = None  # (frame index, position)
        self._velocity = None  # px per frame, once two sightings are close enough in time
        self._misses = 0
        self._recent_areas: list = []

    def _typical_area(self) -> float | None:
        return float(np.median(self._recent_areas)) if len(self._recent_areas) >= 3 else None

    def _window(self, k: int):
        if self._last is None or self._misses >= REACQUIRE_AFTER:
            return None, None
        k_last, p_last = self._last
        gap = k - k_last
        predicted = p_last if self._velocity is None else p_last + self._velocity * gap
        area = self._typical_area() or float(np.mean(self._recent_areas))
        r = np.sqrt(area / np.pi)
        if self._velocity is None:  # one sighting only: allow any plausible motion
            return predicted, SEARCH_RADII * r + UNKNOWN_MOTION * np.hypot(
                self.width, self.height
            ) * gap
        gate = SEARCH_RADII * r + 0.5 * np.linalg.norm(self._velocity) * gap + 2.0 * gap
        return predicted, gate

    def needs_full_frame(self, k: int) -> bool:
        """True when frame ``k`` will be searched whole (no track to follow)."""
        return self._window(k)[0] is None

    def update(
        self,
        k: int,
        image: np.ndarray,
        hsv: np.ndarray | None = None,
        gray: np.ndarray | None = None,
    ) -> None:
        """Find the marker in frame ``k`` (BGR ``image``; its HSV and grey versions if at hand)."""
        predicted, gate = self._window(k)
        if predicted is None:
            full = hsv if hsv is not None else cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
            blobs = find_blobs(full, self.color, min_area=self.min_area)
        else:
            half = gate + 1.5 * np.sqrt(max(self._recent_areas[-1], 1.0) / np.pi) + 3.0
            x0 = int(max(0, np.floor(predicted[0] - half)))
            y0 = int(max(0, np.floor(predicted[1] - half)))
            x1 = int(min(self.width, np.ceil(predicted[0] + half) + 1))
            y1 = int(min(self.height, np.ceil(predicted[1] + half) + 1))
            blobs = []
            if x1 > x0 and y1 > y0:
                window = (
                    hsv[y0:y1, x0:x1]
                    if hsv is not None
                    else cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
                )
                blobs = find_blobs(window, self.color, offset=(x0, y0), min_area=self.min_area)
        chosen = self._choose(blobs, predicted, gate)
        if chosen is None:
            self._record(None)
            self._misses += 1
            return
        position = chosen.centroid
        if self.outline_away_from is not None:
            if gray is None:
                gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            position = outline_centre(gray, chosen, self.outline_away_from)
        self._follow(k, chosen)
        self._record(None if position is None else Blob(position, chosen.area, chosen.radius))

    def _choose(self, blobs, predicted, gate):
        typical = self._typical_area()
        if typical is not None:
            blobs = [b for b in blobs if AREA_LOW * typical <= b.area <= AREA_HIGH * typical]
        if not blobs:
            return None
        if predicted is None:
            return blobs[0]  # the largest
        dist = [np.linalg.norm(b.centroid - predicted) for b in blobs]
        i = int(np.argmin(dist))
        return blobs[i] if dist[i] <= gate else None

    def _follow(self, k: int, blob: Blob) -> None:
        if self._last is not None:
            k_last, p_last = self._last
            gap = k - k_last
            self._velocity = (blob.centroid - p_last) / gap if gap <= MAX_VELOCITY_GAP else None
        self._last = (k, blob.centroid)
        self._misses = 0
        self._recent_areas = (self._recent_areas + [blob.area])[-AREA_HISTORY:]

    def _record(self, blob: Blob | None) -> None:
        if blob is None:
            self.xy.append((np.nan, np.nan))
            self.areas.append(np.nan)
            self.valid.append(False)
        else:
            self.xy.append(tuple(blob.centroid))
            self.areas.append(blob.area)
            self.valid.append(True)

    def track(self) -> MarkerTrack:
        """The detections so far, with isolated jumps rejected (:func:`reject_jumps`)."""
        xy = np.asarray(self.xy, dtype=float).reshape(-1, 2)
        valid = np.asarray(self.valid, dtype=bool)
        area = np.asarray(self.areas, dtype=float)
        valid = reject_jumps(xy, valid, area)
        xy = np.where(valid[:, None], xy, np.nan)
        area = np.where(valid, area, np.nan)
        return MarkerTrack(name=self.color.name, xy=xy, area=area, valid=valid)


def reject_jumps(
    xy: Float[np.ndarray, "n 2"],
    valid: Bool[np.ndarray, " n"],
    area: Float[np.ndarray, " n"],
    half_window: int = 3,
    tolerance_radii: float = 1.5,
) -> Bool[np.ndarray, " n"]:
    """Drop detections that jump off the smooth path their neighbours trace.

    Each valid point is compared with a quadratic in time fitted to the valid points within
    ``half_window`` frames on either side (itself excluded, at least 4 of them); a point farther
    than ``tolerance_radii`` blob radii (at least 2 px) plus the fit's own scatter is dropped.

    Returns:
        The new validity mask.
    """
    n = len(xy)
    keep = valid.copy()
    idx = np.flatnonzero(valid)
    if idx.size < 5:
        return keep
    radius = np.sqrt(np.nanmedian(area[valid]) / np.pi)
    tol = max(2.0, tolerance_radii * radius)
    for k in idx:
        lo, hi = max(0, k - half_window), min(n, k + half_window + 1)
        nb = [j for j in range(lo, hi) if j != k and valid[j]]
        if len(nb) < 4:
            continue
        tj = np.asarray(nb, float) - k
        A = np.stack([np.ones_like(tj), tj, tj * tj], axis=1)
        coef, *_ = np.linalg.lstsq(A, xy[nb], rcond=None)
        scatter = np.sqrt(np.mean(np.sum((A @ coef - xy[nb]) ** 2, axis=1)))
        if np.linalg.norm(xy[k] - coef[0]) > tol + 3.0 * scatter:
            keep[k] = False
    return keep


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
