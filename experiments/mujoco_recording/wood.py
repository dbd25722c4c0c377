"""A generated wood-plank texture for the table, and the woods it imitates."""

from __future__ import annotations

import numpy as np


def wood_texture(rng, palette, size=2048, boards=4):
    """A tileable wood-plank texture, RGB uint8 (grain along x, ``boards`` planks across y)."""
    n = size
    kx = np.fft.fftfreq(n) * n
    KY, KX = np.meshgrid(kx, kx, indexing="ij")

    def noise(cx, cy):
        spec = np.fft.fft2(rng.standard_normal((n, n)))
        field = np.real(np.fft.ifft2(spec * np.exp(-((KX / cx) ** 2) - (KY / cy) ** 2)))
        return (field - field.mean()) / field.std()

    warp, wiggle, streaks = noise(2.0, 4.0), noise(10.0, 25.0), noise(3.0, 400.0)
    fine = noise(12.0, 900.0)  # thin fibres along the grain
    y = (np.arange(n) / n)[:, None]
    board = np.floor(y * boards).astype(int) % boards
    offsets = rng.uniform(0, 10, boards)[board]
    density = rng.uniform(9, 16, boards)[board]  # growth rings per board width
    phase = density * boards * (y + 0.35 * (warp * 0.04 + wiggle * 0.004)) + offsets
    rings = (0.5 + 0.5 * np.cos(2 * np.pi * phase)) ** 4
    light, dark = np.array(palette[0], float), np.array(palette[1], float)
    mix = np.clip(0.55 * rings + 0.12 * streaks + 0.07 * fine + 0.08 * wiggle + 0.3, 0, 1)
    img = light * (1 - mix[..., None]) + dark * mix[..., None]
    img *= (1 + 0.06 * rng.uniform(-1, 1, boards)[board])[..., None]  # boards differ in tone
    seam = np.abs(((y * boards) % 1.0) - 0.5) > 0.5 - 1.2 / (n / boards)
    img[np.broadcast_to(seam, (n, n))] *= 0.45
    img += rng.normal(0, 3.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


WOODS = {  # (light, dark) RGB
    "oak": ((196, 150, 98), (128, 84, 46)),
    "walnut": ((122, 84, 56), (62, 40, 26)),
    "cherry": ((176, 104, 70), (110, 56, 34)),
    "maple": ((222, 190, 146), (170, 130, 86)),
}
