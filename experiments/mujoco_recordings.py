"""Independent test recordings: MuJoCo's physics and MuJoCo's OpenGL renderer, truth kept apart.

Videos of the toy gyroscope made without any of gyrofit's own drawing or vision code, so that
gyrofit's extractor and fit can be tried on pictures gyrofit did not draw. Only the toy's numbers
come from gyrofit (``gyrofit.load_params()``: masses, inertias, L, g and ``params.geometry``);
``--check`` also runs ``gyrofit.simulate`` once, to compare the physics.

Physics: the model of ``experiments/bench_simulate.py`` (a ball joint at the pivot O for the frame
{3}, a hinge about z3 at G = (0, 0, L) for the rotor {4}, RK4, contacts and constraints off), with
optional viscous friction (hinge damping = bearing, ball-joint damping = pivot). Visual geoms carry
no mass (``inertiafromgeom="false"``, explicit inertials). Steps of at most 1e-4 s land exactly on
every sub-frame time; times before 0 (the first frame's exposure) are reached by time reversal
(velocities and damping negated). The study's angles are read from MuJoCo's frame quaternion here
(R = Rz(alpha) Rx(beta) Rz(gamma)), alpha and gamma unwrapped on the dense sub-frame grid; delta is
the hinge angle (continuous).

Look: a brass spoked rotor, a chrome frame (horizontal and vertical rings, rod, knobs, struts), a
tower pedestal, a wooden table (wood grain generated with NumPy, tileable), walls, a headlight and
one or two lights whose places and colours vary per case, shadows. Markers as a lab sticks them:
``tip`` (magenta ball on the top knob, {3} (0, 0, h_rod), radius 1.35 R_sph) and ``ring`` (green
ball on the horizontal ring, {3} (0, R_maj_H_tor, L), radius 2.5 R_min_H_tor), their colours a few
degrees of hue and some saturation off the pure ones, some glossy.

Recording: frame k shows t = k / fps, the exposure (half the frame interval) centred on it: S
sub-frames averaged in linear light, each with a mean-zero sub-pixel jitter of the principal point
(anti-aliasing without MSAA, which software OpenGL makes slow) and translucent copies of the
spokes spread over the rotor's turn during the sub-frame (a smooth spin blur); then a slight gain,
vignetting, an optional smooth handheld shake (whole-image sub-pixel shift, recorded), sensor
noise (Gaussian read noise + shot noise), mp4v.

Camera convention (OpenCV): ``x_cam = R x_world + t`` (x right, y down, z forward),
``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``, square pixels, pixel centres at integers. The MJCF
camera is given by ``focalpixel``, ``resolution``, ``sensorsize`` and a zero ``principalpixel``:
MuJoCo then renders a symmetric frustum whose axis meets the image at its geometric centre, which
in OpenCV's pixel coordinates is (cx, cy) = ((W - 1) / 2, (H - 1) / 2). ``--check`` verifies it:
the stickers' silhouettes (segmentation render) land on the truth camera's projections to ~0.1 px.

Outputs per case: ``NAME.mp4`` and ``NAME.truth.json`` (never ``NAME.json``, which gyrofit would
read as a camera sidecar).

    python experiments/mujoco_recordings.py --out experiments/out/independent [--cases A,B]
        [--check] [--check-only] [--list] [--t-end 7] [--fps 30] [--frames-png]
    python experiments/mujoco_recordings.py --test-clip     # tests/data/mujoco_top_tilted.*

PNG frames (``--frames-png``, and the plain frames of ``--check-only``) always go to ``--out``.
"""

from __future__ import annotations

import argparse
import colorsys
import dataclasses
import json
import math
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import gyrofit  # noqa: E402
from gyrofit._constants import STATE_NAMES  # noqa: E402  (the truth file's column names)

REPO = pathlib.Path(__file__).resolve().parent.parent
PIXEL_PITCH_M = 1e-5  # the MJCF camera's nominal pixel size (only focal / pitch matters)
SPOKE_COPIES = 4  # translucent copies of each spoke per sub-frame: the spinning rotor's blur
MAX_STEP_S = 1e-4  # RK4 step bound: ~20 steps per rotor turn at 480 rad/s
PIVOT_HEIGHT_M = 0.045  # the pedestal puts O this far above the table
TEST_CLIP = REPO / "tests" / "data" / "mujoco_top_tilted"


# --------------------------------------------------------------------------------------------
# Rotations (written here on purpose: nothing of gyrofit's rotation helpers is used).


def quat_mul(p, q):
    """Hamilton product of (w, x, y, z) quaternions."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_from_euler(alpha, beta, gamma):
    """Unit quaternion of Rz(alpha) Rx(beta) Rz(gamma)."""
    qz = lambda a: np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])  # noqa: E731
    qx = np.array([math.cos(beta / 2), math.sin(beta / 2), 0.0, 0.0])
    return quat_mul(quat_mul(qz(alpha), qx), qz(gamma))


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of (..., 4) quaternions (w, x, y, z), normalised first."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def euler_from_matrix(R):
    """(alpha, beta, gamma) of R = Rz(alpha) Rx(beta) Rz(gamma), each wrapped to (-pi, pi]."""
    alpha = np.arctan2(R[..., 0, 2], -R[..., 1, 2])
    beta = np.arctan2(np.hypot(R[..., 0, 2], R[..., 1, 2]), R[..., 2, 2])
    gamma = np.arctan2(R[..., 2, 0], R[..., 2, 1])
    return alpha, beta, gamma


def euler_matrix(alpha, beta, gamma):
    ca, sa, cb, sb, cg, sg = (f(v) for v in (alpha, beta, gamma) for f in (math.cos, math.sin))
    rz = lambda c, s: np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # noqa: E731
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]])
    return rz(ca, sa) @ rx @ rz(cg, sg)


def body_rates(beta, gamma, alpha_dot, beta_dot, gamma_dot):
    """The frame's angular velocity in {3} from the Euler rates."""
    sb, cb, sg, cg = math.sin(beta), math.cos(beta), math.sin(gamma), math.cos(gamma)
    return np.array(
        [
            alpha_dot * sb * sg + beta_dot * cg,
            alpha_dot * sb * cg - beta_dot * sg,
            alpha_dot * cb + gamma_dot,
        ]
    )


def euler_rates(beta, gamma, omega):
    """(alpha_dot, beta_dot, gamma_dot) from the body rates omega (..., 3) in {3}; beta > 0."""
    w0, w1, w2 = np.moveaxis(np.asarray(omega), -1, 0)
    sg, cg = np.sin(gamma), np.cos(gamma)
    alpha_dot = (w0 * sg + w1 * cg) / np.sin(beta)
    beta_dot = w0 * cg - w1 * sg
    gamma_dot = w2 - alpha_dot * np.cos(beta)
    return alpha_dot, beta_dot, gamma_dot


# --------------------------------------------------------------------------------------------
# The toy: numbers from gyrofit.load_params(), everything else drawn here.


