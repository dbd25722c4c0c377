"""gyrofit.vision / gyrofit extract: angles from videos against the renderer's ground truth.

Fresh recordings (recording preset: blur, noise, JPEG, camera shake) are rendered once per module
from initial conditions other than the study's, in both spin directions; the study's recordings in
data/videos/ are used when present. The camera shake in the sidecars is never given to the
extractor.
"""

import json
import math
import pathlib

import cv2
import numpy as np
import pytest

import gyrofit
import gyrofit.render as gr
import gyrofit.vision as gv
from gyrofit.cli import main
from gyrofit.vision._degrade import degrade_video, hide_markers
from gyrofit.vision._video_reader import frame_times

REPO = pathlib.Path(__file__).resolve().parent.parent
VIDEOS = REPO / "data" / "videos"
DEG = math.pi / 180
T_END = 2.0
RECORDING = gr.RECORDING.replace(subframes=4)  # the preset, with fewer exposure sub-frames (quick)
# Issue 4's goals, degrees: alpha (top, front, iso), beta (top).
ALPHA_LIMIT = {"top": 0.5, "front": 1.5, "iso": 1.5}
BETA_LIMIT_TOP = 0.3

# name: (view, angles deg (alpha, beta, gamma, delta), rates rad/s) -- other tilts, rates, both spins.
FRESH = {
    "top_ccw": ("top", [30, 10, 17, 0], [5.0, 0.0, 2.0, 200.0]),
    "top_cw": ("top", [200, 7, 60, 0], [-5.0, 0.0, -3.0, -200.0]),
    "front_ccw": ("front", [120, 10, 30, 0], [5.0, 0.0, 3.0, 200.0]),
    "iso_cw": ("iso", [250, 8, 10, 0], [-5.0, 0.0, -4.0, -200.0]),
}


def rms_deg(err):
    err = np.asarray(err, float)
    err = err[np.isfinite(err)]
    return float(np.degrees(np.sqrt(np.mean(err * err))))


def angle_errors(obs, truth):
    """(alpha, beta, gamma) RMS errors in degrees over the measured frames."""
    return (
        rms_deg(gv.wrap(obs.alpha - truth[:, 0])),
        rms_deg(obs.beta - truth[:, 1]),
        rms_deg(gv.wrap(obs.gamma - truth[:, 2])),
    )


def truth_of(path):
    return np.asarray(json.loads(gr.sidecar_path(path).read_text())["truth"], float)


def run_cli(args):
    try:
        return main(args)
    except SystemExit as stop:
        return stop.code


@pytest.fixture(scope="module")
def clips(tmp_path_factory, params):
    folder = tmp_path_factory.mktemp("extract_clips")
    out = {}
    for name, (view, angles, rates) in FRESH.items():
        x0 = np.array([a * DEG for a in angles] + rates)
        shot = gr.make_shot(x0, view=view, t_end=T_END, recording=RECORDING, seed=7, params=params)
        path = folder / f"{name}.mp4"
        shot.write(path)
        out[name] = path
    return out


@pytest.fixture(scope="module")
def extracted(clips):
    return {name: gv.extract(path, progress=False) for name, path in clips.items()}


# --- accuracy on fresh recordings -----------------------------------------------------------------


@pytest.mark.parametrize("name", list(FRESH))
def test_fresh_recordings_meet_the_accuracy_goals(name, clips, extracted):
    obs = extracted[name]
    view = FRESH[name][0]
    a, b, g = angle_errors(obs, truth_of(clips[name]))
    assert (
        obs.valid.mean() >= 0.95
    )  # a ray grazing the sphere's limb may miss it: invalid, not guessed
    assert a <= ALPHA_LIMIT[view], (name, a)
    if view == "top":
        assert b <= BETA_LIMIT_TOP, (name, b)
        assert g <= 1.0, (name, g)
    assert np.all(
        np.diff(obs.alpha[obs.valid]) * np.sign(FRESH[name][2][3]) > -0.2
    )  # precesses with the spin
    assert obs.metadata["spin"] == ("ccw" if FRESH[name][2][3] > 0 else "cw")


