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
from gyrofit.camera import pixel_rays, project_points
from gyrofit.cli import main
from gyrofit.markers import MARKER_COLORS, default_markers, marker_position
from gyrofit.model._rotation import axis_angles, wrap_angle
from gyrofit.observations import Observations, read_observations
from gyrofit.recording import read_sidecar, sidecar_path
from gyrofit.vision._degrade import hide_markers
from gyrofit.vision._video_reader import frame_times

REPO = pathlib.Path(__file__).resolve().parent.parent
VIDEOS = REPO / "data" / "videos"
DEG = math.pi / 180
T_END = 2.0
RECORDING = gr.RECORDING.replace(subframes=4)  # the preset, with fewer exposure sub-frames (quick)
# Issue 4's goals, degrees: alpha (top, front, iso), beta (top).
ALPHA_LIMIT = {"top": 0.5, "front": 1.5, "iso": 1.5}
BETA_LIMIT_TOP = 0.3

# name: (view, angles deg (alpha, beta, gamma, delta), rates rad/s): other tilts, rates, both
# spins.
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
    """(alpha, beta, gamma) RMS errors in degrees over the measured frames; a self-calibrated
    camera's turn about the vertical is unknown, so its constant offset of alpha is removed."""
    d_alpha = wrap_angle(obs.alpha - truth[:, 0])
    if obs.metadata.get("calibration") == "self-calibrated":
        ok = np.isfinite(d_alpha)
        d_alpha = wrap_angle(d_alpha - np.angle(np.mean(np.exp(1j * d_alpha[ok]))))
    return (
        rms_deg(d_alpha),
        rms_deg(obs.beta - truth[:, 1]),
        rms_deg(wrap_angle(obs.gamma - truth[:, 2])),
    )


def truth_of(path):
    return np.asarray(json.loads(sidecar_path(path).read_text())["truth"], float)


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


def test_a_rerun_reads_an_identical_extraction_back(clips, extracted, tmp_path):
    """extract_reusing keeps a result under a key of everything it depends on: the same bytes,
    read the same way, come back (identical); any change is another key."""
    name = next(iter(clips))
    video = tmp_path / "clip.mp4"
    video.write_bytes(clips[name].read_bytes())
    sidecar_path(video).write_bytes(sidecar_path(clips[name]).read_bytes())
    folder = tmp_path / "kept"
    first, reused = gv.extract_reusing(video, folder, progress=False)
    assert not reused
    again, reused = gv.extract_reusing(video, folder, progress=False)
    assert reused
    for obs in (first, again):
        for field in ("t", "alpha", "beta", "gamma", "valid_alpha", "valid_beta", "shake"):
            np.testing.assert_array_equal(getattr(obs, field), getattr(extracted[name], field))
        np.testing.assert_array_equal(obs.pixels["tip"], extracted[name].pixels["tip"])
        np.testing.assert_array_equal(obs.camera.K, extracted[name].camera.K)
    assert again.source == str(video) and again.metadata == first.metadata

    key = gv.extraction_key(video, {}, None)
    assert gv.extraction_key(video, {"stabilize": False}, None) != key
    assert gv.extraction_key(video, {}, gyrofit.load_params()) != key
    # the path as given (it is the observations' source)
    assert gv.extraction_key(f"{video.parent}//{video.name}", {}, None) != key
    sidecar = sidecar_path(video)
    sidecar.write_bytes(sidecar.read_bytes() + b" ")
    assert gv.extraction_key(video, {}, None) != key  # the sidecar's bytes
    unused = gv.extraction_key(video, {"use_sidecar": False}, None)
    sidecar.write_bytes(sidecar.read_bytes()[:-1])
    assert gv.extraction_key(video, {"use_sidecar": False}, None) == unused  # not read
    assert gv.extraction_key(video, {}, None) == key
    with open(video, "ab") as f:
        f.write(b"\0")
    assert gv.extraction_key(video, {}, None) != key  # the recording's bytes

    # a kept result that cannot be read back: the video is read again
    for kept in folder.glob("*.pickle"):
        kept.write_bytes(b"not a pickle")
    video.write_bytes(clips[name].read_bytes())
    _, reused = gv.extract_reusing(video, folder, progress=False)
    assert not reused
    # a file the key would read is missing: the extractor's own message, not an OSError
    with pytest.raises(gyrofit.InputError, match="cannot read camera file"):
        gv.extract_reusing(video, folder, progress=False, camera=tmp_path / "none.json")
    # a folder that cannot be made: the extraction stands, nothing is kept
    (tmp_path / "a-file").write_text("")
    obs, reused = gv.extract_reusing(video, tmp_path / "a-file" / "kept", progress=False)
    assert not reused and obs.n_frames == first.n_frames


