"""Stability maps as PNG: the sweep's metrics with the heavy-top boundary and Maxwell–Klein drawn
in.

A 2-D sweep gives four heatmaps (time to fall, max tilt, nutation amplitude, mean precession rate);
a 1-D sweep gives line plots of the same. The analytic curves are evaluated on a finer grid over the
same axes (:func:`heavy_top`): solid, the turning-point boundary (beyond it the lower turning point
lies past the fall angle, so the top falls eventually); dotted, where it falls within t_end; dashed,
the sleeping-top bound ``L3^2 = 4 I1 m g L``.
"""

from __future__ import annotations

import math
import pathlib
import textwrap

import numpy as np

from .._runtime.io import atomic_path
from ._analytic import heavy_top, sleeping_top_margin
from ._grid import SweepAxis, SweepGrid, batch_inputs, make_axis
from ._result import SweepResult
from ._sweep import analytic_note

FINE_POINTS = 240  # analytic curve resolution per axis
TITLE_LINE_IN = 0.22  # a line of the title (12 pt), inches
STAYED_UP_COLOR = "#2c7fb8"
FELL_COLOR = "#d9d9d9"


def _fine_axis(axis: SweepAxis) -> SweepAxis:
    if len(axis) == 1:
        return axis
    return make_axis(
        axis.name, float(axis.spec_values[0]), float(axis.spec_values[-1]), FINE_POINTS
    )


def analytic_curves(result: SweepResult):
    """Heavy-top fields on a fine grid over the sweep's axes, or ``None`` if the model does not
    apply.

    Returns:
        ``(fine_grid, {"falls_margin", "within_margin", "sleeping_margin"}, note)``: each margin is
        positive on the falling (or, for ``sleeping_margin``, the stable sleeping) side.
    """
    fine = SweepGrid(*[_fine_axis(a) for a in result.grid.axes])
    x0s, batch = batch_inputs(fine.axes, fine.point_values(), result.x0, result.params)
    applies, note = analytic_note(batch)
    if not applies:
        return None, None, note
    with np.errstate(all="ignore"):
        top = heavy_top(x0s, batch, result.fall_angle, result.t_end)
        cos_fall = math.cos(result.fall_angle)
        falls_margin = cos_fall - top.u_low
        within = np.where(np.isfinite(top.t_fall), result.t_end - top.t_fall, -result.t_end)
        within = np.clip(within, -result.t_end, result.t_end)
        scale = np.abs(sleeping_top_margin(np.asarray(result.x0)[None], result.params)) + 1e-300
        sleeping = sleeping_top_margin(x0s, batch) / scale
    fields = {
        "falls_margin": falls_margin.reshape(fine.shape),
        "within_margin": within.reshape(fine.shape),
        "sleeping_margin": sleeping.reshape(fine.shape),
    }
    return fine, fields, note


def _edges(values: np.ndarray) -> np.ndarray:
    if len(values) == 1:
        half = 0.5 * max(abs(values[0]) * 0.02, 1e-3)
        return np.array([values[0] - half, values[0] + half])
    mid = 0.5 * (values[1:] + values[:-1])
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def _contour(ax, fine, fields, legend):
    X, Y = np.meshgrid(fine.x.spec_values, fine.y.spec_values)
    styles = (
        (
            "falls_margin",
            dict(colors="black", linewidths=2.0, linestyles="solid"),
            "heavy top: lower turning point = fall angle",
        ),
        (
            "within_margin",
            dict(colors="white", linewidths=1.2, linestyles="dotted"),
            "heavy top: falls exactly at t_end",
        ),
        (
            "sleeping_margin",
            dict(colors="#e7298a", linewidths=1.5, linestyles="dashed"),
            "Maxwell–Klein: L3² = 4 I1 m g L",
        ),
    )
    for key, style, label in styles:
        field = fields[key]
        finite = np.isfinite(field)
        if not finite.any() or np.nanmin(field) >= 0 or np.nanmax(field) <= 0:
            continue
        ax.contour(X, Y, np.where(finite, field, np.nanmin(field)), levels=[0.0], **style)
        legend[label] = style


