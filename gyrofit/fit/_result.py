"""What a fit hands back: :class:`FitResult`, and ``fit.json`` (:meth:`FitResult.summary`)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from ..camera import Camera
from ..model._params import GyroParams
from ..observations import ANGLE_NAMES, Observations
from ..quantities import STATE_NAMES
from ._friction import FrictionChoice
from ._shutter import Shutter
from ._starts import StartOutcome
from ._uncertainty import UncertaintyReport

if TYPE_CHECKING:
    from jaxtyping import Float


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`~gyrofit.fit.fit`. Values are SI, angles in radians, named as in the CSVs.

    Attributes:
        names: the fitted quantities, in order.
        fitted, stderr: value and standard error of each fitted quantity.
        correlation: correlation matrix of the fitted quantities (order of ``names``).
        converged: whether the optimiser met its stopping test *and* the fit is plausible;
            ``reason`` says why not.
        reason: why it did or did not converge.
        loss: 1/2 sum of squared weighted residuals at the optimum.
        rmse_deg: residual RMS per observed angle, degrees.
        iterations: the solver's iterations for the best start (the last stage).
        seconds: wall time of the fit.
        warnings: identifiability and quality warnings.
        nuisance: unknowns fitted but not asked for (alpha0, gamma0): value and standard error.
        initial: the start of every unknown, from the data.
        x0: the full initial state used (fitted and fixed entries), at the release time.
        t_offset: the release time before the first frame, s.
        params: the gyroscope with any fitted parameters.
        observations: the data fitted.
        predicted: the fitted model's alpha, beta, gamma at the frames.
        method: the solver's name.
        starts: each start's screened cost and, if refined, its outcome.
        sigma_deg: the angles' expected noise (residual weights), degrees.
        uncertainty: how the standard errors were made, their statistical and systematic parts.
        shutter: what was known of the shutter and the frames' timestamps, and what was
            assumed.
        exposure_s: the shutter time the simulation was averaged over, s.
        residual_kind: what was compared: ``pixels`` or ``angles``.
        rmse_px: residual RMS per marker, px (a pixel-space fit).
        camera: the camera as fitted (a pixel-space fit), else None; for a camera that moved,
            the reference frame's.
        frame_cameras: a moving camera's camera per frame as fitted (a pixel-space fit), else
            None.
        timings: where the seconds went: ``tracing``, ``lowering``, ``compiling``,
            ``cache_loading`` (making the programs) and ``computing`` (the rest), s.
        interval95: each fitted quantity's 95% interval ``(low, high)``.
        friction: which friction model was fitted and why (None: one model fitted alone).
        release: whether the push at the release was fitted and why (None: not decided).
        held: every quantity the fit could adjust that it held: value, unit and why.
        confounded: the combinations the data determine of confounded pairs
            (:func:`~._held.confounded_combinations`).
        adequacy: what the adequacy checks found (:class:`~._adequacy.Adequacy`; None: not
            made, every solve failed).
    """

    names: tuple[str, ...]
    fitted: dict[str, float]
    stderr: dict[str, float]
    correlation: np.ndarray
    converged: bool
    reason: str
    loss: float
    rmse_deg: dict[str, float]
    iterations: int
    seconds: float
    warnings: list[str]
    nuisance: dict[str, dict[str, float]]
    initial: dict[str, float]
    x0: np.ndarray
    t_offset: float
    params: GyroParams
    observations: Observations
    predicted: dict[str, np.ndarray]
    method: str
    starts: tuple[StartOutcome, ...]
    sigma_deg: dict[str, float]
    uncertainty: UncertaintyReport
    shutter: Shutter
    exposure_s: float = 0.0
    residual_kind: str = "angles"
    rmse_px: dict[str, float] = dataclasses.field(default_factory=dict)
    camera: Camera | None = None
    timings: dict[str, float] = dataclasses.field(default_factory=dict)
    interval95: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    friction: FrictionChoice | None = None
    frame_cameras: Camera | None = None
    release: Any = None
    held: dict[str, dict] = dataclasses.field(default_factory=dict)
    confounded: list[dict] = dataclasses.field(default_factory=list)
    adequacy: Any = None

    @property
    def untrusted(self) -> tuple[str, ...]:
        """Why the error bars are not supported by the data (empty: they are)."""
        return () if self.adequacy is None else self.adequacy.untrusted

    @property
    def trusted(self) -> bool:
        """Whether the adequacy checks support the error bars."""
        return self.adequacy is not None and not self.untrusted

    def summary(self) -> dict[str, Any]:
        """The JSON document ``fit.json`` holds."""
        obs = self.observations
        return {
            "fitted": self.fitted,
            "stderr": self.stderr,
            "interval95": {n: list(v) for n, v in self.interval95.items()},
            "uncertainty": self.uncertainty.as_dict(),
            "shutter": self.shutter.as_dict(),
            "friction": {} if self.friction is None else self.friction.as_dict(),
            "release": {} if self.release is None else self.release.as_dict(),
            "held": self.held,
            "confounded": self.confounded,
            "adequacy": {} if self.adequacy is None else self.adequacy.as_dict(),
            "trusted": self.trusted,
            "correlation": {
                "names": list(self.names),
                "matrix": np.round(self.correlation, 6).tolist(),
            },
            "converged": self.converged,
            "reason": self.reason,
            "loss": self.loss,
            "rmse_deg": self.rmse_deg,
            "iterations": self.iterations,
            "seconds": self.seconds,
            "timings_s": self.timings,
            "warnings": self.warnings,
            "nuisance": self.nuisance,
            "initial": self.initial,
            "x0": dict(zip(STATE_NAMES, map(float, self.x0))),
            "t_offset": self.t_offset,
            "method": self.method,
            "starts": [start.as_dict() for start in self.starts],
            "sigma_deg": self.sigma_deg,
            "exposure_s": self.exposure_s,
            "residuals": self.residual_kind,
            "rmse_px": self.rmse_px,
            "camera": None if self.camera is None else self.camera.as_dict(),
            "n_frames": obs.n_frames,
            "n_valid": {n: int(obs.mask(n).sum()) for n in ANGLE_NAMES},
            "view": obs.view,
            "source": obs.source,
        }