# --- accuracy on fresh recordings ---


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


def test_self_calibration_is_within_twice_the_sidecar(clips, extracted):
    for name in ("top_ccw", "top_cw"):
        truth = truth_of(clips[name])
        with_side = angle_errors(extracted[name], truth)
        auto = gv.extract(clips[name], view="top", use_sidecar=False, progress=False)
        a, b, _ = angle_errors(auto, truth)
        assert auto.metadata["calibration"] == "self-calibrated"
        assert a <= 2 * max(with_side[0], ALPHA_LIMIT["top"] / 2), (name, a, with_side)
        assert b <= 2 * max(with_side[1], BETA_LIMIT_TOP / 2), (name, b, with_side)
        # The camera itself: focal length and tilt from the vertical.
        true = read_sidecar(sidecar_path(clips[name])).camera
        details = auto.metadata["calibration_details"]
        assert auto.camera.focal_px == pytest.approx(true.focal_px, rel=0.05), details
        assert abs(auto.camera.tilt_from_vertical_deg - true.tilt_from_vertical_deg) < 0.5
        assert details["reprojection_rms_px"] < 0.5 and details["precession_arc_deg"] >= 270


def test_pivot_and_scale_overrides(clips, extracted):
    true = read_sidecar(sidecar_path(clips["top_ccw"])).camera
    truth = truth_of(clips["top_ccw"])
    scale = true.focal_px / true.t[2] / 1000  # px per mm at the pivot's depth
    obs = gv.extract(
        clips["top_ccw"],
        view="top",
        use_sidecar=False,
        pivot_px=tuple(true.pivot_px),
        scale_px_per_mm=scale,
        progress=False,
    )
    a, b, _ = angle_errors(obs, truth)
    details = obs.metadata["calibration_details"]
    assert details["pivot_given"] and details["scale_given"]
    np.testing.assert_allclose(obs.camera.pivot_px, true.pivot_px, atol=1e-6)
    assert obs.camera.focal_px / obs.camera.t[2] / 1000 == pytest.approx(scale, rel=1e-9)
    assert a <= 2 * ALPHA_LIMIT["top"] and b <= 2 * BETA_LIMIT_TOP
    with pytest.raises(gyrofit.InputError, match="scale-px-per-mm"):
        gv.extract(
            clips["top_ccw"], scale_px_per_mm=5.0, progress=False
        )  # the sidecar fixes the scale


def test_hidden_markers_are_painted_out(clips):
    frame = next(iter(gv.VideoReader(clips["top_ccw"]).frames()))[2]
    hsv = cv2.cvtColor(
        hide_markers(frame, [MARKER_COLORS["tip"], MARKER_COLORS["ring"]]), cv2.COLOR_BGR2HSV
    )
    for name in ("tip", "ring"):
        assert gv.default_marker_colors()[name].mask(hsv).sum() == 0


