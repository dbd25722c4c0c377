"""``gyrofit extract``: measure alpha, beta and gamma in a recording and write them as a CSV."""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from .._constants import VIEW_NAMES
from .._errors import InputError
from .._runtime.io import atomic_path, check_writable, write_json
from ._common import add_params_argument, params_from_args, positive_float

DESCRIPTION = """\
Measure the study's angles in a video of the gyroscope: the precession angle alpha, and the tilt
beta and frame spin gamma, frame by frame, in radians (unwrapped in time), as a CSV with columns
t,alpha,beta,gamma,valid,tip_x,tip_y,ring_x,ring_y (empty where not measured).

Markers are found by colour (defaults: the render's tip magenta, ring green; --marker-hsv to
change them, or 'auto' to find the dominant saturated blobs). Camera shake is measured on the
static background and removed; a camera that moved (held in the hand) is posed in every frame
from the static scene (a textured table), and each frame is measured through its own camera
(written as frame_cameras in NAME.camera.json). Each tip position is turned into (alpha, beta)
by intersecting its viewing ray with the sphere of radius ell_tip about the pivot; gamma comes
from the ring marker.

The camera: --camera FILE (K, R, t, dist: a sidecar, or the NAME.camera.json an earlier
extraction wrote), else the sidecar NAME.json beside NAME.mp4 (what `gyrofit render` wrote), else
the video itself, for any view and placement: focal length, position and tilt from the markers'
tracks, the toy's geometry and the vertical the precession turns about (--pivot-px and
--scale-px-per-mm hold those values; --lens-k1 also estimates radial distortion). It needs the
ring marker and at least 270 degrees of precession. The turn about the vertical cannot be seen:
x0 is taken as the horizontal of image right, which offsets alpha by a constant. The camera used
is written beside the CSV as NAME.camera.json.

A frame where a marker is not found is marked invalid, never filled in.
"""


def parse_pivot(text: str) -> tuple[float, float]:
    fields = text.split(",")
    try:
        x, y = (float(f) for f in fields)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y (two numbers, pixels)") from None
    return x, y


def marker_hsv_arg(text: str) -> str:
    if text.strip().lower() == "auto":
        return "auto"
    try:
        from ..vision._colors import parse_marker_hsv

        parse_marker_hsv(text)
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def add_extract_options(parser: argparse.ArgumentParser, include_view: bool = True) -> None:
    """The options that steer extraction (shared by ``gyrofit extract`` and ``gyrofit fit``)."""
    if include_view:
        parser.add_argument(
            "--view",
            choices=VIEW_NAMES,
            default=None,
            help="a label for the camera's view (default the sidecar's or the camera file's); "
            "any view calibrates itself",
        )
    parser.add_argument(
        "--camera",
        metavar="FILE",
        help="camera JSON: K, R, t, dist (a sidecar, or the NAME.camera.json an extraction wrote)",
    )
    parser.add_argument(
        "--marker-hsv",
        action="append",
        type=marker_hsv_arg,
        default=None,
        metavar="NAME=h1,s1,v1,h2,s2,v2",
        help="a marker's OpenCV HSV range (hue 0..180; h1 > h2 wraps through red), repeatable, "
        "e.g. tip=138,100,50,162,255,255; or 'auto' to find the markers' colours",
    )
    parser.add_argument(
        "--pivot-px",
        type=parse_pivot,
        metavar="X,Y",
        help="the pivot O's pixel: held in self-calibration, or moves a given camera sideways",
    )
    parser.add_argument(
        "--scale-px-per-mm",
        type=positive_float,
        metavar="S",
        help="image scale at the pivot's distance (focal length over its depth), px/mm: held "
        "in self-calibration",
    )
    parser.add_argument(
        "--no-sidecar",
        action="store_true",
        help="ignore the sidecar JSON (the camera from --camera or the video itself)",
    )
    parser.add_argument(
        "--lens-k1",
        action="store_true",
        help="self-calibration also estimates the lens's radial distortion k1",
    )
    parser.add_argument(
        "--fps",
        type=positive_float,
        metavar="F",
        help="frame rate, for a video without one (e.g. a folder of frames)",
    )
    parser.add_argument(
        "--spin",
        choices=("auto", "ccw", "cw"),
        default="auto",
        help="the rotor's spin seen from above (ccw: alpha increases); decides the tip's "
        "front/back where the view leaves it ambiguous (default: inferred)",
    )
    parser.add_argument(
        "--no-stabilize", action="store_true", help="do not measure and remove camera shake"
    )


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "extract",
        help="measure alpha, beta, gamma per frame in a video (CSV, diagnostic overlay)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "video",
        metavar="VIDEO",
        help="a video OpenCV reads (mp4, avi, mov, ...) or a folder of frames",
    )
    add_extract_options(parser)
    add_params_argument(parser)
    parser.add_argument("--out", required=True, metavar="CSV", help="observations CSV to write")
    parser.add_argument(
        "--overlay",
        metavar="PATH",
        help="also write a diagnostic overlay: NAME.png (summary figure) or NAME.mp4 (video)",
    )
    parser.set_defaults(func=run)


