"""Camera-shake registration: gyrofit's hand-written Gauss-Newton against ``cv2.findTransformECC``.

Measures, on the same frames, the same static-background mask and the same mean-frame reference
as ``gyrofit.vision.extract``:

* ``gyrofit``: :class:`gyrofit.vision._stabilize.BackgroundRegistration` (Lucas-Kanade on up to
  6000 static edge pixels, rigid motion about the image centre plus brightness gain and offset),
  warm-started from the previous frame's estimate, exactly as ``_extract._stabilization``;
* ``ecc_euclid``: ``cv2.findTransformECC(mean frame, frame, W, MOTION_EUCLIDEAN, criteria,
  static mask, gauss)`` on the float32 grey images, warm-started from the previous frame's W;
* ``ecc_transl``: the same with ``MOTION_TRANSLATION`` (no rotation).

ECC's W maps template (mean frame) pixels to input (frame) pixels, ``p -> R p + t``, with the
rotation about the image origin; gyrofit's ``(dx, dy, theta)`` is ``p -> c + R (p - c) + d`` about
the image centre c, so ``theta = atan2(W10, W00)`` and ``d = t - (I - R) c``.

Ground truth: the sidecar's ``recording.shake`` (``[dx, dy, angle_deg]`` per frame; the sharp
image's pixel p went to ``A (p - c) + c + (dx, dy)``, A from ``cv2.getRotationMatrix2D(c,
angle_deg, 1)``, which in image axes (y down) is a rotation by ``theta = -angle``). The extractor
knows only the motion relative to the mean camera, so estimates and truth both have their mean
(over the method's registered frames) removed before comparing. Reported per recording and
method: RMS error of dx, dy (px, at the image centre), theta (deg) and of the displacement of
points 200 px from the centre (16 points on that circle); failures (no estimate: an exception,
non-finite or a shift over 50 px) and divergences (registered, but the 200 px-point error over
``--diverged-px``); and the registration step's speed (frames/s of the per-frame call alone, grey
conversion included, reference set-up excluded; the methods interleaved frame by frame, so that
the machine's speed drift affects them alike, and given as each method's time over gyrofit's).

Recordings: data/videos/*.mp4 (mild shake, ~0.5 px); fresh renders with strong shake
(``jitter_px=2.0, jitter_deg=0.3``; top, iso, front; seed 3, 4 s); and degraded copies of all of
them (noise sigma 12, blur 2 px, JPEG 20). Renders and copies are cached under ``--out``.
Uses gyrofit's private extraction helpers (``_extract._track_markers``, ``_static_mask``) so that
both methods see exactly what ``extract`` registers with.

    python experiments/shake_registration.py            # ~5 min renders first time, then ~35 min
    python experiments/shake_registration.py --quick    # data/videos only, no degraded copies
"""

from __future__ import annotations

import argparse
import math
import pathlib
import time

import cv2
import numpy as np

import gyrofit
import gyrofit.render as gr
from gyrofit.observations import shake_warp
from gyrofit.recording import read_sidecar, sidecar_path
from gyrofit.vision._calibration import sidecar_calibration
from gyrofit.vision._degrade import degrade_video
from gyrofit.vision._extract import (
    MIN_STATIC_FRACTION,
    _marker_colors,
    _outline_pivot,
    _static_mask,
    _track_markers,
)
from gyrofit.vision._stabilize import BackgroundRegistration
from gyrofit.vision._video_reader import VideoReader

REPO = pathlib.Path(__file__).resolve().parent.parent
VIDEOS = REPO / "data" / "videos"
STRONG = {
    "strong_top": ("ccw_top", "top"),
    "strong_iso": ("ccw_iso", "iso"),
    "strong_front": ("ccw_front", "front"),
}
STRONG_SHAKE = dict(jitter_px=2.0, jitter_deg=0.3)
DEGRADE = dict(noise_std=12.0, blur_px=2.0, jpeg_quality=20)
RADIUS_PX = 200.0
METHODS = ("gyrofit", "ecc_euclid", "ecc_transl")


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass


