"""Observations: what a recording shows, frame by frame: the angles and the marker pixels.

``gyrofit extract`` makes them, ``gyrofit fit`` consumes them, and the CSV carries them between the
two. Columns (seconds, radians, pixels; empty where not measured; ``valid`` is ``true``/``false``)::

    t, alpha, beta, gamma, valid, tip_x, tip_y, ring_x, ring_y[, NAME_x, NAME_y ...]
    [, shake_dx, shake_dy, shake_rot]

One rule reads them: ``valid`` says the tip was found and trusted in that frame, so alpha and beta
are measured there; gamma is measured where the frame is valid and gamma is not empty (it needs
the ring marker too). Marker columns are the pixels detected in the video as it is; the
``shake_*`` columns are each frame's camera motion against the recording's mean camera (pixels,
pixels, radians; see :func:`shake_unwarp`), so that the pixels the mean camera would have seen are
:meth:`Observations.steady_pixels`.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np
from equinox import Module, field

from ._errors import InputError
from ._runtime.io import read_csv, write_csv
from .camera import Camera
from .model._rotation import array_namespace, wrap_angle

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Bool, Float

ANGLE_NAMES = ("alpha", "beta", "gamma")
# alpha and gamma are turns (compared modulo 2 pi); beta is a tilt in [0, pi].
WRAPPED_ANGLES = ("alpha", "gamma")
SHAKE_COLUMNS = ("shake_dx", "shake_dy", "shake_rot")
REQUIRED_COLUMNS = ("t", "alpha", "valid")


def angle_difference(name: str, predicted, observed):
    """``predicted - observed`` in radians, wrapped to (-pi, pi] for the angles that turn."""
    diff = predicted - observed
    return wrap_angle(diff) if name in WRAPPED_ANGLES else diff


def shake_warp(points, shake, center):
    """Where a camera moved by ``shake = (dx, dy, theta)`` (theta in radians, about the image
    centre ``center``) sees what the mean camera sees at ``points``:
    ``c + A(theta) (p - c) + d``."""
    xp = array_namespace(points, shake)
    dx, dy, theta = shake[..., 0:1], shake[..., 1:2], shake[..., 2:3]
    c, s = xp.cos(theta), xp.sin(theta)
    rel = points - center
    x = c * rel[..., 0:1] - s * rel[..., 1:2] + center[0] + dx
    y = s * rel[..., 0:1] + c * rel[..., 1:2] + center[1] + dy
    return xp.concatenate([x, y], axis=-1)


def shake_unwarp(points, shake, center):
    """The inverse of :func:`shake_warp`: the mean camera's pixels of a shaken frame's points."""
    xp = array_namespace(points, shake)
    dx, dy, theta = shake[..., 0:1], shake[..., 1:2], shake[..., 2:3]
    c, s = xp.cos(theta), xp.sin(theta)
    rel_x = points[..., 0:1] - center[0] - dx
    rel_y = points[..., 1:2] - center[1] - dy
    return xp.concatenate(
        [c * rel_x + s * rel_y + center[0], -s * rel_x + c * rel_y + center[1]], axis=-1
    )


class Observations(Module):
    """Angles and marker pixels measured in a recording.

    Attributes:
        t: frame times, s (increasing).
        alpha, beta, gamma: the study's angles, rad, unwrapped in time; NaN where not measured.
        valid_alpha, valid_beta, valid_gamma: where each angle was measured.
        pixels: marker name -> ``(n, 2)`` pixels as detected (NaN where not found).
        shake: ``(n, 3)`` each frame's camera motion against the mean camera (px, px, rad).
        image_size: ``(width, height)`` of the video, pixels (None if unknown).
        camera: the (mean) camera the angles were measured with, if known; for a camera that
            moved while it filmed, the reference frame's.
        frame_cameras: the recording's camera per frame (a :class:`~gyrofit.camera.Camera` whose
            arrays have a leading frame axis), where the camera moved; None: it stood still
            (``camera``). The pixels are then each frame's own, as that frame's camera saw them.
        markers: the markers' layout on the toy (:class:`gyrofit.markers.Marker` by name), if
            known.
        view: ``top``, ``front``, ``iso``, ``custom`` or ``unknown``.
        exposure_s: the shutter time, s: each frame shows the mean over ``t -+ exposure_s / 2``
            (None: unknown).
        source: where they came from (a video or CSV path).
        metadata: how they were obtained (calibration, stabilisation, counts), for the record.
    """

    t: Float[np.ndarray, " n"]
    alpha: Float[np.ndarray, " n"]
    beta: Float[np.ndarray, " n"]
    gamma: Float[np.ndarray, " n"]
    valid_alpha: Bool[np.ndarray, " n"]
    valid_beta: Bool[np.ndarray, " n"]
    valid_gamma: Bool[np.ndarray, " n"]
    pixels: dict
    shake: Float[np.ndarray, "n 3"]
    image_size: tuple | None = field(static=True, default=None)
    camera: Camera | None = None
    frame_cameras: Camera | None = None
    markers: dict | None = None
    view: str = field(static=True, default="unknown")
    exposure_s: float | None = field(static=True, default=None)
    source: str = field(static=True, default="")
    metadata: dict = field(static=True, default_factory=dict)

    def __check_init__(self):
        where = self.source or "observations"
        n = len(self.t)
        if np.ndim(self.t) != 1 or n == 0:
            raise InputError(f"{where}: no frames")
        if not np.all(np.isfinite(self.t)) or np.any(np.diff(self.t) <= 0):
            raise InputError(f"{where}: frame times must be finite and increasing")
        for name in ANGLE_NAMES + tuple(f"valid_{a}" for a in ANGLE_NAMES):
            if np.shape(getattr(self, name)) != (n,):
                raise InputError(
                    f"{where}: {name} has {np.size(getattr(self, name))} entries, t has {n}"
                )
        for name in ANGLE_NAMES:
            measured = getattr(self, f"valid_{name}")
            if not np.all(np.isfinite(getattr(self, name))[measured]):
                raise InputError(f"{where}: {name} is marked measured where it is not a number")
        for name, xy in self.pixels.items():
            if np.shape(xy) != (n, 2):
                raise InputError(
                    f"{where}: marker {name!r} pixels must be ({n}, 2), got {np.shape(xy)}"
                )
        if np.shape(self.shake) != (n, 3) or not np.all(np.isfinite(self.shake)):
            raise InputError(f"{where}: shake must be ({n}, 3) finite numbers")
        if self.frame_cameras is not None and np.shape(self.frame_cameras.R) != (n, 3, 3):
            raise InputError(
                f"{where}: frame_cameras must hold one camera per frame ({n}), got "
                f"{np.shape(self.frame_cameras.R)[:-2]}"
            )
        if self.exposure_s is not None:
            interval = float(np.min(np.diff(self.t))) if n > 1 else np.inf
            if not (np.isfinite(self.exposure_s) and 0 <= self.exposure_s <= interval * 1.000001):
                raise InputError(
                    f"{where}: exposure {self.exposure_s!r} s must lie between 0 and the frame "
                    f"interval ({interval:.4g} s)"
                )

    @property
    def n_frames(self) -> int:
        return len(self.t)

    @property
    def valid(self) -> Bool[np.ndarray, " n"]:
        """Frames where alpha and beta were both measured."""
        return self.valid_alpha & self.valid_beta

    def mask(self, name: str) -> Bool[np.ndarray, " n"]:
        """Where ``name`` (an angle) was measured."""
        return getattr(self, f"valid_{name}")

    def observed(self, name: str) -> bool:
        """Whether ``name`` was measured in any frame."""
        return bool(self.mask(name).any())

    def replace(self, **changes) -> Observations:
        import dataclasses

        return dataclasses.replace(self, **changes)

    def steady_pixels(self, name: str) -> Float[np.ndarray, "n 2"]:
        """A marker's pixels as the mean camera would have seen them (camera shake removed)."""
        xy = np.asarray(self.pixels[name], float)
        if not np.any(self.shake):
            return xy
        size = self.image_size
        if size is None and self.camera is not None:
            size = (self.camera.width, self.camera.height)
        if size is None:
            raise InputError(
                f"{self.source or 'observations'}: the image size is unknown (give the camera)"
            )
        center = (np.asarray(size, float) - 1.0) / 2.0
        return shake_unwarp(xy, np.asarray(self.shake, float), center)

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV's columns, in order."""
        cols = {
            "t": np.asarray(self.t, float),
            **{
                name: np.where(self.mask(name), getattr(self, name), np.nan) for name in ANGLE_NAMES
            },
            "valid": np.asarray(self.valid, bool),
        }
        first = [n for n in ("tip", "ring") if n in self.pixels]
        names = first + sorted(n for n in self.pixels if n not in first)
        for name in names:
            xy = np.asarray(self.pixels[name], float)
            cols[f"{name}_x"], cols[f"{name}_y"] = xy[:, 0], xy[:, 1]
        if np.any(self.shake):
            for i, column in enumerate(SHAKE_COLUMNS):
                cols[column] = np.asarray(self.shake[:, i], float)
        return cols

    def to_csv(self, path: str | os.PathLike) -> None:
        """Write the CSV atomically (see the module docstring for the columns)."""
        write_csv(path, self.columns(), float_format="%.10g")

    def summary(self) -> str:
        """One line: frames, how many measured, the time span."""
        return (
            f"{self.n_frames} frames over {self.t[-1] - self.t[0]:.3g} s: alpha/beta in "
            f"{int(self.valid.sum())}, gamma in {int(np.sum(self.valid_gamma))}"
        )


