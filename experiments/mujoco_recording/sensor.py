"""The camera's sensor: the average of a frame's sub-frames in, the frame's 8-bit picture out.

The sub-frames are averaged in linear light; then come a slight gain and vignetting, the gamma,
the image shake (a whole-image sub-pixel shift) and sensor noise (Gaussian read noise + shot noise,
in DN of the gamma-encoded picture).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

GAMMA = 2.2
SRGB_TO_LINEAR = ((np.arange(256) / 255.0) ** GAMMA).astype(np.float32)


def to_linear(rgb):
    """Linear light (float32, 0 .. 1) of an 8-bit picture."""
    return cv2.LUT(rgb, SRGB_TO_LINEAR)


@dataclasses.dataclass
class Sensor:
    """One recording's sensor: its gain, vignetting and noise, drawn once (``draw``)."""

    size: tuple  # (W, H)
    gain: float
    read_noise_dn: float
    shot_noise_var_per_dn: float  # variance per DN of signal
    vignette: float
    shade: np.ndarray = dataclasses.field(init=False, repr=False)  # (H, W, 3) gain x vignetting
    noise: np.ndarray = dataclasses.field(init=False, repr=False)  # (H, W, 3) buffer

    @classmethod
    def draw(cls, rng, size) -> Sensor:
        """A sensor for pictures of ``size`` (W, H), its numbers drawn from ``rng``."""
        gain = float(rng.uniform(0.92, 1.12))
        read_sigma = float(rng.uniform(1.2, 2.4))
        shot_k = float(rng.uniform(0.15, 0.35))
        vignette = float(rng.uniform(0.08, 0.22))
        return cls(size, gain, read_sigma, shot_k, vignette)

    def __post_init__(self):
        W, H = self.size
        gain, vignette = self.gain, self.vignette
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - (W - 1) / 2) ** 2 + (yy - (H - 1) / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        shade = (gain * (1 - vignette * r2))[..., None].astype(np.float32)
        self.shade = np.repeat(shade, 3, axis=2).astype(np.float32)
        self.noise = np.empty((H, W, 3), np.float32)

    def develop(self, linear_sum, count, shift=None):
        """The BGR uint8 frame of ``count`` sub-frames summed in linear light, moved by ``shift``.

        The noise comes from OpenCV's generator (``cv2.randn``): seed it (``cv2.setRNGSeed``)
        before a recording's first frame.
        """
        W, H = self.size
        acc = cv2.multiply(linear_sum, self.shade, scale=1.0 / count)
        np.clip(acc, 0.0, 1.0, out=acc)
        img = cv2.pow(acc, 1 / GAMMA) * np.float32(255.0)  # gamma-encoded again
        if shift is not None:
            M = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
            img = cv2.warpAffine(
                img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
            )
        read_sigma, shot_k = self.read_noise_dn, self.shot_noise_var_per_dn
        sigma = cv2.sqrt(img * np.float32(shot_k) + np.float32(read_sigma**2))
        cv2.randn(self.noise, 0.0, 1.0)
        img += sigma * self.noise + np.float32(0.5)
        np.clip(img, 0.0, 255.0, out=img)
        rgb = img.astype(np.uint8)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)

    def settings(self) -> dict:
        """The sensor as the truth file records it."""
        return {
            "gain": self.gain,
            "vignette": self.vignette,
            "read_noise_dn": self.read_noise_dn,
            "shot_noise_var_per_dn": self.shot_noise_var_per_dn,
            "gamma": GAMMA,
        }
