"""A phone's frame clock: frames at a nominal rate, each one's time jittered, some never written.

Slot k of a clip of m slots is exposed at ``t0 + k / fps + j_k``, ``j_k`` a Gaussian jitter of
standard deviation ``jitter_s`` clipped to three of them (none on slot 0, at ``t0``);
``round(drop (m - 2))`` slots other than the first and the last, drawn at random, are dropped
(never written), so the clip keeps its span. The video file stamps each frame with its time on a
``CLOCK_HZ`` clock (rounded), as a phone's muxer writes its sensor's time stamps; OpenCV reads
them back as the frames' positions (``CAP_PROP_POS_MSEC``). Without drops or jitter the clock is
the constant rate (frame k at ``t0 + k / fps``) and the file is written as before.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from .._errors import InputError

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float, Int

CLOCK_HZ = 60_000  # the file's time base (MPEG-4 part 2 allows up to 65535 ticks a second)
MAX_DROP = 0.5
JITTER_CLIP = 3.0  # the jitter is clipped to this many standard deviations
_TIMING_STREAM = 0x54494D  # keeps the clock's draws apart from the recording's for one seed


class FrameClock(Module):
    """When each frame of a clip is exposed (see the module docstring).

    Attributes:
        fps: the nominal rate, frames per second.
        slots: the slot of each frame written.
        dropped: the slots dropped.
        offsets: each frame's time from the start ``t0``, s (``slots / fps`` plus the jitter).
        drop: the fraction of slots dropped.
        jitter_s: the jitter's standard deviation, s.
        seed: the seed of the draws.
    """

    fps: float = field(static=True)
    slots: Int[np.ndarray, " n"]
    dropped: Int[np.ndarray, " d"]
    offsets: Float[np.ndarray, " n"]
    drop: float = field(static=True)
    jitter_s: float = field(static=True)
    seed: int = field(static=True)

    @property
    def variable(self) -> bool:
        """True when the frames are not at the constant rate (drops or jitter)."""
        return self.drop > 0 or self.jitter_s > 0

    def stamps(self) -> Int[np.ndarray, " n"]:
        """The file's time stamps, ticks of ``CLOCK_HZ`` from the first frame."""
        return np.rint((self.offsets - self.offsets[0]) * CLOCK_HZ).astype(np.int64)

    def describe(self) -> dict:
        """The clock for the sidecar."""
        return {
            "kind": "phone" if self.variable else "constant",
            "nominal_fps": self.fps,
            "drop": self.drop,
            "jitter_s": self.jitter_s,
            "seed": self.seed,
            "slots": self.slots.tolist(),
            "dropped_slots": self.dropped.tolist(),
            "clock_hz": CLOCK_HZ,
            "stamps": self.stamps().tolist(),
            "note": "frame k is slot slots[k], exposed at t[k] (true, s); the video stamps it "
            "stamps[k] / clock_hz s after the first frame; dropped slots were never written",
        }


def check_clock_settings(fps: float, drop: float, jitter_s: float) -> None:
    """Check a frame clock's settings before any work.

    Arguments:
        fps: the nominal rate.
        drop: the fraction of slots dropped, 0 .. ``MAX_DROP``.
        jitter_s: the jitter's standard deviation, s.

    Raises:
        InputError: a drop fraction or jitter out of range.
    """
    for name, value in (("the dropped fraction", drop), ("the frame time jitter", jitter_s)):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value < 0
        ):
            raise InputError(f"{name} must be a non-negative number, got {value!r}")
    if drop > MAX_DROP:
        raise InputError(f"the dropped fraction must be at most {MAX_DROP:g}, got {drop!r}")
    if JITTER_CLIP * jitter_s >= 0.5 / fps:
        raise InputError(
            f"the frame time jitter {1000 * jitter_s:g} ms is too large at {fps:g} fps (three of "
            f"it must stay under half a frame interval, {500 / fps:.3g} ms)"
        )


def frame_clock(
    n_slots: int, fps: float, drop: float = 0.0, jitter_s: float = 0.0, seed: int = 0
) -> FrameClock:
    """The frame clock of a clip of ``n_slots`` slots at ``fps`` (see the module docstring).

    Arguments:
        n_slots: slots at the nominal rate (frames without drops).
        fps: the nominal rate.
        drop: the fraction of slots dropped, 0 .. ``MAX_DROP``.
        jitter_s: the jitter's standard deviation, s; three of them stay under half a frame
            interval (the frames keep their order).
        seed: seed of the draws.

    Raises:
        InputError: a drop fraction or jitter out of range.
    """
    check_clock_settings(fps, drop, jitter_s)
    rng = np.random.default_rng((_TIMING_STREAM, int(seed)))
    jitter = np.zeros(n_slots)
    if jitter_s > 0:
        clip = JITTER_CLIP * jitter_s
        jitter = np.clip(rng.normal(0.0, jitter_s, n_slots), -clip, clip)
        jitter[0] = 0.0
    inner = np.arange(1, n_slots - 1)
    count = int(round(drop * inner.size))
    dropped = np.sort(rng.choice(inner, count, replace=False)) if count else inner[:0]
    slots = np.setdiff1d(np.arange(n_slots), dropped)
    return FrameClock(
        fps=float(fps),
        slots=slots,
        dropped=dropped,
        offsets=slots / fps + jitter[slots],
        drop=float(drop),
        jitter_s=float(jitter_s),
        seed=int(seed),
    )