def observations_from_arrays(
    t,
    alpha,
    beta=None,
    gamma=None,
    valid=None,
    *,
    pixels: dict | None = None,
    shake=None,
    image_size=None,
    camera: Camera | None = None,
    markers: dict | None = None,
    view: str = "unknown",
    exposure_s: float | None = None,
    source: str = "",
    metadata: dict[str, Any] | None = None,
    frame_cameras: Camera | None = None,
) -> Observations:
    """:class:`Observations` from arrays by the CSV's rule: alpha and beta are measured where
    ``valid`` (default everywhere) and finite, gamma where ``valid`` and finite.

    Raises:
        InputError: shapes that disagree, times that do not increase, a bad exposure.
    """
    t = np.asarray(t, dtype=float)
    n = t.size
    where = source or "observations"
    valid = np.ones(n, bool) if valid is None else np.asarray(valid).astype(float) > 0.5
    if valid.shape != (n,):
        raise InputError(f"{where}: valid has {valid.size} values, t has {n}")
    angles, masks = {}, {}
    for name, values in (("alpha", alpha), ("beta", beta), ("gamma", gamma)):
        values = np.full(n, np.nan) if values is None else np.asarray(values, dtype=float)
        if values.shape != (n,):
            raise InputError(f"{where}: {name} has {values.size} values, t has {n}")
        masks[f"valid_{name}"] = valid & np.isfinite(values)
        angles[name] = np.where(masks[f"valid_{name}"], values, np.nan)
    shake = np.zeros((n, 3)) if shake is None else np.asarray(shake, float)
    return Observations(
        t=t,
        **angles,
        **masks,
        pixels={k: np.asarray(v, float) for k, v in (pixels or {}).items()},
        shake=shake,
        image_size=None if image_size is None else tuple(int(s) for s in image_size),
        camera=camera,
        frame_cameras=frame_cameras,
        markers=None if markers is None else dict(markers),
        view=view,
        exposure_s=None if exposure_s is None else float(exposure_s),
        source=source,
        metadata=dict(metadata or {}),
    )


