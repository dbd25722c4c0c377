"""Files a person reads after a fit: ``fit.json`` and plots of observed vs fitted angles."""

from __future__ import annotations

import os
import pathlib
import textwrap
import time

import numpy as np

from .._runtime.io import atomic_path, write_json
from ..observations import ANGLE_NAMES, angle_difference
from ..quantities import STATE_ANGLE_NAMES, UNITS
from ._result import FitResult

_LABELS = {"alpha": "precession α", "beta": "tilt β", "gamma": "frame spin γ"}


def fit_figure(result: FitResult, figure=None):
    """Observed (dots) vs fitted angles, one row per observed angle, residuals beside.

    Arguments:
        result: the fit.
        figure: a matplotlib ``Figure`` to draw into (cleared first); default a new one. No
            backend is switched: in a notebook the figure shows as any other.

    Returns:
        The figure.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    obs = result.observations
    t = obs.t
    rows = [n for n in ANGLE_NAMES if obs.observed(n)]
    lines = _title_lines(result)
    height = 2.6 * len(rows) + 0.8 + TITLE_LINE_IN * len(lines)
    fig = Figure(figsize=(11, height)) if figure is None else figure
    fig.clear()
    # one time axis per column: its tick labels drawn once, under the last row
    axes = fig.subplots(
        len(rows), 2, squeeze=False, sharex="col", gridspec_kw={"width_ratios": [2.2, 1]}
    )
    for row, name in enumerate(rows):
        mask = obs.mask(name)
        observed = getattr(obs, name)
        predicted = result.predicted[name]
        ax, ax_res = axes[row]
        ax.plot(t[mask], np.degrees(observed[mask]), ".", ms=3, color="tab:blue", label="observed")
        # The model at the frames, as the fit compares it. A line through those points would draw
        # the tilt's 11 Hz nutation aliased at 30 fps: for beta the points alone.
        if name == "beta":
            style = dict(ls="none", marker="o", mfc="none", ms=3.5, mew=0.8)
        else:
            style = dict(ls="-", lw=1.2)
        ax.plot(t, np.degrees(predicted), color="tab:red", label="fitted (at the frames)", **style)
        ax.set_ylabel(f"{_LABELS[name]} (deg)")
        ax.grid(alpha=0.3)
        diff = angle_difference(name, predicted[mask], observed[mask])
        ax_res.plot(t[mask], np.degrees(diff), ".", ms=3, color="tab:gray")
        ax_res.axhline(0, color="k", lw=0.8)
        ax_res.set_ylabel("residual (deg)")
        # at a fixed height: matplotlib's search for room above the top ticks is slow
        ax_res.set_title(f"RMS {result.rmse_deg.get(name, np.nan):.3f}°", fontsize=9, y=1.0)
        ax_res.grid(alpha=0.3)
        if row == 0:
            # the corner the angle's trend leaves empty (matplotlib's search for one is slow)
            seen = observed[mask]
            rising = seen.size > 1 and seen[-1] > seen[0]
            ax.legend(loc="upper left" if rising else "upper right", fontsize=8)
    for ax in axes.ravel():
        # four to six ticks an axis: enough to read the values off, and each tick matplotlib
        # draws costs its own lines and text
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=ROUND_STEPS))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=4, steps=ROUND_STEPS))
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    for ax in axes[:-1].ravel():
        ax.tick_params(labelbottom=False)
    fig.suptitle("\n".join(lines), fontsize=9, y=1.0 - 0.08 / fig.get_figheight(), va="top")
    # Margins in inches, room for the title however many lines it wraps to (matplotlib's
    # constrained layout finds the same, slowly).
    inches = fig.get_figwidth(), fig.get_figheight()
    fig.subplots_adjust(
        left=0.9 / inches[0],
        right=1.0 - 0.15 / inches[0],
        bottom=0.5 / inches[1],
        top=1.0 - (0.4 + TITLE_LINE_IN * len(lines)) / inches[1],  # the axes' titles too
        hspace=0.25,
        wspace=0.22,
    )
    return fig


TITLE_LINE_IN = 0.17  # a 9 pt title line, inches
ROUND_STEPS = [1, 2, 5, 10]  # tick spacings: 0.5 s, 200 deg, 0.05 deg, not 1.5 s or 0.8 deg


def _title_lines(result: FitResult) -> list[str]:
    """The figure's title: the recording and the verdict, then the fitted values, two a line."""
    obs = result.observations
    status = "converged" if result.converged else f"NOT converged: {result.reason}"
    title = f"{pathlib.Path(obs.source).name or 'fit'} ({obs.view} view): {status}"
    fitted = [_with_interval(result, n) for n in result.names]
    pairs = ["; ".join(fitted[i : i + 2]) for i in range(0, len(fitted), 2)]
    return textwrap.wrap(title, 120) + ["value ± standard error [95% interval]"] + pairs


def _with_interval(result: FitResult, name: str) -> str:
    """``name = value ± stderr [95% interval]`` for a title (angles in degrees)."""
    value, stderr = result.fitted[name], result.stderr[name]
    low, high = result.interval95.get(name, (np.nan, np.nan))
    if name in STATE_ANGLE_NAMES:
        value, stderr, low, high = np.degrees([value, stderr, low, high])
        return f"{name} = {value:.4g}° ± {stderr:.2g}° [{low:.4g}, {high:.4g}]"
    unit = UNITS[name]
    return f"{name} = {value:.5g} ± {stderr:.2g} [{low:.5g}, {high:.5g}] {unit}"


def plot_fit(result: FitResult, path: str | os.PathLike) -> None:
    """Write :func:`fit_figure` as a PNG, atomically."""
    fig = fit_figure(result)
    with atomic_path(path) as tmp:
        # zlib's level 3, not PIL's 6: a little larger, much quicker to write
        fig.savefig(tmp, dpi=110, format="png", pil_kwargs={"compress_level": 3})


def write_fit_outputs(result: FitResult, out_dir: str | os.PathLike) -> dict[str, pathlib.Path]:
    """Write ``fit.json`` and ``fit.png`` into ``out_dir`` (created if missing).

    Returns:
        The paths written, by kind (``plot``, ``json``).
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"plot": out_dir / "fit.png", "json": out_dir / "fit.json"}
    started = time.perf_counter()
    plot_fit(result, paths["plot"])
    summary = result.summary()
    summary["timings_s"] = {**summary["timings_s"], "plot": time.perf_counter() - started}
    write_json(paths["json"], summary)  # last: its presence means the fit finished
    return paths
