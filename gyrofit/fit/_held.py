"""What a fit holds and what the data decide: the release's push (alpha_dot0, beta_dot0) freed
where the data call for it, every quantity held listed with its value, and the combinations of
confounded unknowns that the data do determine.

The study's toys are released from rest (alpha_dot0 = beta_dot0 = 0), but a hand that pushes
the frame round or tips it changes the nutation, and a fit that holds the push at 0 moves the
other unknowns to make up for it, with error bars that know nothing of it. So the push is fitted
beside the quantities asked for, and held at 0 only where the data say the same: neither of its
95% intervals excludes 0, and freeing it widens no quantity asked for by more than
``MAX_WIDENING`` (the standard errors with the push free against those with it known, from the
freed fit's covariance: the held fit's error bars then come from the data, not from the
assumption). The held fit is made only then.

Two unknowns whose estimates are correlated beyond ``CONFOUNDED_CORRELATION`` are confounded:
the data fix a combination of them (from above, alpha_dot0 + gamma_dot0: the frame's spin about
the vertical), not each; the combination is reported with its own interval.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ..quantities import FITTABLE, FITTED_PARAMETER_NAMES, STATE_NAMES, UNITS, parse_fit_names
from ._uncertainty import t_quantile

if TYPE_CHECKING:
    from ._result import FitResult

RELEASE_NAMES = ("alpha_dot", "beta_dot")  # the push at the release
MAX_WIDENING = 1.5  # freeing the push widens no asked quantity by more: it may be held
CONFOUNDED_CORRELATION = 0.98
# The pairs whose sum or difference means something: the frame's spin about the vertical and its
# spin about its axis, the two angles about the vertical (near upright both turn about it). Any
# other pair so correlated is named confounded without a combination.
COMBINABLE = ({"alpha_dot", "gamma_dot"}, {"alpha", "gamma"})


@dataclasses.dataclass(frozen=True)
class ReleaseChoice:
    """Whether the push at the release was fitted, and why.

    Attributes:
        tried: the push's unknowns the data were asked about (neither fitted nor fixed by the
            caller).
        freed: those fitted in the result.
        why: why, in words.
        interval95: their 95% intervals in the fit that freed them.
        widening: each asked quantity's standard error with the push freed over that with it
            held.
        assumed: whether it is held although the data could not say it is 0 (the fit that
            freed it did not pass): the error bars then rest on the assumption.
    """

    tried: tuple[str, ...]
    freed: tuple[str, ...]
    why: str
    interval95: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    widening: dict[str, float] = dataclasses.field(default_factory=dict)
    assumed: bool = False

    def as_dict(self) -> dict[str, Any]:
        """For fit.json."""
        return {
            "tried": list(self.tried),
            "freed": list(self.freed),
            "why": self.why,
            "assumed": self.assumed,
            "interval95": {n: list(v) for n, v in self.interval95.items()},
            "widening": self.widening,
        }


def fit_release_model(
    fit_model: Callable[[tuple[str, ...]], FitResult],
    requested: tuple[str, ...],
    fixed: dict[str, float] | None,
) -> tuple[tuple[str, ...], ReleaseChoice]:
    """The unknowns to fit: ``requested``, with the push at the release where the data call for
    it (see the module's notes).

    Arguments:
        fit_model: fits one model: the quantities to fit -> its result (called with the same
            names again, it should hand back the same fit).
        requested: the quantities asked for.
        fixed: the quantities held by the caller (a push named here is held as given).

    Returns:
        ``(names, choice)``: the quantities to fit, and why.
    """
    tried = tuple(n for n in RELEASE_NAMES if n not in requested and n not in (fixed or {}))
    if not tried:
        return requested, ReleaseChoice((), (), "the push at the release is fitted or fixed")
    freed_names = requested + tried
    freed = fit_model(freed_names)
    intervals = {n: tuple(freed.interval95[n]) for n in tried}
    significant = [n for n in tried if intervals[n][0] > 0 or intervals[n][1] < 0]
    widening = held_widening(freed, requested, tried)
    wider = [n for n, w in widening.items() if not w <= MAX_WIDENING]

    def choice(names, why, assumed=False):
        freed = tuple(n for n in tried if n in names)
        return names, ReleaseChoice(tried, freed, why, intervals, widening, assumed)

    if freed.converged and significant:
        return choice(freed_names, f"{', '.join(significant)} 95% interval excludes 0")
    if freed.converged and wider:
        named = ", ".join(f"{n} x{widening[n]:.3g}" for n in wider)
        why = (
            f"consistent with 0 but not pinned down (freed, it widens {named}): held, the "
            "error bars would rest on the assumption"
        )
        return choice(freed_names, why)
    held = fit_model(requested)
    if not held.converged:
        return choice(freed_names, f"held at 0, the fit did not pass: {held.reason}")
    if not freed.converged:
        return choice(requested, f"the fit with the push did not pass: {freed.reason}", True)
    return choice(requested, "consistent with 0 and pinned down: held at 0 (released from rest)")


def held_widening(freed: FitResult, requested, tried) -> dict[str, float]:
    """Each of ``requested``'s standard error in ``freed`` over the one it would have with
    ``tried`` known (the covariance conditioned on them): how much freeing them widens it."""
    names = list(freed.names)
    stderr = np.array([freed.stderr[n] for n in names])
    with np.errstate(invalid="ignore"):
        cov = np.asarray(freed.correlation) * np.outer(stderr, stderr)
    o, a = [names.index(n) for n in requested], [names.index(n) for n in tried]
    if not np.all(np.isfinite(cov)):
        return {n: math.inf for n in requested}
    conditional = (
        cov[np.ix_(o, o)]
        - cov[np.ix_(o, a)] @ np.linalg.pinv(cov[np.ix_(a, a)]) @ cov[np.ix_(a, o)]
    )
    held_sd = np.sqrt(np.clip(np.diag(conditional), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = stderr[o] / held_sd
    return {n: float(r) if np.isfinite(r) else math.inf for n, r in zip(requested, ratio)}


def whole_state_free(names) -> bool:
    """Whether ``names`` free the push at the release: every seen entry of the state is then
    fitted, and a shift of the frames' times is the same motion from another start (so the
    shift is not fitted beside them)."""
    return set(RELEASE_NAMES) <= set(parse_fit_names(names))


def held_quantities(result: FitResult, fixed: dict[str, float] | None) -> dict[str, dict]:
    """Every quantity a fit could adjust that it held, with its value and why.

    Arguments:
        result: the fit.
        fixed: the quantities the caller held.

    Returns:
        ``name -> {"value": .., "unit": .., "why": ..}``.
    """
    fitted = set(result.names) | set(result.nuisance)
    released = result.release.tried if result.release is not None else ()
    held = {}
    for name in FITTABLE:
        if name in fitted:
            continue
        if name in STATE_NAMES:
            value = float(result.x0[STATE_NAMES.index(name)])
        elif name == "t_offset":
            value = float(result.t_offset)
        else:
            assert name in FITTED_PARAMETER_NAMES
            value = float(getattr(result.params, name))
        if name in (fixed or {}):
            why = "fixed by the caller"
        elif name in released:
            why = "released from rest: the data agree (see release)"
        elif name == "delta":
            why = "the rotor's angle: no marker shows it"
        elif name in ("alpha", "gamma"):
            why = "from the first frames"
        elif name == "t_offset":
            why = "released at the first frame"
        elif name in ("bearing_damping", "pivot_damping"):
            why = "no friction fitted (see friction)"
        elif name == "L":
            why = "the gyroscope's measured lever arm"
        else:
            why = "the default"
        held[name] = {"value": value, "unit": UNITS[name], "why": why}
    return held


def confounded_combinations(result: FitResult, dof: float) -> list[dict[str, Any]]:
    """The combinations the data determine of pairs of fitted quantities confounded with each
    other (correlated beyond ``CONFOUNDED_CORRELATION``; of those only the ``COMBINABLE`` pairs
    have a combination, ``label`` None for the others).

    Arguments:
        result: the fit.
        dof: the degrees of freedom of the intervals' t quantile.

    Returns:
        One ``{"names", "sign", "value", "stderr", "interval95", "correlation"}`` per pair: the
        combination ``a + sign * b`` (sign -1 where they are correlated positively).
    """
    names, corr = result.names, np.asarray(result.correlation)
    t95 = t_quantile(0.975, dof)
    out = []
    for i, a in enumerate(names):
        for j in range(i + 1, len(names)):
            b = names[j]
            rho = corr[i, j]
            if not np.isfinite(rho) or abs(rho) < CONFOUNDED_CORRELATION:
                continue
            if {a, b} not in COMBINABLE:
                out.append({"names": [a, b], "label": None, "correlation": float(rho)})
                continue
            sign = -1.0 if rho > 0 else 1.0
            sa, sb = result.stderr[a], result.stderr[b]
            value = result.fitted[a] + sign * result.fitted[b]
            stderr = math.sqrt(max(sa**2 + sb**2 + 2 * sign * rho * sa * sb, 0.0))
            out.append(
                {
                    "names": [a, b],
                    "sign": sign,
                    "label": f"{a} {'+' if sign > 0 else '-'} {b}",
                    "value": value,
                    "stderr": stderr,
                    "interval95": [value - t95 * stderr, value + t95 * stderr],
                    "correlation": float(rho),
                }
            )
    return out


def with_holdings(result: FitResult, fixed: dict[str, float] | None) -> FitResult:
    """``result`` with what it held (:func:`held_quantities`) and the combinations its
    confounded pairs determine (:func:`confounded_combinations`), each pair also a warning; a
    push held only because the fit that freed it did not pass leaves the error bars
    unsupported (a warning, and a reason in ``adequacy.untrusted``)."""
    confounded = confounded_combinations(result, result.uncertainty.dof)
    warnings = list(result.warnings)
    for pair in confounded:
        if pair["label"] is None:
            warnings.append(
                f"{' and '.join(pair['names'])} are confounded (correlation "
                f"{pair['correlation']:+.3f}): the data fix a combination of them, not each"
            )
            continue
        low, high = pair["interval95"]
        warnings.append(
            f"{' and '.join(pair['names'])} are confounded (correlation {pair['correlation']:+.3f})"
            f": the data fix {pair['label']} = {pair['value']:.6g} ± {pair['stderr']:.2g} "
            f"{UNITS[pair['names'][0]]} (95%: {low:.6g} .. {high:.6g}), not each"
        )
    release, adequacy = result.release, result.adequacy
    if release is not None and release.assumed and adequacy is not None:
        reason = (
            f"{', '.join(release.tried)} held at 0 without the data's support ({release.why}): "
            "the error bars rest on that assumption (--fix alpha_dot=0 states it)"
        )
        warnings.append(reason)
        adequacy = dataclasses.replace(adequacy, untrusted=adequacy.untrusted + (reason,))
    return dataclasses.replace(
        result,
        held=held_quantities(result, fixed),
        confounded=confounded,
        warnings=warnings,
        adequacy=adequacy,
    )
