"""What a fit is asked, checked against the data: the unknowns, the fixed values, the weights,
and what is compared."""

from __future__ import annotations

from equinox import Module, field

from .._constants import RESIDUAL_KINDS
from .._errors import InputError
from ..observations import ANGLE_NAMES, Observations
from ..quantities import CAMERA_NAMES, TABLE_HEIGHT, TIME_SHIFT, check_quantity, parse_fit_names
from ._problem import DEFAULT_SIGMA_DEG, camera_path_record

MIN_VALID_FRAMES = 10


class FitRequest(Module):
    """A validated request: the unknowns (asked for, then nuisance), the fixed values, weights,
    and what is compared (``pixels`` or ``angles``)."""

    requested: tuple[str, ...] = field(static=True)
    nuisance: tuple[str, ...] = field(static=True)
    fixed: dict = field(static=True)
    sigma_deg: dict = field(static=True)
    kind: str = field(static=True, default="angles")

    @property
    def names(self) -> tuple[str, ...]:
        return self.requested + self.nuisance


def residual_kind(observations: Observations, kind: str | None) -> str:
    """``pixels`` where the observations carry the camera and the tip's pixels, else ``angles``
    (or what is asked, checked)."""
    check_residual_kind(kind)
    if kind is None:
        usable = observations.camera is not None and "tip" in observations.pixels
        return "pixels" if usable else "angles"
    return kind


def check_residual_kind(kind: str | None) -> None:
    """Raise an InputError unless ``kind`` is None or one of ``RESIDUAL_KINDS``."""
    if kind is not None and kind not in RESIDUAL_KINDS:
        raise InputError(f"residuals must be one of {', '.join(RESIDUAL_KINDS)}, got {kind!r}")


def validate_request(
    observations: Observations,
    fit_names,
    fixed,
    sigma_deg,
    refine_start: bool,
    kind: str = "angles",
    fit_camera: bool | None = None,
    fit_time_shift: bool = False,
) -> FitRequest:
    """Check what is asked against the data.

    Arguments:
        observations: the data.
        fit_names: the quantities to fit (:func:`gyrofit.quantities.parse_fit_names`).
        fixed: values for unfitted quantities, or None.
        sigma_deg: each angle's expected noise, degrees, beside the defaults, or None.
        refine_start: fit alpha0 (and gamma0, if the ring is observed) as nuisance unknowns
            unless they are fitted or fixed already.
        kind: ``angles`` or ``pixels``.
        fit_camera: fit the camera's unknowns (pixels only; a moving camera's table height
            with them, where extraction estimated it); None: where the camera was estimated from
            the video itself.
        fit_time_shift: fit the frames' times against the release (nuisance ``time_shift``).

    Returns:
        The :class:`FitRequest`.

    Raises:
        InputError: an unknown or doubly given quantity, a bad weight, too little data.
    """
    requested = parse_fit_names(fit_names)
    fixed = dict(fixed or {})
    for name in fixed:
        check_quantity(name, "fix")
        if name in requested:
            raise InputError(f"{name} is both fitted and fixed")
    nuisance = ()
    if refine_start:
        # alpha0 and gamma0 come from the first frames; refined with the fit, one noisy first
        # frame neither biases it nor makes its standard errors look better than they are.
        nuisance = tuple(
            n
            for n in ("alpha", "gamma")
            if n not in requested and n not in fixed and (n == "alpha" or observations.observed(n))
        )
    if kind == "pixels":
        if fit_camera is None:  # the camera of a self-calibration is refined with the motion
            fit_camera = observations.metadata.get("calibration") == "self-calibrated"
        if fit_camera:
            nuisance += CAMERA_NAMES
            # a moving camera's table, where extraction estimated it, scales its path
            if observations.frame_cameras is not None and camera_path_record(observations):
                nuisance += (TABLE_HEIGHT,)
    elif fit_camera:
        raise InputError("the camera can only be fitted in pixel space (residuals='pixels')")
    if fit_time_shift and "t_offset" not in requested and "t_offset" not in fixed:
        nuisance += (TIME_SHIFT,)
    sigma = {**DEFAULT_SIGMA_DEG, **(sigma_deg or {})}
    for name, value in sigma.items():
        if name not in ANGLE_NAMES or not value > 0:
            raise InputError(f"sigma for {name!r} must be a positive number of degrees")
    _check_enough_data(observations, len(requested) + len(nuisance))
    return FitRequest(
        requested=requested, nuisance=nuisance, fixed=fixed, sigma_deg=sigma, kind=kind
    )


def _check_enough_data(observations: Observations, n_unknowns: int) -> None:
    """Raise an InputError where the data are too few for ``n_unknowns``."""
    where = observations.source or "observations"
    n_alpha = int(observations.mask("alpha").sum())
    if n_alpha == 0:
        raise InputError(f"{where}: every frame is invalid (no alpha measured)")
    if n_alpha < MIN_VALID_FRAMES:
        raise InputError(
            f"{where}: only {n_alpha} valid frames with alpha; a fit needs at least "
            f"{MIN_VALID_FRAMES}"
        )
    n_measured = sum(int(observations.mask(n).sum()) for n in ANGLE_NAMES)
    if n_measured <= 2 * n_unknowns:
        raise InputError(
            f"{where}: {n_measured} measured angles are too few to fit {n_unknowns} unknowns"
        )
