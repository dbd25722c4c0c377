"""The named recordings: each case's camera, lens, start state, friction, look and length.

The cases come in sets (``Case.set``, ``cases_in``):

- ``tripod``: still cameras (a tripod), mp4v at a constant 30 fps, some with a whole-image shake;
- ``tuning``: hand-held phones (resting on the elbows, free-hand, one walk-around), from above
  (within 10 deg of vertical) and oblique (40 to 60 deg from vertical), H.264 at a phone's
  variable frame rate (nominal 30 or 60 fps, 3 % of the frames dropped), 1280x720, 8 s;
- ``held-out``: the same kinds of recording drawn with other seeds, other camera paths, other
  views and other start states;
- ``coverage-tuning`` and ``coverage-held-out``: still cameras from above and obliquely, 5 s at
  30 fps, in families (``Case.family``) of sticker size, key light, resolution and shutter; the
  fit's error bars are decided on the first set, the second is reported as it comes.

The held-out set is for measuring, never for tuning: no threshold, weight, prior or choice of
method may be set by looking at how it does on a held-out case, or the held-out numbers stop
meaning what they say. Tune on the tuning set alone; run the held-out set once the choices are
made, and report it as it comes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .camera_paths import (
    CameraPath,
    Still,
    aim_top,
    free_hand,
    orbit,
    resting_on_elbows,
    walk_around,
)
from .exposure import PhoneTiming
from .scene import KeyLight
from .video import CODEC, H264

TRIPOD, TUNING, HELD_OUT = "tripod", "tuning", "held-out"
# Still cameras in families of sticker size, light, resolution and shutter, for the coverage of
# the fit's error bars (experiments/coverage.py): the fit's choices are made on the first set
# alone, the second is reported as it comes. The third is a further held-out split in other
# families, for a method checked on the second (its recordings fitted once, the method fixed).
COVERAGE_TUNING, COVERAGE_HELD_OUT = "coverage-tuning", "coverage-held-out"
COVERAGE_CHECK = "coverage-check"
# The fourth, final split: rendered and fitted once, after the method was fixed on the others.
COVERAGE_FINAL = "coverage-final"
SETS = (
    TRIPOD, TUNING, HELD_OUT, COVERAGE_TUNING, COVERAGE_HELD_OUT, COVERAGE_CHECK, COVERAGE_FINAL
)  # fmt: skip


@dataclasses.dataclass
class Case:
    name: str
    description: str
    view: str  # top | oblique | front
    size: tuple  # (W, H)
    camera_path: CameraPath
    focal_px: float
    x0_deg: tuple  # alpha, beta, gamma, delta (deg)
    rates: tuple  # alpha_dot, beta_dot, gamma_dot, delta_dot (rad/s)
    turn_deg: float | None = None  # top views: the camera's turn about the vertical
    t_end: float = 7.0
    fps: float = 30.0
    damping: tuple = (0.0, 0.0)  # bearing, pivot (N m s)
    shake_px: float = 0.0
    glossy: bool = False
    subframes: tuple = (4, 8)  # (fewest, most) sub-frames per frame; see choose_subframes
    seed: int = 0
    wood: str = "oak"
    wall: str = "white"
    varnish: float = 0.0  # the table's mirror reflectance (a varnished top; costs a render pass)
    bitrate: int = 0  # 0: by resolution, codec and rate
    digits: int = 12
    set: str = TRIPOD  # one of SETS
    timing: PhoneTiming | None = None  # None: frame k at k / fps
    codec: str = CODEC  # CODEC (mp4v) or H264
    sticker_scale: float = 1.0  # the stickers' radii, as a multiple of the toy's (Toy.markers)
    light: KeyLight | None = None  # None: the lights drawn from the seed (scene._light_rig)
    shutter: float = 0.5  # the exposure, as a fraction of the frame interval
    opening: bool = False  # a frame's time marks its exposure's opening (else its middle)
    family: str = ""  # the coverage family (the coverage sets)

    @property
    def x0(self):
        return np.array([math.radians(a) for a in self.x0_deg] + list(self.rates))


def _cases():
    L = 0.044
    cases = [
        Case(
            "top_center_ccw",
            "straight down from 30 cm, pivot at the centre, ccw spin",
            "top",
            (1280, 720),
            Still(aim_top(0.30, 0.0, 0.0, 0.0, 0.9 * 1280, (1280, 720), (0, 0))),
            0.9 * 1280,
            (96, 5, 45, 0),
            (0, 0, 4.0, 400.0),
            turn_deg=0.0,
            seed=1,
            wood="oak",
        ),
        Case(
            "top_turned_cw",
            "4 deg off vertical, turned 137 deg, pivot off-centre, cw spin",
            "top",
            (640, 480),
            Still(aim_top(0.27, 4.0, 200.0, 137.0, 1.0 * 640, (640, 480), (-70, 40))),
            1.0 * 640,
            (30, 4, 10, 0),
            (0, 0, -5.0, -400.0),
            turn_deg=137.0,
            varnish=0.08,
            seed=2,
            wood="walnut",
            wall="beige",
        ),
        Case(
            "top_offcenter_wide",
            "8 deg off vertical, wide lens from 28 cm, pivot 23% of the width off-centre, shake",
            "top",
            (1280, 720),
            Still(aim_top(0.28, 8.0, 220.0, 250.0, 0.8 * 1280, (1280, 720), (300, -20), L)),
            0.8 * 1280,
            (-120, 8, 200, 30),
            (0, 0, 2.0, 300.0),
            turn_deg=250.0,
            shake_px=0.6,
            seed=3,
            wood="cherry",
        ),
        Case(
            "top_tele_fast",
            "2 deg off vertical, long lens from 35 cm, fastest cw spin, glossy stickers",
            "top",
            (640, 480),
            Still(aim_top(0.35, 2.0, 300.0, 75.0, 1.45 * 640, (640, 480), (30, 20))),
            1.45 * 640,
            (200, 3, -30, 0),
            (2.0, 0, 6.0, -480.0),
            turn_deg=75.0,
            glossy=True,
            seed=4,
            wood="maple",
            wall="grey",
        ),
        Case(
            "top_tilted10",
            "10 deg off vertical from 32 cm, turned 310 deg, beta0 10 deg",
            "top",
            (640, 480),
            Still(aim_top(0.32, 10.0, 130.0, 310.0, 1.1 * 640, (640, 480), (40, -30), L)),
            1.1 * 640,
            (0, 10, 90, 0),
            (0, 0, -3.0, 450.0),
            turn_deg=310.0,
            seed=5,
            wood="oak",
            wall="bluegrey",
        ),
        Case(
            "oblique_30",
            "30 deg below horizontal from 35 cm, slight roll",
            "oblique",
            (1280, 720),
            Still(orbit(0.35, 30.0, 200.0, (0.0, 0.0, L), roll_deg=3.0)),
            1.0 * 1280,
            (60, 6, 0, 0),
            (0, 0, 0.0, 350.0),
            seed=6,
            wood="walnut",
            wall="white",
        ),
        Case(
            "oblique_45_close",
            "45 deg below horizontal from 20 cm, wide lens, rolled -8 deg, pivot off-centre, shake",
            "oblique",
            (640, 480),
            Still(orbit(0.20, 45.0, -60.0, (-0.012, 0.018, 0.05), roll_deg=-8.0)),
            0.8 * 640,
            (150, 9, 120, 0),
            (0, 0, 3.0, -300.0),
            shake_px=0.8,
            varnish=0.08,
            seed=7,
            wood="cherry",
            wall="beige",
        ),
        Case(
            "oblique_58_far",
            "58 deg below horizontal from 55 cm, long lens, beta0 12 deg, glossy stickers",
            "oblique",
            (640, 480),
            Still(orbit(0.55, 58.0, 95.0, (0.0, 0.0, 0.035))),
            2.0 * 640,
            (-45, 12, 300, 0),
            (0, 0, -6.0, 480.0),
            glossy=True,
            seed=8,
            wood="oak",
            wall="grey",
        ),
        Case(
            "oblique_20_rolled",
            "20 deg below horizontal from 45 cm, rolled 12 deg, beta_dot0 != 0",
            "oblique",
            (640, 480),
            Still(orbit(0.45, 20.0, 330.0, (0.01, -0.01, 0.05), roll_deg=12.0)),
            1.4 * 640,
            (270, 7, 60, 0),
            (0, 0.3, -2.0, -450.0),
            seed=9,
            wood="maple",
            wall="bluegrey",
        ),
        Case(
            "front_level",
            "2 deg below horizontal from 40 cm, the camera near the table",
            "front",
            (1280, 720),
            Still(orbit(0.40, 2.0, 250.0, (0.0, 0.0, 0.045))),
            1.2 * 1280,
            (96, 4, 45, 0),
            (0, 0, 4.0, 400.0),
            seed=10,
            wood="oak",
            wall="white",
        ),
        Case(
            "front_low_close",
            "8 deg below horizontal from 18 cm, wide lens, rolled -4 deg, shake",
            "front",
            (640, 480),
            Still(orbit(0.18, 8.0, 20.0, (0.0, 0.0, 0.04), roll_deg=-4.0)),
            0.8 * 640,
            (10, 11, 250, 0),
            (0, 0, 5.0, -350.0),
            shake_px=0.5,
            varnish=0.08,
            seed=11,
            wood="walnut",
            wall="beige",
        ),
        Case(
            "friction_oblique",
            "40 deg below horizontal from 30 cm, bearing 2e-6 and pivot 2e-5 N m s, 10 s",
            "oblique",
            (640, 480),
            Still(orbit(0.30, 40.0, 135.0, (0.0, 0.0, 0.04))),
            1.0 * 640,
            (-90, 6, 0, 0),
            (0, 0, 1.0, 420.0),
            t_end=10.0,
            damping=(2e-6, 2e-5),
            seed=12,
            wood="cherry",
            wall="grey",
        ),
    ]
    return {c.name: c for c in cases + _handheld_cases() + _coverage_cases()}


def _phone(name, set_, description, view, path, focal_w, x0_deg, rates, seed, fps=30.0, **kw):
    """A hand-held phone's case: 1280x720, 8 s, H.264 at the phone's timing (seeded by ``seed``)."""
    return Case(
        name,
        description,
        view,
        (1280, 720),
        path,
        focal_w * 1280,
        x0_deg,
        rates,
        t_end=8.0,
        fps=fps,
        seed=seed,
        set=set_,
        timing=PhoneTiming(seed + 50),
        codec=H264,
        **kw,
    )


def _handheld_cases():
    """The tuning and held-out sets (hand seeds: the case's seed + 100)."""
    L = 0.044
    size = (1280, 720)
    return [
        _phone(
            "tune_top_elbows",
            TUNING,
            "from above, 3 deg off vertical at 30 cm, resting on the elbows, 30 fps",
            "top",
            resting_on_elbows(aim_top(0.30, 3.0, 40.0, 20.0, 1.0 * 1280, size, (-60, 30)), 201),
            1.0,
            (80, 6, 30, 0),
            (0, 0, 3.5, 420.0),
            101,
            turn_deg=20.0,
            wood="oak",
            wall="white",
        ),
        _phone(
            "tune_top_free_60",
            TUNING,
            "from above, 7 deg off vertical at 33 cm, free-hand, 60 fps",
            "top",
            free_hand(aim_top(0.33, 7.0, 160.0, 115.0, 1.1 * 1280, size, (90, -40), L), 202),
            1.1,
            (-30, 9, 150, 0),
            (0, 0, -4.0, -380.0),
            102,
            fps=60.0,
            turn_deg=115.0,
            wood="walnut",
            wall="beige",
        ),
        _phone(
            "tune_oblique45_elbows_60",
            TUNING,
            "45 deg from vertical at 32 cm, resting on the elbows, 60 fps",
            "oblique",
            resting_on_elbows(orbit(0.32, 45.0, 210.0, (0.0, 0.0, L)), 203),
            1.1,
            (140, 7, 60, 0),
            (0, 0, 2.5, 450.0),
            103,
            fps=60.0,
            wood="cherry",
            wall="grey",
        ),
        _phone(
            "tune_oblique55_free",
            TUNING,
            "55 deg from vertical at 36 cm, rolled 2 deg, free-hand, 30 fps",
            "oblique",
            free_hand(orbit(0.36, 35.0, 300.0, (0.005, -0.01, 0.045), roll_deg=2.0), 204),
            1.25,
            (10, 10, 270, 0),
            (0, 0.2, -3.0, 400.0),
            104,
            wood="maple",
            wall="bluegrey",
        ),
        _phone(
            "tune_oblique60_elbows",
            TUNING,
            "60 deg from vertical at 40 cm, resting on the elbows, varnished table, 30 fps",
            "oblique",
            resting_on_elbows(orbit(0.40, 30.0, 80.0, (0.0, 0.0, 0.04)), 205),
            1.3,
            (-100, 5, 0, 0),
            (0, 0, 5.0, -470.0),
            105,
            varnish=0.08,
            wood="oak",
            wall="beige",
        ),
        _phone(
            "tune_walk_oblique50",
            TUNING,
            "a walk of 25 deg round the toy, 50 deg from vertical at 34 cm, free-hand, 30 fps",
            "oblique",
            walk_around((0.0, 0.0, L), 0.34, 40.0, 150.0, 25.0, 206),
            1.1,
            (60, 8, 90, 0),
            (0, 0, 3.0, 430.0),
            106,
            wood="walnut",
            wall="white",
        ),
        _phone(
            "held_top_elbows_60",
            HELD_OUT,
            "from above, 5 deg off vertical at 28 cm, resting on the elbows, 60 fps",
            "top",
            resting_on_elbows(aim_top(0.28, 5.0, 280.0, 220.0, 0.95 * 1280, size, (40, 20)), 401),
            0.95,
            (170, 5, -60, 0),
            (0, 0, -3.0, 410.0),
            301,
            fps=60.0,
            turn_deg=220.0,
            wood="maple",
            wall="grey",
        ),
        _phone(
            "held_top_free",
            HELD_OUT,
            "from above, 9 deg off vertical at 31 cm, free-hand, glossy stickers, 30 fps",
            "top",
            free_hand(aim_top(0.31, 9.0, 20.0, 340.0, 1.05 * 1280, size, (-100, -20), L), 402),
            1.05,
            (-150, 8, 10, 0),
            (0, 0, 4.5, -440.0),
            302,
            turn_deg=340.0,
            glossy=True,
            wood="cherry",
            wall="white",
        ),
        _phone(
            "held_oblique42_free_60",
            HELD_OUT,
            "42 deg from vertical at 30 cm, rolled -3 deg, free-hand, 60 fps",
            "oblique",
            free_hand(orbit(0.30, 48.0, 20.0, (0.01, 0.005, 0.045), roll_deg=-3.0), 403),
            1.0,
            (30, 11, 200, 0),
            (0, 0, -2.0, 360.0),
            303,
            fps=60.0,
            wood="oak",
            wall="bluegrey",
        ),
        _phone(
            "held_oblique52_elbows",
            HELD_OUT,
            "52 deg from vertical at 38 cm, resting on the elbows, varnished table, 30 fps",
            "oblique",
            resting_on_elbows(orbit(0.38, 38.0, 250.0, (0.0, 0.0, 0.04)), 404),
            1.2,
            (-60, 6, 120, 0),
            (0, -0.2, 3.5, -420.0),
            304,
            varnish=0.08,
            wood="walnut",
            wall="grey",
        ),
        _phone(
            "held_oblique58_free",
            HELD_OUT,
            "58 deg from vertical at 42 cm, rolled 4 deg, free-hand, 30 fps",
            "oblique",
            free_hand(orbit(0.42, 32.0, 120.0, (0.0, 0.0, 0.045), roll_deg=4.0), 405),
            1.35,
            (100, 9, 300, 0),
            (0, 0, -4.0, 470.0),
            305,
            wood="maple",
            wall="beige",
        ),
        _phone(
            "held_walk_oblique45_60",
            HELD_OUT,
            "a walk of 18 deg round the toy (the other way), 45 deg from vertical at 32 cm, "
            "free-hand, 60 fps",
            "oblique",
            walk_around((0.0, 0.0, 0.04), 0.32, 45.0, 330.0, -18.0, 406),
            1.05,
            (-120, 7, 45, 0),
            (0, 0, 2.0, -400.0),
            306,
            fps=60.0,
            wood="cherry",
            wall="white",
        ),
    ]


def _still(name, set_, family, description, view, size, focal_w, pose, x0_deg, rates, seed, **kw):
    """A coverage family's still camera: 5 s at 30 fps; ``pose`` is ``aim_top``'s or ``orbit``'s
    arguments after the size-dependent ones (a top view's: distance, tilt, tilt azimuth, turn,
    pivot offset; an oblique's: distance, elevation, azimuth, look-at point, roll)."""
    W, H = size
    if view == "top":
        distance, tilt, tilt_az, turn, offset = pose
        path = Still(aim_top(distance, tilt, tilt_az, turn, focal_w * W, size, offset))
        kw.setdefault("turn_deg", turn)
    else:
        distance, elevation, azimuth, look, roll = pose
        path = Still(orbit(distance, elevation, azimuth, look, roll_deg=roll))
    return Case(
        name, description, view, size, path, focal_w * W, x0_deg, rates,
        t_end=5.0, seed=seed, set=set_, family=family, **kw,
    )  # fmt: skip


def _coverage_cases():
    """The coverage families (their seeds from 500): sticker size, light, resolution and shutter
    varied across families, the view and the start state within one."""
    T, H, C, F = COVERAGE_TUNING, COVERAGE_HELD_OUT, COVERAGE_CHECK, COVERAGE_FINAL
    hd, vga, full_hd, qhd = (1280, 720), (640, 480), (1920, 1080), (960, 540)
    look = (0.0, 0.0, 0.04)
    soft = KeyLight(60.0, 65.0, diffuse=0.5, fill=0.35, ambient=0.3)
    hard_high = KeyLight(200.0, 55.0, diffuse=0.85, ambient=0.08)
    hard_low = KeyLight(320.0, 28.0, diffuse=0.9, ambient=0.06)
    side = KeyLight(110.0, 40.0, diffuse=0.8, fill=0.12, ambient=0.12, shadows=False)
    warm = KeyLight(20.0, 40.0, diffuse=0.7, fill=0.25, ambient=0.2)
    overhead = KeyLight(280.0, 75.0, diffuse=0.9, ambient=0.07)
    side_low = KeyLight(160.0, 30.0, diffuse=0.85, fill=0.08, ambient=0.1)
    window = KeyLight(240.0, 35.0, diffuse=0.75, fill=0.2, ambient=0.15)
    hard_side = KeyLight(70.0, 35.0, diffuse=0.9, ambient=0.05)
    dim = KeyLight(300.0, 60.0, diffuse=0.45, fill=0.15, ambient=0.12)
    # fmt: off
    return [
        # tuning: small stickers in soft light; the drawn lights, full size; a hard high key
        # light, the shutter opening at the frame's time; 480p, large stickers, a short shutter
        _still("cov_small_soft_top", T, "small-soft", "stickers 0.5x (10-16 px), soft light",
               "top", hd, 0.9, (0.30, 5.0, 30.0, 40.0, (40, -20)), (20, 6, 0, 0),
               (0, 0, 3.5, 420.0), 501, sticker_scale=0.5, light=soft, wood="oak"),
        _still("cov_small_soft_oblique", T, "small-soft", "stickers 0.5x, soft light, 50 deg "
               "from vertical", "oblique", hd, 1.1, (0.34, 40.0, 120.0, look, 2.0),
               (-60, 8, 0, 0), (0, 0, -4.0, -380.0), 502, sticker_scale=0.5, light=soft,
               wood="walnut", wall="beige"),
        _still("cov_hardkey_opening_top", T, "hardkey-opening", "a hard key light 55 deg up "
               "with shadows, 1/60 s opening at the frame's time", "top", hd, 1.0,
               (0.31, 7.0, 250.0, 160.0, (-50, 30)), (100, 5, 0, 0), (0, 0, -3.0, 440.0), 503,
               light=hard_high, opening=True, wood="cherry", wall="grey"),
        _still("cov_hardkey_opening_oblique", T, "hardkey-opening", "a hard key light 55 deg up "
               "with shadows, 1/60 s opening, 45 deg from vertical", "oblique", hd, 1.05,
               (0.32, 45.0, 300.0, look, -3.0), (40, 7, 0, 0), (0, 0, 4.5, -400.0), 504,
               light=hard_high, opening=True, wood="maple", wall="white"),
        _still("cov_vga_large_short_top", T, "vga-large-short", "640x480, stickers 1.4x, a 1/120 "
               "s shutter", "top", vga, 1.0, (0.29, 4.0, 90.0, 300.0, (30, 20)), (-150, 9, 0, 0),
               (0, 0, 5.0, 360.0), 505, sticker_scale=1.4, shutter=0.25, wood="walnut",
               wall="bluegrey"),
        _still("cov_vga_large_short_oblique", T, "vga-large-short", "640x480, stickers 1.4x, a "
               "1/120 s shutter, 55 deg from vertical", "oblique", vga, 1.2,
               (0.36, 35.0, 200.0, look, 4.0), (150, 6, 0, 0), (0, 0, -2.5, -460.0), 506,
               sticker_scale=1.4, shutter=0.25, wood="oak", wall="beige"),
        # held out: large stickers in a low hard light, the shutter opening at the frame's time
        # (the recordings); 1080p, a full-frame shutter in a side light; 480p, stickers
        # at 0.35x in soft light, a short shutter opening at the frame's time (so small that
        # both are hidden, inside the tip's ball and the ring's torus: no sticker is seen)
        _still("held_large_lowkey_opening_top", H, "large-lowkey-opening", "stickers 1.3x (26-43 "
               "px), a hard key light 28 deg up with shadows, 1/60 s opening", "top", hd, 0.95,
               (0.30, 6.0, 140.0, 70.0, (60, 10)), (-30, 7, 0, 0), (0, 0, 4.0, 410.0), 511,
               sticker_scale=1.3, light=hard_low, opening=True, wood="oak", wall="white"),
        _still("held_large_lowkey_opening_oblique", H, "large-lowkey-opening", "stickers 1.3x, a "
               "hard key light 28 deg up, 1/60 s opening, 48 deg from vertical", "oblique", hd,
               1.0, (0.33, 42.0, 30.0, look, 0.0), (80, 5, 0, 0), (0, 0, -3.5, 430.0), 512,
               sticker_scale=1.3, light=hard_low, opening=True, wood="cherry", wall="grey"),
        _still("held_large_lowkey_opening_top_cw", H, "large-lowkey-opening", "stickers 1.3x, a "
               "hard key light 28 deg up, 1/60 s opening, cw", "top", hd, 1.0,
               (0.32, 3.0, 10.0, 210.0, (-30, -40)), (170, 8, 0, 0), (0, 0, 2.0, -450.0), 513,
               sticker_scale=1.3, light=hard_low, opening=True, wood="walnut", wall="beige"),
        _still("held_fullhd_full_side_top", H, "fullhd-fullshutter-sidelight", "1920x1080, a full "
               "1/30 s shutter, a side light without shadows", "top", full_hd, 0.85,
               (0.33, 8.0, 300.0, 20.0, (-80, 40)), (60, 6, 0, 0), (0, 0, -4.5, -420.0), 514,
               shutter=1.0, light=side, wood="maple", wall="bluegrey"),
        _still("held_fullhd_full_side_oblique", H, "fullhd-fullshutter-sidelight", "1920x1080, a "
               "full 1/30 s shutter, a side light, 40 deg from vertical", "oblique", full_hd, 0.95,
               (0.31, 50.0, 160.0, look, 1.0), (-100, 9, 0, 0), (0, 0, 3.0, 390.0), 515,
               shutter=1.0, light=side, wood="oak", wall="white"),
        _still("held_vga_tiny_opening_top", H, "vga-tiny-opening", "640x480, stickers 0.35x "
               "(hidden in the toy), soft light, 1/120 s opening", "top", vga, 1.0,
               (0.28, 5.0, 200.0, 120.0, (-20, 10)), (-80, 6, 0, 0), (0, 0, -3.0, 430.0), 516,
               sticker_scale=0.35, light=soft, shutter=0.25, opening=True, wood="cherry",
               wall="white"),
        _still("held_vga_tiny_opening_oblique", H, "vga-tiny-opening", "640x480, stickers 0.35x, "
               "soft light, 1/120 s opening, 50 deg from vertical", "oblique", vga, 1.1,
               (0.30, 40.0, 250.0, look, -2.0), (10, 7, 0, 0), (0, 0, 4.0, -400.0), 517,
               sticker_scale=0.35, light=soft, shutter=0.25, opening=True, wood="walnut",
               wall="grey"),
        # the check: 960x540 with mid-size stickers in a warm key light, 1/60 s at the middle;
        # 1080p, a hard overhead light, 1/90 s opening, pushed at the release; 720p, large
        # stickers in a shadowed side light, a full 1/30 s shutter opening at the frame's time
        _still("check_qhd_mid_warm_top", C, "qhd-mid-warm", "960x540, stickers 0.75x, a key light "
               "40 deg up with a fill, 1/60 s", "top", qhd, 0.95,
               (0.30, 4.0, 60.0, 250.0, (25, -30)), (-120, 6, 0, 0), (0, 0, 3.8, 400.0), 521,
               sticker_scale=0.75, light=warm, wood="maple", wall="beige"),
        _still("check_qhd_mid_warm_oblique", C, "qhd-mid-warm", "960x540, stickers 0.75x, a key "
               "light 40 deg up with a fill, 1/60 s, 38 deg from vertical", "oblique", qhd, 1.0,
               (0.32, 52.0, 80.0, look, -1.5), (20, 8, 0, 0), (0, 0, -3.2, -440.0), 522,
               sticker_scale=0.75, light=warm, wood="oak", wall="grey"),
        _still("check_fullhd_overhead_opening_top", C, "fullhd-overhead-opening", "1920x1080, a "
               "hard light 75 deg up, 1/90 s opening, pushed", "top", full_hd, 0.9,
               (0.31, 5.0, 330.0, 100.0, (-40, -25)), (45, 5, 0, 0), (1.5, 0, 5.5, -380.0), 523,
               shutter=1 / 3, light=overhead, opening=True, wood="walnut", wall="white"),
        _still("check_fullhd_overhead_opening_oblique", C, "fullhd-overhead-opening", "1920x1080, "
               "a hard light 75 deg up, 1/90 s opening, pushed, 46 deg from vertical", "oblique",
               full_hd, 1.05, (0.33, 44.0, 220.0, look, 2.5), (-150, 7, 0, 0),
               (-1.2, 0, -2.8, 420.0), 524, shutter=1 / 3, light=overhead, opening=True,
               wood="cherry", wall="bluegrey"),
        _still("check_large_side_full_opening_top", C, "large-side-full-opening", "stickers 1.5x, "
               "a side light 30 deg up with shadows, a full 1/30 s shutter opening", "top", hd,
               1.0, (0.30, 7.0, 170.0, 330.0, (10, 35)), (90, 9, 0, 0), (0, 0, -5.0, 370.0), 525,
               sticker_scale=1.5, shutter=1.0, light=side_low, opening=True, wood="oak",
               wall="white"),
        _still("check_large_side_full_opening_oblique", C, "large-side-full-opening", "stickers "
               "1.5x, a side light 30 deg up with shadows, a full 1/30 s shutter opening, 55 deg "
               "from vertical", "oblique", hd, 1.1, (0.35, 35.0, 340.0, look, -3.0),
               (130, 6, 0, 0), (0, 0, 4.2, -410.0), 526, sticker_scale=1.5, shutter=1.0,
               light=side_low, opening=True, wood="maple", wall="beige"),
        # the final split: 1080p from 50 cm, stickers 0.8x in a window light, 1/120 s at the
        # middle; 720p, a hard side light with shadows, 1/45 s opening; 480p, a dim room, a full
        # 1/30 s at the middle; 960x540 from far, 1/60 s opening, pushed at the release; 480p
        # from far, stickers of 5-9 px. (Stickers below 0.75x are smaller than the ball the
        # tip's sits on, and hidden inside it, as the ring's is inside its torus: small stickers
        # in pixels come from a camera farther off.)
        _still("final_fullhd_far_window_top", F, "fullhd-far-window", "1920x1080 from 50 cm, "
               "stickers 0.8x, a window light 35 deg up with a fill, 1/120 s", "top", full_hd,
               0.9, (0.50, 6.0, 80.0, 190.0, (50, -35)), (130, 7, 0, 0), (0, 0, -4.2, 410.0),
               531, sticker_scale=0.8, shutter=0.25, light=window, wood="cherry", wall="white"),
        _still("final_fullhd_far_window_oblique", F, "fullhd-far-window", "1920x1080 from 55 "
               "cm, stickers 0.8x, a window light, 1/120 s, 42 deg from vertical", "oblique",
               full_hd, 1.0, (0.55, 48.0, 280.0, look, 1.5), (-40, 6, 0, 0), (0, 0, 3.6, -390.0),
               532, sticker_scale=0.8, shutter=0.25, light=window, wood="oak", wall="beige"),
        _still("final_hd_hardside_opening_top", F, "hd-hardside-opening", "a hard side light 35 "
               "deg up with shadows, 1/45 s opening", "top", hd, 0.95,
               (0.30, 5.0, 160.0, 280.0, (-60, 25)), (-160, 8, 0, 0), (0, 0, 4.4, -420.0), 533,
               sticker_scale=0.9, shutter=2 / 3, light=hard_side, opening=True, wood="maple",
               wall="grey"),
        _still("final_hd_hardside_opening_oblique", F, "hd-hardside-opening", "a hard side light "
               "35 deg up, 1/45 s opening, 50 deg from vertical", "oblique", hd, 1.1,
               (0.34, 40.0, 60.0, look, -2.0), (70, 5, 0, 0), (0, 0, -3.8, 440.0), 534,
               sticker_scale=0.9, shutter=2 / 3, light=hard_side, opening=True, wood="walnut",
               wall="white"),
        _still("final_vga_dim_full_top", F, "vga-dim-full", "640x480, a dim room, a full 1/30 s "
               "shutter", "top", vga, 1.0, (0.29, 3.0, 300.0, 60.0, (15, -25)), (10, 6, 0, 0),
               (0, 0, 3.2, 380.0), 535, shutter=1.0, light=dim, wood="oak", wall="bluegrey"),
        _still("final_vga_dim_full_oblique", F, "vga-dim-full", "640x480, a dim room, a full 1/30 "
               "s shutter, 45 deg from vertical", "oblique", vga, 1.15,
               (0.32, 45.0, 190.0, look, 3.0), (-110, 9, 0, 0), (0, 0, -4.6, -400.0), 536,
               shutter=1.0, light=dim, wood="cherry", wall="beige"),
        _still("final_qhd_far_opening_top", F, "qhd-far-opening-pushed", "960x540 from 42 "
               "cm, stickers 0.8x, the drawn lights, 1/60 s opening, pushed", "top", qhd, 1.0,
               (0.42, 4.0, 20.0, 120.0, (-30, 15)), (-70, 6, 0, 0), (-1.8, 0, 4.8, 430.0), 537,
               sticker_scale=0.8, opening=True, wood="walnut", wall="white"),
        _still("final_qhd_far_opening_oblique", F, "qhd-far-opening-pushed", "960x540 from "
               "48 cm, stickers 0.8x, the drawn lights, 1/60 s opening, pushed, 40 deg from "
               "vertical", "oblique", qhd, 1.05, (0.48, 50.0, 100.0, look, -1.0), (160, 7, 0, 0),
               (1.4, 0, -3.4, 410.0), 538, sticker_scale=0.8, opening=True, wood="maple",
               wall="grey"),
        _still("final_vga_far_tiny_top", F, "vga-far-tiny", "640x480 from 55 cm, stickers 0.8x "
               "(5-9 px), a key light 40 deg up with a fill, 1/60 s", "top", vga, 1.0,
               (0.55, 5.0, 240.0, 330.0, (20, 15)), (60, 7, 0, 0), (0, 0, -3.6, -430.0), 539,
               sticker_scale=0.8, light=warm, wood="oak", wall="white"),
        _still("final_vga_far_tiny_oblique", F, "vga-far-tiny", "640x480 from 60 cm, stickers "
               "0.8x, a key light 40 deg up with a fill, 1/60 s, 45 deg from vertical", "oblique",
               vga, 1.1, (0.60, 45.0, 20.0, look, 2.0), (-20, 8, 0, 0), (0, 0, 4.1, 400.0), 540,
               sticker_scale=0.8, light=warm, wood="walnut", wall="grey"),
    ]
    # fmt: on


def cases_in(name: str) -> list[Case]:
    """The cases of set ``name`` (one of SETS), in their order."""
    return [c for c in CASES.values() if c.set == name]


def test_clip_case():
    # 6 deg off vertical, turned 30 deg, pivot ~60 px off the image centre (640x480 at 30 fps).
    return Case(
        "mujoco_top_tilted",
        "unit-test clip: top-like camera 6 deg off vertical, turned 30 deg, pivot off-centre",
        "top",
        (640, 480),
        Still(aim_top(0.30, 6.0, 250.0, 30.0, 640.0, (640, 480), (-50, 33))),
        1.0 * 640,
        (96, 5, 45, 0),
        (0, 0, 4.0, 400.0),
        turn_deg=30.0,
        t_end=4.0,
        seed=21,
        wood="oak",
        wall="white",
        bitrate=700_000,
        digits=9,
    )


CASES = _cases()