def recordings(out: pathlib.Path, quick: bool) -> list[tuple[str, pathlib.Path]]:
    """(name, path) of every recording to compare, rendering and degrading what is missing."""
    items = [(p.stem, p) for p in sorted(VIDEOS.glob("*.mp4"))]
    if not quick:
        out.mkdir(parents=True, exist_ok=True)
        rec = gr.RECORDING.replace(**STRONG_SHAKE)
        for name, (preset, view) in STRONG.items():
            path = out / f"{name}.mp4"
            if not (path.exists() and sidecar_path(path).exists()):
                print(f"rendering {path.name} ...", flush=True)
                shot = gr.make_shot(
                    gyrofit.preset(preset),
                    view=view,
                    recording=rec,
                    seed=3,
                    t_end=4,
                    source={"preset": preset, "shake": "strong"},
                )
                shot.write(path)
            items.append((name, path))
        for name, path in list(items):
            dst = out / f"{name}_degraded.mp4"
            if not (dst.exists() and sidecar_path(dst).exists()):
                print(f"degrading {path.name} ...", flush=True)
                degrade_video(path, dst, **DEGRADE)
            items.append((f"{name}_degraded", dst))
    return items


def extractor_inputs(path: pathlib.Path):
    """What ``extract`` registers with: the frames, the mean grey frame and the static mask."""
    side = read_sidecar(sidecar_path(path))
    reader = VideoReader(path)
    width, height = reader.info.width, reader.info.height
    calibration = sidecar_calibration(side)
    colors, automatic = _marker_colors(None, calibration.markers)
    tracks, _, motion, mean_frame, _ = _track_markers(
        reader, colors, automatic, _NoBar(), _outline_pivot(calibration)
    )
    static = _static_mask(motion, tracks, width, height)
    frames = [frame for _, _, frame in reader.frames()]
    truth = side.shake[: len(frames)]
    truth = np.column_stack([truth[:, 0], truth[:, 1], -np.radians(truth[:, 2])])
    return frames, mean_frame, static, truth


def ecc_to_shake(W: np.ndarray, center: np.ndarray) -> np.ndarray:
    """ECC's ``p -> R p + t`` as gyrofit's ``(dx, dy, theta)`` about ``center``."""
    R = W[:, :2]
    d = W[:, 2] - (np.eye(2) - R) @ center
    return np.array([d[0], d[1], math.atan2(W[1, 0], W[0, 0])])


def shake_to_ecc(shake: np.ndarray, center: np.ndarray) -> np.ndarray:
    """The inverse of :func:`ecc_to_shake`."""
    c, s = math.cos(shake[2]), math.sin(shake[2])
    R = np.array([[c, -s], [s, c]])
    t = shake[:2] + (np.eye(2) - R) @ center
    return np.hstack([R, t[:, None]]).astype(np.float32)


class EccRegistration:
    """``cv2.findTransformECC`` against the mean frame on the static mask, warm-started."""

    def __init__(self, reference, static, motion, criteria, gauss):
        self.template = np.asarray(reference, np.float32)
        self.mask = static.astype(np.uint8)
        self.motion, self.criteria, self.gauss = motion, criteria, gauss
        h, w = self.template.shape
        self.center = np.array([(w - 1) / 2.0, (h - 1) / 2.0])

    def register(self, frame, initial=None):
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32)
        W = (
            np.eye(2, 3, dtype=np.float32)
            if initial is None
            else shake_to_ecc(initial, self.center)
        )
        if self.motion == cv2.MOTION_TRANSLATION:
            W[:, :2] = np.eye(2)
        try:
            rho, W = cv2.findTransformECC(
                self.template, gray, W, self.motion, self.criteria, self.mask, self.gauss
            )
        except cv2.error:
            return np.full(3, np.nan), np.nan
        q = ecc_to_shake(W.astype(np.float64), self.center)
        if not np.all(np.isfinite(q)) or np.hypot(q[0], q[1]) > 50:
            return np.full(3, np.nan), np.nan
        return q, rho