def test_automatic_top_calibration_is_within_twice_the_sidecar(clips, extracted):
    for name in ("top_ccw", "top_cw"):
        truth = truth_of(clips[name])
        with_side = angle_errors(extracted[name], truth)
        auto = gv.extract(clips[name], view="top", use_sidecar=False, progress=False)
        a, b, _ = angle_errors(auto, truth)
        assert auto.metadata["calibration"] == "automatic"
        assert a <= 2 * max(with_side[0], ALPHA_LIMIT["top"] / 2), (name, a, with_side)
        assert b <= 2 * max(with_side[1], BETA_LIMIT_TOP / 2), (name, b, with_side)
        # The scale from the ring's circle matches the true camera's at the tip's height.
        side = json.loads(gr.sidecar_path(clips[name]).read_text())
        z_tip = side["camera"]["t"][2] - side["markers"]["tip"]["position_m"][2] * math.cos(
            truth[0, 1]
        )
        true_scale = side["camera"]["K"][0][0] / z_tip / 1000
        assert auto.metadata["calibration_details"]["scale_px_per_mm_at_tip"] == pytest.approx(
            true_scale, rel=0.02
        )


def test_pivot_and_scale_overrides(clips, extracted):
    side = json.loads(gr.sidecar_path(clips["top_ccw"]).read_text())
    truth = truth_of(clips["top_ccw"])
    z_tip = side["camera"]["t"][2] - side["markers"]["tip"]["position_m"][2] * math.cos(truth[0, 1])
    scale = side["camera"]["K"][0][0] / z_tip / 1000
    obs = gv.extract(
        clips["top_ccw"],
        view="top",
        use_sidecar=False,
        pivot_px=(319.5, 239.5),
        scale_px_per_mm=scale,
        progress=False,
    )
    a, b, _ = angle_errors(obs, truth)
    assert obs.metadata["calibration_details"]["pivot_from"] == "given"
    assert a <= 2 * ALPHA_LIMIT["top"] and b <= 2 * BETA_LIMIT_TOP
    with pytest.raises(gyrofit.InputError, match="scale-px-per-mm"):
        gv.extract(
            clips["top_ccw"], scale_px_per_mm=5.0, progress=False
        )  # the sidecar fixes the scale


# --- the study's recordings ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["ccw_top", "cw_top", "ccw_front", "ccw_iso"])
def test_study_recordings_meet_the_accuracy_goals(name):
    path = VIDEOS / f"{name}.mp4"
    if not (path.exists() and gr.sidecar_path(path).exists()):
        pytest.skip(f"{path} not rendered yet (experiments/make_videos.py)")
    truth = truth_of(path)
    view = json.loads(gr.sidecar_path(path).read_text())["view"]
    obs = gv.extract(path, progress=False)
    a, b, _ = angle_errors(obs, truth)
    assert obs.valid.all()
    assert a <= ALPHA_LIMIT[view], (name, a)
    if view == "top":
        assert b <= BETA_LIMIT_TOP, (name, b)
        auto = gv.extract(path, view="top", use_sidecar=False, progress=False)
        a2, b2, _ = angle_errors(auto, truth)
        assert a2 <= 2 * a and b2 <= 2 * max(b, BETA_LIMIT_TOP / 2)