@dataclasses.dataclass(frozen=True)
class Toy:
    m_frame: float
    m_rotor: float
    I_frame: tuple
    I_rotor: tuple
    L: float
    g: float
    r_rot: float
    R_maj_rotor: float
    R_min_rotor: float
    h_rod: float
    R_sph: float
    R_maj_v_tor: float
    R_maj_H_tor: float
    R_min_v_tor: float
    R_min_H_tor: float
    params: dict

    @classmethod
    def load(cls) -> Toy:
        p = gyrofit.load_params()
        geo = p.geometry
        f = lambda v: float(np.asarray(v))  # noqa: E731
        return cls(
            m_frame=f(p.m_frame),
            m_rotor=f(p.m_rotor),
            I_frame=tuple(float(v) for v in np.asarray(p.I_frame)),
            I_rotor=tuple(float(v) for v in np.asarray(p.I_rotor)),
            L=f(p.L),
            g=f(p.g),
            r_rot=f(geo.r_rot),
            R_maj_rotor=f(geo.R_maj_rotor),
            R_min_rotor=f(geo.R_min_rotor),
            h_rod=f(geo.h_rod),
            R_sph=f(geo.R_sph),
            R_maj_v_tor=f(geo.R_maj_v_tor),
            R_maj_H_tor=f(geo.R_maj_H_tor),
            R_min_v_tor=f(geo.R_min_v_tor),
            R_min_H_tor=f(geo.R_min_H_tor),
            params=p.as_dict() if hasattr(p, "as_dict") else {},
        )

    def markers(self):
        """Body {3} positions and radii of the stickers (gyrofit's documented default layout)."""
        return {
            "tip": ((0.0, 0.0, self.h_rod), 1.35 * self.R_sph),
            "ring": ((0.0, self.R_maj_H_tor, self.L), 2.5 * self.R_min_H_tor),
        }

    def outline_points(self):
        """Points on the toy's outside in {3} (rotor included: it is symmetric about z3)."""
        u = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        c, s = np.cos(u), np.sin(u)
        pts = []
        rh = self.R_maj_H_tor + self.R_min_H_tor
        pts.append(np.stack([rh * c, rh * s, np.full_like(u, self.L)], -1))
        rv = self.R_maj_v_tor + self.R_min_v_tor
        pts.append(np.stack([rv * c, 0 * u, self.L + rv * s], -1))
        rr = self.R_maj_rotor + self.R_min_rotor
        for dz in (-self.R_min_rotor, self.R_min_rotor):
            pts.append(np.stack([rr * c, rr * s, np.full_like(u, self.L + dz)], -1))
        for pos, radius in self.markers().values():  # a great circle and the poles of each ball
            pts.append(np.asarray(pos) + radius * np.stack([c, s, 0 * u], -1))
            pts.append(np.asarray(pos)[None] + radius * np.array([[0, 0, 1.0], [0, 0, -1.0]]))
        return np.concatenate(pts)


def torus_mesh(major, minor, n_u, n_v):
    """(vertices, normals, faces) of a ring torus about z, faces counter-clockwise from outside."""
    u = np.linspace(0, 2 * np.pi, n_u, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_v, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    normals = np.stack([np.cos(V) * np.cos(U), np.cos(V) * np.sin(U), np.sin(V)], -1)
    verts = np.stack(
        [(major + minor * np.cos(V)) * np.cos(U), (major + minor * np.cos(V)) * np.sin(U)], -1
    )
    verts = np.concatenate([verts, (minor * np.sin(V))[..., None]], -1)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    idx = lambda a, b: (a % n_u) * n_v + (b % n_v)  # noqa: E731
    a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return verts.reshape(-1, 3), normals.reshape(-1, 3), faces


def _nums(a, fmt="{:.7g}"):
    return " ".join(fmt.format(v) for v in np.asarray(a).ravel())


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
WALLS = {
    "white": (0.86, 0.85, 0.82),
    "beige": (0.80, 0.74, 0.64),
    "grey": (0.62, 0.64, 0.67),
    "bluegrey": (0.60, 0.66, 0.74),
}


def marker_rgb(base_hue_deg, hue_shift_deg, saturation, value):
    r, g, b = colorsys.hsv_to_rgb(((base_hue_deg + hue_shift_deg) % 360) / 360, saturation, value)
    return r, g, b


# --------------------------------------------------------------------------------------------
# Cases.


@dataclasses.dataclass
class Case:
    name: str
    description: str
    view: str  # top | oblique | front
    size: tuple  # (W, H)
    position: tuple  # camera, m, world
    look_at: tuple
    roll_deg: float
    focal_px: float
    x0_deg: tuple  # alpha, beta, gamma, delta (deg)
    rates: tuple  # alpha_dot, beta_dot, gamma_dot, delta_dot (rad/s)
    up_hint_deg: float | None = None  # top views: world azimuth shown towards the image top
    turn_deg: float | None = None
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
    bitrate: int = 0  # 0: by resolution
    digits: int = 12

    @property
    def x0(self):
        return np.array([math.radians(a) for a in self.x0_deg] + list(self.rates))


def top_camera(height_above_table, off_vertical_deg, tilt_azimuth_deg, look_at):
    """A camera position that far above the table, seen from look_at tilted off the vertical."""
    la = np.asarray(look_at, float)
    dz = height_above_table - PIVOT_HEIGHT_M - la[2]
    th, ph = math.radians(off_vertical_deg), math.radians(tilt_azimuth_deg)
    d = dz / math.cos(th)
    off = d * np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    return tuple(float(v) for v in la + off)


def aim_top(
    height_above_table,
    off_vertical_deg,
    tilt_azimuth_deg,
    turn_deg,
    focal_px,
    size,
    pivot_offset_px,
    look_z=0.0,
):
    """(position, look_at) of a top-like camera whose image shows O at ``pivot_offset_px``.

    The camera is ``off_vertical_deg`` off straight down (displaced towards ``tilt_azimuth_deg``),
    turned by ``turn_deg`` about the vertical; the look-at point (at height ``look_z`` above O) is
    slid horizontally until the pivot lands on the requested offset from the image centre.
    """
    look = np.array([0.0, 0.0, look_z])
    target = np.asarray(pivot_offset_px, float)
    for _ in range(100):
        pos = np.asarray(top_camera(height_above_table, off_vertical_deg, tilt_azimuth_deg, look))
        R = camera_rotation(pos, look, 90.0 + turn_deg, 0.0)
        c = R @ (-pos)
        err = target - focal_px * c[:2] / c[2]
        if np.max(np.abs(err)) < 1e-6:
            break
        step = -R.T @ np.array([err[0] * c[2] / focal_px, err[1] * c[2] / focal_px, 0.0])
        look[:2] += step[:2]
    return tuple(float(v) for v in pos), tuple(float(v) for v in look)


def orbit_camera(distance, elevation_deg, azimuth_deg, look_at):
    """A camera ``distance`` from look_at, its axis ``elevation_deg`` below horizontal."""
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    la = np.asarray(look_at, float)
    off = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), 0])
    off[2] = distance * math.sin(el)
    return tuple(float(v) for v in la + off)


