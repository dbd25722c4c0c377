"""Camera paths: where the camera is at any instant of a recording, as a phone held by a person.

A :class:`CameraPath` is a function of time (s, the clip's clock) giving the camera then: one
:class:`~gyrofit.camera.Camera` for one time, cameras stacked along the times' axes for an array
of them. It moves a nominal camera (a view's, a preset's, or any camera):

    path          what moves the camera                         turn RMS   shift RMS
    still         nothing (a tripod)                            0          0
    elbows        a hand resting on its elbows on the table     0.22 deg   0.6 mm
    free-hand     a hand held free                              0.9 deg    2.4 mm
    walk-around   a walk of ``walk_deg`` round the toy's        0.9 deg    2.4 mm
                  vertical axis z0, in a free hand              (about the walking camera)

A :class:`Hand` wanders about the camera's place: it turns the camera by a rotation vector
(degrees, in the camera's own axes: x right, y down, z forward) and shifts its centre (mm, along
the same axes). Each of the six components is a drift, the sum of ``DRIFT_TONES`` sinusoids with
frequencies drawn log-uniformly in ``DRIFT_HZ`` and amplitudes in proportion to 1 / f (a slow
wander), plus a tremor, ``TREMOR_TONES`` sinusoids with frequencies in ``TREMOR_HZ`` whose RMS is
``TREMOR_RATIO`` times the drift's. The mean over the recording is taken off (the nominal camera
is the hand's mean place) and the turn and the shift are scaled so that their RMS over the
recording (of the turn's angle, of the shift's length) is the path's.

The walk turns the camera's place and aim about z0 by ``walk_deg * s^2 (3 - 2 s)``, ``s`` going
from 0 to 1 over the recording (counter-clockwise seen from above for a positive turn, as the
view azimuth turns): it starts at the nominal camera and ends ``walk_deg`` round, starting and
stopping at rest.

With camera ``R0, c0`` (rotation, centre), walk turn ``W = Rz(a)`` and the hand's turn
``Q = exp([turn]x)`` and shift ``s``: ``R = Q^T R0 W^T`` and ``c = W c0 + (R0 W^T)^T s``
(``t = -R c``). The random draws come from ``seed`` alone.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from .._constants import CAMERA_PATH_NAMES
from .._errors import InputError
from ..camera import Camera, with_arrays
from ..model._rotation import rot_z, rotation_vector_matrix

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float

DRIFT_TONES = 6
DRIFT_HZ = (0.08, 1.2)
TREMOR_TONES = 2
TREMOR_HZ = (8.0, 12.0)
TREMOR_RATIO = 0.1
HAND_GRID_HZ = 1000.0  # the grid on which the hand's mean and RMS over the recording are taken
# path -> (turn RMS deg, shift RMS mm) of its hand
HANDS = {"elbows": (0.22, 0.6), "free-hand": (0.9, 2.4), "walk-around": (0.9, 2.4)}
DEFAULT_WALK_DEG = 20.0
MAX_WALK_DEG = 180.0
_HAND_STREAM = 0x4A4E44  # keeps the hand's draws apart from the recording's for one seed
assert set(CAMERA_PATH_NAMES) == set(HANDS) | {"still"}


class Hand(Module):
    """A hand's wander (see the module docstring): sinusoids per component, mean taken off.

    Attributes:
        freq_hz: each component's tones' frequencies (turn x, y, z; shift x, y, z).
        amplitude: their amplitudes, deg for the turn's rows, mm for the shift's.
        phase: their phases, rad.
        mean: the mean over the recording taken off each component.
    """

    freq_hz: Float[np.ndarray, "6 k"]
    amplitude: Float[np.ndarray, "6 k"]
    phase: Float[np.ndarray, "6 k"]
    mean: Float[np.ndarray, "6"]

    def components(self, t: Float[np.ndarray, "*times"]) -> Float[np.ndarray, "*times 6"]:
        """The six components at times ``t`` (s)."""
        t = np.asarray(t, float)
        arg = 2 * np.pi * self.freq_hz * t[..., None, None] + self.phase
        return np.sum(self.amplitude * np.sin(arg), axis=-1) - self.mean

    def __call__(self, t):
        """``(turn_deg (*times, 3), shift_mm (*times, 3))`` at times ``t`` (s)."""
        c = self.components(t)
        return c[..., :3], c[..., 3:]


def _rms_length(vectors: Float[np.ndarray, "m 3"]) -> float:
    return float(np.sqrt(np.mean(np.sum(vectors**2, axis=-1))))


def draw_hand(
    seed: int, turn_rms_deg: float, shift_rms_mm: float, start_s: float, end_s: float
) -> Hand:
    """A hand drawn from ``seed``, its mean over ``start_s .. end_s`` zero and its turn's and
    shift's RMS there ``turn_rms_deg`` and ``shift_rms_mm`` (see the module docstring)."""
    rng = np.random.default_rng((_HAND_STREAM, int(seed)))
    lo, hi = np.log(DRIFT_HZ)
    drift_f = np.exp(rng.uniform(lo, hi, (6, DRIFT_TONES)))
    drift_a = rng.uniform(0.5, 1.0, (6, DRIFT_TONES)) / drift_f
    tremor_f = rng.uniform(*TREMOR_HZ, (6, TREMOR_TONES))
    tremor_a = rng.uniform(0.5, 1.0, (6, TREMOR_TONES))
    freq = np.concatenate([drift_f, tremor_f], axis=1)
    phase = rng.uniform(0.0, 2 * np.pi, freq.shape)
    n = max(2, int(math.ceil((end_s - start_s) * HAND_GRID_HZ)) + 1)
    grid = np.linspace(start_s, end_s, n)
    zero = np.zeros(6)

    def tones(amplitude, columns):
        return Hand(freq[:, columns], amplitude, phase[:, columns], zero).components(grid)

    drift = tones(drift_a, slice(0, DRIFT_TONES))
    tremor = tones(tremor_a, slice(DRIFT_TONES, None))
    for group in (slice(0, 3), slice(3, 6)):
        size = _rms_length(tremor[:, group])
        if size > 0:
            tremor_a[group] *= TREMOR_RATIO * _rms_length(drift[:, group]) / size
    amplitude = np.concatenate([drift_a, tremor_a], axis=1)
    total = Hand(freq, amplitude, phase, zero).components(grid)
    mean = total.mean(axis=0)
    total -= mean
    scale = np.empty(6)
    for group, target in ((slice(0, 3), turn_rms_deg), (slice(3, 6), shift_rms_mm)):
        size = _rms_length(total[:, group])
        scale[group] = target / size if size > 0 else 0.0
    return Hand(freq, amplitude * scale[:, None], phase, mean * scale)


