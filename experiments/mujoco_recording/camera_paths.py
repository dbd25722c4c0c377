"""Where the camera stands, how it is turned, and how it moves over a recording.

A camera's place at one time is a ``Pose`` (a look-at camera, with a hand's turn and shift on
top); a camera path is a function of time (s, the recording's clock: the truth file's frame
times) returning the pose then. ``Still`` stays at one pose (a tripod); ``Handheld`` is a pose
with a ``Hand``'s wander on top (``resting_on_elbows``, ``free_hand``); ``WalkAround`` carries the
camera round the toy with the hand's wander on top. A path's ``moving`` says whether the model's
camera is re-placed for every sub-frame (``recording.py``) or placed once, at the pose at t = 0
(``camera.camera_for``). ``image_shake`` is the smooth whole-image shift that stands for a hand's
shake on a still camera; it moves the picture, not the pose.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from .rotations import rotvec_matrix
from .scene import PIVOT_HEIGHT_M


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


@dataclasses.dataclass(frozen=True)
class Pose:
    """A look-at camera (where it is, the point it looks at, which way is up in its image), then
    turned and shifted by a hand.

    ``turn_deg`` is a rotation vector (deg) in the look-at camera's own axes (x right, y down,
    z forward): the camera turns by |turn| about that axis. ``shift_mm`` moves the camera's centre
    along the look-at camera's axes. Both zero: the look-at camera itself.
    """

    position: tuple  # m, world
    look_at: tuple  # m, world
    roll_deg: float = 0.0
    up_hint_deg: float | None = None  # cameras looking down: world azimuth towards the image top
    turn_deg: tuple = (0.0, 0.0, 0.0)  # the hand's turn, camera axes
    shift_mm: tuple = (0.0, 0.0, 0.0)  # the hand's shift, camera axes

    def look_at_rotation(self) -> np.ndarray:
        """World-to-camera rotation of the look-at camera (no turn)."""
        return camera_rotation(self.position, self.look_at, self.up_hint_deg, self.roll_deg)

    def rotation(self) -> np.ndarray:
        """World-to-camera rotation (rows: camera x right, y down, z forward)."""
        R = self.look_at_rotation()
        if any(self.turn_deg):
            R = rotvec_matrix(np.radians(self.turn_deg)).T @ R
        return R

    def centre(self) -> np.ndarray:
        """The camera's centre, m, world."""
        pos = np.asarray(self.position, float)
        if any(self.shift_mm):
            pos = pos + self.look_at_rotation().T @ (np.asarray(self.shift_mm, float) / 1000)
        return pos


CameraPath = Callable[[float], Pose]  # the camera's pose at time t (s); ``moving``, ``describe``


@dataclasses.dataclass(frozen=True)
class Still:
    """A camera path that stays at one pose (a camera on a tripod)."""

    pose: Pose
    moving: ClassVar[bool] = False

    def __call__(self, t: float) -> Pose:
        return self.pose

    def describe(self) -> dict:
        return {"kind": "still"}


DRIFT_COMPONENTS = 6  # sinusoids per component of the drift
DRIFT_HZ = (0.08, 1.2)  # their frequencies, drawn log-uniform
TREMOR_HZ = (8.0, 12.0)  # the hand's tremor frequency, drawn uniform
TREMOR_SPREAD_HZ = 0.4  # each component's two tremor tones lie within this of it
HAND_GRID_HZ = 1000.0  # the grid on which a hand's mean and RMS are set