@pytest.mark.parametrize(
    "degraded",
    [{}, dict(noise_std=5.0, blur_px=1.0, jpeg_quality=40)],
    ids=["as-recorded", "blurred-noisy-compressed"],
)
def test_blank_frames_cost_only_themselves(clips, tmp_path, degraded):
    """A dropped or flashed frame (uniform grey) in a side view, as recorded or also blurred,
    noisy and compressed: that frame is flagged, and the front/back choice and the shake
    registration of the others are as without it."""
    blank = list(range(10, 60, 20))
    # the same re-encoding and degradation, without and with the blank frames
    plain = gv.degrade_video(clips["front_ccw"], tmp_path / "plain.mp4", seed=3, **degraded)
    copy = gv.degrade_video(
        clips["front_ccw"], tmp_path / "blank.mp4", blank_frames=blank, seed=3, **degraded
    )
    obs, reference = gv.extract(copy, progress=False), gv.extract(plain, progress=False)
    assert not obs.valid[blank].any()
    others = np.setdiff1d(np.arange(obs.n_frames), blank)
    assert obs.valid[others].mean() >= 0.95
    assert obs.metadata["stabilized"]
    centred = obs.metadata["centring"]["centred"]
    assert centred == reference.metadata["centring"]["centred"] and (centred or degraded)
    truth = truth_of(clips["front_ccw"])
    a_blank, a_plain = (
        rms_deg(wrap_angle(got.alpha[others] - truth[others, 0])) for got in (obs, reference)
    )
    assert a_blank <= ALPHA_LIMIT["front"] and a_blank <= a_plain + 0.1, (a_blank, a_plain)


def test_the_registration_reuses_the_first_pass_grey_frames(clips, extracted, monkeypatch):
    # The camera-shake pass registers the grey frames the marker pass kept, decoding nothing
    # again; a recording too large to keep is decoded again, to the same answer
    from gyrofit.vision import _extract
    from gyrofit.vision._video_reader import VideoReader

    passes, frames = [], VideoReader.frames

    def counted(self, *args, **kwargs):
        passes.append(None)
        return frames(self, *args, **kwargs)

    monkeypatch.setattr(VideoReader, "frames", counted)
    kept = gv.extract(clips["top_ccw"], progress=False)
    assert kept.metadata["stabilized"] and len(passes) == 1
    monkeypatch.setattr(_extract, "KEEP_GRAY_BYTES", 0)
    decoded = gv.extract(clips["top_ccw"], progress=False)
    assert len(passes) == 3
    for got in (kept, decoded):
        for name in ("alpha", "beta", "gamma"):
            np.testing.assert_array_equal(getattr(got, name), getattr(extracted["top_ccw"], name))


