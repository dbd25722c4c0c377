"""When each frame is exposed, and the sub-frames whose average makes it.

A tripod case's frames come at k / fps; a phone's (``PhoneTiming``) come at a jittered nominal
rate with some frames dropped, and its file stamps them on the container's clock.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .rotations import quat_to_matrix


@dataclasses.dataclass(frozen=True)
class PhoneTiming:
    """A phone's frame clock: nominal slots k / fps, each frame's time jittered, some dropped.

    Over the slots k = 0 .. m - 1 of ``span_s`` (m = floor(span_s fps) + 1; of the recording
    where that is longer), slot k is exposed at k / fps + a Gaussian jitter of ``jitter_s``
    (clipped to 3 sigma; none on slot 0, which is at t = 0), and ``round(drop (m - 2))`` slots
    other than the first and the last, drawn from ``seed``, are dropped (never written). A
    recording shorter than ``span_s`` is the start of that one. The file's time stamps are the
    true times on a ``clock_hz`` clock (rounded), as a phone's muxer writes its sensor's time
    stamps.
    """

    seed: int
    drop: float = 0.03
    jitter_s: float = 0.25e-3
    clock_hz: int = 90_000
    span_s: float = 8.0

    def frames(self, fps, t_end):
        """(the kept frames' true times, s; their slots; the dropped slots) up to ``t_end``."""
        n = int(math.floor(t_end * fps + 1e-9)) + 1
        m = max(n, int(math.floor(self.span_s * fps + 1e-9)) + 1)
        rng = np.random.default_rng(self.seed)
        jitter = np.clip(rng.normal(0.0, self.jitter_s, m), -3 * self.jitter_s, 3 * self.jitter_s)
        jitter[0] = 0.0
        dropped = np.sort(rng.choice(np.arange(1, m - 1), round(self.drop * (m - 2)), False))
        dropped = dropped[dropped < n]
        slots = np.setdiff1d(np.arange(n), dropped)
        return slots / fps + jitter[slots], slots, dropped

    def stamps(self, times):
        """The file's time stamps of frames at ``times``: ticks of the ``clock_hz`` clock."""
        return np.round(np.asarray(times) * self.clock_hz).astype(np.int64)


@dataclasses.dataclass
class Plan:
    """One recording's sample times: frames and sub-frames, each an index into ``times``."""

    frame_times: np.ndarray
    offsets: dict  # S -> the S sub-frame offsets from the frame's time, s
    times: np.ndarray  # sorted unique sample times
    frame_index: np.ndarray  # (n,) into times
    sub_index: dict  # S -> (n, S) into times
    exposure: float


def make_plan(fps, t_end, subframes, shutter=0.5, frame_times=None, opening=False):
    """Sample times: every frame's time and its sub-frames for each count S in ``subframes``.

    With S sub-frames, frame k averages t_k + exposure ((j + 0.5) / S - 0.5), j = 0 .. S - 1
    (``opening``: t_k + exposure (j + 0.5) / S, the exposure opening at t_k); the exposure is
    ``shutter`` / fps. The frames are at k / fps up to ``t_end``, or at ``frame_times``.
    """
    if frame_times is None:
        n = int(math.floor(t_end * fps + 1e-9)) + 1
        frame_times = np.arange(n) / fps
    n = len(frame_times)
    exposure = shutter / fps
    counts = range(subframes[0], subframes[1] + 1)
    centre = 0.0 if opening else 0.5
    offsets = {S: exposure * ((np.arange(S) + 0.5) / S - centre) for S in counts}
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


def choose_subframes(case, toy, camera, plan, qpos, cameras=None):
    """Sub-frames per frame: enough that the toy moves at most SUBFRAME_SPACING_PX between two.

    The motion is the largest image displacement of the toy's outline (rings, rotor rim,
    stickers) over the exposure; the count is clipped to ``case.subframes`` (fewest, most).
    ``cameras`` (one per sample time, a moving camera) or ``camera`` (a still one) sees it.
    """
    lo, hi = case.subframes
    ends = plan.sub_index[hi][:, [0, -1]]  # first and last of the finest set
    R = quat_to_matrix(qpos[ends][..., :4])  # (n, 2, 3, 3)
    world = np.einsum("nkij,pj->nkpi", R, toy.outline_points())
    if cameras is None:
        uv, _ = camera.project(world)
    else:
        uv = np.array(
            [[cameras[i].project(w)[0] for i, w in zip(e, ws)] for e, ws in zip(ends, world)]
        )
    motion = np.linalg.norm(uv[:, 1] - uv[:, 0], axis=-1).max(axis=1) * hi / (hi - 1)
    return np.clip(np.ceil(motion / SUBFRAME_SPACING_PX), lo, hi).astype(int), motion


def jitter_pattern(n):
    """n sub-pixel offsets (px) with mean zero, spread over a pixel (an R2 low-discrepancy set)."""
    g = 1.32471795724474602596
    k = np.arange(n)[:, None]
    pts = (0.5 + k * np.array([1 / g, 1 / g**2])) % 1.0 - 0.5
    return pts - pts.mean(axis=0)
