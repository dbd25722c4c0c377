"""``gyrofit render``: draw the gyroscope's motion as a video with a ground-truth sidecar."""

from __future__ import annotations

import argparse
import math
import pathlib

from .._constants import (
    CAMERA_PATH_NAMES,
    CAMERA_PRESET_NAMES,
    LIGHTING_NAMES,
    MARKER_COLORS,
    VIEW_NAMES,
    check_bgr,
)
from .._errors import InputError
from ._common import (
    add_state_arguments,
    finite_float,
    initial_state,
    non_negative_float,
    non_negative_int,
    params_from_args,
    positive_float,
    positive_int,
)

# the preparation bar's note while a first run compiles the simulation
COMPILING = "compiling the simulation (a first run only: kept for the next)"

DESCRIPTION = f"""\
Render the gyroscope's motion (simulated from --preset or --ic, or read from a trajectory CSV
written by `gyrofit simulate`) as seen by a pinhole camera, and write the video with a sidecar
NAME.json (camera K, R, t; marker positions in the body frames; the true state per frame).
Frame k shows t = k/fps.

Output by suffix: .mp4 (OpenCV mp4v), .gif, .png (a strip of 8 frames), or a folder name without
a suffix (one PNG per frame).

Markers (BGR): tip magenta {MARKER_COLORS["tip"]} on the top knob, ring green
{MARKER_COLORS["ring"]} on the horizontal ring, rim yellow {MARKER_COLORS["rim"]} on the rotor.

--recording applies the recording preset: motion blur over a half-frame exposure (sub-frames, so
a 400 rad/s rotor blurs), lens softness, vignetting, brightness -6 and contrast 0.9 with a slow
flicker, read and shot noise, JPEG quality 75 per frame, and a smooth camera shake of 0.5 px and
0.05 deg (recorded per frame in the sidecar); --seed fixes its random draws.

--camera-path moves the camera as a phone held by a person (about the camera that --view,
--camera-preset or --camera-pos place, which is the hand's mean place): elbows (resting on the
elbows on the table: turn 0.22 deg RMS, shift 0.6 mm RMS), free-hand (0.9 deg, 2.4 mm) or
walk-around (--walk-deg round the toy's vertical axis, default 20, in a free hand); each a slow
1/f drift (0.08 to 1.2 Hz) with an 8 to 12 Hz tremor, drawn from --path-seed (default --seed).
The camera is placed anew for every sub-frame, so with --recording its motion blurs the picture
(and the whole-image shake is off). The sidecar then holds the camera at every frame
(frame_cameras: K, R, t, dist per frame) and the path (camera_path).

--drop-frames and --frame-jitter write a phone's variable frame rate: that fraction of the frame
slots dropped (never written), each frame's time jittered about its slot; the .mp4 (written
through PyAV: pip install av) stamps every frame with its time, which OpenCV reads back, and the
sidecar keeps the true times (t) and the slots (timing).
"""


def parse_size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT (e.g. 640x480)")
    try:
        width, height = int(parts[0]), int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT (e.g. 640x480)") from None
    for name, value in (("width", width), ("height", height)):
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{text!r}: the {name} must be positive")
        if value % 2:
            raise argparse.ArgumentTypeError(
                f"{text!r}: the {name} must be even (video codecs need even sizes)"
            )
    return width, height


def parse_marker_color(text: str) -> tuple[str, tuple[int, int, int]]:
    name, sep, rest = text.partition("=")
    fields = rest.split(",")
    if not sep or len(fields) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=B,G,R (e.g. tip=255,0,255)")
    try:
        bgr = tuple(int(f) for f in fields)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: B,G,R must be integers 0..255") from None
    try:
        check_bgr(bgr, f"--marker-color {name}")
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return name.strip(), bgr