def plot_sweep(result: SweepResult, path) -> pathlib.Path:
    """Write the sweep's figure (PNG) with the analytic curves.

    Arguments:
        result: a finished sweep.
        path: the PNG to write (atomically).

    Returns:
        The path written.
    """
    fig = sweep_figure(result)
    path = pathlib.Path(path)
    with atomic_path(path) as tmp:
        # zlib's level 3, not PIL's 6 (as fit.png): less time for a few per cent more bytes
        fig.savefig(tmp, format="png", dpi=110, pil_kwargs={"compress_level": 3})
    return path


def sweep_figure(result: SweepResult):
    """The sweep's figure with the analytic curves, as a matplotlib ``Figure`` (no backend is
    switched: in a notebook it shows as any other figure)."""
    fine, fields, note = analytic_curves(result)
    if result.grid.y is None:
        return _plot_1d(result, fine, fields, note)
    return _plot_2d(result, fine, fields, note)


def _title(result: SweepResult, note: str) -> str:
    names = " x ".join(a.name for a in result.grid.axes)
    title = (
        f"{result.label}: sweep over {names}, {result.grid.size} points, "
        f"t_end {result.t_end:g} s, fall at beta = {math.degrees(result.fall_angle):g} deg"
    )
    if note:
        title += "\n" + textwrap.shorten(f"analytic curves {note}", width=100)
    return title


def _plot_2d(result: SweepResult, fine, fields, note):
    import matplotlib
    from matplotlib.colors import LogNorm, TwoSlopeNorm
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    grid = result.grid
    xe, ye = _edges(grid.x.spec_values), _edges(grid.y.spec_values)
    fell = result["fell"]
    title = _title(result, note if fine is not None else "")
    fig = Figure(figsize=(13, 9.5))
    axes = fig.subplots(2, 2)
    # Margins in inches, room for the title's lines and the legend's row: matplotlib's
    # constrained layout found much the same and took half the figure's drawing time.
    inches = fig.get_figwidth(), fig.get_figheight()
    fig.subplots_adjust(
        left=0.75 / inches[0],
        right=1.0 - 0.75 / inches[0],  # the right colorbar's ticks and label
        bottom=1.05 / inches[1],
        top=1.0 - (0.45 + TITLE_LINE_IN * (1 + title.count("\n"))) / inches[1],
        hspace=0.3,
        wspace=0.3,
    )
    legend: dict = {}

    def panel(ax, values, title, cmap, norm=None, mask=None, bad=FELL_COLOR, unit=""):
        data = np.ma.masked_invalid(np.where(mask, np.nan, values) if mask is not None else values)
        cmap = matplotlib.colormaps[cmap].with_extremes(bad=bad)
        mesh = ax.pcolormesh(xe, ye, data, cmap=cmap, norm=norm, shading="flat")
        fig.colorbar(mesh, ax=ax, label=unit, fraction=0.08, pad=0.03)
        ax.set_title(title)
        ax.set_xlabel(grid.x.label)
        ax.set_ylabel(grid.y.label)
        if fine is not None:
            _contour(ax, fine, fields, legend)

    t_fall = np.where(fell, result["t_fall"], np.nan)
    panel(
        axes[0, 0], t_fall, "time to fall (blue: stayed up)", "magma", bad=STAYED_UP_COLOR, unit="s"
    )
    panel(axes[0, 1], np.degrees(result["max_beta"]), "max tilt beta", "viridis", unit="deg")
    nutation = np.degrees(result["nutation_amplitude"])
    positive = nutation[(~fell) & (nutation > 0) & np.isfinite(nutation)]
    norm = None
    if positive.size and positive.max() / max(positive.min(), 1e-12) > 100:
        vmin = max(positive.min(), positive.max() * 1e-6)
        norm = LogNorm(vmin=vmin, vmax=positive.max())
        nutation = np.maximum(nutation, vmin)  # a sleeping top's 0 shows as the least colour
    panel(
        axes[1, 0],
        nutation,
        "nutation amplitude (grey: fell)",
        "cividis",
        norm=norm,
        mask=fell,
        unit="deg",
    )
    rate = np.where(fell, np.nan, result["mean_precession_rate"])
    finite = rate[np.isfinite(rate)]
    span = float(np.max(np.abs(finite))) if finite.size else 1.0
    span = span if span > 0 else 1.0
    panel(
        axes[1, 1],
        rate,
        "mean precession rate (grey: fell)",
        "RdBu_r",
        norm=TwoSlopeNorm(vcenter=0.0, vmin=-span, vmax=span),
        mask=fell,
        unit="rad/s",
    )
    handles = [Patch(color=STAYED_UP_COLOR, label=f"stayed up for {result.t_end:g} s")]
    handles += [
        Line2D([], [], color=s["colors"], lw=s["linewidths"], ls=s["linestyles"], label=label)
        for label, s in legend.items()
    ]
    if fine is None:
        handles.append(Patch(color="none", label=f"no analytic curve: {note}"))
    fig.legend(
        handles=handles,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.08 / inches[1]),
        ncol=min(4, len(handles)),
        facecolor="#bdbdbd",
        framealpha=0.9,
    )
    fig.suptitle(title, y=1.0 - 0.08 / inches[1], va="top")
    return fig