@dataclasses.dataclass(frozen=True)
class Hand:
    """A hand's wander about a camera's pose: a turn (deg) and a shift (mm), in the camera's axes.

    Each of the six components (turn about x, y, z; shift along x, y, z) is a drift, the sum of
    DRIFT_COMPONENTS sinusoids at frequencies in DRIFT_HZ with amplitudes in proportion to 1 / f
    (a slow random walk), plus a tremor, two sinusoids within TREMOR_SPREAD_HZ of one frequency in
    TREMOR_HZ (beating, so that it swells and fades), its RMS ``tremor`` times the drift's, all
    drawn from ``seed``. The turn and the shift each have their mean over 0 .. ``span_s`` taken
    off (the pose is the hand's mean place there) and are scaled so that the RMS over that span of
    their magnitudes (the angle between the turned camera and the pose's; the distance between
    their centres) is ``turn_rms_deg`` and ``shift_rms_mm``. The peaks over the span come out at
    about 1.4 to 1.9 times the RMS for the turn and 1.4 to 2.5 times for the shift.
    """

    seed: int
    turn_rms_deg: float
    shift_rms_mm: float
    tremor: float = 0.1
    span_s: float = 8.0
    terms: tuple = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        lo, hi = np.log(DRIFT_HZ[0]), np.log(DRIFT_HZ[1])
        freq = np.exp(rng.uniform(lo, hi, (6, DRIFT_COMPONENTS)))
        amp = rng.uniform(0.5, 1.0, (6, DRIFT_COMPONENTS)) / freq
        phase = rng.uniform(0, 2 * np.pi, (6, DRIFT_COMPONENTS))
        f0 = rng.uniform(*TREMOR_HZ)
        t_freq = f0 + rng.uniform(-TREMOR_SPREAD_HZ, TREMOR_SPREAD_HZ, (6, 2))
        t_amp = rng.uniform(0.5, 1.0, (6, 2))
        t_phase = rng.uniform(0, 2 * np.pi, (6, 2))
        grid = np.arange(0.0, self.span_s, 1.0 / HAND_GRID_HZ)
        drift, tremor = _waves(freq, amp, phase, grid), _waves(t_freq, t_amp, t_phase, grid)
        for group in (slice(0, 3), slice(3, 6)):
            t_amp[group] *= self.tremor * _rms_norm(drift[group]) / _rms_norm(tremor[group])
        total = drift + _waves(t_freq, t_amp, t_phase, grid)
        mean = total.mean(axis=1)
        total -= mean[:, None]
        scale = np.empty(6)
        scale[:3] = self.turn_rms_deg / _rms_norm(total[:3])
        scale[3:] = self.shift_rms_mm / _rms_norm(total[3:])
        freq = np.concatenate([freq, t_freq], axis=1)
        amp = np.concatenate([amp, t_amp], axis=1) * scale[:, None]
        phase = np.concatenate([phase, t_phase], axis=1)
        object.__setattr__(self, "terms", (freq, amp, phase, mean * scale, float(f0)))

    def __call__(self, t: float):
        """(turn_deg (3,), shift_mm (3,)) at time t (s)."""
        freq, amp, phase, mean, _ = self.terms
        out = _waves(freq, amp, phase, np.array([t]))[:, 0] - mean
        return out[:3], out[3:]

    def describe(self) -> dict:
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        return fields | {"tremor_hz": self.terms[4]}


def _waves(freq, amp, phase, t):
    """Per component c (rows), sum over k of amp[c, k] sin(2 pi freq[c, k] t + phase[c, k])."""
    return np.einsum("ck,ckn->cn", amp, np.sin(2 * np.pi * freq[..., None] * t + phase[..., None]))


def _rms_norm(x):
    """RMS over samples (axis 1) of the magnitude of vectors (axis 0)."""
    return float(np.sqrt(np.mean(np.sum(x**2, axis=0))))


ELBOWS = {"turn_rms_deg": 0.22, "shift_rms_mm": 0.6}  # a phone held with the elbows on the table
FREE_HAND = {"turn_rms_deg": 0.9, "shift_rms_mm": 2.4}  # a phone held in free hands


@dataclasses.dataclass(frozen=True)
class Handheld:
    """A camera held at one place: ``pose``, with ``hand``'s turn and shift on top."""

    pose: Pose
    hand: Hand
    moving: ClassVar[bool] = True

    def __call__(self, t: float) -> Pose:
        turn, shift = self.hand(t)
        return dataclasses.replace(self.pose, turn_deg=tuple(turn), shift_mm=tuple(shift))

    def describe(self) -> dict:
        return {"kind": "handheld", "hand": self.hand.describe()}


def resting_on_elbows(pose: Pose, seed: int, span_s: float = 8.0) -> Handheld:
    """A phone held with both elbows on the table (``ELBOWS``): turn RMS 0.22 deg, shift RMS 0.6 mm.

    RMS as ``Hand`` defines it, over 0 .. ``span_s``; the peaks are about 0.3 to 0.4 deg and
    0.8 to 1.5 mm.
    The tremor (8 to 12 Hz) is a tenth of the drift's RMS.
    """
    return Handheld(pose, Hand(seed, **ELBOWS, span_s=span_s))


