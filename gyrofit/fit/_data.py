"""What a fit works on: observed angle time series with masks (from ``extract`` or a CSV)."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from .._errors import InputError
from .._io import read_csv

ANGLE_NAMES = ("alpha", "beta", "gamma")
MIN_VALID_FRAMES = 10


@dataclasses.dataclass(frozen=True)
class FitData:
    """Observed angles, radians, at frame times; ``mask_*`` says where each one was measured.

    Attributes:
        t: frame times, s (increasing).
        alpha, beta, gamma: the study's angles (unwrapped), NaN where not measured.
        mask_alpha, mask_beta, mask_gamma: True where the angle is a measurement.
        view: the camera view the angles came from (``top``, ``front``, ``iso`` or ``unknown``).
        source: where the data came from, for reports.
        exposure_s: the camera's shutter time, s: each frame's angles are the mean over
            ``t -+ exposure_s / 2`` (0: instantaneous, or unknown).
    """

    t: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    mask_alpha: np.ndarray
    mask_beta: np.ndarray
    mask_gamma: np.ndarray
    view: str = "unknown"
    source: str = ""
    exposure_s: float = 0.0

    @property
    def n_frames(self) -> int:
        return int(self.t.size)

    def mask(self, name: str) -> np.ndarray:
        return getattr(self, f"mask_{name}")

    def observed(self, name: str) -> bool:
        return bool(self.mask(name).any())


def fit_data(
    t,
    alpha,
    beta=None,
    gamma=None,
    valid=None,
    *,
    view: str = "unknown",
    source: str = "",
    exposure_s: float = 0.0,
) -> FitData:
    """Build and check :class:`FitData` from arrays (NaN or ``valid`` False = not measured).

    Raises:
        InputError: non-increasing times, too few valid frames, all frames invalid, an exposure
            that is negative or longer than the frame interval.
    """
    t = np.asarray(t, dtype=float)
    n = t.size
    if t.ndim != 1 or n == 0:
        raise InputError(f"{source or 'observations'}: no frames")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError(f"{source or 'observations'}: frame times must be finite and increasing")
    valid = np.ones(n, bool) if valid is None else np.asarray(valid).astype(float) > 0.5
    columns = {}
    for name, values in (("alpha", alpha), ("beta", beta), ("gamma", gamma)):
        values = np.full(n, np.nan) if values is None else np.asarray(values, dtype=float)
        if values.shape != (n,):
            raise InputError(
                f"{source or 'observations'}: {name} has {values.size} values, t has {n}"
            )
        mask = valid & np.isfinite(values)
        columns[name] = np.where(mask, values, np.nan)
        columns[f"mask_{name}"] = mask
    n_valid = int(columns["mask_alpha"].sum())
    if n_valid == 0:
        raise InputError(f"{source or 'observations'}: every frame is invalid (no alpha measured)")
    if n_valid < MIN_VALID_FRAMES:
        raise InputError(
            f"{source or 'observations'}: only {n_valid} valid frames with alpha; a fit needs at "
            f"least {MIN_VALID_FRAMES}"
        )
    exposure_s = check_exposure(exposure_s, t, source)
    return FitData(t=t, **columns, view=view, source=source, exposure_s=exposure_s)


def check_exposure(exposure_s, t, source: str = "") -> float:
    """The shutter time as a float, checked against the frame times (0 <= exposure <= interval)."""
    try:
        exposure = float(exposure_s)
    except (TypeError, ValueError):
        raise InputError(
            f"{source or 'observations'}: exposure {exposure_s!r} is not a number"
        ) from None
    interval = float(np.min(np.diff(t))) if len(t) > 1 else np.inf
    if not (math.isfinite(exposure) and 0.0 <= exposure <= interval * (1 + 1e-9)):
        raise InputError(
            f"{source or 'observations'}: exposure {exposure_s!r} s must lie between 0 and "
            f"the frame interval ({interval:.4g} s)"
        )
    return exposure


def read_observations(path: str | os.PathLike, view: str = "unknown") -> FitData:
    """Read an observations CSV (columns ``t,alpha,beta,gamma,valid``; beta and gamma optional)."""
    table = read_csv(path, required=("t", "alpha", "valid"))
    return fit_data(
        table["t"],
        table["alpha"],
        table.get("beta"),
        table.get("gamma"),
        table["valid"],
        view=view,
        source=os.fspath(path),
    )


def from_observations(observations, source: str = "") -> FitData:
    """Adapt the observations of :func:`gyrofit.vision.extract` (``t``, ``alpha``, ``beta``,
    ``gamma`` with ``valid_alpha``/``valid_beta``/``valid_gamma``, ``view``, ``metadata``)."""

    def measured(name):
        values = np.asarray(getattr(observations, name), dtype=float)
        valid = getattr(observations, f"valid_{name}", None)
        return values if valid is None else np.where(np.asarray(valid, bool), values, np.nan)

    metadata = getattr(observations, "metadata", {}) or {}
    return fit_data(
        np.asarray(observations.t),
        measured("alpha"),
        measured("beta"),
        measured("gamma"),
        view=str(getattr(observations, "view", "unknown") or "unknown"),
        source=source or str(metadata.get("video", "") or ""),
        exposure_s=metadata.get("exposure_s") or 0.0,
    )