def _plot_1d(result: SweepResult, fine, fields, note):
    from matplotlib.figure import Figure

    grid = result.grid
    x = grid.x.spec_values
    fell = result["fell"]
    fig = Figure(figsize=(10, 8), layout="constrained")
    ax_beta, ax_time = fig.subplots(2, 1, sharex=True)
    fall_deg = math.degrees(result.fall_angle)
    ax_beta.plot(x, np.degrees(result["max_beta"]), "o-", ms=3, label="max beta (sweep)")
    ax_beta.plot(x, np.degrees(result["min_beta"]), "s-", ms=3, label="min beta (sweep)")
    ax_beta.axhline(fall_deg, color="grey", lw=1, label="fall angle")
    ax_time.plot(x[fell], result["t_fall"][fell], "o", ms=4, color="C3", label="t_fall (sweep)")
    if fine is not None:
        xf = fine.x.spec_values
        x0s, batch = batch_inputs(fine.axes, fine.point_values(), result.x0, result.params)
        with np.errstate(all="ignore"):
            top = heavy_top(x0s, batch, result.fall_angle, result.t_end)
        ax_beta.plot(
            xf, np.degrees(top.beta_max), "k--", lw=1, label="heavy top: lower turning point"
        )
        ax_beta.plot(
            xf, np.degrees(top.beta_min), "k:", lw=1, label="heavy top: upper turning point"
        )
        finite = np.isfinite(top.t_fall)
        ax_time.plot(xf[finite], top.t_fall[finite], "k-", lw=1, label="heavy top: time to fall")
        for key, style, label in (
            ("falls_margin", "k", "turning point = fall angle"),
            ("sleeping_margin", "#e7298a", "Maxwell-Klein bound"),
        ):
            field = fields[key]
            crossings = np.nonzero(np.diff(np.sign(field)) != 0)[0]
            for i, k in enumerate(crossings):
                # Linear interpolation of the zero between the two fine points.
                x_cross = xf[k] - field[k] * (xf[k + 1] - xf[k]) / (field[k + 1] - field[k])
                for ax in (ax_beta, ax_time):
                    ax.axvline(
                        x_cross,
                        color=style,
                        ls="--" if key == "sleeping_margin" else "-",
                        lw=1.2,
                        label=label if (i == 0 and ax is ax_beta) else None,
                    )
    for ax in (ax_beta, ax_time):
        lo, hi = _edges(x)[0], _edges(x)[-1]
        for k in np.nonzero(fell)[0]:
            e = _edges(x)
            ax.axvspan(e[k], e[k + 1], color="#fdd0a2", lw=0, zorder=0)
        ax.set_xlim(min(lo, hi), max(lo, hi))
        ax.legend(fontsize=8, loc="best")
    ax_beta.set_ylabel("beta (deg)")
    ax_time.set_ylabel("t_fall (s); shaded: fell")
    ax_time.set_xlabel(grid.x.label)
    fig.suptitle(_title(result, note if fine is not None else ""))
    return fig