def _cases():
    L = 0.044
    cases = [
        Case(
            "top_center_ccw",
            "straight down from 30 cm, pivot at the centre, ccw spin",
            "top",
            (1280, 720),
            *aim_top(0.30, 0.0, 0.0, 0.0, 0.9 * 1280, (1280, 720), (0, 0)),
            0.0,
            0.9 * 1280,
            (96, 5, 45, 0),
            (0, 0, 4.0, 400.0),
            up_hint_deg=90.0,
            turn_deg=0.0,
            seed=1,
            wood="oak",
        ),
        Case(
            "top_turned_cw",
            "4 deg off vertical, turned 137 deg, pivot off-centre, cw spin",
            "top",
            (640, 480),
            *aim_top(0.27, 4.0, 200.0, 137.0, 1.0 * 640, (640, 480), (-70, 40)),
            0.0,
            1.0 * 640,
            (30, 4, 10, 0),
            (0, 0, -5.0, -400.0),
            up_hint_deg=90.0 + 137.0,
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
            *aim_top(0.28, 8.0, 220.0, 250.0, 0.8 * 1280, (1280, 720), (300, -20), L),
            0.0,
            0.8 * 1280,
            (-120, 8, 200, 30),
            (0, 0, 2.0, 300.0),
            up_hint_deg=90.0 + 250.0,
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
            *aim_top(0.35, 2.0, 300.0, 75.0, 1.45 * 640, (640, 480), (30, 20)),
            0.0,
            1.45 * 640,
            (200, 3, -30, 0),
            (2.0, 0, 6.0, -480.0),
            up_hint_deg=90.0 + 75.0,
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
            *aim_top(0.32, 10.0, 130.0, 310.0, 1.1 * 640, (640, 480), (40, -30), L),
            0.0,
            1.1 * 640,
            (0, 10, 90, 0),
            (0, 0, -3.0, 450.0),
            up_hint_deg=90.0 + 310.0,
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
            orbit_camera(0.35, 30.0, 200.0, (0.0, 0.0, L)),
            (0.0, 0.0, L),
            3.0,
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
            orbit_camera(0.20, 45.0, -60.0, (-0.012, 0.018, 0.05)),
            (-0.012, 0.018, 0.05),
            -8.0,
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
            orbit_camera(0.55, 58.0, 95.0, (0.0, 0.0, 0.035)),
            (0.0, 0.0, 0.035),
            0.0,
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
            orbit_camera(0.45, 20.0, 330.0, (0.01, -0.01, 0.05)),
            (0.01, -0.01, 0.05),
            12.0,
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
            orbit_camera(0.40, 2.0, 250.0, (0.0, 0.0, 0.045)),
            (0.0, 0.0, 0.045),
            0.0,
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
            orbit_camera(0.18, 8.0, 20.0, (0.0, 0.0, 0.04)),
            (0.0, 0.0, 0.04),
            -4.0,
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
            orbit_camera(0.30, 40.0, 135.0, (0.0, 0.0, 0.04)),
            (0.0, 0.0, 0.04),
            0.0,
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
    return {c.name: c for c in cases}


def test_clip_case():
    # 6 deg off vertical, turned 30 deg, pivot ~60 px off the image centre (640x480 at 30 fps).
    return Case(
        "mujoco_top_tilted",
        "unit-test clip: top-like camera 6 deg off vertical, turned 30 deg, pivot off-centre",
        "top",
        (640, 480),
        *aim_top(0.30, 6.0, 250.0, 30.0, 640.0, (640, 480), (-50, 33)),
        0.0,
        1.0 * 640,
        (96, 5, 45, 0),
        (0, 0, 4.0, 400.0),
        up_hint_deg=90.0 + 30.0,
        turn_deg=30.0,
        t_end=4.0,
        seed=21,
        wood="oak",
        wall="white",
        bitrate=700_000,
        digits=9,
    )


# --------------------------------------------------------------------------------------------
# Camera.


@dataclasses.dataclass
class Camera:
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    def sphere_outline_centre(self, centre, radius):
        """Pixel centre of the ellipse a ball's outline projects to (exact, perspective)."""
        C = self.R @ np.asarray(centre, float) + self.t
        M = np.outer(C, C) - (C @ C - radius**2) * np.eye(3)
        xy = -np.linalg.solve(M[:2, :2], M[:2, 2])
        return xy * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]

    def project(self, pts):
        cam = np.asarray(pts) @ self.R.T + self.t
        uv = cam[..., :2] / cam[..., 2:3]
        return uv * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]], cam[..., 2]


def camera_rotation(pos, look, up_hint_deg, roll_deg):
    """World-to-camera rotation (rows: camera x right, y down, z forward) of a look-at camera.

    The image's up direction is the world's z (``up_hint_deg`` None) or, for cameras looking
    (nearly) straight down, the horizontal direction at azimuth ``up_hint_deg``; then the camera
    rolls by ``roll_deg`` about its optical axis (positive: clockwise as seen from behind it, so
    the scene turns counter-clockwise in the image).
    """
    pos, look = np.asarray(pos, float), np.asarray(look, float)
    z = look - pos
    z /= np.linalg.norm(z)
    if up_hint_deg is not None:
        a = math.radians(up_hint_deg)
        up = np.array([math.cos(a), math.sin(a), 0.0])
    else:
        up = np.array([0.0, 0.0, 1.0])
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    r = math.radians(roll_deg)
    x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
    return np.stack([x, y, z])


def camera_for(case: Case) -> tuple[Camera, dict]:
    W, H = case.size
    pos, look = np.asarray(case.position, float), np.asarray(case.look_at, float)
    R = camera_rotation(pos, look, case.up_hint_deg, case.roll_deg)
    z = R[2]
    t = -R @ pos
    f = float(case.focal_px)
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    cam = Camera(K, R, t, W, H)
    pivot_px, _ = cam.project(np.zeros(3))
    pose = {
        "position_m": pos.tolist(),
        "look_at_m": look.tolist(),
        "roll_deg": case.roll_deg,
        "focal_px": f,
        "fovy_deg": math.degrees(2 * math.atan(H / 2 / f)),
        "tilt_from_vertical_deg": math.degrees(math.acos(np.clip(-z[2], -1, 1))),
        "elevation_deg": math.degrees(math.asin(np.clip(-z[2], -1, 1))),
        "pivot_px": pivot_px.tolist(),
        "distance_to_pivot_m": float(np.linalg.norm(pos)),
        "height_above_table_m": float(pos[2] + PIVOT_HEIGHT_M),
        "view": case.view,
    }
    if case.turn_deg is not None:
        pose["turn_deg"] = case.turn_deg
    return cam, pose


CASES = _cases()


# --------------------------------------------------------------------------------------------
# The MJCF.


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


def _spherical(d, el_deg, az_deg):
    el, az = math.radians(el_deg), math.radians(az_deg)
    return [d * math.cos(el) * math.cos(az), d * math.cos(el) * math.sin(az), d * math.sin(el)]


def scene_setup(case: Case, toy: Toy):
    rng = np.random.default_rng(1000 + case.seed)
    head, lights = _light_rig(rng)
    glossy = case.glossy
    stickers = {}
    for name, base_hue in (("tip", 300.0), ("ring", 120.0)):
        shift = float(rng.uniform(2, 7) * rng.choice([-1, 1]))
        sat = float(rng.uniform(0.7, 1.0))
        val = float(rng.uniform(0.88, 1.0))
        rgb = marker_rgb(base_hue, shift, sat, val)
        pos, radius = toy.markers()[name]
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


