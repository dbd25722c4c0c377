"""Hand-held recordings: the camera moved while it filmed. Extraction sees the motion in the
static scene, poses every frame's camera and calibrates through them; the pixel fit projects
every frame through its own camera. On both renderers' clips (tests/data/README.md): gyrofit's
(free-hand, 4 s at 30 fps) and MuJoCo's (the first 2.5 s of two tuning recordings, 640x360);
a tripod recording keeps the path it took; the refusals say why, with the numbers."""

import json
import math
import pathlib

import numpy as np
import pytest
from test_self_calibration import errors as self_calibration_errors

import gyrofit.vision as gv
from gyrofit import InputError
from gyrofit import fit as gf
from gyrofit.recording import read_sidecar

DATA = pathlib.Path(__file__).resolve().parent / "data"


def errors(obs, truth):
    """alpha RMS after the constant offset (the camera's unknown turn), beta RMS; degrees."""
    return self_calibration_errors(obs, truth)[:2]


def mujoco_truth(name):
    doc = json.loads((DATA / f"{name}.truth.json").read_text())
    return doc, np.asarray(doc["truth"], float)


@pytest.fixture(scope="module")
def mujoco_extracted():
    """The MuJoCo clips extracted from the video alone (each once for the module)."""
    return {
        name: gv.extract(DATA / f"{name}.mp4", progress=False)
        for name in ("handheld_top_free", "handheld_oblique_free")
    }


# alpha, beta RMS limits, degrees: the goals for hand-held from above and oblique
GOALS = {"handheld_top_free": (1.0, 0.6), "handheld_oblique_free": (2.0, 1.5)}


@pytest.mark.parametrize("name", list(GOALS))
def test_mujoco_handheld_extracts_through_a_camera_per_frame(mujoco_extracted, name):
    obs = mujoco_extracted[name]
    doc, truth = mujoco_truth(name)
    assert obs.metadata["calibration"] == "self-calibrated"
    details = obs.metadata["calibration_details"]
    assert details["camera_motion"]["moving"]
    assert obs.frame_cameras is not None and obs.frame_cameras.R.shape == (obs.n_frames, 3, 3)
    path = details["camera_path"]
    assert path["frames_posed"] == obs.n_frames
    if name == "handheld_top_free":  # (obliquely, 2.5 s of a free hand leave it loose)
        assert abs(path["table_height_m"] - doc["scene"]["pivot_height_above_table_m"]) < 0.025
    alpha, beta = errors(obs, truth)
    assert alpha <= GOALS[name][0] and beta <= GOALS[name][1], (alpha, beta)


def test_mujoco_handheld_fits_in_pixels_with_the_path_in_the_error_bars(mujoco_extracted, params):
    """Both clips fitted (one compiled program: the same frame bucket, both with a path)."""
    for name in GOALS:
        obs = mujoco_extracted[name]
        doc, _ = mujoco_truth(name)
        result = gf.fit(obs, params, starts=4, refine=1, progress=False)
        assert result.residual_kind == "pixels" and result.converged, (name, result.reason)
        assert result.frame_cameras is not None
        assert result.frame_cameras.R.shape == (obs.n_frames, 3, 3)
        assert "table_height" in result.nuisance
        # each frame's pose error at the toy is carried in the error bars
        assert result.uncertainty.stderr_systematic["camera_path"]["delta_dot"] > 0
        x0 = doc["x0"]
        assert result.fitted["delta_dot"] == pytest.approx(x0[7], rel=0.01), name
        assert abs(math.degrees(result.fitted["beta"] - x0[1])) <= 0.3, name
        # with the push free, gamma_dot0 may be confounded with alpha_dot0: then the sum the
        # video fixes is what is reported and checked
        pairs = [p for p in result.confounded if set(p["names"]) == {"alpha_dot", "gamma_dot"}]
        if pairs:
            (pair,) = pairs
            index = {"alpha_dot": 4, "gamma_dot": 6}
            first, second = (index[n] for n in pair["names"])
            truth_sum = x0[first] + pair["sign"] * x0[second]
            assert pair["value"] == pytest.approx(truth_sum, rel=0.10), (name, pair)
        else:
            assert result.fitted["gamma_dot"] == pytest.approx(x0[6], rel=0.10), name
        assert not result.friction.fitted, name  # the recordings have none
        low, high = result.interval95["beta"]
        assert low < x0[1] < high, name


def first_frames(obs, n: int):
    """The observations' first ``n`` frames (a shorter horizon for a quick fit)."""
    from gyrofit.camera import with_arrays

    cameras = obs.frame_cameras
    arrays = (cameras.K[:n], cameras.R[:n], cameras.t[:n], cameras.dist[:n])
    return obs.replace(
        **{c: getattr(obs, c)[:n] for c in ("t", "alpha", "beta", "gamma", "shake")},
        **{f"valid_{c}": getattr(obs, f"valid_{c}")[:n] for c in ("alpha", "beta", "gamma")},
        pixels={name: xy[:n] for name, xy in obs.pixels.items()},
        frame_cameras=with_arrays(cameras, *arrays),
    )