def parse_point(text: str) -> tuple[float, float, float]:
    """``X,Y,Z`` in metres (negative values as written)."""
    fields = text.split(",")
    try:
        point = tuple(float(f) for f in fields)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (three numbers, metres)") from None
    if len(point) != 3 or not all(math.isfinite(v) for v in point):
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (three finite numbers, metres)")
    return point


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "render",
        help="render the motion as a video (mp4/gif/png) with a ground-truth sidecar JSON",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_state_arguments(parser, required=False)
    parser.add_argument(
        "--traj",
        metavar="CSV",
        help="trajectory CSV from `gyrofit simulate` (t,alpha,...,delta_dot), "
        "interpolated at the frame times (instead of --preset/--ic)",
    )
    parser.add_argument(
        "--view",
        choices=VIEW_NAMES,
        default=None,
        help="camera: top (down z0), front (along +y0), iso (MATLAB's view(3)) or "
        "custom (needs --azimuth, --elevation); default the preset's view, else iso",
    )
    parser.add_argument(
        "--azimuth",
        type=finite_float,
        metavar="DEG",
        help="viewpoint azimuth about z0 from the -y0 side (MATLAB view), degrees",
    )
    parser.add_argument(
        "--elevation",
        type=finite_float,
        metavar="DEG",
        help="viewpoint elevation above the floor plane, degrees (-90..90)",
    )
    parser.add_argument(
        "--distance",
        type=positive_float,
        metavar="M",
        help="camera distance from its aim point on the z0 axis, metres",
    )
    parser.add_argument(
        "--focal",
        type=positive_float,
        metavar="PX",
        help="focal length, pixels (default 1.5 x image width)",
    )
    parser.add_argument(
        "--roll",
        type=finite_float,
        default=0.0,
        metavar="DEG",
        help="turn the camera about its optical axis, degrees (the picture turns clockwise)",
    )
    parser.add_argument(
        "--camera-pos",
        type=parse_point,
        metavar="X,Y,Z",
        help="put the camera here (world metres, origin at the pivot, z up) instead of on the "
        "view's orbit; it looks at --look-at",
    )
    parser.add_argument(
        "--look-at",
        type=parse_point,
        metavar="X,Y,Z",
        help="the point at the image centre (world metres; default the view's aim point on the "
        "z0 axis)",
    )
    parser.add_argument(
        "--camera-preset",
        choices=CAMERA_PRESET_NAMES,
        help="a camera placed as people film: tilted over the toy, rolled, off-centre, low or "
        "close (instead of --view's)",
    )
    parser.add_argument(
        "--lighting",
        choices=LIGHTING_NAMES,
        default="studio",
        help="lights, colour cast and table: studio (default), window, warm, dim",
    )
    parser.add_argument(
        "--glossy-markers",
        action="store_true",
        help="stickers with a specular highlight (default matte)",
    )
    parser.add_argument(
        "--fps", type=positive_float, default=30.0, help="frames per second (default 30)"
    )
    parser.add_argument(
        "--size",
        type=parse_size,
        default=(640, 480),
        metavar="WxH",
        help="image size, even numbers (default 640x480)",
    )
    parser.add_argument(
        "--t-end",
        type=positive_float,
        default=None,
        metavar="S",
        help="clip length, s (default 7; with --traj its whole span)",
    )
    parser.add_argument(
        "--recording",
        action="store_true",
        help="apply the recording preset (motion blur, noise, exposure drift, JPEG, shake)",
    )
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="seed of the recording's random draws (default 0)",
    )
    parser.add_argument(
        "--camera-path",
        choices=CAMERA_PATH_NAMES,
        default="still",
        help="how the camera moves: still (default, a tripod), elbows (held resting on the "
        "elbows), free-hand, walk-around (see above)",
    )
    parser.add_argument(
        "--walk-deg",
        type=finite_float,
        metavar="DEG",
        help="the walk-around's turn round the toy, degrees (default 20; positive: "
        "counter-clockwise seen from above)",
    )
    parser.add_argument(
        "--path-seed",
        type=non_negative_int,
        metavar="N",
        help="seed of the moving camera's hand (default --seed)",
    )
    parser.add_argument(
        "--drop-frames",
        type=non_negative_float,
        default=0.0,
        metavar="FRACTION",
        help="drop this fraction of the frames (0..0.5, e.g. 0.03), as a phone does; .mp4 only",
    )
    parser.add_argument(
        "--frame-jitter",
        type=non_negative_float,
        default=0.0,
        metavar="MS",
        help="standard deviation of each frame's time about its slot, ms (e.g. 0.25); .mp4 only",
    )
    parser.add_argument(
        "--markers",
        default="tip,ring,rim",
        metavar="LIST",
        help="markers to draw, comma-separated from tip, ring, rim (default all; 'none' for none)",
    )
    parser.add_argument(
        "--marker-color",
        type=parse_marker_color,
        action="append",
        default=[],
        metavar="NAME=B,G,R",
        help="recolour a marker (repeatable), e.g. tip=0,0,255",
    )
    parser.add_argument(
        "--supersample",
        type=positive_int,
        default=2,
        choices=(1, 2, 3, 4),
        help="anti-aliasing factor (default 2)",
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="video to write: NAME.mp4, NAME.gif, NAME.png (strip) or a folder NAME; "
        "the sidecar is NAME.json",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    chosen = [
        flag
        for flag, value in (("--preset", args.preset), ("--ic", args.ic), ("--traj", args.traj))
        if value
    ]
    if len(chosen) != 1:
        raise InputError(
            "give exactly one of --preset, --ic or --traj"
            + (f" (got {' and '.join(chosen)})" if chosen else "")
        )
    if args.traj and args.degrees:
        raise InputError("--degrees applies to --ic only, not to --traj")
    if args.camera_preset and (args.camera_pos or args.look_at or args.view):
        raise InputError(
            "--camera-preset places the camera itself: drop --view, --camera-pos and --look-at"
        )
    if args.traj and not pathlib.Path(args.traj).is_file():
        raise InputError(f"cannot read trajectory {args.traj!r}: no such file")
    if args.walk_deg is not None and args.camera_path != "walk-around":
        raise InputError("--walk-deg applies to --camera-path walk-around only")
    if args.path_seed is not None and args.camera_path == "still":
        raise InputError(
            "--path-seed applies to a moving --camera-path (elbows, free-hand, walk-around)"
        )
    from tqdm import tqdm

    from .._runtime.programs import announcing_new_programs
    from ..markers import default_markers
    from ..model._presets import preset_view
    from ..render._timing import check_clock_settings
    from ..render._video import check_output, check_stamped_output

    check_output(args.out)  # before the work, so a bad path fails fast and writes nothing
    if args.drop_frames or args.frame_jitter:
        # the values first: a wrong number is the answer whether or not PyAV is installed
        check_clock_settings(args.fps, args.drop_frames, args.frame_jitter / 1000.0)
        check_stamped_output(args.out)
    params = params_from_args(args)
    view = args.view or (preset_view(args.preset) if args.preset else "iso")
    names = (
        []
        if args.markers.strip().lower() == "none"
        else [n.strip() for n in args.markers.split(",") if n.strip()]
    )
    if len(set(names)) != len(names):
        raise InputError(f"--markers lists a marker twice: {args.markers!r}")
    colors = dict(args.marker_color)
    missing = [n for n in colors if n not in names and n in MARKER_COLORS]
    if missing:
        raise InputError(f"--marker-color {missing[0]}: that marker is not drawn (see --markers)")
    markers = default_markers(params, colors=colors, names=tuple(names))
    if args.traj:
        x0, source = None, {"traj": str(args.traj)}
    else:
        x0, label = initial_state(args)
        source = {"preset": args.preset} if args.preset else {"ic": [float(v) for v in x0]}
    # the simulation on the exposure's sub-frame grid comes first (a first run compiles it: tens
    # of seconds), so the wait is shown before the frames' own progress bar
    preparing = tqdm(
        desc="render: simulating the motion",
        bar_format="{desc} {elapsed}{postfix}",
        leave=False,
        disable=None,
    )
    with preparing, announcing_new_programs(lambda _: preparing.set_postfix_str(COMPILING)):
        shot = _make_shot(args, x0, params, view, markers, source)
    side = shot.write(args.out, progress=True)
    width, height = args.size
    extras = [
        "recording preset" if args.recording else "",
        f"{args.camera_path} camera" if args.camera_path != "still" else "",
        f"{shot.clock.dropped.size} frames dropped" if args.drop_frames else "",
    ]
    print(
        f"wrote {shot.n_frames} frames ({width}x{height}, {args.fps:g} fps, {view} view"
        f"{''.join(', ' + e for e in extras if e)}) to {args.out}"
    )
    print(f"wrote the sidecar {side}")
    return 0


def _make_shot(args, x0, params, view, markers, source):
    """The shot the arguments describe."""
    from ..render import RECORDING, make_shot

    return make_shot(
        x0,
        traj=args.traj,
        params=params,
        view=view,
        size=args.size,
        fps=args.fps,
        t_end=args.t_end,
        recording=RECORDING if args.recording else None,
        seed=args.seed,
        markers=markers,
        azimuth_deg=args.azimuth,
        elevation_deg=args.elevation,
        distance_m=args.distance,
        focal_px=args.focal,
        roll_deg=args.roll,
        camera_pos_m=args.camera_pos,
        look_at_m=args.look_at,
        camera_preset=args.camera_preset,
        lighting=args.lighting,
        glossy_markers=args.glossy_markers,
        supersample=args.supersample,
        source=source,
        camera_path=args.camera_path,
        path_seed=args.path_seed,
        walk_deg=args.walk_deg,
        drop_frames=args.drop_frames,
        frame_jitter_s=args.frame_jitter / 1000.0,
    )
