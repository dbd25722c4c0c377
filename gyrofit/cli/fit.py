"""``gyrofit fit``: initial conditions from a video (extracted first) or an observations CSV."""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

from .._errors import InputError
from .._io import atomic_path
from .._simulate import STATE_NAMES
from ..fit import DEFAULT_FIT, FITTABLE, METHODS, fit, read_observations, write_fit_outputs
from ._common import add_params_argument, non_negative_float, params_from_args, positive_int

EXIT_NOT_CONVERGED = 3


def add_fit_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fit",
        default=",".join(DEFAULT_FIT),
        metavar="NAMES",
        help=f"comma-separated quantities to fit (default {','.join(DEFAULT_FIT)}); any of "
        f"{', '.join(FITTABLE)}",
    )
    parser.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="hold an unfitted quantity at VALUE (SI; angles in radians), e.g. --fix alpha_dot=2; "
        "repeatable",
    )
    parser.add_argument(
        "--starts",
        type=positive_int,
        default=8,
        help="starts screened together under vmap; the best 2 are refined (default 8)",
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="lm",
        help="lm: Levenberg-Marquardt, forward-mode Jacobians (default); lbfgs: optax "
        "L-BFGS, reverse-mode gradients",
    )
    parser.add_argument(
        "--exposure-ms",
        type=non_negative_float,
        metavar="MS",
        help="the camera's shutter time: each frame is compared with the motion "
        "averaged over it (default: a rendered recording's sidecar; else 0, instants)",
    )
    add_params_argument(parser)


def parse_fixed(items: list[str]) -> dict[str, float]:
    fixed = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in STATE_NAMES + (
            "t_offset",
            "L",
            "bearing_damping",
            "pivot_damping",
        ):
            raise InputError(
                f"--fix {item!r}: expected NAME=VALUE with NAME one of {', '.join(FITTABLE)}"
            )
        try:
            number = float(value)
        except ValueError:
            raise InputError(f"--fix {item!r}: {value!r} is not a number") from None
        if not math.isfinite(number):
            raise InputError(f"--fix {item!r}: value is not finite")
        fixed[name] = number
    return fixed


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fit",
        help="fit initial conditions to a video or an observations CSV",
        description="Fit the gyroscope's initial conditions (default beta, gamma_dot, delta_dot) "
        "to the angles seen in a video, or to an observations CSV from `gyrofit extract`; write "
        "fit.json (values, standard errors, convergence) and fit.png into --out DIR. Exit status 3 "
        "when the fit did not converge (fit.json then says why).",
    )
    parser.add_argument("input", metavar="VIDEO|OBS.csv", help="a video, or observations CSV")
    parser.add_argument(
        "--view",
        choices=("top", "front", "iso", "custom"),
        help="the camera view (default: the video's sidecar; for a CSV, a label)",
    )
    from .extract import add_extract_options

    add_extract_options(parser, include_view=False)
    add_fit_options(parser)
    parser.add_argument(
        "--animate",
        action="store_true",
        help="also render the fitted motion as fit.gif (320x240, 10 fps)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for fit.json and plots")
    parser.set_defaults(func=run)


def animate(result, out_dir: pathlib.Path) -> pathlib.Path:
    """The fitted initial state, rendered in the data's view, for a side-by-side look."""
    import gyrofit.render as gr

    view = result.data.view if result.data.view in ("top", "front", "iso") else "iso"
    span = float(result.data.t[-1] - result.data.t[0]) + result.t_offset
    path = out_dir / "fit.gif"
    shot = gr.make_shot(
        result.x0,
        params=result.params,
        view=view,
        size=(320, 240),
        fps=10.0,
        t_end=max(span, 0.1),
        recording=gr.PLAIN,
        supersample=1,
    )
    shot.write(path)
    return path


def load_input(args: argparse.Namespace, params, out_dir: pathlib.Path):
    """Observations from a CSV, or extracted from a video (saved as obs.csv beside the fit)."""
    from ..fit import from_observations

    source = pathlib.Path(args.input)
    if source.suffix.lower() == ".csv":
        return read_observations(source, view=args.view or "unknown")
    from ..vision import extract
    from .extract import extract_options

    observations = extract(source, params=params, progress=True, **extract_options(args))
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / "obs.csv") as tmp:
        observations.to_csv(tmp)
    return from_observations(observations, source=str(source))


def run(args: argparse.Namespace) -> int:
    out_dir = pathlib.Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {str(out_dir)!r} exists and is not a folder")
    params = params_from_args(args)
    fixed = parse_fixed(args.fix)
    data = load_input(args, params, out_dir)
    exposure_s = None if args.exposure_ms is None else args.exposure_ms / 1000.0
    result = fit(
        data,
        params,
        fit_names=args.fit,
        fixed=fixed,
        starts=args.starts,
        method=args.method,
        exposure_s=exposure_s,
        progress=True,
    )
    paths = write_fit_outputs(result, out_dir)
    if args.animate:
        paths["animation"] = animate(result, out_dir)
    for name in result.names:
        unit = "rad/s" if name.endswith("_dot") else ("rad" if name in STATE_NAMES else "")
        extra = f" ({math.degrees(result.fitted[name]):.4f} deg)" if unit == "rad" else ""
        print(f"{name:>16} = {result.fitted[name]:+.6g} ± {result.stderr[name]:.2g} {unit}{extra}")
    rmse = ", ".join(f"{k} {v:.3f}°" for k, v in result.rmse_deg.items())
    print(f"residual RMS: {rmse}; {result.iterations} iterations, {result.seconds:.1f} s")
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    if not result.converged:
        print(f"gyrofit fit: not converged: {result.reason}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return 0


__all__ = ["add_parser", "add_fit_options", "parse_fixed"]
