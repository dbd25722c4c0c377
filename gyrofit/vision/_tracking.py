"""Markers in video frames: blobs, sub-pixel centroids, outline centres, tracking.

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

import statistics
from typing import TYPE_CHECKING, NamedTuple

import cv2
import numpy as np
from equinox import Module, field

from .._errors import InputError
from ._colors import MIN_AREA_PX, MarkerColor
from ._geometry import fit_circle

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Bool, Float

# A blob this much smaller / larger than the marker's recent median size is not trusted.
AREA_LOW, AREA_HIGH = 0.45, 2.5
SEARCH_RADII = 2.5  # search window half-size in blob radii, on top of the predicted motion
REACQUIRE_AFTER = 3  # misses in a row before the whole frame is searched again
AREA_HISTORY = 15
UNKNOWN_MOTION = 0.08  # per frame, in image diagonals, while a marker's velocity is unknown
MAX_VELOCITY_GAP = 6  # frames between two sightings that still give a velocity

_DILATE = np.ones((5, 5), np.uint8)


class Blob(NamedTuple):
    """A connected patch of a marker's colour: centroid ``(u, v)`` (sub-pixel), area, radius."""

    centroid: Float[np.ndarray, "2"]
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
OUTLINE_MIN_SHARE = 0.5  # of the frames the blob was found in; fewer: use centroids throughout
OUTLINE_MIN_CONTRAST = 15.0  # grey levels between a ball and its surroundings
# Gaussian smoothing of the grey image before the edge search: noise moves each crossing, a
# symmetric blur moves none of a round ball's.
OUTLINE_SMOOTH_PX = 2.0


def outline_centre(
    gray: np.ndarray, blob: Blob, away_from: Float[np.ndarray, "2"] | None
) -> Float[np.ndarray, "2"] | None:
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


class MarkerTrack(Module):
    """One marker's detections over a recording.

    Attributes:
        name: the marker.
        xy: ``(u, v)`` per frame, pixels; NaN where not found.
        area: blob area per frame, pixels; NaN where not found.
        valid: found and trusted in that frame.
    """

    name: str = field(static=True)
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
            where the outline is unclear is invalid. Where the outline is unclear in most frames
            (a ball shaded from bright to dark across the background's brightness, as lamps
            light a real one) the whole track uses the moment centroids instead: one estimator
            per track, never a mix. Default: the blob's moment centroid.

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
        self.centroids: list = []  # (u, v, area) of the colour blob, where the outline is used
        self._last = None  # (frame index, position)
        self._velocity = None  # px per frame, once two sightings are close enough in time
        self._misses = 0
        self._recent_areas: list = []

    def _typical_area(self) -> float | None:
        # statistics, not NumPy: the median of at most AREA_HISTORY floats, called several times a
        # frame, costs NumPy 50x more in call overhead than the sort.
        return statistics.median(self._recent_areas) if len(self._recent_areas) >= 3 else None

    def _window(self, k: int):
        if self._last is None or self._misses >= REACQUIRE_AFTER:
            return None, None
        k_last, p_last = self._last
        gap = k - k_last
        predicted = p_last if self._velocity is None else p_last + self._velocity * gap
        area = self._typical_area() or statistics.fmean(self._recent_areas)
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
        if self.outline_away_from is not None:
            seen = (np.nan,) * 3 if chosen is None else (*chosen.centroid, chosen.area)
            self.centroids.append(seen)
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
        if self.outline_away_from is not None:
            seen = np.asarray(self.centroids, dtype=float).reshape(-1, 3)
            found = np.isfinite(seen[:, 2])
            if valid.sum() < OUTLINE_MIN_SHARE * found.sum():
                xy, area, valid = seen[:, :2], seen[:, 2], found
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
    # Every point's fit at once: weighted normal equations over the 2 * half_window neighbour
    # slots (weight 0 for a slot outside the video or invalid), one batched 3x3 solve.
    offsets = np.array([j for j in range(-half_window, half_window + 1) if j != 0])
    slots = idx[:, None] + offsets[None, :]
    inside = (slots >= 0) & (slots < n)
    slots = np.clip(slots, 0, n - 1)
    weight = (inside & valid[slots]).astype(float)
    fitted = weight.sum(axis=1) >= 4
    if not fitted.any():
        return keep
    idx, slots, weight = idx[fitted], slots[fitted], weight[fitted]
    t = offsets.astype(float)
    basis = np.stack([np.ones_like(t), t, t * t], axis=1)  # (slots, 3)
    seen = np.where(weight[:, :, None] > 0, xy[slots], 0.0)  # (m, slots, 2)
    normal = np.einsum("ms,sa,sb->mab", weight, basis, basis)
    coef = np.linalg.solve(normal, np.einsum("ms,sa,msd->mad", weight, basis, seen))
    misfit = np.einsum("sa,mad->msd", basis, coef) - seen
    scatter = np.sqrt(np.sum(weight * np.sum(misfit**2, axis=2), axis=1) / weight.sum(axis=1))
    jump = np.linalg.norm(xy[idx] - coef[:, 0], axis=1) > tol + 3.0 * scatter
    keep[idx[jump]] = False
    return keep