class CameraPath(Module):
    """The camera over a recording, a function of time (see the module docstring).

    Attributes:
        camera: the nominal camera (where the hand wanders about; where a walk starts).
        hand: the hand's wander, or None (still).
        kind: ``still``, ``elbows``, ``free-hand`` or ``walk-around``.
        seed: the seed of the hand's draws.
        walk_deg: the walk's turn round z0, degrees (0 but for ``walk-around``).
        start_s, end_s: the recording's span, s (the hand's mean and RMS, the walk's course).
    """

    camera: Camera
    hand: Hand | None
    kind: str = field(static=True)
    seed: int = field(static=True)
    walk_deg: float = field(static=True)
    start_s: float = field(static=True)
    end_s: float = field(static=True)

    @property
    def moving(self) -> bool:
        """False for a still camera (the same camera at every time)."""
        return self.kind != "still"

    def walk_turn_rad(self, t: Float[np.ndarray, "*times"]) -> Float[np.ndarray, "*times"]:
        """The walk's turn round z0 at times ``t``, rad."""
        span = self.end_s - self.start_s
        s = np.clip((np.asarray(t, float) - self.start_s) / span if span > 0 else 1.0, 0.0, 1.0)
        return math.radians(self.walk_deg) * s * s * (3.0 - 2.0 * s)

    def __call__(self, t) -> Camera:
        """The camera at time ``t`` (s), or at each of an array of times (stacked cameras,
        ``K`` ``(*times, 3, 3)``, ``R`` ``(*times, 3, 3)``, ``t`` ``(*times, 3)``, ``dist``
        ``(*times, 5)``)."""
        t = np.asarray(t, float)
        cam = self.camera
        if not self.moving:
            if t.ndim == 0:
                return cam
            arrays = (cam.K, cam.R, cam.t, cam.dist)
            return with_arrays(cam, *(np.broadcast_to(a, (*t.shape, *np.shape(a))) for a in arrays))
        R0, c0 = np.asarray(cam.R, float), cam.center
        W = rot_z(np.broadcast_to(self.walk_turn_rad(t), t.shape))  # (*times, 3, 3)
        R = R0 @ np.swapaxes(W, -1, -2)
        centre = W @ c0
        if self.hand is not None:
            turn_deg, shift_mm = self.hand(t)
            Q = rotation_vector_matrix(np.radians(turn_deg))
            centre = centre + np.einsum("...ji,...j->...i", R, shift_mm / 1000.0)
            R = np.swapaxes(Q, -1, -2) @ R
        translation = -np.einsum("...ij,...j->...i", R, centre)
        K = np.broadcast_to(np.asarray(cam.K, float), (*t.shape, 3, 3)).copy()
        dist = np.broadcast_to(np.asarray(cam.dist, float), (*t.shape, 5)).copy()
        return with_arrays(cam, K, R, translation, dist)

    def describe(self) -> dict:
        """The path for the sidecar: kind, seed, amplitudes, the walk and the span."""
        turn, shift = HANDS.get(self.kind, (0.0, 0.0))
        return {
            "kind": self.kind,
            "seed": self.seed,
            "turn_rms_deg": turn,
            "shift_rms_mm": shift,
            "drift_hz": list(DRIFT_HZ),
            "tremor_hz": list(TREMOR_HZ),
            "tremor_ratio": TREMOR_RATIO,
            "walk_deg": self.walk_deg,
            "span_s": [self.start_s, self.end_s],
            "turn_axes": "a rotation vector in the nominal camera's axes (x right, y down, "
            "z forward); the shift along them",
        }


