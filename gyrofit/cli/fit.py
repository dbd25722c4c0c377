"""``gyrofit fit``: initial conditions from a video (extracted first) or an observations CSV."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

from .._constants import DEFAULT_FIT, SOLVER_NAMES, TIMESTAMPS
from .._errors import InputError
from .._runtime.io import check_output_folder, write_json
from ..quantities import FITTABLE, parse_fit_names, parse_fixed_item
from ._common import (
    PROCESS_STARTED,
    add_params_argument,
    import_in_background,
    non_negative_float,
    params_from_args,
    positive_int,
)

EXIT_NOT_CONVERGED = 3
EXIT_UNTRUSTED = 4  # converged, but the adequacy checks do not support the error bars


def _while_parsing(parse):
    """``parse`` as an argparse type: its InputError becomes argparse's own error, so a bad
    value is refused while the arguments are read, before any work."""

    def checked(text: str):
        try:
            return parse(text)
        except InputError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    checked.__name__ = parse.__name__
    return checked


fixed_value = _while_parsing(parse_fixed_item)  # --fix NAME=VALUE
fit_names = _while_parsing(parse_fit_names)  # --fit NAMES


def add_fit_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fit",
        type=fit_names,
        default=DEFAULT_FIT,
        metavar="NAMES",
        help=f"comma-separated quantities to fit (default {','.join(DEFAULT_FIT)}); any of "
        f"{', '.join(FITTABLE)}",
    )
    parser.add_argument(
        "--fix",
        action="append",
        type=fixed_value,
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
        choices=SOLVER_NAMES,
        default="lm",
        help="lm: gyrofit's Levenberg-Marquardt, forward-mode Jacobians (default); "
        "optimistix-lm: optimistix's; lbfgs: optax L-BFGS, reverse-mode gradients",
    )
    parser.add_argument(
        "--residuals",
        choices=("pixels", "angles"),
        default=None,
        help="compare the markers' pixels with the model's (needs the camera: from the video's "
        "calibration, or --camera with a CSV) or the angles; default pixels where the camera is "
        "known",
    )
    parser.add_argument(
        "--exposure-ms",
        type=non_negative_float,
        metavar="MS",
        help="the camera's shutter time: each frame is compared with the motion averaged over "
        "it (default: a rendered recording's sidecar; else unknown: half the frame interval "
        "assumed, the range 0..1 interval carried in the error bars)",
    )
    parser.add_argument(
        "--timestamps",
        choices=TIMESTAMPS,
        default=None,
        help="where a frame's time lies in its exposure (default: a sidecar's middle; else "
        "unknown: the middle assumed, anything to the opening or the close in the error bars, "
        "or the frames' times fitted where the push at the release is held)",
    )
    parser.add_argument(
        "--friction",
        choices=("auto", "on", "off"),
        default="auto",
        help="fit the bearing's and the ball joint's damping: auto (default) where the "
        "precession or the frame's spin drifts or the frictionless fit fails its checks, and "
        "kept only if that fit passes them; on: always; off: never",
    )
    parser.add_argument(
        "--refine-camera",
        action="store_true",
        help="refine a camera given by --camera or a sidecar with the motion, as a calibration "
        "from the video is, and check the fit against the camera held as given (default: held "
        "as given). For stickers whose seen centres a hard light moves off their marks",
    )
    add_params_argument(parser)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fit",
        help="fit initial conditions to a video or an observations CSV",
        description="Fit the gyroscope's initial conditions (default beta, gamma_dot, delta_dot) "
        "to the angles seen in a video, or to an observations CSV from `gyrofit extract`; write "
        "fit.json (values, standard errors, 95% intervals, convergence, and why friction was or "
        "was not fitted) and fit.png into --out DIR. Exit status 3 when the fit did not converge, "
        "4 when it converged but its error bars are not supported by the data (too short to "
        "check against itself, or singular): fit.json then says why. A rerun of the same "
        "recording, read the same way, reads its extraction back from the cache folder "
        "(GYROFIT_CACHE_DIR='' turns every cache off).",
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

    obs = result.observations
    view = obs.view if obs.view in ("top", "front", "iso") else "iso"
    span = float(obs.t[-1] - obs.t[0]) + result.t_offset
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
    """Observations from a CSV (with --camera, the camera they were measured with), or extracted
    from a video (saved as obs.csv and obs.camera.json beside the fit; an identical earlier
    extraction, kept in the cache folder, is read back instead)."""
    from ..camera import read_camera, read_frame_cameras
    from ..markers import default_markers
    from ..observations import read_observations

    source = pathlib.Path(args.input)
    if source.suffix.lower() == ".csv":
        camera = None if args.camera is None else read_camera(args.camera)
        frames, metadata = None, None
        if camera is not None:
            frames = read_frame_cameras(args.camera, camera.width, camera.height)
            metadata = _camera_path_metadata(args.camera) if frames is not None else None
        return read_observations(
            source,
            view=args.view or "unknown",
            camera=camera,
            markers=default_markers(params) if camera is not None else None,
            frame_cameras=frames,
            metadata=metadata,
        )
    from ..vision import extract_reusing
    from ._common import cache_root
    from .extract import extract_options, warn_about_calibration, write_observations

    root = cache_root()
    observations, reused = extract_reusing(
        source,
        None if root is None else root / "observations",
        params=params,
        progress=True,
        **extract_options(args),
    )
    if reused:
        print(
            f"extract: {source} read as before (the same bytes and options); "
            "GYROFIT_CACHE_DIR='' reads it anew",
            file=sys.stderr,
        )
    warn_about_calibration(observations)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_observations(observations, out_dir / "obs.csv")
    return observations


def _camera_path_metadata(camera_file) -> dict | None:
    """The camera path's record a camera file holds (its table), as observations' metadata."""
    from .._runtime.io import read_json

    record = (read_json(camera_file, "camera file").get("details") or {}).get("camera_path")
    return None if record is None else {"calibration_details": {"camera_path": record}}


def camera_document(result) -> dict:
    """The fitted camera as a camera file, with the standard errors of its unknowns (and a
    moving camera's camera per frame)."""
    from ..camera import frame_cameras_document
    from ..quantities import TABLE_HEIGHT

    stderr = {
        n: v["stderr"]
        for n, v in result.nuisance.items()
        if n.startswith("camera_") or n == TABLE_HEIGHT
    }
    document = {
        **result.camera.as_dict(),
        "source": f"pixel-space fit of {result.observations.source or 'the observations'}",
        "unknowns_stderr": stderr,
        "rmse_px": result.rmse_px,
    }
    if result.frame_cameras is not None:
        document["frame_cameras"] = frame_cameras_document(result.frame_cameras)
    return document


def print_holdings(result) -> None:
    """The combinations of confounded pairs, the push at the release, and what was held."""
    for pair in result.confounded:
        if pair["label"] is None:  # (a warning names it)
            continue
        low, high = pair["interval95"]
        print(
            f"{pair['label']:>16} = {pair['value']:+.6g} ± {pair['stderr']:.2g} "
            f"(95%: {low:.6g} .. {high:.6g})  confounded: the data fix this, not each"
        )
    if result.release is not None and result.release.tried:
        freed = ", ".join(result.release.freed) or "none"
        print(f"push at the release fitted: {freed} ({result.release.why})")
    held = ", ".join(f"{n} = {h['value']:.6g} {h['unit']}".rstrip() for n, h in result.held.items())
    print(f"held: {held}")


# What the user may know that the fit had to assume: the systematic terms it makes, the
# shutter's spread that says it was assumed, the option that gives it, and in words.
ASSUMED = {
    "timestamps": (
        ("timestamps",),
        "time_shift_sd_s",
        "--timestamps middle|opening|close",
        "where a frame's time lies in its exposure",
    ),
    # the seen exposure scales with the shutter time
    "shutter": (("shutter", "blur"), "exposure_sd_s", "--exposure-ms", "shutter time"),
}
MOSTLY = 0.5  # of a quantity's variance: an assumption that makes more is named


def assumption_notes(result) -> list[str]:
    """One line for each assumption that makes most of some quantity's error bar, naming the
    option that gives it (:data:`ASSUMED`: where a timestamp lies in its exposure, the shutter
    time), where the fit assumed it."""
    parts = result.uncertainty.stderr_systematic
    notes = []
    for terms, spread, option, what in ASSUMED.values():
        if not getattr(result.shutter, spread) > 0:
            continue
        mostly = [
            name
            for name in result.names
            if sum(parts.get(t, {}).get(name, 0.0) ** 2 for t in terms)
            > MOSTLY * result.stderr[name] ** 2
        ]
        if mostly:
            notes.append(
                f"the unknown {what} makes most of the error bar of {', '.join(mostly)}: "
                f"give {option} if you know it"
            )
    return notes


def run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    from ..fit import SOLVERS, fit, write_fit_outputs
    from ..fit._quantities import describe

    imported = time.perf_counter()

    if args.refine_camera and args.residuals == "angles":  # (before any output is written)
        raise InputError(
            "--refine-camera refines the camera with the markers' pixels: it cannot go with "
            "--residuals angles"
        )
    out_dir = check_output_folder(args.out)  # before the extraction and the fit
    params = params_from_args(args)
    fixed = dict(args.fix)
    observations = load_input(args, params, out_dir)
    extracted = time.perf_counter()
    exposure_s = None if args.exposure_ms is None else args.exposure_ms / 1000.0
    from .._runtime.programs import when_xla_starts

    # The plots' library loads on the other core while XLA compiles or computes the fit (it
    # holds no GIL), not while JAX traces a first run's program (which holds it throughout).
    plotting = []

    def import_plotting():
        plotting.append(
            import_in_background("matplotlib.figure", "matplotlib.backends.backend_agg")
        )

    try:
        with when_xla_starts(import_plotting):
            result = fit(
                observations,
                params,
                fit_names=args.fit,
                fixed=fixed,
                starts=args.starts,
                solver=SOLVERS[args.method](),
                exposure_s=exposure_s,
                timestamps=args.timestamps,
                friction=args.friction,
                residuals=args.residuals,
                fit_camera=True if args.refine_camera else None,
                progress=True,
            )
    finally:
        for thread in plotting:
            thread.join()
    # where a run's seconds went, for fit.json: before the command ran (Python, argument
    # parsing), importing JAX and the rest, reading or extracting the data, then the fit's own
    timings = {
        "startup": started - PROCESS_STARTED,
        "import": imported - started,
        "extraction": extracted - imported,
        **{f"fit_{k}": v for k, v in result.timings.items()},
    }
    result = dataclasses.replace(result, timings=timings)
    paths = write_fit_outputs(result, out_dir)
    if result.camera is not None:
        paths["camera"] = out_dir / "camera.json"
        write_json(paths["camera"], camera_document(result))
    if args.animate:
        paths["animation"] = animate(result, out_dir)
    statistical = result.uncertainty.stderr_noise
    systematic = result.uncertainty.stderr_systematic_total
    confounded = {n for pair in result.confounded for n in pair["names"]}
    for name in result.names:
        low, high = result.interval95[name]
        note = "  confounded (below)" if name in confounded else ""
        print(
            f"{name:>16} = {describe(name, result.fitted[name], result.stderr[name])}"
            f"  (95%: {low:.6g} .. {high:.6g}; statistical {statistical[name]:.2g}, "
            f"systematic {systematic[name]:.2g}){note}"
        )
    if result.friction.fitted:
        print(f"friction fitted: {result.friction.why}")
    print_holdings(result)
    rmse = ", ".join(f"{k} {v:.3f}°" for k, v in result.rmse_deg.items())
    if result.residual_kind == "pixels":
        pixels = ", ".join(f"{k} {v:.2f} px" for k, v in result.rmse_px.items())
        rmse = f"{pixels} (angles against the extracted: {rmse})"
    print(f"residual RMS: {rmse}; {result.iterations} iterations, {result.seconds:.1f} s")
    if result.camera is not None:
        cam = result.camera
        print(
            f"camera: focal {cam.focal_px:.1f} px, {cam.tilt_from_vertical_deg:.2f} deg from "
            f"straight down, {1000 * float(np.linalg.norm(cam.center)):.0f} mm from the pivot"
        )
    for note in assumption_notes(result):
        print(f"note: {note}")
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    if not result.converged:
        print(f"gyrofit fit: not converged: {result.reason}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    if not result.trusted:
        why = "; ".join(result.untrusted) or "the adequacy checks were not made"
        print(f"gyrofit fit: error bars not supported by the data: {why}", file=sys.stderr)
        return EXIT_UNTRUSTED
    return 0


__all__ = ["add_parser", "add_fit_options"]