@pytest.mark.parametrize("name", ["handheld_top", "handheld_oblique"])
def test_gyrofit_handheld_through_its_frame_cameras(name, params):
    """gyrofit's renderer's free-hand clips with their sidecars: each frame measured and fitted
    through its own camera as given (the first 80 frames fitted: the MuJoCo clips' program)."""
    side = read_sidecar(DATA / f"{name}.json")
    obs = gv.extract(DATA / f"{name}.mp4", progress=False)
    assert obs.metadata["calibration"] == "sidecar"
    np.testing.assert_array_equal(obs.frame_cameras.R, side.frame_cameras.R)
    alpha, beta = errors(obs, side.truth)
    assert alpha <= (0.5 if name == "handheld_top" else 1.0) and beta <= 0.1, (alpha, beta)
    result = gf.fit(first_frames(obs, 80), params, starts=4, refine=1, progress=False)
    assert result.residual_kind == "pixels" and result.converged, result.reason
    assert "camera_x" not in result.nuisance and "table_height" not in result.nuisance
    # a path as given (rendered) carries no pose error
    assert "camera_path" not in result.uncertainty.stderr_systematic
    x0 = side.truth[0]
    assert result.fitted["delta_dot"] == pytest.approx(x0[7], rel=0.01)
    assert abs(math.degrees(result.fitted["beta"] - x0[1])) <= 0.3
    assert result.fitted["gamma_dot"] == pytest.approx(x0[6], rel=0.10)


def test_a_tripod_recording_keeps_its_still_camera_path(monkeypatch):
    """MuJoCo's tripod clip: the scene's motion is measured and found still, and the extraction
    is the one the shake registration alone makes (the scene's check changes nothing)."""
    from gyrofit.vision import _extract

    clip = DATA / "mujoco_top_tilted.mp4"
    obs = gv.extract(clip, progress=False)
    motion = obs.metadata["calibration_details"]["camera_motion"]
    assert not motion["moving"] and motion["peak_px"] < 3.0
    assert obs.frame_cameras is None
    calls, measured = [], _extract.scene_motion

    def still(tracks):
        calls.append(1)
        return {**measured(tracks), "moving": False}

    monkeypatch.setattr(_extract, "scene_motion", still)
    alone = gv.extract(clip, progress=False)
    assert calls and alone.frame_cameras is None
    for column in ("alpha", "beta", "gamma"):
        np.testing.assert_array_equal(getattr(alone, column), getattr(obs, column))
    np.testing.assert_array_equal(alone.camera.R, obs.camera.R)


def test_a_camera_followed_on_too_few_frames_is_refused_with_its_numbers(monkeypatch):
    from gyrofit.vision import _extract

    monkeypatch.setattr(_extract, "MIN_TRACKED_FRACTION", 1.01)  # (no clip is followed so well)
    with pytest.raises(InputError) as refused:
        gv.extract(DATA / "handheld_top_free.mp4", progress=False)
    message = str(refused.value)
    assert message.startswith("the camera moved (it turned ")
    assert "background points in 75 of 75 frames, too few (need 101% of the frames)" in message
    assert "textured table" in message


def test_an_uncertain_vertical_after_a_full_turn_says_so(monkeypatch):
    """The tip traced 360 degrees but the vertical is uncertain: the refusal says the
    uncertainty, not 'too little precession'; a moving camera's refusal says how it moved."""
    from gyrofit.vision import _self_calibration

    level = _self_calibration.level

    def uncertain(*args, **kwargs):
        camera, attitudes, _, arc = level(*args, **kwargs)
        return camera, attitudes, 3.0, arc

    monkeypatch.setattr(_self_calibration, "level", uncertain)
    with pytest.raises(InputError) as refused:
        gv.extract(DATA / "handheld_top_free.mp4", progress=False)
    message = str(refused.value)
    assert "the vertical is uncertain by 3.0 deg (at most 1.0 deg is used)" in message
    assert "although the tip traced 360 degrees of precession" in message
    assert "too little" not in message
    assert message.startswith("the camera moved (it turned ")


def test_a_scene_that_cannot_be_followed_warns_that_motion_went_unseen(tmp_path):
    """gyrofit's free-hand clip from above without its sidecar: the toy covers most of the
    picture and the tiles are lost between the first pass's frames; the camera is taken as
    still, with a warning that says why (the tripod's path)."""
    import shutil

    video = tmp_path / "handheld_top.mp4"
    shutil.copy(DATA / "handheld_top.mp4", video)  # (no sidecar beside it)
    obs = gv.extract(video, progress=False)
    details = obs.metadata["calibration_details"]
    assert obs.frame_cameras is None and not details["camera_motion"]["moving"]
    sampled = details["camera_motion"]["frames_sampled"]
    tracked = details["camera_motion"]["frames_tracked"]
    assert tracked < sampled / 2
    assert (
        f"the static scene was followed in only {tracked} of {sampled} sampled frames, so a "
        "moving camera could not be seen" in details["warning"]
    )
