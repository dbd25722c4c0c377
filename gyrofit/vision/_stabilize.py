"""Camera shake from the static background, so that marker positions refer to one steady camera.

A hand-held (or merely bumped) camera moves the whole picture by a fraction of a pixel to a few
pixels from frame to frame; at the top view's ~30 px tip circle that alone is a degree of alpha.
The toy moves, the floor and the support do not: each frame is registered to a reference image on
the static background's edge pixels by Gauss-Newton (Lucas-Kanade with the reference's gradients,
a rigid image motion ``p -> c + A(theta) (p - c) + d`` about the image centre ``c``, plus a
brightness gain and offset for auto-exposure drift).

The true (unshaken) camera is unknown to the extractor, so the shake is taken to average to zero
over the recording: marker positions are moved from each frame to the *mean* camera position.
The reference is the recording's mean frame (:class:`MeanFrame`), which sits at that mean camera
and has the sensor noise averaged away. A single noisy frame as the reference would bias every
estimate towards zero motion (its noise is in the gradients and the values alike).

The moving region is excluded: pixels that change between frames (the toy, found in the first
pass over the video) and a disc about each marker track, both dilated.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from equinox import Module, field

from ..observations import shake_unwarp

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Bool, Float

# Reference and frames are averaged over 3x3 pixels: less noise, smoother gradients.
MAX_POINTS = 6000
MIN_POINTS = 400
GRADIENT_OVER_TYPICAL = 4.0
MOTION_SCALE = 4  # the moving-region mask is built at 1/4 resolution
MOTION_THRESHOLD = 10.0  # grey levels of change (after removing the frame's overall drift)
MOTION_FRACTION = 0.02
# A frame that differs from the first almost everywhere is not the scene moving: a dropped,
# flashed or blank frame. It is left out of the moving mask and the mean frame.
OUTLIER_CHANGED_FRACTION = 0.5
MAX_ITERATIONS = 6
CONVERGED_PX = 2e-3


class MotionMask:
    """Accumulates, frame by frame, where the picture changes (the toy) at reduced resolution.

    A pixel moved when it differs from the first frame (less the frame's overall brightness
    drift) by more than ``MOTION_THRESHOLD`` grey levels, or five times the noise of such
    differences if that is more, in at least ``MOTION_FRACTION`` of the frames. A frame changed
    in more than ``OUTLIER_CHANGED_FRACTION`` of the picture is an outlier (a blank or flashed
    frame): :meth:`update` says so and it does not count.
    """

    def __init__(self, width: int, height: int):
        self.size = (max(1, width // MOTION_SCALE), max(1, height // MOTION_SCALE))
        self.full = (width, height)
        self.first = None
        self.threshold = MOTION_THRESHOLD
        self.count = np.zeros(self.size[::-1], np.int32)
        self.frames = 0

    def update(self, gray: np.ndarray) -> bool:
        """Count where frame ``gray`` changed; False (and nothing counted) for an outlier."""
        small = cv2.resize(gray, self.size, interpolation=cv2.INTER_AREA).astype(np.float32)
        if self.first is None:
            # Shake moves static edges by a pixel or two (a fraction of a reduced pixel): compare
            # with the first frame's local range, not its value, so that they do not count.
            self.frames += 1
            self.first = small
            self.low = cv2.erode(small, np.ones((3, 3), np.uint8))
            self.high = cv2.dilate(small, np.ones((3, 3), np.uint8))
            return True
        drift = float(
            np.median((small - self.first)[::2, ::2])
        )  # auto-exposure drift is not motion
        threshold = self.threshold
        if self.frames == 1:
            mad = float(np.median(np.abs(small - self.first - drift)[::2, ::2]))
            threshold = max(MOTION_THRESHOLD, 5.0 * 1.4826 * mad)
        shifted = small - drift
        kernel = np.ones((3, 3), np.uint8)
        low, high = cv2.erode(shifted, kernel), cv2.dilate(shifted, kernel)
        # Changed both ways: this frame outside the first's local range, or the first outside this
        # frame's (an edge of the first frame that moved away).
        changed = (
            (shifted < self.low - threshold)
            | (shifted > self.high + threshold)
            | (self.first < low - threshold)
            | (self.first > high + threshold)
        )
        if changed.mean() > OUTLIER_CHANGED_FRACTION:
            return False
        self.frames += 1
        self.threshold = threshold
        self.count += changed
        return True

    def moving(self, dilate_px: int = 10) -> Bool[np.ndarray, "h w"]:
        """Full-resolution mask of the pixels that moved, dilated by about ``dilate_px``."""
        small = (self.count >= max(1, MOTION_FRACTION * self.frames)).astype(np.uint8)
        r = max(1, int(round(dilate_px / MOTION_SCALE)))
        small = cv2.dilate(
            small, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        )
        return cv2.resize(small, self.full, interpolation=cv2.INTER_NEAREST).astype(bool)


def prepare_gray(frame: np.ndarray) -> np.ndarray:
    """A BGR frame (or an already grey image) as float32 grey, averaged over 3x3 pixels."""
    gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    return cv2.boxFilter(gray, cv2.CV_32F, (3, 3))


# A float32 sum of uint8 frames is exact (whole numbers below 2**24) for this many frames, and
# accumulates 2.5x as fast as a float64 one; past it the sum goes on in float64.
EXACT_FLOAT32_FRAMES = (2**24 - 1) // 255


class MeanFrame:
    """The running mean of a recording's grey (uint8) frames (the registration's reference)."""

    def __init__(self):
        self._sum = None
        self.frames = 0

    def update(self, gray: np.ndarray) -> None:
        if self._sum is None:
            exact = gray.dtype == np.uint8
            self._sum = np.zeros(gray.shape, np.float32 if exact else np.float64)
        elif self.frames == EXACT_FLOAT32_FRAMES and self._sum.dtype == np.float32:
            self._sum = self._sum.astype(np.float64)
        cv2.accumulate(gray, self._sum)
        self.frames += 1

    @property
    def image(self) -> np.ndarray:
        """The mean grey frame, float32 (None before the first frame)."""
        if self._sum is None:
            return None
        return (self._sum.astype(np.float64) / self.frames).astype(np.float32)


class BackgroundRegistration:
    """Registers frames to a reference on its static edge pixels.

    Arguments:
        reference: the reference image: a BGR frame or a grey one (e.g. :attr:`MeanFrame.image`).
        static: True where the scene does not move.
        seed: seed of the subsampling of edge pixels (deterministic results).
    """

    def __init__(self, reference: np.ndarray, static: Bool[np.ndarray, "h w"], seed: int = 0):
        ref = prepare_gray(reference)
        h, w = ref.shape
        self.center = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        gx = cv2.Sobel(ref, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(ref, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        mag = np.hypot(gx, gy)
        border = 4
        usable = static.copy()
        usable[:border], usable[-border:], usable[:, :border], usable[:, -border:] = (
            False,
            False,
            False,
            False,
        )
        vals = mag[usable]
        self.n_static = int(usable.sum())
        if vals.size == 0:
            self.ok = False
            return
        # Edges, not noise: well above the typical (mostly flat-background) gradient.
        typical = float(np.median(vals))
        threshold = max(0.5, GRADIENT_OVER_TYPICAL * typical, float(np.percentile(vals, 50)))
        if np.count_nonzero(vals >= threshold) < MIN_POINTS:
            threshold = max(
                0.5, float(np.percentile(vals, 100.0 * (1 - MIN_POINTS / max(vals.size, 1))))
            )
        ys, xs = np.nonzero(usable & (mag >= threshold))
        if xs.size > MAX_POINTS:
            pick = np.random.default_rng(seed).choice(xs.size, MAX_POINTS, replace=False)
            ys, xs = ys[pick], xs[pick]
        self.points = np.stack([xs, ys], axis=1).astype(np.float64)
        self.ref_values = ref[ys, xs].astype(np.float64)
        rx, ry = gx[ys, xs].astype(np.float64), gy[ys, xs].astype(np.float64)
        rel = self.points - self.center
        self._rel = rel
        self.J = np.stack(
            [rx, ry, -rx * rel[:, 1] + ry * rel[:, 0], -self.ref_values, -np.ones_like(rx)], axis=1
        )
        H = self.J.T @ self.J
        self.ok = xs.size >= 50 and np.linalg.cond(H) < 1e14
        if not self.ok:
            return
        self.H_inv = np.linalg.inv(H)
        # Expected precision for a grey-level noise of 1 (scales with the actual noise).
        self.unit_std = np.sqrt(np.diag(self.H_inv)[:3])
        self._mapx = np.empty((1, len(xs)), np.float32)
        self._mapy = np.empty((1, len(xs)), np.float32)

    def register(self, frame: np.ndarray, initial: Float[np.ndarray, "3"] | None = None):
        """Estimate the frame's motion against the reference.

        Returns:
            ``(shake, residual_std)``: ``shake = (dx, dy, theta)`` mapping reference pixels to
            this frame's pixels, and the RMS grey-level residual (NaN if it failed).
        """
        gray = prepare_gray(frame)
        q = np.zeros(5)
        if initial is not None:
            q[:3] = initial
        px, py = self._rel[:, 0], self._rel[:, 1]
        for _ in range(MAX_ITERATIONS):
            c, s = np.cos(q[2]), np.sin(q[2])
            np.add(c * px - s * py, self.center[0] + q[0], out=self._mapx[0], casting="unsafe")
            np.add(s * px + c * py, self.center[1] + q[1], out=self._mapy[0], casting="unsafe")
            sampled = cv2.remap(
                gray, self._mapx, self._mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )[0]
            r = sampled.astype(np.float64) - (1.0 + q[3]) * self.ref_values - q[4]
            step = -self.H_inv @ (self.J.T @ r)
            q += step
            if (
                abs(step[0]) < CONVERGED_PX
                and abs(step[1]) < CONVERGED_PX
                and abs(step[2]) * 300 < CONVERGED_PX
            ):
                break
        if not np.all(np.isfinite(q)) or np.hypot(q[0], q[1]) > 50:
            return np.full(3, np.nan), np.nan
        return q[:3].copy(), float(np.sqrt(np.mean(r * r)))


class Stabilization(Module):
    """Each frame's estimated camera motion and how to undo it.

    Attributes:
        shake: ``(dx, dy, theta)`` per frame relative to the *mean* camera (px, px, rad); zeros
            where registration was off or failed.
        center: the rotation centre (the image centre), px.
        registered: frames whose registration succeeded.
        enabled: False when the background had too little texture (no correction applied).
        precision_px: expected one-frame standard error of the shift, px (NaN if disabled).
    """

    shake: Float[np.ndarray, "n 3"]
    center: Float[np.ndarray, "2"]
    registered: Bool[np.ndarray, " n"]
    enabled: bool = field(static=True)
    precision_px: float = field(static=True)

    def steady(self, xy: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "n 2"]:
        """Marker pixels moved from each frame to the mean camera (NaN stays NaN)."""
        if not self.enabled:
            return np.asarray(xy, float)
        return shake_unwarp(np.asarray(xy, float), self.shake, self.center)


def no_stabilization(n: int, width: int, height: int) -> Stabilization:
    return Stabilization(
        shake=np.zeros((n, 3)),
        center=np.array([(width - 1) / 2, (height - 1) / 2]),
        registered=np.zeros(n, bool),
        enabled=False,
        precision_px=float("nan"),
    )


def relative_to_mean(
    raw: Float[np.ndarray, "n 3"],
    ok: Bool[np.ndarray, " n"],
    center,
    residual_std: float,
    unit_std: Float[np.ndarray, "3"],
) -> Stabilization:
    """Re-express per-frame motions (against a reference frame) against the mean camera."""
    mean = np.mean(raw[ok], axis=0)
    shake = np.where(ok[:, None], raw - mean, 0.0)
    precision = float(residual_std * np.hypot(unit_std[0], unit_std[1]) / np.sqrt(2))
    return Stabilization(
        shake=shake,
        center=np.asarray(center, float),
        registered=ok.copy(),
        enabled=True,
        precision_px=precision,
    )