def build_xml(case: Case, toy: Toy, scene, camera: Camera, texdir: pathlib.Path) -> str:
    W, H = case.size
    L = toy.L
    wood_png = texdir / f"wood_{case.name}.png"
    wood = wood_texture(np.random.default_rng(scene["wood_seed"]), WOODS[scene["wood"]])
    cv2.imwrite(str(wood_png), wood[..., ::-1])

    def mesh(name, major, minor, n_u, n_v):
        v, n, f = torus_mesh(major, minor, n_u, n_v)
        return (
            f'<mesh name="{name}" vertex="{_nums(v)}" normal="{_nums(n, "{:.5f}")}" '
            f'face="{_nums(f, "{:d}")}"/>'
        )

    # Camera in MuJoCo's convention: x right, y up, looking along -z.
    R = camera.R
    xyaxes = _nums(np.concatenate([R[0], -R[1]]), "{:.12g}")
    cam_pos = _nums(-R.T @ camera.t, "{:.12g}")
    fovy = math.degrees(2 * math.atan(H / 2 / camera.K[1, 1]))

    head = scene["headlight"]
    light_xml = []
    for i, light in enumerate(scene["lights"]):
        pos = np.asarray(light["pos"])
        direction = -pos / np.linalg.norm(pos)
        extra = f'cutoff="{light["cutoff"]}" exponent="12"' if light["kind"] == "spot" else ""
        light_xml.append(
            f'<light name="light{i}" type="{light["kind"]}" pos="{_nums(pos)}" '
            f'dir="{_nums(direction)}" diffuse="{_nums(light["diffuse"])}" '
            f'specular="{_nums(light["specular"])}" '
            f'castshadow="{"true" if light["castshadow"] else "false"}" {extra}/>'
        )

    mk = scene["markers"]

    def sticker_mat(name):
        r, g, b = mk[name]["rgb_float"]
        if mk[name]["glossy"]:
            return f'rgba="{r:.4f} {g:.4f} {b:.4f} 1" specular="0.7" shininess="0.85"'
        return f'rgba="{r:.4f} {g:.4f} {b:.4f} 1" specular="0.02" shininess="0.05"'

    ped = scene["pedestal"]
    ped_mat = (
        'rgba="0.05 0.05 0.055 1" specular="0.5" shininess="0.7"'
        if ped == "black"
        else 'rgba="0.50 0.51 0.53 1" specular="1" shininess="0.9"'
    )
    wall_rgb = _nums(WALLS[scene["wall"]])
    I_f, I_r = toy.I_frame, toy.I_rotor
    table_z = -PIVOT_HEIGHT_M
    rr, rt = toy.R_maj_rotor, toy.R_min_rotor
    hub_r, hub_half = 2.4 * toy.r_rot, 0.9 * rt
    spoke_in, spoke_out = hub_r * 0.9, rr - 0.8 * rt
    spokes = []
    mid = 0.5 * (spoke_in + spoke_out)
    for k in range(scene["spokes"]):
        a = 2 * math.pi * k / scene["spokes"]
        for m in range(SPOKE_COPIES):  # copies spread over a sub-frame's turn at render time
            spokes.append(
                f'<geom name="spoke_{k}_{m}" type="box" material="spoke" '
                f'pos="{mid * math.cos(a):.6g} {mid * math.sin(a):.6g} 0" '
                f'euler="0 0 {math.degrees(a):.6g}" '
                f'size="{0.5 * (spoke_out - spoke_in):.6g} {0.55 * rt:.6g} {0.22 * rt:.6g}"/>'
            )
    spokes = "\n              ".join(spokes)
    base_r, base_h = 0.024, 0.004
    col_r, cup_r = 0.0042, 0.0040
    cup_top = -0.3 * toy.R_sph
    rv, rh = toy.R_maj_v_tor, toy.R_maj_H_tor
    return f"""
<mujoco model="toy gyroscope ({case.name})">
  <compiler inertiafromgeom="false" angle="degree"/>
  <option gravity="0 0 {-toy.g}" integrator="RK4" timestep="{MAX_STEP_S}">
    <flag contact="disable" constraint="disable"/>
  </option>
  <statistic center="0 0 0.02" extent="0.15"/>
  <visual>
    <global offwidth="{W}" offheight="{H}" fovy="{fovy:.10g}"/>
    <quality shadowsize="2048" offsamples="0"/>
    <map znear="0.005" zfar="30" shadowclip="2" shadowscale="0.6"/>
    <headlight ambient="{head["ambient"]:.3f} {head["ambient"]:.3f} {head["ambient"]:.3f}"
               diffuse="{head["diffuse"]:.3f} {head["diffuse"]:.3f} {head["diffuse"]:.3f}"
               specular="0.15 0.15 0.15"/>
    <rgba haze="0.5 0.5 0.5 0"/>
  </visual>
  <asset>
    <texture name="wood" type="2d" file="{wood_png}"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.8 0.8 0.78" rgb2="0.5 0.5 0.5"
             width="64" height="64"/>
    <material name="wood" texture="wood" texrepeat="1.25 1.25" texuniform="true"
              specular="0.25" shininess="0.35" reflectance="{scene["table_reflectance"]:.3f}"/>
    <material name="wall" rgba="{wall_rgb} 1" specular="0.02" shininess="0.05"/>
    <material name="chrome" rgba="0.52 0.53 0.56 1" specular="1" shininess="0.6"/>
    <material name="brass" rgba="0.80 0.60 0.28 1" specular="0.85" shininess="0.7"/>
    <material name="spoke" rgba="0.74 0.55 0.26 {1 / SPOKE_COPIES}" specular="0.35"
              shininess="0.4"/>
    <material name="pedestal" {ped_mat}/>
    <material name="tip" {sticker_mat("tip")}/>
    <material name="ring" {sticker_mat("ring")}/>
    {mesh("ring_h", rh, toy.R_min_H_tor, 96, 10)}
    {mesh("ring_v", rv, toy.R_min_v_tor, 96, 10)}
    {mesh("rim", rr, rt, 96, 16)}
    {mesh("bevel", base_r, base_h / 2, 64, 10)}
  </asset>
  <default>
    <geom contype="0" conaffinity="0" group="0"/>
    <default class="sticker">
      <geom group="1"/>
    </default>
  </default>
  <worldbody>
    {chr(10).join(light_xml)}
    <camera name="cam" pos="{cam_pos}" xyaxes="{xyaxes}" resolution="{W} {H}"
            focalpixel="{float(camera.K[0, 0])!r} {float(camera.K[1, 1])!r}" principalpixel="0 0"
            sensorsize="{W * PIXEL_PITCH_M!r} {H * PIXEL_PITCH_M!r}"/>
    <geom name="table" type="plane" size="1.2 1.2 0.01" pos="0 0 {table_z}" material="wood"/>
    <geom type="plane" size="1.2 1 0.01" pos="1.2 0 {table_z + 1}" zaxis="-1 0 0" material="wall"/>
    <geom type="plane" size="1.2 1 0.01" pos="-1.2 0 {table_z + 1}" zaxis="1 0 0" material="wall"/>
    <geom type="plane" size="1.2 1 0.01" pos="0 1.2 {table_z + 1}" zaxis="0 -1 0" material="wall"/>
    <geom type="plane" size="1.2 1 0.01" pos="0 -1.2 {table_z + 1}" zaxis="0 1 0" material="wall"/>
    <geom name="base" type="cylinder" size="{base_r} {base_h / 2}"
          pos="0 0 {table_z + base_h / 2}" material="pedestal"/>
    <geom type="mesh" mesh="bevel" pos="0 0 {table_z + base_h / 2}" material="pedestal"/>
    <geom name="column" type="cylinder" fromto="0 0 {table_z + base_h} 0 0 {-0.006}"
          size="{col_r}" material="pedestal"/>
    <geom name="collar" type="cylinder" size="{col_r * 1.5} 0.0015"
          pos="0 0 {table_z + base_h + 0.0015}" material="pedestal"/>
    <geom name="cup" type="cylinder" fromto="0 0 -0.008 0 0 {cup_top}" size="{cup_r}"
          material="chrome"/>
    <body name="frame">
      <joint name="pivot" type="ball" pos="0 0 0" damping="{case.damping[1]:.10g}"/>
      <inertial pos="0 0 {L}" mass="{toy.m_frame!r}"
                diaginertia="{I_f[0]!r} {I_f[1]!r} {I_f[2]!r}"/>
      <geom name="rod" type="cylinder" fromto="0 0 0 0 0 {toy.h_rod}" size="{toy.r_rot}"
            material="chrome"/>
      <geom name="knob_bottom" type="sphere" size="{toy.R_sph}" material="chrome"/>
      <geom name="knob_top" type="sphere" size="{toy.R_sph}" pos="0 0 {toy.h_rod}"
            material="chrome"/>
      <geom name="ring_h" type="mesh" mesh="ring_h" pos="0 0 {L}" material="chrome"/>
      <geom name="ring_v" type="mesh" mesh="ring_v" pos="0 0 {L}" euler="90 0 0"
            material="chrome"/>
      <geom name="strut_p" type="capsule" fromto="{rv} 0 {L} {rh} 0 {L}"
            size="{1.3 * toy.R_min_H_tor}" material="chrome"/>
      <geom name="strut_m" type="capsule" fromto="{-rv} 0 {L} {-rh} 0 {L}"
            size="{1.3 * toy.R_min_H_tor}" material="chrome"/>
      <geom name="boss_top" type="cylinder" size="{2.0 * toy.r_rot} 0.0018"
            pos="0 0 {L + rv}" material="chrome"/>
      <geom name="boss_bottom" type="cylinder" size="{2.0 * toy.r_rot} 0.0018"
            pos="0 0 {L - rv}" material="chrome"/>
      <geom name="marker_tip" type="sphere" size="{mk["tip"]["radius_m"]}"
            pos="{_nums(mk["tip"]["position_m"])}" material="tip" class="sticker"/>
      <geom name="marker_ring" type="sphere" size="{mk["ring"]["radius_m"]}"
            pos="{_nums(mk["ring"]["position_m"])}" material="ring" class="sticker"/>
      <body name="rotor" pos="0 0 {L}">
        <joint name="bearing" type="hinge" axis="0 0 1" damping="{case.damping[0]:.10g}"/>
        <inertial pos="0 0 0" mass="{toy.m_rotor!r}"
                  diaginertia="{I_r[0]!r} {I_r[1]!r} {I_r[2]!r}"/>
        <geom name="rim" type="mesh" mesh="rim" material="brass"/>
        <geom name="hub" type="cylinder" size="{hub_r} {hub_half}" material="brass"/>
        {spokes}
      </body>
    </body>
  </worldbody>
</mujoco>
"""