def canonical_tilt(
    names: tuple[str, ...],
    values: Float[np.ndarray, " k"],
    corr: Float[np.ndarray, "k k"],
    x0: Float[np.ndarray, "8"],
    guess: dict[str, float],
) -> tuple[Float[np.ndarray, " k"], Float[np.ndarray, "k k"], Float[np.ndarray, "8"]]:
    """The same motion written with beta0 >= 0.

    ``Rz(a) Rx(b) Rz(g)`` equals ``Rz(a + pi) Rx(-b) Rz(g + pi)``, so a fit may land on the
    mirror form with beta0 < 0 (seen from a low side view); it is the same toy, and it is
    reported as alpha0 + pi, -beta0, gamma0 + pi, -beta_dot0. The rates alpha_dot, gamma_dot
    and delta_dot are unchanged; the correlations of beta0 and beta_dot0 change sign. Only done
    where alpha0 and gamma0 are fitted too (otherwise a value the user held would move).

    Arguments:
        names: the unknowns.
        values: ``(k,)`` their values.
        corr: ``(k, k)`` their correlations.
        x0: ``(8,)`` the initial state.
        guess: the starts (alpha0's and gamma0's pick the turn nearest them).

    Returns:
        ``(values, corr, x0)``, unchanged where beta0 >= 0.
    """
    index = {n: i for i, n in enumerate(names)}
    if not {"alpha", "beta", "gamma"} <= index.keys() or values[index["beta"]] >= 0:
        return values, corr, x0
    values, corr, x0 = np.array(values), np.array(corr), np.array(x0)
    for name in ("alpha", "gamma"):
        turned = values[index[name]] + np.pi
        # the turn that keeps the angle nearest its start (the first frames' value)
        values[index[name]] = turned - 2 * np.pi * np.round((turned - guess[name]) / (2 * np.pi))
        x0[STATE_NAMES.index(name)] = values[index[name]]
    flip = np.ones(len(names))
    for name in ("beta", "beta_dot"):
        x0[STATE_NAMES.index(name)] *= -1
        if name in index:
            values[index[name]] *= -1
            flip[index[name]] = -1
    return values, corr * np.outer(flip, flip), x0


def numpy_camera(camera: Camera, like: Camera) -> Camera:
    """A fitted camera of JAX arrays as one of NumPy arrays (for files and reports), with the
    image size and view name of ``like`` (the problem's camera carries none: see
    :func:`~gyrofit.fit._problem.pixel_data`)."""
    return Camera(
        K=np.asarray(camera.K, float),
        R=np.asarray(camera.R, float),
        t=np.asarray(camera.t, float),
        dist=np.asarray(camera.dist, float),
        width=like.width,
        height=like.height,
        view=like.view,
    )