def read_observations(
    path: str | os.PathLike,
    *,
    view: str = "unknown",
    exposure_s: float | None = None,
    image_size=None,
    camera: Camera | None = None,
    markers: dict | None = None,
    frame_cameras: Camera | None = None,
    metadata: dict[str, Any] | None = None,
) -> Observations:
    """Read an observations CSV (see the module docstring; ``beta`` and ``gamma`` optional).

    Arguments:
        path: the CSV.
        view: a label for the view.
        exposure_s: the camera's shutter time, s, if known.
        image_size: the video's ``(width, height)`` (default the camera's).
        camera: the camera the angles were measured with (a pixel-space fit needs it).
        markers: the toy's marker layout (default: none recorded).
        frame_cameras: the camera per frame, where the camera moved.
        metadata: how they were obtained (the camera file's record, for instance).

    Raises:
        InputError: unreadable file, missing columns, no rows, times not increasing.
    """
    cols = read_csv(path, required=REQUIRED_COLUMNS)
    if len(cols["t"]) == 0:
        raise InputError(f"{str(path)!r} holds no observations (no rows)")
    pixels = {
        name[:-2]: np.stack([cols[name], cols[f"{name[:-2]}_y"]], axis=1)
        for name in cols
        if name.endswith("_x") and f"{name[:-2]}_y" in cols and not name.startswith("shake_")
    }
    shake = None
    if all(c in cols for c in SHAKE_COLUMNS):
        shake = np.nan_to_num(np.stack([cols[c] for c in SHAKE_COLUMNS], axis=1))
    return observations_from_arrays(
        cols["t"],
        cols["alpha"],
        cols.get("beta"),
        cols.get("gamma"),
        cols["valid"],
        pixels=pixels,
        shake=shake,
        image_size=image_size,
        camera=camera,
        markers=markers,
        view=view,
        exposure_s=exposure_s,
        source=os.fspath(path),
        frame_cameras=frame_cameras,
        metadata=metadata,
    )