# --- degraded recordings --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["top_ccw", "front_ccw"])
def test_degraded_recordings_stay_within_twice_the_goals(name, clips, tmp_path):
    view = FRESH[name][0]
    truth = truth_of(clips[name])
    n = len(truth)
    hidden = np.sort(np.random.default_rng(1).choice(np.arange(2, n - 2), n // 10, replace=False))
    conditions = {
        "noise": dict(noise_std=12.0),
        "blur": dict(blur_px=2.0),
        "compression": dict(jpeg_quality=20),
        "combined": dict(noise_std=8.0, blur_px=1.5, jpeg_quality=25, hidden_frames=hidden),
    }
    for label, kwargs in conditions.items():
        dst = degrade_video(clips[name], tmp_path / f"{label}.mp4", seed=2, **kwargs)
        obs = gv.extract(dst, progress=False)
        a, b, _ = angle_errors(obs, truth)
        assert a <= 2 * ALPHA_LIMIT[view], (label, a)
        if view == "top":
            assert b <= 2 * BETA_LIMIT_TOP, (label, b)
        if label == "noise":
            # The camera shake is still measured (against the mean frame, not one noisy frame).
            shake = np.asarray(
                json.loads(gr.sidecar_path(clips[name]).read_text())["recording"]["shake"]
            )[:, :2]
            shake -= shake.mean(axis=0)
            measured = np.asarray(obs.metadata["shake_px"])
            slope = np.sum(measured * shake) / np.sum(shake * shake)
            residual = np.sqrt(np.mean((measured - shake) ** 2))
            assert 0.9 <= slope <= 1.1 and residual <= 0.15, (slope, residual)
        others = np.ones(n, bool)
        if "hidden_frames" in kwargs:
            others[hidden] = False
            assert not obs.valid[hidden].any(), label  # hidden: invalid, never filled in
            assert np.all(np.isnan(obs.alpha[hidden])) and np.all(
                np.isnan(obs.markers["tip"][hidden])
            )
        assert obs.valid[others].mean() >= 0.9, label


def test_hidden_markers_are_painted_out(clips):
    frame = next(iter(gv.VideoReader(clips["top_ccw"]).frames()))[2]
    hsv = cv2.cvtColor(
        hide_markers(frame, [gr.MARKER_COLORS["tip"], gr.MARKER_COLORS["ring"]]), cv2.COLOR_BGR2HSV
    )
    for name in ("tip", "ring"):
        assert gv.default_marker_colors()[name].mask(hsv).sum() == 0


# --- outputs and the command line -------------------------------------------------------------------


def test_cli_writes_csv_and_overlays(clips, tmp_path, capsys):
    out, png, mp4 = tmp_path / "obs.csv", tmp_path / "overlay.png", tmp_path / "overlay.mp4"
    assert run_cli(["extract", str(clips["iso_cw"]), "--out", str(out), "--overlay", str(png)]) == 0
    assert "wrote" in capsys.readouterr().out
    header = out.read_text().splitlines()[0].split(",")
    assert header[:9] == [
        "t",
        "alpha",
        "beta",
        "gamma",
        "valid",
        "tip_x",
        "tip_y",
        "ring_x",
        "ring_y",
    ]
    obs = gv.Observations.from_csv(out)
    ref = gv.extract(clips["iso_cw"], progress=False)
    np.testing.assert_allclose(obs.alpha, ref.alpha, atol=1e-8)
    np.testing.assert_array_equal(obs.valid_gamma, ref.valid_gamma)
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 300
    assert (
        run_cli(
            [
                "extract",
                str(clips["top_cw"]),
                "--no-sidecar",
                "--view",
                "top",
                "--out",
                str(out),
                "--overlay",
                str(mp4),
            ]
        )
        == 0
    )
    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(obs.t)
    cap.release()


def test_automatic_marker_colours(clips):
    frames = [f for k, _, f in gv.VideoReader(clips["top_ccw"]).frames() if k % 10 == 0]
    hues = sorted(int(np.mean([c.lower[0], c.upper[0]])) for c in gv.auto_marker_colors(frames))
    assert any(abs(h - 150) <= 6 for h in hues) and any(
        abs(h - 60) <= 6 for h in hues
    )  # magenta, green
    obs = gv.extract(clips["top_ccw"], marker_hsv="auto", progress=False)
    a, _, _ = angle_errors(obs, truth_of(clips["top_ccw"]))
    assert a <= ALPHA_LIMIT["top"]


def test_custom_marker_hsv_and_bad_spec(clips):
    obs = gv.extract(clips["top_ccw"], marker_hsv=["tip=135,90,40,165,255,255"], progress=False)
    assert obs.valid.mean() > 0.98
    assert obs.metadata["marker_colors"]["tip"] == "tip=135,90,40,165,255,255"
    for bad in ("tip=1,2,3", "tip=a,b,c,d,e,f", "=1,2,3,4,5,6", "tip=0,0,0,200,255,255"):
        with pytest.raises(gyrofit.InputError):
            gv.parse_marker_hsv(bad)


def _write_frames(path, frames, fps=30.0, fourcc="mp4v"):
    writer = cv2.VideoWriter(
        str(path),
        cv2.CAP_FFMPEG,
        cv2.VideoWriter_fourcc(*fourcc),
        fps,
        (frames[0].shape[1], frames[0].shape[0]),
    )
    for f in frames:
        writer.write(f)
    writer.release()


@pytest.fixture(scope="module")
def bad_inputs(clips, tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad_inputs")
    data = clips["top_ccw"].read_bytes()
    cases = {"missing": folder / "missing.mp4"}
    (folder / "text.mp4").write_text("this is not a video\n")
    cases["not a video"] = folder / "text.mp4"
    (folder / "truncated.mp4").write_bytes(data[: len(data) // 2])
    cases["truncated"] = folder / "truncated.mp4"
    corrupt = bytearray(data)
    lo = len(data) // 3
    corrupt[lo : lo + len(data) // 3] = bytes(
        (b * 7 + 13) % 256 for b in corrupt[lo : lo + len(data) // 3]
    )
    (folder / "corrupt.mp4").write_bytes(bytes(corrupt))
    cases["corrupt"] = folder / "corrupt.mp4"
    writer = cv2.VideoWriter(
        str(folder / "zero.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48)
    )
    writer.release()
    cases["zero frames"] = folder / "zero.avi"
    _write_frames(folder / "grey.mp4", [np.full((96, 128, 3), 128, np.uint8)] * 10)
    cases["no markers"] = folder / "grey.mp4"
    frames = folder / "frames"
    frames.mkdir()
    for k in range(3):
        cv2.imwrite(str(frames / f"frame_{k:05d}.png"), np.full((48, 64, 3), 100, np.uint8))
    cases["no fps"] = frames
    return cases


@pytest.mark.parametrize(
    "case,message",
    [
        ("missing", "no such file"),
        ("not a video", "cannot open"),
        ("truncated", "cannot open"),
        ("corrupt", "truncated or corrupt"),
        ("zero frames", "zero frames"),
        ("no markers", "no markers found"),
        ("no fps", "no frame rate"),
    ],
)
def test_bad_input_gives_one_message_and_no_output(case, message, bad_inputs, tmp_path, capsys):
    out, overlay = tmp_path / "obs.csv", tmp_path / "overlay.png"
    code = run_cli(
        [
            "extract",
            str(bad_inputs[case]),
            "--view",
            "top",
            "--out",
            str(out),
            "--overlay",
            str(overlay),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("gyrofit extract: error:") and message in err[0], err
    assert not out.exists() and not overlay.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary files either


def test_cli_argument_errors(clips, tmp_path, capsys):
    out = tmp_path / "obs.csv"
    assert (
        run_cli(["extract", str(clips["top_ccw"]), "--out", str(out), "--marker-hsv", "tip=1,2"])
        == 2
    )
    assert run_cli(["extract", str(clips["top_ccw"]), "--out", str(out), "--pivot-px", "3"]) == 2
    assert (
        run_cli(
            [
                "extract",
                str(clips["front_ccw"]),
                "--no-sidecar",
                "--view",
                "front",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert "needs a camera" in capsys.readouterr().err
    assert (
        run_cli(["extract", str(clips["top_ccw"]), "--out", str(tmp_path / "nofolder" / "o.csv")])
        == 2
    )
    assert (
        run_cli(
            [
                "extract",
                str(clips["top_ccw"]),
                "--out",
                str(out),
                "--overlay",
                str(tmp_path / "o.txt"),
            ]
        )
        == 2
    )
    assert not out.exists()


def test_camera_file_calibration(clips, tmp_path):
    side = json.loads(gr.sidecar_path(clips["front_ccw"]).read_text())
    video = tmp_path / "front.mp4"
    video.write_bytes(clips["front_ccw"].read_bytes())  # no sidecar beside this copy
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps(side["camera"]))
    obs = gv.extract(video, camera=camera, view="front", progress=False)
    a, _, _ = angle_errors(obs, np.asarray(side["truth"]))
    assert obs.metadata["calibration"] == "camera file" and a <= ALPHA_LIMIT["front"]
    camera.write_text(json.dumps({"K": [[1, 0], [0, 1]], "R": np.eye(3).tolist(), "t": [0, 0, 1]}))
    with pytest.raises(gyrofit.InputError, match="camera K"):
        gv.extract(video, camera=camera, view="front", progress=False)


# --- pieces -----------------------------------------------------------------------------------------


def test_sphere_geometry_recovers_the_angles_exactly(params):
    cam = gr.view_camera("iso", 640, 480, float(params.geometry.h_rod))
    ell = float(params.geometry.h_rod)
    rng = np.random.default_rng(0)
    alpha, beta = rng.uniform(-np.pi, np.pi, 50), rng.uniform(0.02, 0.4, 50)
    tip = ell * np.stack(
        [np.sin(alpha) * np.sin(beta), -np.cos(alpha) * np.sin(beta), np.cos(beta)], axis=1
    )
    origin, dirs = gv.pixel_rays(cam, gv.project(cam, tip))
    near, far, hit = gv.ray_sphere(origin, dirs, ell)
    assert hit.all()
    best = np.where(
        (np.linalg.norm(near - tip, axis=1) < np.linalg.norm(far - tip, axis=1))[:, None], near, far
    )
    a, b = gv.axis_angles(best)
    np.testing.assert_allclose(gv.wrap(a - alpha), 0, atol=1e-9)
    np.testing.assert_allclose(b, beta, atol=1e-9)
    # gamma from the ring given alpha and beta
    ring = np.array([0.0, float(params.geometry.R_maj_H_tor), float(params.L)])
    gamma = rng.uniform(-np.pi, np.pi, 50)
    pix = gv.project(cam, gv._geometry.body_point(alpha, beta, gamma, ring))
    g, res, ok = gv.ring_gamma(cam, pix, alpha, beta, ring, np.ones(50, bool))
    assert ok.mean() > 0.9
    np.testing.assert_allclose(gv.wrap(g[ok] - gamma[ok]), 0, atol=1e-6)


def test_spin_direction_resolves_an_edge_on_view():
    """Seen edge-on, the tip's two sphere points are mirror images moving opposite ways."""
    t = np.linspace(0, 2, 60)
    alpha, beta = 0.3 + 2.5 * t, np.full_like(t, 0.2)
    true = np.stack(
        [np.sin(alpha) * np.sin(beta), -np.cos(alpha) * np.sin(beta), np.cos(beta)], axis=1
    )
    mirror = true * np.array([1.0, -1.0, 1.0])  # same image for a camera looking along y
    for spin, expected in ((1, true), (-1, mirror)):
        # Shuffle which candidate is 'near' so that only the rules decide.
        swap = (np.arange(len(t)) % 3) == 0
        near = np.where(swap[:, None], mirror, true)
        far = np.where(swap[:, None], true, mirror)
        pts, used = gv.choose_branches(near, far, np.ones(len(t), bool), spin)
        np.testing.assert_allclose(pts, expected, atol=1e-12)
    pts, used = gv.choose_branches(
        np.where(swap[:, None], mirror, true),
        np.where(swap[:, None], true, mirror),
        np.ones(len(t), bool),
        None,
    )
    assert used in (1, -1)


def test_circle_and_ellipse_fits():
    rng = np.random.default_rng(3)
    th = rng.uniform(0, 2 * np.pi, 200)
    pts = np.stack([40 + 25 * np.cos(th), -7 + 25 * np.sin(th)], axis=1)
    centre, r, rms, arc = gv.fit_circle(pts + rng.normal(0, 0.05, pts.shape))
    assert np.allclose(centre, [40, -7], atol=0.02) and abs(r - 25) < 0.02 and arc > 6.0
    ell = np.stack(
        [
            10 + 30 * np.cos(th) * np.cos(0.4) - 12 * np.sin(th) * np.sin(0.4),
            5 + 30 * np.cos(th) * np.sin(0.4) + 12 * np.sin(th) * np.cos(0.4),
        ],
        axis=1,
    )
    c, (a, b), angle = gv.fit_ellipse(ell)
    assert np.allclose(c, [10, 5], atol=1e-6) and abs(a - 30) < 1e-6 and abs(b - 12) < 1e-6
    assert abs(gv.wrap(2 * (angle - 0.4))) < 1e-6


def test_jumps_are_rejected_and_gaps_are_never_filled():
    t = np.arange(40.0)
    xy = np.stack([100 + 20 * np.cos(0.2 * t), 100 + 20 * np.sin(0.2 * t)], axis=1)
    xy[17] += (15.0, -12.0)  # a false detection far off the path
    valid = np.ones(40, bool)
    valid[25] = False
    kept = gv.reject_jumps(xy, valid, np.full(40, 50.0))
    assert not kept[17] and not kept[25] and kept.sum() == 38


def test_tracker_marks_missing_frames_invalid(clips):
    color = gv.default_marker_colors()["tip"]
    tracker = gv.MarkerTracker(color, (640, 480))
    for k, _, frame in gv.VideoReader(clips["top_ccw"]).frames():
        if k in (10, 11, 30):
            frame = hide_markers(frame, [gr.MARKER_COLORS["tip"]])
        tracker.update(k, frame)
    track = tracker.track()
    assert not track.valid[[10, 11, 30]].any() and track.valid.sum() >= len(track.valid) - 4
    assert np.isnan(track.xy[[10, 11, 30]]).all()


def test_hsv_ranges_wrap_through_red():
    red = gv.parse_marker_hsv("red=170,100,50,10,255,255")
    hsv = np.array([[[175, 200, 200], [5, 200, 200], [90, 200, 200], [0, 50, 200]]], np.uint8)
    assert red.mask(hsv)[0].tolist() == [255, 255, 0, 0]


def test_observations_csv_round_trip(tmp_path):
    n = 6
    valid = np.array([1, 1, 0, 1, 1, 1], bool)
    obs = gv.Observations(
        t=np.arange(n) / 30,
        alpha=np.where(valid, np.linspace(0, 1, n), np.nan),
        beta=np.where(valid, 0.1, np.nan),
        gamma=np.array([0.1, np.nan, np.nan, 0.4, 0.5, 0.6]),
        valid_alpha=valid,
        valid_beta=valid,
        valid_gamma=np.array([1, 0, 0, 1, 1, 1], bool),
        markers={
            "tip": np.where(valid[:, None], 100.0, np.nan) * np.ones((n, 2)),
            "ring": np.ones((n, 2)),
        },
        view="top",
    )
    obs.to_csv(tmp_path / "o.csv")
    lines = (tmp_path / "o.csv").read_text().splitlines()
    assert lines[0] == "t,alpha,beta,gamma,valid,tip_x,tip_y,ring_x,ring_y"
    assert lines[3].split(",")[1:5] == ["", "", "", "false"]
    back = gv.Observations.from_csv(tmp_path / "o.csv")
    np.testing.assert_array_equal(back.valid, valid)
    np.testing.assert_allclose(back.alpha, obs.alpha, equal_nan=True)
    np.testing.assert_array_equal(back.valid_gamma, obs.valid_gamma)
    np.testing.assert_allclose(back.markers["tip"], obs.markers["tip"], equal_nan=True)


def test_frame_times_constant_and_variable_rate():
    fps = 30.0
    stamps = np.arange(10) / fps + np.array([0, 1, -1, 0, 2, 0, 0, -2, 1, 0]) * 1e-3
    np.testing.assert_array_equal(
        frame_times(stamps, fps), np.arange(10) / fps
    )  # jitter < 1/4 frame
    vfr = np.cumsum(np.r_[0.0, np.full(4, 1 / 30), np.full(5, 1 / 15)])
    np.testing.assert_allclose(
        frame_times(vfr + 5.0, fps), vfr
    )  # variable rate: the stamps, from 0