# --- outputs and the command line ---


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
    obs = read_observations(out)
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
        ("no markers", "not hidden by the toy"),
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
    # Without the ring marker (no such colour in the picture) the video cannot give the camera:
    # one line says so and names the override.
    capsys.readouterr()
    assert (
        run_cli(
            [
                "extract",
                str(clips["front_ccw"]),
                "--no-sidecar",
                "--marker-hsv",
                "ring=0,200,200,5,255,255",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ring marker" in err[0] and "--camera FILE" in err[0], err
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
    side = json.loads(sidecar_path(clips["front_ccw"]).read_text())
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


# --- pieces ---


def test_sphere_geometry_recovers_the_angles_exactly(params):
    cam = gr.view_camera("iso", 640, 480, float(params.geometry.h_rod))
    ell = float(params.geometry.h_rod)
    rng = np.random.default_rng(0)
    alpha, beta = rng.uniform(-np.pi, np.pi, 50), rng.uniform(0.02, 0.4, 50)
    tip = ell * np.stack(
        [np.sin(alpha) * np.sin(beta), -np.cos(alpha) * np.sin(beta), np.cos(beta)], axis=1
    )
    origin, dirs = pixel_rays(cam, project_points(cam, tip))
    near, far, hit = gv.ray_sphere(origin, dirs, ell)
    assert hit.all()
    best = np.where(
        (np.linalg.norm(near - tip, axis=1) < np.linalg.norm(far - tip, axis=1))[:, None], near, far
    )
    a, b = axis_angles(best)
    np.testing.assert_allclose(wrap_angle(a - alpha), 0, atol=1e-9)
    np.testing.assert_allclose(b, beta, atol=1e-9)
    # gamma from the ring given alpha and beta
    ring = default_markers(params, names=("ring",))["ring"]  # at (0, R_maj_H_tor, L) in {3}
    gamma = rng.uniform(-np.pi, np.pi, 50)
    pix = project_points(cam, marker_position(ring, alpha, beta, gamma))
    g, res, ok = gv.ring_gamma(cam, pix, alpha, beta, ring, np.ones(50, bool))
    assert ok.mean() > 0.9
    np.testing.assert_allclose(wrap_angle(g[ok] - gamma[ok]), 0, atol=1e-6)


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
    # Inferred: exactly edge-on, both readings are consistent; the path must match the spin used.
    pts, used = gv.choose_branches(
        np.where(swap[:, None], mirror, true),
        np.where(swap[:, None], true, mirror),
        np.ones(len(t), bool),
        None,
    )
    np.testing.assert_allclose(pts, true if used == 1 else mirror, atol=1e-12)


def test_circle_fit():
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
    # The ellipse fit is OpenCV's (cv2.fitEllipseDirect): full axes, degrees.
    (cx, cy), (w, h), angle = cv2.fitEllipseDirect(ell.astype(np.float32))
    assert np.allclose([cx, cy], [10, 5], atol=1e-3)
    assert np.allclose(sorted([w, h]), [24, 60], atol=1e-3)


def test_jumps_are_rejected_and_gaps_are_never_filled():
    t = np.arange(40.0)
    xy = np.stack([100 + 20 * np.cos(0.2 * t), 100 + 20 * np.sin(0.2 * t)], axis=1)
    xy[17] += (15.0, -12.0)  # a false detection far off the path
    valid = np.ones(40, bool)
    valid[25] = False
    kept = gv.reject_jumps(xy, valid, np.full(40, 50.0))
    assert not kept[17] and not kept[25] and kept.sum() == 38


def _reject_jumps_one_by_one(xy, valid, area, half_window=3, tolerance_radii=1.5):
    """reject_jumps's rule written point by point (numpy's lstsq per point): the reference."""
    keep = valid.copy()
    tol = max(2.0, tolerance_radii * np.sqrt(np.nanmedian(area[valid]) / np.pi))
    for k in np.flatnonzero(valid):
        near = [j for j in range(k - half_window, k + half_window + 1) if j != k]
        near = [j for j in near if 0 <= j < len(xy) and valid[j]]
        if len(near) < 4:
            continue
        tj = np.asarray(near, float) - k
        A = np.stack([np.ones_like(tj), tj, tj * tj], axis=1)
        coef = np.linalg.lstsq(A, xy[near], rcond=None)[0]
        scatter = np.sqrt(np.mean(np.sum((A @ coef - xy[near]) ** 2, axis=1)))
        keep[k] = np.linalg.norm(xy[k] - coef[0]) <= tol + 3.0 * scatter
    return keep


def test_jump_rejection_matches_the_rule_point_by_point():
    rng = np.random.default_rng(3)
    rejected = 0
    for _ in range(60):
        n = int(rng.integers(5, 80))
        t = np.arange(n)
        xy = np.stack([100 + 30 * np.cos(0.2 * t), 80 + 30 * np.sin(0.2 * t)], 1)
        xy += rng.normal(0, 0.3, (n, 2))
        jumps = rng.random(n) < 0.1
        xy[jumps] += rng.normal(0, 8, (int(jumps.sum()), 2))
        valid = rng.random(n) < 0.8
        xy[~valid] = np.nan
        area = np.where(valid, 50 + rng.normal(0, 2, n), np.nan)
        kept = gv.reject_jumps(xy, valid, area)
        np.testing.assert_array_equal(kept, _reject_jumps_one_by_one(xy, valid, area))
        rejected += int((valid & ~kept).sum())
    assert rejected > 10  # the comparison covered points that were dropped


def test_frames_read_ahead_keep_order_errors_and_release():
    from gyrofit.vision._video_reader import read_ahead

    released = []

    def source(n, fail_at=None):
        try:
            for i in range(n):
                if i == fail_at:
                    raise gyrofit.InputError(f"frame {i} is corrupt")
                yield i
        finally:
            released.append(n)

    assert list(read_ahead(source(50), depth=3)) == list(range(50))
    with pytest.raises(gyrofit.InputError, match="frame 7 is corrupt"):
        list(read_ahead(source(20, fail_at=7)))
    ahead = read_ahead(source(1000), depth=2)
    assert [next(ahead) for _ in range(3)] == [0, 1, 2]
    ahead.close()  # stopped early: the thread ends and the source's finally runs
    assert released == [50, 20, 1000]


def test_mean_frame_is_exact_and_goes_on_past_float32(monkeypatch):
    from gyrofit.vision import _stabilize

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (7, 12, 16), dtype=np.uint8)
    for limit in (10**6, 3):  # the float32 sum throughout, and switched to float64 after 3
        monkeypatch.setattr(_stabilize, "EXACT_FLOAT32_FRAMES", limit)
        mean = _stabilize.MeanFrame()
        for frame in frames:
            mean.update(frame)
        expected = (frames.astype(np.float64).sum(0) / len(frames)).astype(np.float32)
        np.testing.assert_array_equal(mean.image, expected)


def test_tracker_marks_missing_frames_invalid(clips):
    color = gv.default_marker_colors()["tip"]
    tracker = gv.MarkerTracker(color, (640, 480))
    for k, _, frame in gv.VideoReader(clips["top_ccw"]).frames():
        if k in (10, 11, 30):
            frame = hide_markers(frame, [MARKER_COLORS["tip"]])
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
    obs = Observations(
        t=np.arange(n) / 30,
        alpha=np.where(valid, np.linspace(0, 1, n), np.nan),
        beta=np.where(valid, 0.1, np.nan),
        gamma=np.array([0.1, np.nan, np.nan, 0.4, 0.5, 0.6]),
        valid_alpha=valid,
        valid_beta=valid,
        valid_gamma=np.array([1, 0, 0, 1, 1, 1], bool),
        pixels={
            "tip": np.where(valid[:, None], 100.0, np.nan) * np.ones((n, 2)),
            "ring": np.ones((n, 2)),
        },
        shake=np.zeros((n, 3)),
        view="top",
    )
    obs.to_csv(tmp_path / "o.csv")
    lines = (tmp_path / "o.csv").read_text().splitlines()
    assert lines[0] == "t,alpha,beta,gamma,valid,tip_x,tip_y,ring_x,ring_y"
    assert lines[3].split(",")[1:5] == ["", "", "", "false"]
    back = read_observations(tmp_path / "o.csv")
    np.testing.assert_array_equal(back.valid, valid)
    np.testing.assert_allclose(back.alpha, obs.alpha, equal_nan=True)
    np.testing.assert_array_equal(back.valid_gamma, obs.valid_gamma)
    np.testing.assert_allclose(back.pixels["tip"], obs.pixels["tip"], equal_nan=True)
    # With camera shake the CSV carries it, and the mean camera's pixels come back the same.
    shaken = obs.replace(shake=np.tile([0.5, -0.2, 0.001], (n, 1)), image_size=(640, 480))
    shaken.to_csv(tmp_path / "s.csv")
    assert (tmp_path / "s.csv").read_text().splitlines()[0].endswith("shake_dx,shake_dy,shake_rot")
    back = read_observations(tmp_path / "s.csv", image_size=(640, 480))
    np.testing.assert_allclose(back.steady_pixels("ring"), shaken.steady_pixels("ring"))
    assert np.abs(shaken.steady_pixels("ring") - obs.pixels["ring"]).max() > 0.4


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