# --------------------------------------------------------------------------------------------
# Physics.


def initial_qpos_qvel(x0):
    a, b, g, d, ad, bd, gd, dd = (float(v) for v in x0)
    qpos = np.concatenate([quat_from_euler(a, b, g), [d]])
    qvel = np.concatenate([body_rates(b, g, ad, bd, gd), [dd]])
    return qpos, qvel


def _integrate(model, data, times, sign):
    """qpos, qvel at increasing ``times`` (>= 0) from data's state at 0, steps <= MAX_STEP_S."""
    qpos, qvel = [data.qpos.copy()], [data.qvel.copy()]
    previous = 0.0
    for t in times[1:]:
        span = t - previous
        n = max(1, math.ceil(span / MAX_STEP_S - 1e-9))
        model.opt.timestep = span / n
        mujoco.mj_step(model, data, nstep=n)
        qpos.append(data.qpos.copy())
        qvel.append(sign * data.qvel)
        previous = t
    return qpos, qvel


def simulate_mujoco(model, x0, times):
    """States at sorted ``times`` (which include 0) from x0 at 0: (qpos (n, 5), qvel (n, 4))."""
    times = np.asarray(times, float)
    i0 = int(np.argmin(np.abs(times)))
    assert abs(times[i0]) < 1e-12
    qpos0, qvel0 = initial_qpos_qvel(x0)
    data = mujoco.MjData(model)
    damping = model.dof_damping.copy()
    # Forward from 0.
    data.qpos[:], data.qvel[:] = qpos0, qvel0
    fwd_p, fwd_v = _integrate(model, data, np.concatenate([[0.0], times[i0 + 1 :]]), 1.0)
    # Backward (time reversal: negated velocities and damping, integrated forward).
    back_times = -times[:i0][::-1]
    back_p, back_v = [], []
    if len(back_times):
        model.dof_damping[:] = -damping
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = qpos0, -qvel0
        back_p, back_v = _integrate(model, data, np.concatenate([[0.0], back_times]), -1.0)
        back_p, back_v = back_p[1:][::-1], back_v[1:][::-1]
        model.dof_damping[:] = damping
    model.opt.timestep = MAX_STEP_S
    return np.array(back_p + fwd_p), np.array(back_v + fwd_v)


def study_states(times, qpos, qvel, x0):
    """The 8-state at each time; alpha, gamma unwrapped along ``times`` and matched to x0 at 0."""
    R = quat_to_matrix(qpos[:, :4])
    alpha, beta, gamma = euler_from_matrix(R)
    alpha, gamma = np.unwrap(alpha), np.unwrap(gamma)
    i0 = int(np.argmin(np.abs(times)))
    for arr, ref in ((alpha, x0[0]), (gamma, x0[2])):
        arr += 2 * np.pi * np.round((ref - arr[i0]) / (2 * np.pi))
    ad, bd, gd = euler_rates(beta, gamma, qvel[:, :3])
    return np.stack([alpha, beta, gamma, qpos[:, 4], ad, bd, gd, qvel[:, 3]], -1)


# --------------------------------------------------------------------------------------------
# Recording.


@dataclasses.dataclass
class Plan:
    frame_times: np.ndarray
    offsets: dict  # S -> the S sub-frame offsets from the frame's time, s
    times: np.ndarray  # sorted unique sample times
    frame_index: np.ndarray  # (n,) into times
    sub_index: dict  # S -> (n, S) into times
    exposure: float


def make_plan(fps, t_end, subframes, shutter=0.5):
    """Sample times: every frame's time and its sub-frames for each count S in ``subframes``.

    With S sub-frames, frame k averages t_k + exposure ((j + 0.5) / S - 0.5), j = 0 .. S - 1.
    """
    n = int(math.floor(t_end * fps + 1e-9)) + 1
    frame_times = np.arange(n) / fps
    exposure = shutter / fps
    counts = range(subframes[0], subframes[1] + 1)
    offsets = {S: exposure * ((np.arange(S) + 0.5) / S - 0.5) for S in counts}
    every = np.concatenate(
        [frame_times] + [(frame_times[:, None] + offsets[S][None]).ravel() for S in counts]
    )
    key = np.round(every * 1e12).astype(np.int64)  # merges coincident times (ps)
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    times = every[first]  # the exact times, not their rounded keys
    times[np.abs(times) < 1e-15] = 0.0
    sub_index, start = {}, n
    for S in counts:
        sub_index[S] = inverse[start : start + n * S].reshape(n, S)
        start += n * S
    return Plan(frame_times, offsets, times, inverse[:n], sub_index, exposure)


SUBFRAME_SPACING_PX = 3.5


