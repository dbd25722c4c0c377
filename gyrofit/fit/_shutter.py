"""The shutter: how long each frame's exposure lasts and where its timestamp lies in it, known
or assumed with a spread that the error bars carry."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .._constants import TIMESTAMPS
from .._errors import InputError
from ..observations import Observations

# Gauss-Legendre nodes over the timestamps' shifts (exact to degree 9; the middle one moves
# nothing, so four refits)
NODES = 5


@dataclasses.dataclass(frozen=True)
class Shutter:
    """The shutter time and where a frame's timestamp lies in its exposure: known, or assumed
    with a spread that the error bars carry.

    Attributes:
        exposure_s: the shutter time the model averages each frame over, s.
        exposure_sd_s: its standard deviation (0: known).
        time_shift_s: added to every frame's time (a timestamp at the opening of an exposure
            marks a moment half the exposure before its middle; at the close, after it).
        time_shift_sd_s: its root mean square about ``time_shift_s`` over
            :meth:`timestamp_shifts` (0: known, or fitted).
        exposure_from, timestamps_from: where each came from, in words (for fit.json).
    """

    exposure_s: float
    exposure_sd_s: float
    time_shift_s: float
    time_shift_sd_s: float
    exposure_from: str
    timestamps_from: str

    @property
    def longest_exposure_s(self) -> float:
        """The longest shutter time the assumption allows, s: the known one, or the top of the
        uniform spread whose mean and standard deviation are assumed."""
        return self.exposure_s + math.sqrt(3.0) * self.exposure_sd_s

    def timestamp_shifts(self) -> tuple[np.ndarray, np.ndarray]:
        """The shifts of the frames' times that the timestamps' unknown place allows about the
        assumed middle, with their probabilities: anything up to half the longest shutter time
        either way (a timestamp at the opening, or at the close, of an exposure up to that
        long), uniform, as Gauss-Legendre nodes.

        Returns:
            ``(shifts, weights)``, s: empty where the timestamps are known or fitted; else the
            weights sum to 1.
        """
        if self.time_shift_sd_s == 0:
            return np.zeros(0), np.zeros(0)
        nodes, weights = np.polynomial.legendre.leggauss(NODES)
        return 0.5 * self.longest_exposure_s * nodes, weights / 2

    def as_dict(self) -> dict[str, Any]:
        """For fit.json."""
        return dataclasses.asdict(self)

    def with_time_shift_fitted(self) -> Shutter:
        """The same shutter where the frames' times against the release are fitted (nuisance
        ``time_shift``): estimated, their spread no longer a systematic term."""
        return dataclasses.replace(
            self,
            time_shift_sd_s=0.0,
            timestamps_from="unknown: the frames' times against the release fitted "
            "(nuisance time_shift)",
        )


def check_timestamps(timestamps: str | None) -> None:
    """Raise an InputError unless ``timestamps`` is None or one of :data:`TIMESTAMPS`."""
    if timestamps is not None and timestamps not in TIMESTAMPS:
        raise InputError(f"timestamps must be one of {', '.join(TIMESTAMPS)}, got {timestamps!r}")


def shutter_of(observations: Observations, exposure_s, timestamps) -> Shutter:
    """What the fit assumes of the shutter.

    The recording's own exposure (a sidecar's) is known, and its timestamps mark the middle of
    each exposure (as :class:`~gyrofit.observations.Observations` defines). A shutter time given
    by the caller is known, but a real camera does not say where its timestamp lies: the
    middle is assumed, and anything up to the opening or the close of the exposure is as likely
    (:meth:`Shutter.timestamp_shifts`; :func:`~gyrofit.fit.fit` fits the frames' times instead,
    nuisance ``time_shift``, where it can). With neither,
    the exposure is taken as half the frame interval (the middle of what a camera can do) and
    its spread over 0 .. 1 frame interval, uniform, goes into the error bars.

    Arguments:
        observations: the recording (its frames' times and exposure, if known).
        exposure_s: the shutter time the caller gives, s, or None.
        timestamps: ``middle``, ``opening`` or ``close``, where the caller says a frame's time
            lies in its exposure, or None.

    Returns:
        The :class:`Shutter`.

    Raises:
        InputError: ``timestamps`` is none of those.
    """
    check_timestamps(timestamps)
    t = observations.t
    interval = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if exposure_s is not None:
        exposure, exposure_sd, source = float(exposure_s), 0.0, "given"
    elif observations.exposure_s is not None:
        exposure, exposure_sd = float(observations.exposure_s), 0.0
        source = "the recording's"
        timestamps = "middle" if timestamps is None else timestamps
    else:
        exposure, exposure_sd = 0.5 * interval, interval / math.sqrt(12.0)
        source = "unknown: half the frame interval assumed, 0 .. 1 interval in the error bars"
    if timestamps == "middle":
        shift, shift_sd, when = 0.0, 0.0, "the middle of each exposure"
    elif timestamps in ("opening", "close"):  # the middle half an exposure later, or earlier
        sign = 1.0 if timestamps == "opening" else -1.0
        shift, shift_sd, when = sign * 0.5 * exposure, 0.0, f"the {timestamps} of each exposure"
    else:
        # the middle assumed; the opening or the close, up to half the longest exposure either
        # way, as likely as anything between (the root mean square of Shutter.timestamp_shifts)
        longest = exposure if exposure_sd == 0 else interval
        shift, shift_sd = 0.0, 0.5 * longest / math.sqrt(3.0)
        when = (
            "unknown: the middle of each exposure assumed, the opening or the close in the "
            "error bars"
        )
    return Shutter(exposure, exposure_sd, shift, shift_sd, source, when)