def run_all(frames, registrations: dict) -> tuple[dict, dict]:
    """Every method on every frame (interleaved), warm-started from its last good estimate."""
    n = len(frames)
    est = {m: np.full((n, 3), np.nan) for m in registrations}
    seconds = dict.fromkeys(registrations, 0.0)
    prev = dict.fromkeys(registrations)
    for k, frame in enumerate(frames):
        for m, reg in registrations.items():
            t0 = time.perf_counter()
            q, _ = reg.register(frame, prev[m])
            seconds[m] += time.perf_counter() - t0
            est[m][k] = q
            if np.all(np.isfinite(q)):
                prev[m] = q
    return est, seconds


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def score(est, truth, center, diverged_px: float) -> dict:
    ok = np.all(np.isfinite(est), axis=1)
    if ok.sum() < 2:
        nan = math.nan
        return dict(
            dx=nan, dy=nan, theta=nan, p200=nan, fail=int((~ok).sum()), diverged=0, true_rms=nan
        )
    e = est[ok] - est[ok].mean(axis=0)
    t = truth[ok] - truth[ok].mean(axis=0)
    err = e - t
    phi = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = center + RADIUS_PX * np.column_stack([np.cos(phi), np.sin(phi)])
    disp = np.array(
        [
            np.linalg.norm(shake_warp(ring, a, center) - shake_warp(ring, b, center), axis=1)
            for a, b in zip(e, t, strict=True)
        ]
    )
    return dict(
        dx=rms(err[:, 0]),
        dy=rms(err[:, 1]),
        theta=math.degrees(rms(err[:, 2])),
        p200=rms(disp),
        fail=int((~ok).sum()),
        diverged=int(np.sum(disp.max(axis=1) > diverged_px)),
        true_rms=rms(np.linalg.norm(t[:, :2], axis=1)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=REPO / "experiments" / "out" / "shake")
    ap.add_argument("--quick", action="store_true", help="data/videos only, no degraded copies")
    ap.add_argument("--gauss", type=int, default=5, help="ECC gaussFiltSize (odd)")
    ap.add_argument("--iterations", type=int, default=50, help="ECC maximum iterations")
    ap.add_argument("--eps", type=float, default=1e-6, help="ECC correlation-increment stop")
    ap.add_argument("--diverged-px", type=float, default=1.0, help="200 px-point error limit")
    ap.add_argument("--max-frames", type=int, default=None, help="register only the first N")
    args = ap.parse_args()

    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, args.iterations, args.eps)
    print(
        f"ECC: gaussFiltSize={args.gauss}, criteria=(COUNT|EPS, {args.iterations}, {args.eps}), "
        f"inputMask=static mask, float32 grey (cv2 threads: {cv2.getNumThreads()})\n",
        flush=True,
    )
    rows = []
    for name, path in recordings(args.out, args.quick):
        frames, mean_frame, static, truth = extractor_inputs(path)
        frames, truth = frames[: args.max_frames], truth[: args.max_frames]
        if static.mean() < MIN_STATIC_FRACTION:
            print(f"{name}: static background too small ({static.mean():.3f}), skipped")
            continue
        gyro = BackgroundRegistration(mean_frame, static)
        if not gyro.ok:
            print(f"{name}: gyrofit's registration found too little texture, skipped")
            continue
        regs = {
            "gyrofit": gyro,
            "ecc_euclid": EccRegistration(
                mean_frame, static, cv2.MOTION_EUCLIDEAN, criteria, args.gauss
            ),
            "ecc_transl": EccRegistration(
                mean_frame, static, cv2.MOTION_TRANSLATION, criteria, args.gauss
            ),
        }
        est, seconds = run_all(frames, regs)
        fps0 = len(frames) / seconds["gyrofit"]
        for m in METHODS:
            s = score(est[m], truth, gyro.center, args.diverged_px)
            rows.append(
                dict(video=name, method=m, n=len(frames), fps=len(frames) / seconds[m], **s)
            )
            rows[-1]["slowdown"] = fps0 / rows[-1]["fps"]
            r = rows[-1]
            print(
                f"{name:22s} {m:10s} dx {r['dx']:.3f} dy {r['dy']:.3f} theta {r['theta']:.4f} "
                f"p200 {r['p200']:.3f} fail {r['fail']} div {r['diverged']} "
                f"{r['fps']:.1f} fr/s ({r['slowdown']:.0f}x gyrofit's time)",
                flush=True,
            )

    print(
        f"\n| recording | shake RMS px | method | dx px | dy px | theta deg | 200 px-point px "
        f"| failed | diverged (> {args.diverged_px:g} px) | frames/s | time / gyrofit's |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['video']} | {r['true_rms']:.2f} | {r['method']} | {r['dx']:.3f} | {r['dy']:.3f} "
            f"| {r['theta']:.4f} | {r['p200']:.3f} | {r['fail']}/{r['n']} | {r['diverged']} "
            f"| {r['fps']:.1f} | {r['slowdown']:.0f} |"
        )
    ratios = {
        m: float(np.exp(np.mean([np.log(r["slowdown"]) for r in rows if r["method"] == m])))
        for m in METHODS
    }
    print(
        "\nregistration time / gyrofit's (geometric mean over recordings): "
        + ", ".join(f"{m} {v:.0f}x" for m, v in ratios.items())
    )


if __name__ == "__main__":
    main()
