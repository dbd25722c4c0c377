"""Which friction model a fit keeps: the frictionless one, or the one with the bearing's and the
ball joint's damping fitted too.

``auto`` fits the dampings where the recording shows friction (its precession rate or frame spin
drifting, :func:`~._initial.friction_evidence`) or the frictionless fit fails its checks, and
keeps that fit only if it passes the same checks: a frictionless fit that passed is not
replaced by one that did not, nor by one whose dampings are both indistinguishable from 0.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ..observations import Observations
from ..quantities import FRICTION_NAMES
from ._initial import friction_evidence

if TYPE_CHECKING:
    from ._result import FitResult

FRICTION_MODES = ("auto", "on", "off")


@dataclasses.dataclass(frozen=True)
class ModelFit:
    """One friction model's fit as the choice saw it (what fit.json reports of it).

    Attributes:
        converged: whether it converged.
        reason: why it did or did not (None: not reported).
        loss: its loss (None: not reported).
        why_not_kept: why a fit that converged was not kept (None: not reported).
        interval95: the dampings' 95% intervals that decided it (None: not reported).
    """

    converged: bool
    reason: str | None = None
    loss: float | None = None
    why_not_kept: str | None = None
    interval95: dict[str, tuple[float, float]] | None = None

    def as_dict(self) -> dict[str, Any]:
        """For fit.json: what is reported."""
        out: dict[str, Any] = {"converged": self.converged}
        for name in ("reason", "loss", "why_not_kept"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        if self.interval95 is not None:
            out["interval95"] = {n: list(v) for n, v in self.interval95.items()}
        return out


@dataclasses.dataclass(frozen=True)
class FrictionChoice:
    """Which friction model was fitted and why.

    Attributes:
        mode: ``auto``, ``on`` or ``off``, as asked.
        why: why this model, in words.
        evidence: the recording's drifts (:func:`~._initial.friction_evidence`; ``auto`` only,
            else None).
        frictionless_fit: the frictionless fit, where the dampings were tried after it.
        friction_fit: the fit with the dampings, where it was tried and not kept.
        fitted: the dampings fitted in the result.
        significant: whether each fitted damping's 95% interval excludes 0.
    """

    mode: str
    why: str
    evidence: dict[str, Any] | None = None
    frictionless_fit: ModelFit | None = None
    friction_fit: ModelFit | None = None
    fitted: tuple[str, ...] = ()
    significant: dict[str, bool] = dataclasses.field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """For fit.json."""
        out: dict[str, Any] = {"mode": self.mode}
        if self.evidence is not None:
            out["evidence"] = self.evidence
        out["why"] = self.why
        for name in ("frictionless_fit", "friction_fit"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name).as_dict()
        out["fitted"] = list(self.fitted)
        if self.fitted:
            out["significant"] = dict(self.significant)
        return out


def fit_friction_model(
    fit_model: Callable[[tuple[str, ...]], FitResult],
    observations: Observations,
    requested: tuple[str, ...],
    fixed: dict[str, float] | None,
    mode: str,
) -> FitResult:
    """The fit of the friction model ``mode`` chooses (see the module's notes).

    Arguments:
        fit_model: fits one model: the quantities to fit -> its result.
        observations: the recording (its drifts, for ``auto``).
        requested: the quantities asked for.
        fixed: the quantities held (a damping named here, or in ``requested``, decides it).
        mode: ``auto``, ``on`` or ``off``.

    Returns:
        The result kept, its ``friction`` the :class:`FrictionChoice`.
    """
    named = [n for n in FRICTION_NAMES if n in requested or n in (fixed or {})]
    damped = requested + tuple(n for n in FRICTION_NAMES if n not in requested)
    if named or mode == "off":
        why = f"named: {', '.join(named)}" if named else "friction='off'"
        return _with_choice(fit_model(requested), FrictionChoice(mode, why))
    if mode == "on":
        return _with_choice(fit_model(damped), FrictionChoice("on", "friction='on'"))
    return _automatic(fit_model, observations, requested, damped)


def _automatic(fit_model, observations, requested, damped_names) -> FitResult:
    """``auto``: the frictionless fit, and the one with the dampings where the recording or
    that fit's checks call for it."""
    evidence = friction_evidence(observations)
    plain = fit_model(requested)
    if evidence["precession_drift"] is None:  # too short to tell friction from the start
        return _with_choice(plain, FrictionChoice("auto", evidence["why"], evidence))
    if plain.converged and not evidence["shows_friction"]:
        why = f"no sign of friction ({evidence['why']}); the frictionless fit holds"
        return _with_choice(plain, FrictionChoice("auto", why, evidence))
    why = (
        evidence["why"]
        if evidence["shows_friction"]
        else f"the frictionless fit failed its checks ({plain.reason})"
    )
    frictionless = ModelFit(plain.converged, plain.reason, plain.loss)
    tried = FrictionChoice("auto", why, evidence, frictionless_fit=frictionless)
    damped = fit_model(damped_names)
    # only a damping above 0 is friction seen; one below 0 is no physical answer
    significant = [n for n in FRICTION_NAMES if damped.interval95[n][0] > 0]
    if damped.converged and plain.converged and not significant:
        not_kept = ModelFit(
            True,
            why_not_kept="neither damping's 95% interval excludes 0",
            interval95={n: damped.interval95[n] for n in FRICTION_NAMES},
        )
        return _with_choice(plain, dataclasses.replace(tried, friction_fit=not_kept))
    if damped.converged or (not plain.converged and damped.loss < plain.loss):
        return _with_choice(damped, tried)
    warning = f"friction suspected ({why}) but the fit with friction did not pass: {damped.reason}"
    plain = dataclasses.replace(plain, warnings=plain.warnings + [warning])
    failed = ModelFit(damped.converged, damped.reason)
    return _with_choice(plain, dataclasses.replace(tried, friction_fit=failed))


def _excludes_zero(interval) -> bool:
    low, high = interval
    return bool(low > 0 or high < 0)


def _with_choice(result: FitResult, choice: FrictionChoice) -> FitResult:
    """``result`` with ``choice``, completed by the dampings it fitted and their significance.

    A damping is a loss, never a gain: one whose 95% interval lies below 0 makes the fit fail
    (the camera, the markers or the model do not match), and one below 0 within its interval
    gets a warning that no friction is seen in it.
    """
    fitted = tuple(n for n in FRICTION_NAMES if n in result.fitted)
    significant = {n: _excludes_zero(result.interval95[n]) for n in fitted}
    choice = dataclasses.replace(choice, fitted=fitted, significant=significant)
    result = dataclasses.replace(result, friction=choice)
    negative = [n for n in fitted if result.fitted[n] < 0]
    warnings = [
        f"{n} fitted below 0 ({result.fitted[n]:.3g} N m s, its 95% interval holding 0): "
        "no friction is seen in it"
        for n in negative
        if not significant[n]
    ]
    impossible = [n for n in negative if significant[n]]
    if impossible:
        name = impossible[0]
        low, high = result.interval95[name]
        reason = (
            f"{name} fitted below 0 ({low:.3g} .. {high:.3g} N m s at 95%), which no friction "
            "does: the camera, the markers or the model do not match the recording"
        )
        return dataclasses.replace(
            result, converged=False, reason=reason, warnings=result.warnings + warnings
        )
    return dataclasses.replace(result, warnings=result.warnings + warnings) if warnings else result
