"""What a fit solves: the observations as arrays, the unknowns' scaling, the fixed inputs.

A :class:`FitProblem` is a pytree of arrays (its names and step budget are static), so one
compiled solver serves every continuation window (windows are masks, not slices) and every
recording whose length falls in the same bucket: the frames are padded to a few sizes
(:func:`frame_bucket`), the padding masked out.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
from equinox import Module, field

from .._constants import DEFAULT_TABLE_HEIGHT_M
from .._errors import InputError
from .._runtime.arrays import on_device
from ..camera import Camera, relative_path
from ..markers import default_markers
from ..model._params import GyroParams
from ..observations import ANGLE_NAMES, Observations
from ..quantities import STATE_NAMES
from ._quantities import scale_of

if TYPE_CHECKING:  # annotations only: the solver is made where a program is traced
    import diffrax
    from jaxtyping import Array, Bool, Float


EXPOSURE_SAMPLES = 5  # instants averaged over an open shutter
DEFAULT_SIGMA_DEG = {"alpha": 0.5, "beta": 0.3, "gamma": 2.0}  # typical extraction noise
# Typical pixel noise of the markers' centres: the ring marker is often partly hidden by the ring
# it sits on, which moves its visible centre by up to a pixel.
DEFAULT_SIGMA_PX = {"tip": 0.5, "ring": 1.0}
PIXEL_MARKERS = ("tip", "ring")
MIN_BUCKET = 32


def frame_bucket(n_frames: int) -> int:
    """The padded length of a recording of ``n_frames``: the smallest ``2**k * {1, 1.25, 1.5,
    1.75}`` (at least ``MIN_BUCKET``) that holds it, so at most a quarter is padding and
    recordings of 150 to 600 frames share 9 compiled programs."""
    n = max(int(n_frames), MIN_BUCKET)
    power = 2 ** (n.bit_length() - 1)  # the largest power of two <= n
    for factor in (1.0, 1.25, 1.5, 1.75, 2.0):
        if power * factor >= n:
            return int(power * factor)
    raise AssertionError("unreachable")


def _pad(values, length: int, fill, axis: int = -1) -> np.ndarray:
    """``values`` padded along ``axis`` (the frames) to ``length`` with ``fill``."""
    values = np.asarray(values)
    widths = [(0, 0)] * values.ndim
    widths[axis] = (0, length - values.shape[axis])
    return np.pad(values, widths, constant_values=fill)


class PixelData(Module):
    """The markers' pixels a pixel-space fit compares with the model's.

    Attributes:
        observed: ``(2, n, 2)`` the tip's and the ring marker's pixels as the mean camera saw
            them (camera shake removed; 0 where not found).
        mask: ``(2, n)`` where each was found.
        sigma: ``(2,)`` their expected noise, px (residual weights).
        body: ``(2, 3)`` their positions on the frame, {3}, m.
        camera: the camera the unknowns ``camera_*`` move from (a moving camera's reference
            frame's).
        path: a camera that moved while it filmed: its path against ``camera`` (None: it stood
            still).
    """

    observed: Float[Array, "2 n 2"]
    mask: Bool[Array, "2 n"]
    sigma: Float[Array, "2"]
    body: Float[Array, "2 3"]
    camera: Camera
    path: PixelPath | None = None


class PixelPath(Module):
    """A moving camera's path in a pixel-space fit: each frame's camera is the (moved) reference
    camera turned by ``rotations`` and moved by ``translations`` scaled by the table's distance
    from the reference camera over the one the path was posed with (``normal``, ``table``).

    Attributes:
        rotations: ``(n, 3, 3)`` each frame's rotation from the reference camera's coordinates.
        translations: ``(n, 3)`` each frame's translation, m, as posed.
        normal: the table's unit normal in the reference camera's coordinates (away from it).
        table: the table's height below O the translations were made with, m.
        estimated: whether the path was estimated from the video (not known, as a render's).
    """

    rotations: Float[Array, "n 3 3"]
    translations: Float[Array, "n 3"]
    normal: Float[Array, "3"]
    table: Float[Array, ""]
    estimated: Bool[Array, ""]


class FitProblem(Module):
    """The unknowns, the data and everything held fixed.

    The optimiser works on scaled unknowns ``theta``: ``value = start + scale * theta`` for each
    name, so that every unknown is O(1) near the answer.

    Attributes:
        names: the unknowns, in order (fitted and nuisance).
        start: their physical start values.
        scale: their typical sizes.
        x0: the initial state the unknowns are put into (at the release time).
        params: the gyroscope the unknowns are put into.
        t_offset: the release time before the first frame, s (>= 0).
        t_rel: frame times since the first frame, s.
        exposure_s: the shutter time each frame is averaged over, s.
        exposure_fractions: instants across each frame's exposure, as fractions of it centred on
            the frame's time (one zero: instants, whatever ``exposure_s``).
        time_shift: added to every frame's time, s (0: a timestamp marks the middle of its
            exposure); the error bars' derivatives are taken with respect to it and
            ``exposure_s``.
        observed: ``(3, n)`` observed alpha, beta, gamma (0 where not measured).
        mask: ``(3, n)`` where each angle was measured (and lies inside the window).
        sigma: ``(3,)`` the angles' expected noise, rad (residual weights).
        rtol, atol: ODE tolerances inside the fit.
        max_steps: the ODE's step budget.
        ode_solver: the diffrax solver of the simulations inside the fit (None:
            ``diffrax.Dopri8()``).
        pixels: the markers' pixels (None: an angle-space fit).
        kind: ``pixels`` (the markers' pixels are compared) or ``angles``.
    """

    names: tuple[str, ...] = field(static=True)
    start: Float[Array, " k"]
    scale: Float[Array, " k"]
    x0: Float[Array, "8"]
    params: GyroParams
    t_offset: Float[Array, ""]
    t_rel: Float[Array, " n"]
    exposure_s: Float[Array, ""]
    exposure_fractions: Float[Array, " s"]
    time_shift: Float[Array, ""]
    observed: Float[Array, "3 n"]
    mask: Bool[Array, "3 n"]
    sigma: Float[Array, "3"]
    rtol: Float[Array, ""]
    atol: Float[Array, ""]
    max_steps: int = field(static=True)
    ode_solver: diffrax.AbstractSolver | None = field(static=True, default=None)
    pixels: PixelData | None = None
    kind: str = field(static=True, default="angles")

    @property
    def exposure_offsets(self):
        """The instants across each frame's exposure, s, relative to its (shifted) time."""
        return self.exposure_s * self.exposure_fractions

    @property
    def n_unknowns(self) -> int:
        return len(self.names)

    def values(self, theta):
        """Physical values of scaled unknowns."""
        return self.start + self.scale * theta

    def theta(self, values):
        """Scaled unknowns of physical values."""
        return (values - self.start) / self.scale

    def windowed(self, limit_s) -> FitProblem:
        """The same problem seeing only the frames up to ``limit_s`` after the first.

        The later frames are masked out, and their times held at the last frame inside (as the
        padding frames repeat the last one), so that the simulations end there: a window's
        solves cost its own length, not the record's. A window holding the whole record is
        the problem itself, to the bit.
        """
        # on the host: an eager JAX operation would compile a program of its own
        t_rel = np.asarray(self.t_rel)
        inside = t_rel <= limit_s + 1e-9
        last = t_rel[inside].max() if inside.any() else t_rel[0]
        mask = on_device(np.asarray(self.mask) & inside[None, :])
        pixels = self.pixels
        if pixels is not None:
            pixel_mask = on_device(np.asarray(pixels.mask) & inside[None, :])
            pixels = dataclasses.replace(pixels, mask=pixel_mask)
        return dataclasses.replace(
            self, mask=mask, t_rel=on_device(np.minimum(t_rel, last)), pixels=pixels
        )

    def residual_frames(self) -> np.ndarray:
        """The frame each entry of the residual vector belongs to (see
        :func:`~gyrofit.fit._residuals.residuals`: pixels ``(marker, frame, u|v)``, angles
        ``(angle, frame)``), on the host."""
        n = self.t_rel.shape[0]
        if self.kind == "pixels":
            return np.tile(np.repeat(np.arange(n), 2), len(PIXEL_MARKERS))
        return np.tile(np.arange(n), len(ANGLE_NAMES))

    @property
    def n_measured(self) -> int:
        """The number of residuals that are measurements."""
        if self.kind == "pixels":
            return 2 * int(np.asarray(self.pixels.mask).sum())
        return int(np.asarray(self.mask).sum())


def make_problem(
    observations: Observations,
    params: GyroParams,
    names: tuple[str, ...],
    guess: dict[str, float],
    sigma_deg: dict[str, float],
    exposure_s: float,
    rtol: float,
    atol: float,
    max_steps: int,
    kind: str = "angles",
    sigma_px: dict[str, float] | None = None,
    ode_solver: diffrax.AbstractSolver | None = None,
    exposure_uncertain: bool = False,
    time_shift: float = 0.0,
) -> FitProblem:
    """A :class:`FitProblem` from observations and a start.

    Arguments:
        observations: the measured angles.
        params: the gyroscope.
        names: the unknowns.
        guess: start values of every state entry, ``t_offset`` and the unknowns.
        sigma_deg: each angle's expected noise, degrees.
        exposure_s: the shutter time each frame is averaged over, s (0: instants).
        rtol, atol, max_steps: the ODE solver's settings.
        kind: ``angles`` or ``pixels`` (needs the observations' camera).
        sigma_px: the markers' expected pixel noise (default ``DEFAULT_SIGMA_PX``).
        ode_solver: the diffrax solver inside the fit (default ``diffrax.Dopri8()``).
        exposure_uncertain: average over instants across the exposure even where
            ``exposure_s`` is 0, so that the residuals' derivative with respect to it exists.
        time_shift: added to every frame's time, s (a timestamp at the opening of an exposure).
    """
    t = np.asarray(observations.t, float)
    n_padded = frame_bucket(len(t))
    # Where the shutter stays open a while, each frame is the mean over EXPOSURE_SAMPLES instants
    # across it (motion blur damps the fast nutation the fit reads alpha_dot0 from).
    if exposure_s > 0 or exposure_uncertain:
        fractions = (np.arange(EXPOSURE_SAMPLES) + 0.5) / EXPOSURE_SAMPLES - 0.5
    else:
        fractions = np.zeros(1)
    masks = np.stack([observations.mask(n) for n in ANGLE_NAMES])
    observed = np.stack(
        [np.where(observations.mask(n), getattr(observations, n), 0.0) for n in ANGLE_NAMES]
    )
    return FitProblem(
        names=tuple(names),
        start=on_device([guess[n] for n in names], np.float64),
        scale=on_device([scale_of(n, guess[n]) for n in names], np.float64),
        x0=on_device([guess[n] for n in STATE_NAMES], np.float64),
        params=params,
        t_offset=on_device(guess["t_offset"], np.float64),
        # padding frames repeat the last time (no longer a simulation) and are masked out
        t_rel=on_device(_pad(t - t[0], n_padded, t[-1] - t[0])),
        exposure_s=on_device(exposure_s, np.float64),
        exposure_fractions=on_device(fractions),
        time_shift=on_device(time_shift, np.float64),
        observed=on_device(_pad(observed, n_padded, 0.0)),
        mask=on_device(_pad(masks, n_padded, False)),
        sigma=on_device([math.radians(sigma_deg[n]) for n in ANGLE_NAMES]),
        rtol=on_device(rtol, np.float64),
        atol=on_device(atol, np.float64),
        max_steps=int(max_steps),
        ode_solver=ode_solver,
        pixels=pixel_data(observations, params, sigma_px, n_padded) if kind == "pixels" else None,
        kind=kind,
    )


def pixel_data(
    observations: Observations,
    params: GyroParams,
    sigma_px: dict[str, float] | None = None,
    n_padded: int | None = None,
) -> PixelData:
    """The markers' pixels of ``observations`` as a pixel-space fit needs them (frames padded
    to ``n_padded``, masked out).

    Raises:
        InputError: no camera, or no tip pixels.
    """
    where = observations.source or "observations"
    if observations.camera is None:
        raise InputError(
            f"{where}: a pixel-space fit needs the camera the pixels were measured with; give it "
            "(camera file) or fit the angles instead (residuals='angles')"
        )
    markers = observations.markers or default_markers(params)
    sigma = {**DEFAULT_SIGMA_PX, **(sigma_px or {})}
    observed, masks, bodies = [], [], []
    for name in PIXEL_MARKERS:
        if name in observations.pixels and name in markers:
            xy = observations.steady_pixels(name)
            ok = np.all(np.isfinite(xy), axis=1)
            if name == "tip":
                ok &= observations.valid  # the frames extraction trusted
        else:
            xy, ok = np.zeros((observations.n_frames, 2)), np.zeros(observations.n_frames, bool)
        observed.append(np.where(ok[:, None], xy, 0.0))
        masks.append(ok)
        bodies.append(
            np.asarray(markers[name].position_m, float) if name in markers else np.zeros(3)
        )
    if not masks[0].any():
        raise InputError(f"{where}: no tip pixels to fit")
    camera = observations.camera
    n_padded = observations.n_frames if n_padded is None else n_padded
    path = None
    if observations.frame_cameras is not None:
        path = pixel_path(observations, n_padded)
    return PixelData(
        observed=on_device(_pad(np.stack(observed), n_padded, 0.0, axis=1)),
        mask=on_device(_pad(np.stack(masks), n_padded, False)),
        sigma=on_device([float(sigma[n]) for n in PIXEL_MARKERS]),
        body=on_device(np.stack(bodies)),
        camera=Camera(
            K=on_device(camera.K, np.float64),
            R=on_device(camera.R, np.float64),
            t=on_device(camera.t, np.float64),
            dist=on_device(camera.dist, np.float64),
            # Static fields are part of a compiled program's key, and the projection needs
            # neither the image size nor the view's name: left out, every camera shares one.
            width=0,
            height=0,
            view="fit",
        ),
        path=path,
    )


def camera_path_record(observations: Observations) -> dict:
    """What the extraction recorded of a moving camera's path (its table's height below O and
    normal), or an empty dict."""
    details = observations.metadata.get("calibration_details") or {}
    return dict(details.get("camera_path") or {})


def pixel_path(observations: Observations, n_padded: int) -> PixelPath:
    """The observations' camera per frame as a path against their camera (padding frames
    hold still); the table as extraction recorded it, else the camera's world down and
    ``DEFAULT_TABLE_HEIGHT_M`` (which then scales nothing the fit moves: the table's height is
    fitted only where it was recorded)."""
    rotations, translations = relative_path(observations.camera, observations.frame_cameras)
    record = camera_path_record(observations)
    normal = record.get("table_normal")
    if normal is None:
        normal = -np.asarray(observations.camera.R, float)[:, 2]
    table = record.get("table_height_m", DEFAULT_TABLE_HEIGHT_M)
    extra = n_padded - len(rotations)
    rotations = np.concatenate([rotations, np.broadcast_to(np.eye(3), (extra, 3, 3))])
    return PixelPath(
        rotations=on_device(rotations, np.float64),
        translations=on_device(_pad(translations, n_padded, 0.0, axis=0), np.float64),
        normal=on_device(np.asarray(normal, float), np.float64),
        table=on_device(float(table), np.float64),
        estimated=on_device(bool(record), bool),
    )