def choose_subframes(case, toy, camera, plan, qpos):
    """Sub-frames per frame: enough that the toy moves at most SUBFRAME_SPACING_PX between two.

    The motion is the largest image displacement of the toy's outline (rings, rotor rim,
    stickers) over the exposure; the count is clipped to ``case.subframes`` (fewest, most).
    """
    lo, hi = case.subframes
    ends = plan.sub_index[hi][:, [0, -1]]  # first and last of the finest set
    R = quat_to_matrix(qpos[ends][..., :4])  # (n, 2, 3, 3)
    uv, _ = camera.project(np.einsum("nkij,pj->nkpi", R, toy.outline_points()))
    motion = np.linalg.norm(uv[:, 1] - uv[:, 0], axis=-1).max(axis=1) * hi / (hi - 1)
    return np.clip(np.ceil(motion / SUBFRAME_SPACING_PX), lo, hi).astype(int), motion


def shake_path(rng, n, fps, amplitude):
    """A smooth random whole-image shift (n, 2) px, max |component| = amplitude."""
    if amplitude <= 0:
        return None
    t = np.arange(n) / fps
    out = np.zeros((n, 2))
    for axis in range(2):
        for _ in range(4):
            f = rng.uniform(0.3, 2.5)
            out[:, axis] += rng.uniform(0.4, 1.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 7))
    return out * (amplitude / np.max(np.abs(out)))


SRGB_TO_LINEAR = ((np.arange(256) / 255.0) ** 2.2).astype(np.float32)


def jitter_pattern(n):
    """n sub-pixel offsets (px) with mean zero, spread over a pixel (an R2 low-discrepancy set)."""
    g = 1.32471795724474602596
    k = np.arange(n)[:, None]
    pts = (0.5 + k * np.array([1 / g, 1 / g**2])) % 1.0 - 0.5
    return pts - pts.mean(axis=0)


class Recorder:
    def __init__(self, case: Case, toy: Toy, texdir: pathlib.Path):
        self.case, self.toy = case, toy
        self.camera, self.pose = camera_for(case)
        self.scene = scene_setup(case, toy)
        self.xml = build_xml(case, toy, self.scene, self.camera, texdir)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        W, H = case.size
        self.renderer = mujoco.Renderer(self.model, H, W)
        self.cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
        geom = lambda name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        n = self.scene["spokes"]
        self.spoke_ids = np.array(
            [[geom(f"spoke_{k}_{m}") for m in range(SPOKE_COPIES)] for k in range(n)]
        )
        self.spoke_base = 2 * np.pi * np.arange(n) / n
        self.spoke_radius = float(np.linalg.norm(self.model.geom_pos[self.spoke_ids[0, 0]]))
        self.spoke_mat = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_MATERIAL, "spoke")

    def set_spokes(self, turn):
        """Spread each spoke's copies over ``turn`` rad (the rotor's turn during one sub-frame).

        Each copy is 1 / SPOKE_COPIES opaque, so a spinning rotor's spokes blur smoothly as on a
        real camera's sensor; with ``turn`` = 0 the copies coincide and the spokes are opaque.
        """
        frac = (np.arange(SPOKE_COPIES) + 0.5) / SPOKE_COPIES - 0.5
        angles = self.spoke_base[:, None] + turn * frac[None, :]
        ids = self.spoke_ids.ravel()
        a = angles.ravel()
        self.model.geom_pos[ids] = np.stack(
            [self.spoke_radius * np.cos(a), self.spoke_radius * np.sin(a), 0 * a], -1
        )
        self.model.geom_quat[ids] = np.stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)], -1)
        self.model.mat_rgba[self.spoke_mat, 3] = 1.0 / SPOKE_COPIES if turn else 1.0

    def close(self):
        self.renderer.close()

    def render(self, qpos, segmentation=False, jitter=(0.0, 0.0), spoke_turn=0.0):
        """RGB uint8, row 0 at the top; with ``segmentation``, the stickers' geom ids (-1: none).

        ``jitter`` (px) moves the picture by a fraction of a pixel (the principal point moves):
        the sub-frames of one frame use mean-zero jitters, which anti-aliases their average.
        """
        # MuJoCo's principal offset moves the picture the other way, in both image axes.
        self.model.cam_intrinsic[self.cam_id, 2:] = -np.asarray(jitter) * PIXEL_PITCH_M
        self.set_spokes(spoke_turn)
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        if not segmentation:
            self.renderer.update_scene(self.data, camera=self.cam_id)
            return self.renderer.render()
        option = mujoco.MjvOption()  # the stickers (geom group 1) alone: nothing hides them
        option.geomgroup[:] = 0
        option.geomgroup[1] = 1
        self.renderer.update_scene(self.data, camera=self.cam_id, scene_option=option)
        self.renderer.enable_segmentation_rendering()
        try:
            seg = self.renderer.render()
        finally:
            self.renderer.disable_segmentation_rendering()
        return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)


def frame_rotations(states):
    return np.stack([euler_matrix(a, b, g) for a, b, g in states[:, :3]])


def visibility(case, toy, camera, states):
    """Smallest distance (px) of the toy's outline to the image border, and the nearest depth."""
    pts = toy.outline_points()
    R = frame_rotations(states)
    world = np.einsum("nij,pj->npi", R, pts)
    uv, depth = camera.project(world)
    W, H = case.size
    margin = np.min(np.stack([uv[..., 0], W - 1 - uv[..., 0], uv[..., 1], H - 1 - uv[..., 1]]))
    return float(margin), float(depth.min())


