"""Regenerate the study's four recordings in data/videos/ and the README's GIF (deterministic).

Each of the study's Table 2.1 rows is rendered in its view (ccw_top and cw_top from the top,
ccw_front from the front, ccw_iso isometric), 7 s at 30 fps, 640x480, with the recording preset
and a fixed seed per video, as NAME.mp4 with its sidecar NAME.json. The README GIF is the iso view
of ccw_iso, motion blur only (no noise, which GIF palettes handle badly), 320x240 at 15 fps.

    python experiments/make_videos.py            # about 8 minutes on 2 cores
    python experiments/make_videos.py --only cw_top --gif-only
"""

from __future__ import annotations

import argparse
import pathlib
import time

import gyrofit
import gyrofit.render as gr

REPO = pathlib.Path(__file__).resolve().parent.parent
VIDEOS = REPO / "data" / "videos"
GIF = REPO / "docs" / "gyroscope.gif"
SEEDS = {"ccw_top": 1, "cw_top": 2, "ccw_front": 3, "ccw_iso": 4}
MAX_BYTES = 2_000_000


def make_recordings(names) -> None:
    params = gyrofit.load_params()
    VIDEOS.mkdir(parents=True, exist_ok=True)
    for name in names:
        start = time.perf_counter()
        shot = gr.make_shot(
            gyrofit.preset(name),
            view=gyrofit.preset_view(name),
            size=(640, 480),
            fps=30.0,
            t_end=7.0,
            recording=gr.RECORDING,
            seed=SEEDS[name],
            params=params,
            source={"preset": name},
        )
        out = VIDEOS / f"{name}.mp4"
        shot.write(out, progress=True)
        size = out.stat().st_size
        print(
            f"{name}: {shot.n_frames} frames, {shot.n_subframes} sub-frames each, "
            f"{size / 1e6:.2f} MB, {time.perf_counter() - start:.0f} s"
        )
        if size > MAX_BYTES:
            raise SystemExit(f"{out} is {size} bytes, over the {MAX_BYTES} byte budget")


def make_gif() -> None:
    GIF.parent.mkdir(parents=True, exist_ok=True)
    blur_only = gr.PLAIN.replace(exposure=0.5)
    shot = gr.make_shot(
        gyrofit.preset("ccw_iso"),
        view="iso",
        size=(320, 240),
        fps=15.0,
        t_end=3.0,
        recording=blur_only,
        seed=0,
        source={"preset": "ccw_iso"},
    )
    side = shot.write(GIF, progress=True)
    side.unlink()  # the README needs the picture only
    print(f"{GIF.relative_to(REPO)}: {shot.n_frames} frames, {GIF.stat().st_size / 1e6:.2f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--only", nargs="*", default=list(SEEDS), choices=list(SEEDS), help="videos to make"
    )
    parser.add_argument("--gif-only", action="store_true", help="make the README GIF only")
    parser.add_argument("--no-gif", action="store_true", help="skip the README GIF")
    args = parser.parse_args()
    if not args.gif_only:
        make_recordings(args.only)
    if not args.no_gif:
        make_gif()


if __name__ == "__main__":
    main()
