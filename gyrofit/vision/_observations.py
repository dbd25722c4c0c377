"""Observations: the angles measured in a recording, frame by frame, as the fit consumes them.

CSV columns (radians, seconds; empty where not measured; ``valid`` is ``true``/``false``)::

    t, alpha, beta, gamma, valid, tip_x, tip_y, ring_x, ring_y[, NAME_x, NAME_y ...]

``valid`` says alpha and beta were measured in that frame (the tip was found and trusted); gamma
is measured where it is not empty (the ring marker too). Marker columns are the pixels detected in
the video as it is (before removing camera shake), OpenCV's convention (pixel centres at integers).
"""

from __future__ import annotations

import os

import equinox as eqx
import numpy as np
from jaxtyping import Bool, Float

from .._errors import InputError
from .._io import read_csv, write_csv

ANGLE_COLUMNS = ("t", "alpha", "beta", "gamma", "valid")


class Observations(eqx.Module):
    """Angles measured from a recording.

    Attributes:
        t: frame times, s.
        alpha, beta, gamma: the study's angles, rad, unwrapped in time; NaN where not measured.
        valid_alpha, valid_beta, valid_gamma: where each angle was measured.
        markers: marker name -> ``(n, 2)`` detected pixels (NaN where not found).
        view: ``top``, ``front``, ``iso`` or ``custom``.
        metadata: how the angles were obtained (video, calibration, stabilisation, counts).
    """

    t: Float[np.ndarray, " n"]
    alpha: Float[np.ndarray, " n"]
    beta: Float[np.ndarray, " n"]
    gamma: Float[np.ndarray, " n"]
    valid_alpha: Bool[np.ndarray, " n"]
    valid_beta: Bool[np.ndarray, " n"]
    valid_gamma: Bool[np.ndarray, " n"]
    markers: dict
    view: str = eqx.field(static=True, default="custom")
    metadata: dict = eqx.field(static=True, default_factory=dict)

    def __check_init__(self):
        n = len(self.t)
        for name in ("alpha", "beta", "gamma", "valid_alpha", "valid_beta", "valid_gamma"):
            if len(getattr(self, name)) != n:
                raise InputError(
                    f"observations: {name} has {len(getattr(self, name))} entries, t has {n}"
                )
        for name, xy in self.markers.items():
            if np.shape(xy) != (n, 2):
                raise InputError(
                    f"observations: marker {name!r} pixels must be ({n}, 2), got {np.shape(xy)}"
                )

    @property
    def n_frames(self) -> int:
        return len(self.t)

    @property
    def valid(self) -> Bool[np.ndarray, " n"]:
        """Frames where alpha and beta were both measured."""
        return self.valid_alpha & self.valid_beta

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV's columns, in order."""
        cols = {
            "t": np.asarray(self.t, float),
            "alpha": np.where(self.valid_alpha, self.alpha, np.nan),
            "beta": np.where(self.valid_beta, self.beta, np.nan),
            "gamma": np.where(self.valid_gamma, self.gamma, np.nan),
            "valid": np.asarray(self.valid, bool),
        }
        names = [n for n in ("tip", "ring") if n in self.markers] + sorted(
            n for n in self.markers if n not in ("tip", "ring")
        )
        for name in names:
            xy = np.asarray(self.markers[name], float)
            cols[f"{name}_x"], cols[f"{name}_y"] = xy[:, 0], xy[:, 1]
        return cols

    def to_csv(self, path: str | os.PathLike) -> None:
        """Write the CSV atomically (see the module docstring for the columns)."""
        write_csv(path, self.columns(), float_format="%.10g")

    @classmethod
    def from_csv(cls, path: str | os.PathLike, view: str = "custom") -> Observations:
        """Read observations written by :meth:`to_csv` (or any CSV with those columns).

        Raises:
            InputError: unreadable file, missing columns, times not increasing.
        """
        cols = read_csv(path, required=ANGLE_COLUMNS)
        t = cols["t"]
        if len(t) == 0:
            raise InputError(f"{str(path)!r} holds no observations (no rows)")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise InputError(f"{str(path)!r}: the t column must be finite and increasing")
        valid = cols["valid"] > 0.5
        alpha, beta, gamma = cols["alpha"], cols["beta"], cols["gamma"]
        markers = {}
        for name in cols:
            if name.endswith("_x") and f"{name[:-2]}_y" in cols:
                base = name[:-2]
                markers[base] = np.stack([cols[name], cols[f"{base}_y"]], axis=1)
        return cls(
            t=t,
            alpha=alpha,
            beta=beta,
            gamma=gamma,
            valid_alpha=valid & np.isfinite(alpha),
            valid_beta=valid & np.isfinite(beta),
            valid_gamma=np.isfinite(gamma),
            markers=markers,
            view=view,
            metadata={"source": str(path)},
        )

    def summary(self) -> str:
        """One line: frames, how many measured, the time span."""
        n = self.n_frames
        return (
            f"{n} frames over {self.t[-1] - self.t[0]:.3g} s: alpha/beta in {int(self.valid.sum())}, "
            f"gamma in {int(np.sum(self.valid_gamma))}"
        )