def _number(name: str, value, low: float | None = None, high: float | None = None) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or (low is not None and value < low)
        or (high is not None and value > high)
    ):
        bounds = "" if low is None else f" in {low:g}..{high:g}"
        raise InputError(f"{name} must be a finite number{bounds}, got {value!r}")
    return float(value)


def camera_path(
    kind: str,
    camera: Camera,
    start_s: float = 0.0,
    end_s: float = 7.0,
    *,
    seed: int = 0,
    walk_deg: float | None = None,
) -> CameraPath:
    """A camera path of one of the kinds (see the module docstring) about ``camera``.

    Arguments:
        kind: ``still``, ``elbows``, ``free-hand`` or ``walk-around``.
        camera: the nominal camera.
        start_s, end_s: the recording's first and last frame times, s.
        seed: seed of the hand's draws (a non-negative integer).
        walk_deg: the walk's turn round z0, degrees (``walk-around`` only; default
            ``DEFAULT_WALK_DEG``).

    Returns:
        A :class:`CameraPath`.

    Raises:
        InputError: an unknown kind, a bad seed, span or turn.
    """
    if kind not in CAMERA_PATH_NAMES:
        raise InputError(
            f"unknown camera path {kind!r} (choose from {', '.join(CAMERA_PATH_NAMES)})"
        )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"the camera path's seed must be a non-negative integer, got {seed!r}")
    start_s, end_s = _number("start_s", start_s), _number("end_s", end_s)
    if end_s < start_s:
        raise InputError(f"the camera path's span {start_s:g} .. {end_s:g} s runs backwards")
    if walk_deg is not None and kind != "walk-around":
        raise InputError(f"a walk's turn applies to the walk-around path, not to {kind!r}")
    walk = 0.0
    if kind == "walk-around":
        walk = DEFAULT_WALK_DEG if walk_deg is None else walk_deg
        walk = _number("the walk's turn (degrees)", walk, -MAX_WALK_DEG, MAX_WALK_DEG)
    hand = None
    if kind != "still":
        hand = draw_hand(int(seed), *HANDS[kind], start_s, end_s)
    return CameraPath(
        camera=camera,
        hand=hand,
        kind=kind,
        seed=int(seed),
        walk_deg=walk,
        start_s=start_s,
        end_s=end_s,
    )