def _round(x, digits):
    if isinstance(x, dict):
        return {k: _round(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_round(v, digits) for v in x]
    if isinstance(x, np.ndarray):
        return _round(x.tolist(), digits)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(f"{float(x):.{digits}g}")
    return x


def _atomic_write_text(path: pathlib.Path, text: str):
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


def run_physics(case, toy, model, fps, t_end, subframes):
    plan = make_plan(fps, t_end, subframes)
    qpos, qvel = simulate_mujoco(model, case.x0, plan.times)
    states = study_states(plan.times, qpos, qvel, case.x0)
    return plan, qpos, qvel, states


def record(
    case: Case, toy: Toy, out_dir: pathlib.Path, texdir, fps=None, t_end=None, png=(), png_dir=None
):
    """Render one clip and write NAME.mp4 and NAME.truth.json; returns a summary dict."""
    png_dir = out_dir if png_dir is None else png_dir
    start = time.perf_counter()
    fps = case.fps if fps is None else fps
    t_end = case.t_end if t_end is None else t_end
    rec = Recorder(case, toy, texdir)
    try:
        plan, qpos, qvel, states = run_physics(case, toy, rec.model, fps, t_end, case.subframes)
        truth = states[plan.frame_index]
        margin, near = visibility(case, toy, rec.camera, truth)
        if margin < 0:
            print(f"warning: {case.name}: the toy leaves the image by {-margin:.0f} px")
        rng = np.random.default_rng(case.seed)
        W, H = case.size
        n = len(plan.frame_times)
        shake = shake_path(rng, n, fps, case.shake_px)
        gain = float(rng.uniform(0.92, 1.12))
        read_sigma = float(rng.uniform(1.2, 2.4))
        shot_k = float(rng.uniform(0.15, 0.35))  # variance per DN of signal
        vignette = float(rng.uniform(0.08, 0.22))
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - (W - 1) / 2) ** 2 + (yy - (H - 1) / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        shade = (gain * (1 - vignette * r2))[..., None].astype(np.float32)
        bitrate = case.bitrate or (4_000_000 if W * H > 640 * 480 else 1_500_000)
        out_dir.mkdir(parents=True, exist_ok=True)
        video = out_dir / f"{case.name}.mp4"
        tmp_video = out_dir / f".{case.name}.partial.mp4"
        writer = cv2.VideoWriter(
            str(tmp_video),
            cv2.CAP_FFMPEG,
            cv2.VideoWriter_fourcc(*"mp4v"),
            fps,
            (W, H),
            [cv2.VIDEOWRITER_PROP_BITRATE, bitrate],
        )
        if not writer.isOpened():
            raise SystemExit(f"cannot open a video writer for {tmp_video}")
        counts, motion = choose_subframes(case, toy, rec.camera, plan, qpos)
        shade = np.repeat(shade, 3, axis=2).astype(np.float32)
        noise = np.empty((H, W, 3), np.float32)
        cv2.setRNGSeed(case.seed)
        for k in tqdm(range(n), desc=case.name, unit="frame", leave=False):
            S = int(counts[k])
            acc = np.zeros((H, W, 3), np.float32)
            for idx, jitter in zip(plan.sub_index[S][k], jitter_pattern(S)):
                turn = float(qvel[idx, 3]) * plan.exposure / S
                acc += cv2.LUT(
                    rec.render(qpos[idx], jitter=jitter, spoke_turn=turn), SRGB_TO_LINEAR
                )
            acc = cv2.multiply(acc, shade, scale=1.0 / S)
            np.clip(acc, 0.0, 1.0, out=acc)
            img = cv2.pow(acc, 1 / 2.2) * np.float32(255.0)  # gamma-encoded again
            if shake is not None:
                M = np.float32([[1, 0, shake[k, 0]], [0, 1, shake[k, 1]]])
                img = cv2.warpAffine(
                    img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
                )
            sigma = cv2.sqrt(img * np.float32(shot_k) + np.float32(read_sigma**2))
            cv2.randn(noise, 0.0, 1.0)
            img += sigma * noise + np.float32(0.5)
            np.clip(img, 0.0, 255.0, out=img)
            rgb = img.astype(np.uint8)
            bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            writer.write(bgr)
            if k in png:
                png_dir.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(png_dir / f"{case.name}_frame{k}.png"), bgr)
        writer.release()
        os.replace(tmp_video, video)
        doc = truth_document(case, toy, rec, plan, truth, fps, shake, counts)
        doc["toy_motion_px_per_exposure"] = {
            "max": float(motion.max()),
            "median": float(np.median(motion)),
        }
        doc["image"] = {
            "gain": gain,
            "vignette": vignette,
            "read_noise_dn": read_sigma,
            "shot_noise_var_per_dn": shot_k,
            "gamma": 2.2,
            "codec": "mp4v",
            "bitrate": bitrate,
        }
        doc["checks"] = {"min_margin_px": margin, "nearest_toy_depth_m": near}
        _atomic_write_text(
            out_dir / f"{case.name}.truth.json", json.dumps(_round(doc, case.digits)) + "\n"
        )
    finally:
        rec.close()
    seconds = time.perf_counter() - start
    return {
        "name": case.name,
        "seconds": seconds,
        "bytes": video.stat().st_size,
        "frames": n,
        "margin_px": margin,
    }


def truth_document(case, toy, rec, plan, truth, fps, shake, counts):
    W, H = case.size
    cam = rec.camera
    markers = {
        name: {k: m[k] for k in ("body", "position_m", "bgr", "radius_m", "glossy")}
        | {"hue_shift_deg": m["hue_shift_deg"], "saturation": m["saturation"]}
        for name, m in rec.scene["markers"].items()
    }
    doc = {
        "generator": f"mujoco {mujoco.__version__}",
        "generator_detail": {
            "physics": "MuJoCo RK4, ball joint at O + hinge at G, contacts/constraints off",
            "max_step_s": MAX_STEP_S,
            "renderer": f"MuJoCo OpenGL ({os.environ.get('MUJOCO_GL', 'default')})",
            "script": "experiments/mujoco_recordings.py",
        },
        "case": {
            "name": case.name,
            "description": case.description,
            "view": case.view,
            "seed": case.seed,
        },
        "fps": fps,
        "n_frames": len(plan.frame_times),
        "width": W,
        "height": H,
        "exposure_s": plan.exposure,
        "subframes": int(counts.max()),
        "subframes_per_frame": counts,
        "subframes_note": "frame k averages S_k = subframes_per_frame[k] renders at t_k + "
        "exposure_s * ((j + 0.5) / S_k - 0.5), j = 0 .. S_k - 1 (S_k: the toy moves at most "
        f"{SUBFRAME_SPACING_PX:g} px between two), in linear light, each with a mean-zero "
        "sub-pixel jitter (anti-aliasing)",
        "camera": {
            "K": cam.K,
            "R": cam.R,
            "t": cam.t,
            "dist": [0.0] * 5,
            "convention": "OpenCV: x_cam = R x_world + t, x right, y down, z forward; pixel "
            "centres at integers, principal point ((W-1)/2, (H-1)/2)",
        },
        "camera_pose": rec.pose,
        "markers": markers,
        "state_names": list(STATE_NAMES),
        "x0": case.x0,
        "t": plan.frame_times,
        "truth": truth,
        "damping": {"bearing_Nms": case.damping[0], "pivot_Nms": case.damping[1]},
        "scene": {
            "pivot_height_above_table_m": PIVOT_HEIGHT_M,
            "table": case.wood,
            "wall": case.wall,
            "table_reflectance": rec.scene["table_reflectance"],
            "pedestal": rec.scene["pedestal"],
            "rotor_spokes": rec.scene["spokes"],
            "headlight": rec.scene["headlight"],
            "lights": rec.scene["lights"],
        },
        "world": "metres, origin at the pivot O, z up; R_frame = Rz(alpha) Rx(beta) Rz(gamma)",
        "params": toy.params,
    }
    if shake is not None:
        doc["shake_px"] = shake
        doc["shake_note"] = (
            "per frame (dx, dy): the whole image is shifted by it, a point's pixel is the "
            "camera's projection + (dx, dy)"
        )
        doc["shake_amplitude_px"] = case.shake_px
    return doc


# --------------------------------------------------------------------------------------------
# Self-checks.


def check_physics(case: Case, toy: Toy, texdir, t_end=7.0) -> float:
    """Max |angle| difference between MuJoCo's truth and gyrofit.simulate over the clip's frames.

    The case's friction, if any, goes into gyrofit's parameters too (its bearing and pivot
    damping: the same viscous torques, -c delta_dot on the rotor and -c omega on the frame).
    """
    model = mujoco.MjModel.from_xml_string(
        build_xml(case, toy, scene_setup(case, toy), camera_for(case)[0], texdir)
    )
    plan, _, _, states = run_physics(case, toy, model, case.fps, t_end, case.subframes)
    truth = states[plan.frame_index]
    params = gyrofit.load_params().replace(
        bearing_damping=case.damping[0], pivot_damping=case.damping[1]
    )
    worst = 0.0
    for label, tol in (("default tolerances", {}), ("rtol=atol=1e-12", {"rtol": 1e-12})):
        if tol:
            tol["atol"] = tol["rtol"]
        ys = np.asarray(gyrofit.simulate(case.x0, plan.frame_times, params, **tol).ys)
        diff = np.abs(ys[:, :4] - truth[:, :4])
        rate = np.abs(ys[:, 4:] - truth[:, 4:])
        print(
            f"physics check ({case.name}, damping {list(case.damping)}, {t_end:g} s, "
            f"{len(plan.frame_times)} frames) vs gyrofit.simulate ({label}): max |angle| diff "
            f"{diff.max():.2e} rad (alpha {diff[:, 0].max():.1e}, beta {diff[:, 1].max():.1e}, "
            f"gamma {diff[:, 2].max():.1e}, delta {diff[:, 3].max():.1e}); "
            f"max rate diff {rate.max():.1e} rad/s"
        )
        worst = max(worst, float(diff.max()))
    return worst