def free_hand(pose: Pose, seed: int, span_s: float = 8.0) -> Handheld:
    """A phone held in free hands (``FREE_HAND``): turn RMS 0.9 deg, shift RMS 2.4 mm.

    RMS as ``Hand`` defines it, over 0 .. ``span_s``; the peaks are about 1.3 to 1.7 deg and 3.5
    to 5 mm. The tremor (8 to 12 Hz) is a tenth of the drift's RMS.
    """
    return Handheld(pose, Hand(seed, **FREE_HAND, span_s=span_s))


@dataclasses.dataclass(frozen=True)
class WalkAround:
    """A camera carried round the toy, aimed at ``look_at`` all the while, ``hand``'s wander on top.

    Its pose without the hand is ``orbit(distance, elevation_deg, azimuth, look_at, roll_deg)``
    with the azimuth going from ``azimuth_deg`` to ``azimuth_deg + turn_deg`` over 0 ..
    ``span_s`` (smoothly: the walker starts and stops at rest; before 0 and after ``span_s`` it
    stands). ``walk_around`` gives it free hands.
    """

    look_at: tuple
    distance: float
    elevation_deg: float
    azimuth_deg: float
    turn_deg: float
    hand: Hand
    roll_deg: float = 0.0
    moving: ClassVar[bool] = True

    def nominal(self, t: float) -> Pose:
        """The pose at time t without the hand's wander."""
        u = min(max(t / self.hand.span_s, 0.0), 1.0)
        azimuth = self.azimuth_deg + self.turn_deg * u * u * (3 - 2 * u)
        return orbit(self.distance, self.elevation_deg, azimuth, self.look_at, self.roll_deg)

    def __call__(self, t: float) -> Pose:
        return Handheld(self.nominal(t), self.hand)(t)

    def describe(self) -> dict:
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {"kind": "walk-around"} | fields | {"hand": self.hand.describe()}


def walk_around(
    look_at, distance, elevation_deg, azimuth_deg, turn_deg, seed, roll_deg=0.0, span_s=8.0
) -> WalkAround:
    """A walk of ``turn_deg`` round the toy over ``span_s``, in free hands (``FREE_HAND``: turn
    RMS 0.9 deg and shift RMS 2.4 mm about the walking pose)."""
    hand = Hand(seed, **FREE_HAND, span_s=span_s)
    return WalkAround(look_at, distance, elevation_deg, azimuth_deg, turn_deg, hand, roll_deg)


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
    """The pose of a top-like camera whose image shows O at ``pivot_offset_px``.

    The camera is ``off_vertical_deg`` off straight down (displaced towards ``tilt_azimuth_deg``),
    turned by ``turn_deg`` about the vertical (the image's top towards the world azimuth
    90 deg + ``turn_deg``), not rolled; the look-at point (at height ``look_z`` above O) is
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
    return Pose(
        tuple(float(v) for v in pos), tuple(float(v) for v in look), up_hint_deg=90.0 + turn_deg
    )


def orbit(distance, elevation_deg, azimuth_deg, look_at, roll_deg=0.0) -> Pose:
    """The pose of a camera ``distance`` from look_at, its axis ``elevation_deg`` below horizontal.

    The camera stands at world azimuth ``azimuth_deg`` from look_at; the image's up is the world's
    z, then the camera rolls by ``roll_deg``.
    """
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    la = np.asarray(look_at, float)
    off = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), 0])
    off[2] = distance * math.sin(el)
    return Pose(tuple(float(v) for v in la + off), look_at, roll_deg)


def image_shake(rng, n, fps, amplitude):
    """A smooth random whole-image shift (n, 2) px per frame, max |component| = amplitude.

    None where ``amplitude`` is 0 (and then nothing is drawn from ``rng``).
    """
    if amplitude <= 0:
        return None
    t = np.arange(n) / fps
    out = np.zeros((n, 2))
    for axis in range(2):
        for _ in range(4):
            f = rng.uniform(0.3, 2.5)
            out[:, axis] += rng.uniform(0.4, 1.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 7))
    return out * (amplitude / np.max(np.abs(out)))