def extract_options(args: argparse.Namespace) -> dict:
    """Keyword arguments for :func:`gyrofit.vision.extract` from the options above."""
    marker_hsv = args.marker_hsv
    if marker_hsv and "auto" in marker_hsv:
        if len(marker_hsv) > 1:
            raise InputError("--marker-hsv auto finds every marker's colour; give it alone")
        marker_hsv = "auto"
    return dict(
        view=args.view,
        camera=args.camera,
        marker_hsv=marker_hsv,
        pivot_px=args.pivot_px,
        scale_px_per_mm=args.scale_px_per_mm,
        lens_k1=args.lens_k1,
        use_sidecar=not args.no_sidecar,
        fps=args.fps,
        spin=args.spin,
        stabilize=not args.no_stabilize,
    )


def camera_path(observations_csv) -> pathlib.Path:
    """``NAME.camera.json`` beside ``NAME.csv``."""
    path = pathlib.Path(observations_csv)
    return path.with_name(path.stem + ".camera.json")


def write_observations(obs, path, also=None) -> pathlib.Path:
    """The observations CSV and, beside it, the camera they were measured with (a camera file,
    reusable as --camera, with how it was obtained); ``also()`` writes more before either is
    renamed into place, so that a failure leaves none of them."""
    from ..camera import frame_cameras_document

    side = camera_path(path)
    document = {
        **obs.camera.as_dict(),
        "source": obs.metadata.get("calibration"),
        "details": obs.metadata.get("calibration_details", {}),
    }
    if obs.frame_cameras is not None:  # a camera that moved: each frame's, the first the above
        document["frame_cameras"] = frame_cameras_document(obs.frame_cameras)
    with atomic_path(path) as tmp, atomic_path(side) as tmp_side:
        obs.to_csv(tmp)
        write_json(tmp_side, document)
        if also is not None:
            also()
    return side


def warn_about_calibration(obs) -> None:
    """Print the calibration's warning, if it left one (a self-calibration that did not
    converge), on stderr."""
    warning = obs.metadata.get("calibration_details", {}).get("warning")
    if warning:
        print(f"warning: {warning}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from ..vision import check_overlay_path, extract, write_overlay

    check_writable(args.out)  # fail before the work: nothing is written unless all succeeds
    if args.overlay:
        check_overlay_path(args.overlay)
        if str(args.overlay) == str(args.out):
            raise InputError("--overlay and --out name the same file")
    params = params_from_args(args) if args.params else None
    obs = extract(args.video, params=params, progress=True, **extract_options(args))
    check_writable(camera_path(args.out))

    def overlay():
        if args.overlay:
            write_overlay(args.overlay, args.video, obs, progress=True, params=params)

    side = write_observations(obs, args.out, also=overlay)
    meta = obs.metadata
    if obs.frame_cameras is not None:
        motion = "each frame seen through its own camera"
    else:
        motion = f"camera shake {'removed' if meta['stabilized'] else 'not removed'}"
    print(
        f"{args.video}: {obs.summary()} ({obs.view} view, calibration: {meta['calibration']}, "
        f"{motion})"
    )
    cam = obs.camera
    print(
        f"camera ({meta['calibration']}): focal {cam.focal_px:.1f} px, "
        f"{cam.tilt_from_vertical_deg:.2f} deg from straight down, "
        f"{1000 * float(np.linalg.norm(cam.center)):.0f} mm from the pivot"
    )
    path = meta.get("calibration_details", {}).get("camera_path")
    if obs.frame_cameras is not None and path:
        print(
            f"the camera moved: up to {path['turn_max_deg']:.2f} deg and {path['shift_max_mm']:.1f}"
            f" mm from frame {path['reference_frame']}'s, posed in {path['frames_posed']} frames "
            f"on {path['points_median']} background points; the table "
            f"{100 * path['table_height_m']:.1f} cm below the pivot"
        )
    warn_about_calibration(obs)
    print(f"wrote {args.out}, {side}" + (f" and {args.overlay}" if args.overlay else ""))
    return 0
