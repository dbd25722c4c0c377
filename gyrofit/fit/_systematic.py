"""What the error bars carry beside the noise: quantities the fit holds at assumed values, each
with its spread (the shutter time, how long a blurred sticker's seen centre averages over, where
a timestamp lies in its exposure, in a pixel fit where each marker's seen centre lies on the
toy, and where the camera moved, each frame's camera's error at the toy)."""

from __future__ import annotations

import numpy as np

from ._problem import PIXEL_MARKERS, FitProblem
from ._shutter import Shutter

# The held quantities, in the order of the residuals' derivatives in them
# (:func:`~._residuals.held_changes`).
SYSTEMATIC_NAMES = {"angles": ("shutter", "timestamps"), "pixels": ("shutter", "timestamps")}
SYSTEMATIC_NAMES["pixels"] += tuple(f"markers/{m}_{axis}" for m in PIXEL_MARKERS for axis in "xyz")
# The tip's along the axis alone (a shift across it would move the tip's seen centre round with
# the frame's spin, which renders do not show); the ring marker's every way.
MARKER_AXES = ("markers/tip_z", "markers/ring_x", "markers/ring_y", "markers/ring_z")
# A sticker's seen centre is not its centre: shading, blur through a camera's tone curve and the
# ring's edge shift it, the same way over a whole record, so no noise model sees it: each
# marker's body position is uncertain by this much (in pixels at its depth), in each direction
# (experiments/coverage.py measures the shift on MuJoCo's renders).
MARKER_BIAS_PX = {"tip": 0.15, "ring": 0.3}
# A moving camera's frames are each posed from the table on their own, and each pose is off at
# the toy by a fraction of a pixel, a frame's error its own (experiments/handheld_accuracy.py
# --poses measures 0.1-0.5 px RMS at the tip on the tuning recordings, the reference camera
# given): each frame's markers are moved together by this much, in each image direction, each
# frame independently (FRAME_INDEPENDENT). The residuals hold the same errors, so the noise part
# sees them too: the sum errs on the safe side.
PATH_PX = 0.3
PATH_NAMES = ("camera_path/u", "camera_path/v")
# A blurred sticker's seen centre is not its mean position over the exposure, which the model
# averages: the extraction weighs the streak's pixels by a colour weight that saturates, so its
# centre lies between that mean (a weight linear in the time the sticker covered a pixel) and
# the middle of the streak (a binary mask). To second order in the motion across the exposure,
# the streak's middle is the mean over an exposure sqrt(3) times as long, a change the residuals'
# derivative in the shutter time carries as one whole exposure: the seen exposure is uncertain
# by this share of the longest one the shutter allows (0 for instants), along that derivative.
BLUR_SHARE = 0.5
BLUR = "blur"  # its name; its column is the shutter time's (SHARED_COLUMNS)
SHARED_COLUMNS = {BLUR: "shutter"}
FRAME_INDEPENDENT = ("camera_path/",)  # names whose quantity is drawn anew in every frame


def systematic_spreads(shutter: Shutter, problem: FitProblem, kind: str) -> dict[str, float]:
    """The standard deviation of each of ``SYSTEMATIC_NAMES[kind]``.

    Arguments:
        shutter: the shutter's and the timestamps' spreads (:class:`~._shutter.Shutter`).
        problem: the problem, on the host (its camera and markers, in a pixel fit).
        kind: ``angles`` or ``pixels``.

    Returns:
        Each name's standard deviation, s or m (0: known), in the order of
        :func:`systematic_columns`; the seen exposure ``BLUR_SHARE`` of the longest one the
        shutter allows; each marker's body position
        ``MARKER_BIAS_PX`` at the scale of its depth in the camera, along ``MARKER_AXES``; a
        moving camera's frames' error at the toy ``PATH_PX`` (px, each frame's own), where the
        path was estimated (a rendered recording's camera per frame is known).
    """
    spreads = {"shutter": shutter.exposure_sd_s, "timestamps": shutter.time_shift_sd_s}
    if kind == "pixels":
        camera = problem.pixels.camera
        focal = float(np.asarray(camera.K)[0, 0])
        for i, marker in enumerate(PIXEL_MARKERS):
            upright = np.asarray(camera.R) @ np.asarray(problem.pixels.body)[i]
            depth = float(upright[2] + np.asarray(camera.t)[2])
            for axis in "xyz":  # every axis has a column; those not in MARKER_AXES held known
                name = f"markers/{marker}_{axis}"
                spread = MARKER_BIAS_PX[marker] * depth / focal
                spreads[name] = spread if name in MARKER_AXES else 0.0
        if problem.pixels.path is not None:
            estimated = bool(np.asarray(problem.pixels.path.estimated))
            spreads.update({name: PATH_PX if estimated else 0.0 for name in PATH_NAMES})
    # last, as systematic_columns appends the column it shares
    spreads[BLUR] = BLUR_SHARE * shutter.longest_exposure_s
    return spreads


def systematic_columns(derivatives, kind: str):
    """The residuals' derivatives in every name of :func:`systematic_spreads`, in its order: the
    held changes' own (``(m, q)``, in ``SYSTEMATIC_NAMES[kind]``'s order and any path after
    them), then a copy of the column each of ``SHARED_COLUMNS`` shares."""
    derivatives = np.asarray(derivatives, float)
    shared = [SYSTEMATIC_NAMES[kind].index(of) for of in SHARED_COLUMNS.values()]
    return np.concatenate([derivatives, derivatives[:, shared]], axis=1)
