"""What a real camera does to the picture: motion blur, noise, exposure drift, compression, shake.

Each effect is optional (off in :data:`PLAIN`); :data:`RECORDING` is the ``--recording`` preset,
a handheld phone-like recording:

    effect               setting            RECORDING   meaning
    motion blur          exposure           0.5         shutter open half the frame interval; the
                         subframes          0 (auto)    exposure is averaged over sub-frames spaced
                         blur_step_rad      0.1         so that no body turns more than this between
                         max_subframes      96          two of them (at most this many)
    lens softness        defocus_px         0.6         Gaussian blur, pixels
    vignetting           vignetting         0.18        corners this much darker
    exposure/contrast    brightness         -6          offset, grey levels (0..255)
                         contrast           0.9         gain about mid-grey
                         flicker            3           slow brightness drift, grey levels
    sensor noise         read_noise         2.0         Gaussian, grey levels
                         shot_noise         0.06        variance per grey level (Poisson-like)
    lossy compression    jpeg_quality       75          JPEG round trip per frame (0: off)
    camera shake         jitter_px          0.5         smooth random image shift, pixels (std)
                         jitter_deg         0.05        smooth random image rotation, degrees (std)

Frame k shows t = k / fps: the exposure is centred on it (from t - e/2 to t + e/2, e = exposure /
fps), so a blurred marker's centroid stays at its position at t. The shake moves the image
against the sidecar's camera by the per-frame offsets recorded in the sidecar; a moving camera
(a camera path other than still) has none, the path moving the camera itself. All random draws
come from one ``numpy.random.default_rng(seed)``: a seed gives the same video every time.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import cv2
import numpy as np
from equinox import Module

from .._errors import InputError

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float, UInt8

JITTER_TIME_CONSTANT_S = 0.4  # the shake wanders smoothly, like a hand-held camera
FLICKER_PERIOD_S = (1.5, 4.0)  # slow auto-exposure drift: a period drawn in this range


class RecordingSettings(Module):
    """Camera realism settings (see the module docstring for each field's meaning)."""

    exposure: float = 0.0
    subframes: int = 0
    blur_step_rad: float = 0.1
    max_subframes: int = 96
    defocus_px: float = 0.0
    vignetting: float = 0.0
    brightness: float = 0.0
    contrast: float = 1.0
    flicker: float = 0.0
    read_noise: float = 0.0
    shot_noise: float = 0.0
    jpeg_quality: int = 0
    jitter_px: float = 0.0
    jitter_deg: float = 0.0

    def __check_init__(self):
        for name in (
            "exposure",
            "blur_step_rad",
            "defocus_px",
            "vignetting",
            "contrast",
            "flicker",
            "read_noise",
            "shot_noise",
            "jitter_px",
            "jitter_deg",
            "brightness",
        ):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
            ):
                raise InputError(f"recording setting {name} must be a finite number, got {value!r}")
            if name != "brightness" and value < 0:
                raise InputError(f"recording setting {name} must be >= 0, got {value!r}")
        if self.exposure > 1:
            raise InputError(
                "recording setting exposure is a fraction of the frame interval (0..1), "
                f"got {self.exposure!r}"
            )
        if self.blur_step_rad == 0:
            raise InputError("recording setting blur_step_rad must be positive")
        if self.vignetting >= 1:
            raise InputError(
                f"recording setting vignetting must be below 1, got {self.vignetting!r}"
            )
        for name, low, high in (
            ("subframes", 0, 1024),
            ("max_subframes", 1, 1024),
            ("jpeg_quality", 0, 100),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise InputError(
                    f"recording setting {name} must be an integer in {low}..{high}, got {value!r}"
                )

    @property
    def is_plain(self) -> bool:
        """True when no effect is on (frames are the rasteriser's output as is)."""
        return self.as_dict() == PLAIN.as_dict()

    def replace(self, **changes) -> RecordingSettings:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


PLAIN = RecordingSettings()
RECORDING = RecordingSettings(
    exposure=0.5,
    subframes=0,
    blur_step_rad=0.1,
    max_subframes=96,
    defocus_px=0.6,
    vignetting=0.18,
    brightness=-6.0,
    contrast=0.9,
    flicker=3.0,
    read_noise=2.0,
    shot_noise=0.06,
    jpeg_quality=75,
    jitter_px=0.5,
    jitter_deg=0.05,
)


def subframe_count(settings: RecordingSettings, fps: float, max_rate: float) -> int:
    """Sub-frames per frame: ``subframes`` if set, else enough that no body turns more than
    ``blur_step_rad`` between two (``max_rate``: the fastest angular speed, rad/s)."""
    if settings.exposure == 0:
        return 1
    if settings.subframes:
        return settings.subframes
    turn = abs(max_rate) * settings.exposure / fps
    return int(min(settings.max_subframes, max(2, math.ceil(turn / settings.blur_step_rad))))


def subframe_offsets(
    settings: RecordingSettings, fps: float, n_sub: int
) -> Float[np.ndarray, " s"]:
    """Sub-frame times relative to the frame time, centred on it (0 alone without blur)."""
    if n_sub == 1:
        return np.zeros(1)
    span = settings.exposure / fps
    return span * ((np.arange(n_sub) + 0.5) / n_sub - 0.5)


def smooth_noise(rng: np.random.Generator, n: int, dt: float, tau: float, std: float) -> np.ndarray:
    """A stationary AR(1) sequence of standard deviation ``std`` and correlation time ``tau``."""
    rho = math.exp(-dt / tau)
    w = rng.standard_normal(n)
    out = np.empty(n)
    out[0] = std * w[0]
    scale = std * math.sqrt(1 - rho * rho)
    for k in range(1, n):
        out[k] = rho * out[k - 1] + scale * w[k]
    return out


class CameraEffects:
    """The per-clip random draws and per-frame image processing of :class:`RecordingSettings`."""

    def __init__(
        self,
        settings: RecordingSettings,
        n_frames: int,
        fps: float,
        width: int,
        height: int,
        seed: int,
        times: Float[np.ndarray, " n"] | None = None,
    ):
        """Draw the clip's shake and flicker from ``seed``; ``times`` (s): the frames' times
        where they are not at ``k / fps`` (the flicker follows them)."""
        self.settings = settings
        self.rng = np.random.default_rng(seed)
        rng, s, dt = self.rng, settings, 1.0 / fps
        self.jitter = np.stack(
            [
                smooth_noise(rng, n_frames, dt, JITTER_TIME_CONSTANT_S, s.jitter_px),
                smooth_noise(rng, n_frames, dt, JITTER_TIME_CONSTANT_S, s.jitter_px),
                smooth_noise(rng, n_frames, dt, JITTER_TIME_CONSTANT_S, s.jitter_deg),
            ],
            axis=1,
        )  # (dx px, dy px, rotation deg) per frame
        period = rng.uniform(*FLICKER_PERIOD_S)
        phase = rng.uniform(0, 2 * np.pi)
        t = np.arange(n_frames) * dt if times is None else np.asarray(times, float) - times[0]
        self.offset = s.brightness + s.flicker * np.sin(2 * np.pi * t / period + phase)
        self.center = ((width - 1) / 2.0, (height - 1) / 2.0)
        self.gain_map = None
        if s.vignetting > 0:
            y, x = np.mgrid[0:height, 0:width].astype(np.float32)
            r2 = ((x - self.center[0]) ** 2 + (y - self.center[1]) ** 2) / (
                self.center[0] ** 2 + self.center[1] ** 2
            )
            self.gain_map = (1.0 - s.vignetting * r2)[..., None].astype(np.float32)

    def apply(self, k: int, image: Float[np.ndarray, "h w 3"]) -> UInt8[np.ndarray, "h w 3"]:
        """Frame ``k``'s camera pipeline on a linear image (0..255 floats): shake, lens, exposure,
        noise, quantisation, compression."""
        s = self.settings
        img = np.asarray(image, dtype=np.float32)
        dx, dy, angle = self.jitter[k]
        if dx or dy or angle:
            M = cv2.getRotationMatrix2D(self.center, float(angle), 1.0)
            M[:, 2] += (dx, dy)
            img = cv2.warpAffine(
                img,
                M,
                (img.shape[1], img.shape[0]),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
        if s.defocus_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), s.defocus_px)
        if self.gain_map is not None:
            img = img * self.gain_map
        img = (img - 128.0) * s.contrast + 128.0 + self.offset[k]
        if s.read_noise > 0 or s.shot_noise > 0:
            sigma = np.sqrt(s.read_noise**2 + s.shot_noise * np.clip(img, 0, None))
            img = img + sigma * self.rng.standard_normal(img.shape, dtype=np.float32)
        out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        if s.jpeg_quality:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(s.jpeg_quality)])
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return out