def marker_centroid(bgr, rgb_float, max_hue_diff=14):
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    hue = colorsys.rgb_to_hsv(*rgb_float)[0] * 180
    dh = np.abs(((hsv[..., 0].astype(float) - hue + 90) % 180) - 90)
    mask = ((dh < max_hue_diff) & (hsv[..., 1] > 60) & (hsv[..., 2] > 40)).astype(np.uint8)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        return None, 0
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(labels == best)
    return np.array([xs.mean(), ys.mean()]), len(xs)


def check_camera(case: Case, toy: Toy, texdir, out_dir=None) -> dict:
    """Render t = 0 plainly; compare the markers' HSV centroids with the truth's projections.

    Two ways: the ball's silhouette from MuJoCo's segmentation render of the stickers alone
    (unshaded, unoccluded: this checks the exported camera) and an HSV threshold of the lit
    picture (what a tracker sees: shading thins the dark side, the rod or a ring may hide part of
    a ball).
    """
    rec = Recorder(case, toy, texdir)
    try:
        qpos0, _ = initial_qpos_qvel(case.x0)
        bgr = np.ascontiguousarray(rec.render(qpos0)[..., ::-1])
        seg = rec.render(qpos0, segmentation=True)
        R = euler_matrix(*case.x0[:3])
        result = {}
        for name, m in rec.scene["markers"].items():
            uv, _ = rec.camera.project(R @ np.asarray(m["position_m"]))
            gid = mujoco.mj_name2id(rec.model, mujoco.mjtObj.mjOBJ_GEOM, f"marker_{name}")
            ys, xs = np.nonzero(seg == gid)
            sil = np.array([xs.mean(), ys.mean()]) if len(xs) else None
            hsv, area = marker_centroid(bgr, m["rgb_float"])
            ellipse = rec.camera.sphere_outline_centre(
                R @ np.asarray(m["position_m"]), m["radius_m"]
            )
            for kind, found, n in (("silhouette", sil, len(xs)), ("hsv", hsv, area)):
                err = None if found is None else float(np.linalg.norm(found - uv))
                result[(name, kind)] = (err, n)
            if sil is not None:
                err = float(np.linalg.norm(sil - ellipse))
                result[(name, "silhouette vs outline ellipse")] = (err, len(xs))
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(out_dir / f"{case.name}_plain.png"), bgr)
    finally:
        rec.close()
    text = "; ".join(
        f"{name} {kind} {'not found' if e is None else f'{e:.3f} px'} ({a} px)"
        for (name, kind), (e, a) in result.items()
    )
    print(f"camera check {case.name}: HSV centroid vs projection: {text}")
    return result


# --------------------------------------------------------------------------------------------


def describe(case: Case, toy: Toy, texdir, fps=None, t_end=None):
    cam, pose = camera_for(case)
    model = mujoco.MjModel.from_xml_string(
        build_xml(case, toy, scene_setup(case, toy), cam, texdir)
    )
    plan, qpos, _, states = run_physics(
        case, toy, model, fps or case.fps, t_end or case.t_end, case.subframes
    )
    truth = states[plan.frame_index]
    margin, near = visibility(case, toy, cam, truth)
    counts, motion = choose_subframes(case, toy, cam, plan, qpos)
    W, H = case.size
    px = pose["pivot_px"]
    print(
        f"{case.name:<20} {case.view:<8} {W}x{H} f={case.focal_px / W:.2f}W "
        f"d={pose['distance_to_pivot_m'] * 100:.0f}cm h={pose['height_above_table_m'] * 100:.0f}cm "
        f"tilt={pose['tilt_from_vertical_deg']:.1f} elev={pose['elevation_deg']:.1f} "
        f"roll={case.roll_deg:g} pivot=({px[0] - (W - 1) / 2:+.0f},{px[1] - (H - 1) / 2:+.0f})px "
        f"from centre | beta0={case.x0_deg[1]:g} dd={case.rates[3]:+g} gd={case.rates[2]:+g} | "
        f"beta {np.degrees(truth[:, 1].min()):.1f}..{np.degrees(truth[:, 1].max()):.1f} deg, "
        f"margin {margin:.0f}px, nearest {near * 100:.1f}cm | motion/exposure up to "
        f"{motion.max():.0f}px, sub-frames {counts.mean():.2f} on average"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "experiments" / "out" / "independent"))
    parser.add_argument("--cases", help="comma-separated case names (default: all)")
    parser.add_argument("--list", action="store_true", help="describe the cases and exit")
    parser.add_argument("--check", action="store_true", help="run the self-checks first")
    parser.add_argument("--check-only", action="store_true", help="self-checks, no videos")
    parser.add_argument("--test-clip", action="store_true", help=f"write {TEST_CLIP}.*")
    parser.add_argument("--t-end", type=float)
    parser.add_argument("--fps", type=float)
    parser.add_argument("--frames-png", default="", help="frame numbers to save as PNG, e.g. 0,90")
    args = parser.parse_args(argv)

    toy = Toy.load()
    if args.test_clip:
        selected = [test_clip_case()]
        out_dir = TEST_CLIP.parent
    else:
        names = args.cases.split(",") if args.cases else list(CASES)
        unknown = [n for n in names if n not in CASES]
        if unknown:
            raise SystemExit(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
        selected = [CASES[n] for n in names]
        out_dir = pathlib.Path(args.out)
    png = tuple(int(v) for v in args.frames_png.split(",") if v.strip())
    png_dir = pathlib.Path(args.out)

    with tempfile.TemporaryDirectory(prefix="gyro_mj_") as tmp:
        texdir = pathlib.Path(tmp)
        if args.list:
            for case in selected:
                describe(case, toy, texdir, args.fps, args.t_end)
            return
        if args.check or args.check_only:
            plain = [c for c in selected if c.damping == (0.0, 0.0)] or [CASES["top_center_ccw"]]
            check_physics(plain[0], toy, texdir)
            check_physics(CASES["friction_oblique"], toy, texdir, t_end=10.0)
            worst = {}
            for case in selected:
                res = check_camera(case, toy, texdir, png_dir if args.check_only else None)
                for (name, kind), (err, _) in res.items():
                    if err is not None:
                        worst[(name, kind)] = max(worst.get((name, kind), 0.0), err)
            print(
                "camera check, worst over the cases: "
                + ", ".join(f"{n} ({k}) {e:.3f} px" for (n, k), e in sorted(worst.items()))
            )
            if args.check_only:
                return
        total = time.perf_counter()
        for case in selected:
            info = record(case, toy, out_dir, texdir, args.fps, args.t_end, png, png_dir)
            print(
                f"{info['name']}: {info['frames']} frames in {info['seconds']:.0f} s, "
                f"{info['bytes'] / 1e3:.0f} kB, toy margin {info['margin_px']:.0f} px",
                flush=True,
            )
        print(f"total {time.perf_counter() - total:.0f} s for {len(selected)} clip(s) in {out_dir}")


if __name__ == "__main__":
    sys.exit(main())
