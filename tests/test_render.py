"""gyrofit.render: cameras, meshes, marker ground truth, video files, the recording preset, the
CLI."""

import json
import math
import os
import pathlib

import cv2
import numpy as np
import pytest

import gyrofit
import gyrofit.render as gr
from gyrofit.camera import project_points, to_camera
from gyrofit.cli import main
from gyrofit.markers import MARKER_COLORS, Marker, default_markers
from gyrofit.model._rotation import rot_z

SIZE = (320, 240)  # small frames keep the suite quick; the geometry scales with the width
T_END = 1.0
FPS = 30.0


def run_cli(args):
    try:
        return main(args)
    except SystemExit as stop:  # argparse's own errors
        return stop.code


def hsv_mask(image, bgr, hue_tol=10):
    """Pixels of a saturated colour, as an extractor would threshold them."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(int)
    target = int(cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
    dh = np.abs(hsv[..., 0] - target)
    dh = np.minimum(dh, 180 - dh)
    return (dh <= hue_tol) & (hsv[..., 1] >= 120) & (hsv[..., 2] >= 60)


def blob(image, bgr):
    """(centroid (u, v), pixel count) of a colour's pixels; centroid None when absent."""
    v, u = np.nonzero(hsv_mask(image, bgr))
    if u.size == 0:
        return None, 0
    return np.array([u.mean(), v.mean()]), u.size


def expected_area(shot, name, k):
    """Pixel area of a marker ball's image when nothing hides it."""
    marker = shot.markers[name]
    z = to_camera(shot.camera, shot.marker_world(name)[k])[2]
    return np.pi * (shot.camera.K[0, 0] * marker.radius_m / z) ** 2


@pytest.fixture(scope="module")
def shots(params):
    """Plain 1 s clips of three presets in their views (one simulation shape: one compile)."""
    return {
        view: gr.make_shot(
            gyrofit.preset(name), view=view, size=SIZE, fps=FPS, t_end=T_END, params=params
        )
        for name, view in (("cw_top", "top"), ("ccw_front", "front"), ("ccw_iso", "iso"))
    }


# --- camera ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("view", ["top", "front", "iso", "custom"])
def test_projection_equals_opencv(view):
    extra = (
        {"azimuth_deg": 63.0, "elevation_deg": -20.0, "distance_m": 0.5, "focal_px": 700.0}
        if view == "custom"
        else {}
    )
    camera = gr.view_camera(view, 640, 480, 0.088, **extra)
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.08, 0.12, size=(200, 3))
    rvec, _ = cv2.Rodrigues(camera.R)
    expected, _ = cv2.projectPoints(points, rvec, camera.t, camera.K, camera.dist)
    np.testing.assert_allclose(project_points(camera, points), expected[:, 0, :], atol=1e-9)
    np.testing.assert_allclose(camera.R @ camera.R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(camera.R) == pytest.approx(1.0)
    # Cameras aim at the z0 axis and keep image right horizontal: the axis is the centre column.
    axis = project_points(camera, np.array([[0, 0, 0.0], [0, 0, 0.05], [0, 0, 0.09]]))
    np.testing.assert_allclose(axis[:, 0], camera.K[0, 2], atol=1e-9 if view != "top" else 1e-6)


def test_view_orientations():
    top = gr.view_camera("top", 640, 480, 0.088)
    o, x, y, z = project_points(
        top, np.array([[0, 0, 0.0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]])
    )
    assert x[0] > o[0] and abs(x[1] - o[1]) < 1e-9  # x0 points right
    assert y[1] < o[1] and abs(y[0] - o[0]) < 1e-9  # y0 points up
    assert top.center[2] > 0.1 and np.allclose(top.center[:2], 0)
    front = gr.view_camera("front", 640, 480, 0.088)
    o, x, y, z = project_points(
        front, np.array([[0, 0, 0.0], [0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]])
    )
    assert x[0] > o[0] and z[1] < o[1]  # x0 right, z0 up
    assert front.center[1] < 0 and front.R[2] @ [0, 1, 0] == pytest.approx(1.0)  # looks along +y0
    iso = gr.view_camera("iso", 640, 480, 0.088)
    assert iso.center[0] < 0 and iso.center[1] < 0 and iso.center[2] > 0  # MATLAB view(3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"view": "side"}, "unknown view 'side'"),
        ({"view": "custom"}, "needs an azimuth and an elevation"),
        ({"view": "top", "width": 641}, "must be even"),
        ({"view": "top", "width": 0}, "must be positive"),
        ({"view": "top", "height": 3}, "must be even"),
        ({"view": "top", "focal_px": -5.0}, "focal length must be a positive number"),
        (
            {"view": "custom", "azimuth_deg": 0.0, "elevation_deg": 95.0},
            "elevation must lie in -90..90",
        ),
    ],
)
def test_camera_errors(kwargs, message):
    args = {"width": 640, "height": 480, **kwargs}
    view = args.pop("view")
    with pytest.raises(gyrofit.InputError, match=message):
        gr.view_camera(view, args.pop("width"), args.pop("height"), 0.088, **args)


# --- model ----------------------------------------------------------------------------------------


def test_mesh_follows_geometry(params):
    g = params.geometry
    parts = {p.name: p for p in gr.gyroscope_parts(params)}
    L = float(params.L)

    def radial(part):
        v = part.vertices
        return np.hypot(v[:, 0], v[:, 1]), v[:, 2]

    rho, z = radial(parts["horizontal_torus"])
    assert rho.min() == pytest.approx(float(g.R_maj_H_tor - g.R_min_H_tor))
    assert rho.max() == pytest.approx(float(g.R_maj_H_tor + g.R_min_H_tor))
    assert z.min() == pytest.approx(L - float(g.R_min_H_tor), abs=1e-6)
    rho, z = radial(parts["rotor_torus"])
    assert rho.max() == pytest.approx(float(g.R_maj_rotor + g.R_min_rotor))
    v = parts["vertical_torus"].vertices  # stands in x3-z3
    assert np.abs(v[:, 1]).max() == pytest.approx(float(g.R_min_v_tor), rel=1e-6)
    assert v[:, 2].max() == pytest.approx(L + float(g.R_maj_v_tor + g.R_min_v_tor))
    # The rod ends where it enters the knobs (or a bigger marker ball on the top one).
    inside = math.sqrt(float(g.R_sph) ** 2 - float(g.r_rot) ** 2)
    v = parts["rod"].vertices
    assert v[:, 2].min() == pytest.approx(inside) and v[:, 2].max() == pytest.approx(
        float(g.h_rod) - inside
    )
    side = (v[:, 2] > inside + 1e-9) & (v[:, 2] < float(g.h_rod) - inside - 1e-9)
    assert side.any() and np.allclose(np.hypot(v[side, 0], v[side, 1]), float(g.r_rot))
    ball = 1.35 * float(g.R_sph)
    v = {p.name: p for p in gr.gyroscope_parts(params, balls=[(float(g.h_rod), ball)])}[
        "rod"
    ].vertices
    assert v[:, 2].max() == pytest.approx(float(g.h_rod) - math.sqrt(ball**2 - float(g.r_rot) ** 2))
    assert parts["support"].body == "world" and parts["support"].vertices[:, 2].max() < 0
    assert parts["rotor_torus"].body == "rotor" and parts["rod"].body == "frame"
    for part in parts.values():  # outward normals: closed surfaces, consistently wound
        centres = part.vertices[part.quads].mean(axis=1)
        edge1 = part.vertices[part.quads[:, 2]] - part.vertices[part.quads[:, 0]]
        edge2 = part.vertices[part.quads[:, 3]] - part.vertices[part.quads[:, 1]]
        area_normal = np.cross(edge1, edge2)
        big = np.linalg.norm(area_normal, axis=1) > 1e-12
        assert np.all(np.sum(area_normal[big] * part.normals[big], axis=1) > 0), part.name
        del centres


def test_default_markers(params):
    markers = default_markers(params)
    assert set(markers) == {"tip", "ring", "rim"}
    assert markers["tip"].body == "frame" and markers["rim"].body == "rotor"
    np.testing.assert_allclose(markers["tip"].position_m, [0, 0, float(params.geometry.h_rod)])
    colors = {tuple(m.bgr) for m in markers.values()}
    assert len(colors) == 3
    recoloured = default_markers(params, colors={"tip": (0, 0, 255)}, names=("tip",))
    assert list(recoloured) == ["tip"] and recoloured["tip"].bgr == (0, 0, 255)
    with pytest.raises(gyrofit.InputError, match="unknown marker 'nose'"):
        default_markers(params, names=("nose",))
    with pytest.raises(gyrofit.InputError, match="body must be 'frame' or 'rotor'"):
        Marker(name="x", body="floor", position_m=np.zeros(3), radius_m=0.002, bgr=(0, 0, 255))
    with pytest.raises(gyrofit.InputError, match="colour must be three integers"):
        Marker(name="x", body="frame", position_m=np.zeros(3), radius_m=0.002, bgr=(0, 0, 256))


@pytest.mark.parametrize("view", ["top", "front", "iso"])
def test_marker_colours_stand_apart_from_the_body(params, view):
    """No body, support, floor or backdrop pixel falls in a marker's colour band."""
    bare = gr.make_shot(
        gyrofit.preset("ccw_iso"), view=view, size=SIZE, t_end=T_END, markers={}, params=params
    )
    for k in (0, 15):
        image, _ = bare.plain_frame(k)
        for bgr in MARKER_COLORS.values():
            assert hsv_mask(image, bgr).sum() == 0


# --- ground truth in plain frames -----------------------------------------------------------------


@pytest.mark.parametrize("view", ["top", "front", "iso"])
def test_marker_pixels_at_projected_sidecar_position(shots, view):
    """Every frame: the tip is the part seen at its projected pixel (nothing hides the top knob
    from these views), and each marker seen whole has its centroid within 1 px of where the
    sidecar alone projects it."""
    shot = shots[view]
    doc = shot.sidecar()
    K, R, t = (np.asarray(doc["camera"][k]) for k in ("K", "R", "t"))
    part_names = shot.rasterizer.scene.part_names
    compared = {name: 0 for name in shot.markers}
    for k in range(shot.n_frames):
        image, labels = shot.plain_frame(k, labels=True)
        frame = gyrofit.frame_matrix(*doc["truth"][k][:3])
        rotor = np.asarray(frame) @ rot_z(np.asarray(doc["truth"][k][3]))
        for name, entry in doc["markers"].items():
            body = np.asarray(frame) if entry["body"] == "frame" else rotor
            world = body @ np.asarray(entry["position_m"])  # from the sidecar alone
            cam = R @ world + t
            projected = (K @ (cam / cam[2]))[:2]
            if name == "tip":
                u, v = np.round(projected).astype(int)
                assert part_names[labels[v, u] - 1] == "marker:tip", (view, k)
            centroid, area = blob(image, entry["bgr"])
            if area < 0.9 * expected_area(shot, name, k):
                continue  # partly hidden behind another part in this frame
            assert np.linalg.norm(centroid - projected) <= 1.0, (view, k, name, centroid, projected)
            compared[name] += 1
    # The tip and the ring bead are in clear view in most frames of every view.
    assert compared["tip"] >= 24 and compared["ring"] >= 10, compared
    if view == "top":
        assert compared["rim"] >= 10, compared


def test_top_view_tip_traces_circle_of_radius_ell_sin_beta(shots):
    shot = shots["top"]
    cam = shot.camera
    ell = float(np.linalg.norm(shot.markers["tip"].position_m))
    alpha, beta = shot.truth[:, 0], shot.truth[:, 1]
    radii, expected, angles = [], [], []
    for k in range(shot.n_frames):
        centroid, _ = blob(shot.plain_frame(k)[0], shot.markers["tip"].bgr)
        ray = cam.R.T @ np.linalg.solve(cam.K, [centroid[0], centroid[1], 1.0])
        s = (ell * np.cos(beta[k]) - cam.center[2]) / ray[2]  # onto the tip's height
        point = cam.center + s * ray
        radii.append(np.hypot(point[0], point[1]))
        expected.append(ell * np.sin(beta[k]))
        angles.append(np.arctan2(point[0], -point[1]))  # the axis points along (sin a, -cos a)
    metres_per_px = (cam.center[2] - ell) / cam.K[0, 0]
    np.testing.assert_allclose(radii, expected, atol=1.0 * metres_per_px)
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    assert np.max(np.abs(wrap(np.asarray(angles) - alpha))) < 0.08
    assert np.ptp(np.unwrap(angles)) > 1.0  # cw_top precesses: the tip sweeps a real arc


def test_rotor_hides_a_marker_behind_it(params):
    """A marker under the rotor's rim is hidden from the top, and seen from below."""
    g = params.geometry
    L, R, r = float(params.L), float(g.R_maj_rotor), float(g.R_min_rotor)
    under = Marker(
        name="under",
        body="rotor",
        position_m=np.array([R, 0, L - r - 0.001]),
        radius_m=0.002,
        bgr=(0, 0, 255),
    )
    over = Marker(
        name="over",
        body="rotor",
        position_m=np.array([-R, 0, L + r + 0.001]),
        radius_m=0.002,
        bgr=(0, 255, 0),
    )
    x0 = np.asarray(gyrofit.preset("ccw_top")).copy()
    x0[1] = 0.0
    x0[3] = np.pi / 2  # rotor markers away from the vertical ring
    markers = {"under": under, "over": over}
    top = gr.make_shot(x0, view="top", size=SIZE, t_end=2 / FPS, params=params, markers=markers)
    below = gr.make_shot(
        x0,
        view="custom",
        azimuth_deg=0.0,
        elevation_deg=-60.0,
        size=SIZE,
        t_end=2 / FPS,
        params=params,
        markers=markers,
    )
    for shot, hidden, shown in ((top, "under", "over"), (below, None, "under")):
        image, labels = shot.plain_frame(0, labels=True)
        names = ("background",) + shot.rasterizer.scene.part_names
        seen = {names[i] for i in np.unique(labels)}
        assert blob(image, markers[shown].bgr)[1] >= 0.9 * expected_area(shot, shown, 0)
        assert f"marker:{shown}" in seen
        if hidden:
            assert blob(image, markers[hidden].bgr)[1] == 0
            assert f"marker:{hidden}" not in seen


# --- files ----------------------------------------------------------------------------------------


def test_mp4_frame_count_fps_and_truth_agree(shots, tmp_path, params):
    shot = shots["top"]
    out = tmp_path / "clip.mp4"
    side = shot.write(out)
    assert side == tmp_path / "clip.json"
    doc = json.loads(side.read_text())
    capture = cv2.VideoCapture(str(out))
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(FPS)
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    assert len(frames) == doc["n_frames"] == len(doc["truth"]) == len(doc["t"]) == int(T_END * FPS)
    assert frames[0].shape == (doc["height"], doc["width"], 3) == (SIZE[1], SIZE[0], 3)
    assert doc["fps"] == FPS and doc["view"] == "top"
    assert set(doc) >= {
        "fps",
        "n_frames",
        "width",
        "height",
        "view",
        "camera",
        "markers",
        "params",
        "truth",
    }
    assert set(doc["camera"]) == {"K", "R", "t", "dist", "width", "height", "view"}
    assert {"tip", "ring"} <= set(doc["markers"])
    assert doc["params"] == params.as_dict()
    # truth row k is the study's X at t = k / fps, as gyrofit.simulate gives it
    ts = np.arange(doc["n_frames"]) / FPS
    np.testing.assert_allclose(doc["t"], ts, atol=1e-12)
    reference = np.asarray(gyrofit.simulate(gyrofit.preset("cw_top"), ts, params).ys)
    np.testing.assert_allclose(doc["truth"], reference, atol=1e-8)
    # the decoded video shows the frames that were drawn
    assert np.mean(np.abs(frames[10].astype(float) - shot.plain_frame(10)[0])) < 4.0
    assert os.listdir(tmp_path) == ["clip.json", "clip.mp4"] or sorted(os.listdir(tmp_path)) == [
        "clip.json",
        "clip.mp4",
    ]


def test_gif_strip_and_frame_folder(shots, tmp_path):
    shot = shots["iso"]
    shot.write(tmp_path / "clip.gif")
    ok, animation = cv2.imreadanimation(str(tmp_path / "clip.gif"))
    assert ok and len(animation.frames) == shot.n_frames
    assert sum(animation.durations) == pytest.approx(1000 * shot.n_frames / FPS, abs=10)
    shot.write(tmp_path / "strip.png")
    strip = cv2.imread(str(tmp_path / "strip.png"))
    assert strip.shape == (2 * SIZE[1], 4 * SIZE[0], 3)
    shot.write(tmp_path / "frames")
    names = sorted(os.listdir(tmp_path / "frames"))
    assert len(names) == shot.n_frames and names[0] == "frame_00000.png"
    first = cv2.imread(str(tmp_path / "frames" / names[0]))
    np.testing.assert_array_equal(first, shot.plain_frame(0)[0])
    for name in ("clip", "strip", "frames"):
        assert json.loads((tmp_path / f"{name}.json").read_text())["n_frames"] == shot.n_frames


def test_failed_write_leaves_nothing(shots, tmp_path):
    shot = shots["top"]

    def broken():
        for k, frame in enumerate(shot.frames()):
            if k == 5:
                raise RuntimeError("disk full")
            yield frame

    for name in ("a.mp4", "a.gif", "a.png", "a"):
        with pytest.raises(RuntimeError, match="disk full"):
            gr.write_clip(
                tmp_path / name,
                broken(),
                fps=FPS,
                width=SIZE[0],
                height=SIZE[1],
                n_frames=shot.n_frames,
                sidecar={},
            )
    with pytest.raises(gyrofit.InputError, match="expected 30 frames, got 3"):
        gr.write_clip(
            tmp_path / "b.mp4",
            (shot.plain_frame(k)[0] for k in range(3)),
            fps=FPS,
            width=SIZE[0],
            height=SIZE[1],
            n_frames=30,
            sidecar={},
        )
    assert os.listdir(tmp_path) == []


# --- recording realism ----------------------------------------------------------------------------


def preset_recording(params, seed, **extra):
    """Six frames of ccw_top from the top through the recording preset (all with one
    simulation grid's shape)."""
    return gr.make_shot(
        gyrofit.preset("ccw_top"),
        view="top",
        size=SIZE,
        t_end=6 / FPS,
        recording=gr.RECORDING,
        seed=seed,
        params=params,
        **extra,
    )


@pytest.fixture(scope="module")
def recording(params):
    return preset_recording(params, seed=3)


def test_recording_preset(recording, params):
    shot = recording
    frames = list(shot.frames())
    assert len(frames) == 6 and shot.n_subframes >= 48  # a 400 rad/s rotor needs many sub-frames
    again = list(shot.frames())
    np.testing.assert_array_equal(frames[2], again[2])  # seeded
    other = preset_recording(params, seed=4)
    assert np.any(next(iter(other.frames())) != frames[0])
    doc = shot.sidecar()
    assert doc["recording"]["seed"] == 3 and len(doc["recording"]["shake"]) == 6
    pixels = shot.marker_pixels()
    for k, frame in enumerate(frames):
        plain = shot.plain_frame(k)[0]
        # the spinning rotor's marker is smeared round the rim; the slow frame's stay sharp
        assert (
            blob(frame, shot.markers["rim"].bgr)[1] < 0.3 * blob(plain, shot.markers["rim"].bgr)[1]
        )
        for name in ("tip", "ring"):
            centroid, area = blob(frame, shot.markers[name].bgr)
            assert area > 0.5 * expected_area(shot, name, k)
            assert np.linalg.norm(centroid - pixels[name][k]) < 3.0
        # sensor noise: neighbouring floor pixels differ
        patch = frame[5:25, 5:25].astype(float)
        assert 0.5 < np.std(patch - cv2.GaussianBlur(patch, (0, 0), 3)) < 8
    assert doc["truth"][0] == pytest.approx(np.asarray(gyrofit.preset("ccw_top")).tolist())


def test_recording_settings_are_checked():
    with pytest.raises(gyrofit.InputError, match="exposure"):
        gr.RecordingSettings(exposure=1.5)
    with pytest.raises(gyrofit.InputError, match="jpeg_quality"):
        gr.RecordingSettings(jpeg_quality=101)
    with pytest.raises(gyrofit.InputError, match="read_noise must be >= 0"):
        gr.RECORDING.replace(read_noise=-1.0)
    assert gr.PLAIN.is_plain and not gr.RECORDING.is_plain


def test_blur_before_t0_uses_time_reversal(params):
    """Sub-frames of frame 0 fall before t = 0: simulating forwards from them returns to x0."""
    x0 = np.asarray(gyrofit.preset("ccw_top"))
    motion = gr.simulated_motion(x0, np.array([-0.01, 0.0]), params)
    back = np.asarray(gyrofit.simulate(motion.states[0], np.array([0.0, 0.01]), params).ys[-1])
    np.testing.assert_allclose(back, x0, atol=1e-8)


# --- hand-held cameras ----------------------------------------------------------------------------

HANDHELD_T_END = 4.0
# The still renderer's frames, to the byte (sha256 of every frame's pixels, in order), for the
# clips of test_still_render_is_unchanged. Its clips, and this section's, have the lengths of the
# shots and recording fixtures' (1 s plain, 6 frames through the preset): their simulations
# have those grids' shapes, compiled once.
STILL_DIGESTS = {
    "plain": "cacca6dea59b05d8c00c6f5254a9258babbb7c8f61ca3873a6559b7cc3797a00",
    "recording": "ad76ce4eeaab5c1f6b4e56db5697332480a231bc75b5bb785653916281f3cb71",
}


def hand_motion(path, times):
    """The hand's turn (deg) and shift (mm) of ``path``'s cameras at ``times``, measured from the
    cameras against the nominal camera (carried round z0 by the walk)."""
    cameras = path(times)
    walk = rot_z(path.walk_turn_rad(times))
    R_nominal = path.camera.R @ np.swapaxes(walk, -1, -2)
    relative = cameras.R @ np.swapaxes(R_nominal, -1, -2)
    cos = (np.trace(relative, axis1=1, axis2=2) - 1) / 2
    turn = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    centres = -np.einsum("nji,nj->ni", cameras.R, cameras.t)
    shift = 1000 * np.linalg.norm(centres - walk @ path.camera.center, axis=1)
    return turn, shift, centres


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.parametrize(
    "kind, turn_rms, shift_rms",
    [("elbows", 0.22, 0.6), ("free-hand", 0.9, 2.4), ("walk-around", 0.9, 2.4)],
)
def test_camera_path_amplitudes(kind, turn_rms, shift_rms):
    camera = gr.view_camera("iso", 640, 480, 0.088)
    times = np.arange(int(HANDHELD_T_END * FPS)) / FPS
    walk = 25.0 if kind == "walk-around" else None
    path = gr.camera_path(kind, camera, times[0], times[-1], seed=7, walk_deg=walk)
    assert path.moving
    cameras = path(times)
    assert cameras.K.shape == (times.size, 3, 3) and cameras.dist.shape == (times.size, 5)
    np.testing.assert_allclose(
        cameras.R @ np.swapaxes(cameras.R, -1, -2),
        np.broadcast_to(np.eye(3), (times.size, 3, 3)),
        atol=1e-12,
    )
    np.testing.assert_array_equal(cameras.K, np.broadcast_to(camera.K, cameras.K.shape))
    turn, shift, centres = hand_motion(path, times)
    # the RMS over the recording's frames is the path's (the hand's tremor is sampled at 30 Hz)
    assert rms(turn) == pytest.approx(turn_rms, rel=0.03)
    assert rms(shift) == pytest.approx(shift_rms, rel=0.03)
    assert turn.max() < 3 * turn_rms and shift.max() < 3 * shift_rms
    # the hand's mean place is the nominal camera's
    turn_vectors, shift_vectors = path.hand(times)
    assert np.linalg.norm(turn_vectors.mean(axis=0)) < 0.05 * turn_rms
    assert np.linalg.norm(shift_vectors.mean(axis=0)) < 0.05 * shift_rms
    # one camera for one time, the same as the stacked one's
    single = path(times[40])
    np.testing.assert_allclose(single.R, cameras.R[40], atol=1e-15)
    np.testing.assert_allclose(single.t, cameras.t[40], atol=1e-15)
    # seeded: the same seed gives the same path, another seed another
    again = gr.camera_path(kind, camera, times[0], times[-1], seed=7, walk_deg=walk)(times)
    np.testing.assert_array_equal(again.R, cameras.R)
    other = gr.camera_path(kind, camera, times[0], times[-1], seed=8, walk_deg=walk)(times)
    assert np.max(np.abs(other.R - cameras.R)) > 1e-3
    if kind == "walk-around":  # 25 deg round z0, from the nominal camera's azimuth
        azimuth = np.degrees(np.unwrap(np.arctan2(centres[:, 1], centres[:, 0])))
        start = math.degrees(math.atan2(camera.center[1], camera.center[0]))
        assert azimuth[0] - start == pytest.approx(0.0, abs=1.0)
        assert azimuth[-1] - azimuth[0] == pytest.approx(25.0, abs=1.5)
        assert np.all(np.diff(path.walk_turn_rad(times)) >= 0)


def test_hand_drift_and_tremor():
    """The hand's drift lies in 0.08..1.2 Hz with 1/f amplitudes, its tremor in 8..12 Hz at a
    tenth of the drift's RMS."""
    hand = gr.draw_hand(3, 0.9, 2.4, 0.0, HANDHELD_T_END)
    tremor = hand.freq_hz >= 8.0
    assert np.all((hand.freq_hz[~tremor] >= 0.08) & (hand.freq_hz[~tremor] <= 1.2))
    assert np.all((hand.freq_hz[tremor] >= 8.0) & (hand.freq_hz[tremor] <= 12.0))
    grid = np.linspace(0.0, HANDHELD_T_END, 8001)
    zero = np.zeros(6)
    for group in (slice(0, 3), slice(3, 6)):
        parts = []
        for tones in (~tremor, tremor):
            k = tones[0]
            only = gr.Hand(hand.freq_hz[:, k], hand.amplitude[:, k], hand.phase[:, k], zero)
            parts.append(only.components(grid)[:, group])
        drift, shake = (np.sqrt(np.mean(np.sum(p**2, axis=1))) for p in parts)
        assert shake / drift == pytest.approx(0.1, rel=0.05)
        amplitude = hand.amplitude[group][:, ~tremor[0]] * hand.freq_hz[group][:, ~tremor[0]]
        assert amplitude.max() / amplitude.min() <= 2.0 + 1e-9  # 1/f times 0.5..1


def test_still_path_is_the_still_camera(params):
    camera = gr.view_camera("top", 320, 240, 0.088)
    path = gr.camera_path("still", camera, 0.0, 1.0)
    assert not path.moving and path(0.3) is camera
    stacked = path(np.arange(4) / FPS)
    np.testing.assert_array_equal(stacked.R, np.broadcast_to(camera.R, (4, 3, 3)))
    np.testing.assert_array_equal(stacked.t, np.broadcast_to(camera.t, (4, 3)))


def test_still_render_is_unchanged(params):
    """A still camera's frames, plain and through the recording preset, to the byte; its
    sidecar has no moving camera's keys."""
    import hashlib

    for name, (preset, t_end, kwargs) in {
        "plain": ("cw_top", T_END, dict(view="top")),
        "recording": (
            "ccw_top",
            6 / FPS,
            dict(camera_preset="tilted-top", recording=gr.RECORDING, seed=5),
        ),
    }.items():
        shot = gr.make_shot(
            gyrofit.preset(preset), size=(160, 120), t_end=t_end, params=params, **kwargs
        )
        digest = hashlib.sha256()
        for frame in shot.frames():
            digest.update(frame.tobytes())
        assert digest.hexdigest() == STILL_DIGESTS[name], name
        assert shot.frame_cameras is None
        assert not {"frame_cameras", "camera_path", "timing"} & set(shot.sidecar())
    default, named = (
        gr.make_shot(
            gyrofit.preset("cw_top"),
            view="top",
            size=(160, 120),
            t_end=T_END,
            params=params,
            **extra,
        )
        for extra in ({}, {"camera_path": "still", "path_seed": 4})
    )
    assert json.dumps(named.sidecar()) == json.dumps(default.sidecar())


@pytest.fixture(scope="module")
def handheld(params):
    """Plain 1 s clips filmed free-hand from the iso view and walking 20 deg round a top view."""
    clips = {
        "free-hand": ("ccw_iso", dict(view="iso", path_seed=5)),
        "walk-around": ("cw_top", dict(view="top", walk_deg=20.0)),
    }
    return {
        kind: gr.make_shot(
            gyrofit.preset(preset), size=SIZE, t_end=T_END, params=params, camera_path=kind, **extra
        )
        for kind, (preset, extra) in clips.items()
    }


@pytest.mark.parametrize("kind", ["free-hand", "walk-around"])
def test_moving_camera_markers_at_each_frames_camera(handheld, kind):
    """Every sampled frame shows each marker where that frame's camera (the sidecar's
    frame_cameras) projects it, and the camera really moves."""
    shot = handheld[kind]
    doc = json.loads(json.dumps(shot.sidecar()))
    cameras = {key: np.asarray(value) for key, value in doc["frame_cameras"].items()}
    assert cameras["K"].shape == (shot.n_frames, 3, 3) and cameras["t"].shape == (shot.n_frames, 3)
    assert cameras["dist"].shape == (shot.n_frames, 5)
    np.testing.assert_allclose(cameras["R"][0], doc["camera"]["R"], atol=0)
    assert doc["camera_path"]["kind"] == kind and doc["recording"] is None
    compared, moved = 0, 0.0
    for k in range(0, shot.n_frames, 6):
        image, _ = shot.plain_frame(k)
        frame = gyrofit.frame_matrix(*doc["truth"][k][:3])
        K, R, t = cameras["K"][k], cameras["R"][k], cameras["t"][k]
        for name in ("tip", "ring"):
            entry = doc["markers"][name]
            cam = R @ (np.asarray(frame) @ np.asarray(entry["position_m"])) + t
            projected = (K @ (cam / cam[2]))[:2]
            centroid, area = blob(image, entry["bgr"])
            z = cam[2]
            if area < 0.9 * np.pi * (K[0, 0] * shot.markers[name].radius_m / z) ** 2:
                continue  # partly hidden in this frame
            assert np.linalg.norm(centroid - projected) <= 1.0, (kind, k, name)
            compared += 1
            still = project_points(shot.camera, shot.marker_world(name)[k])
            moved = max(moved, float(np.linalg.norm(still - projected)))
    assert compared >= 6
    assert moved > 3.0  # px: the first frame's camera would put them elsewhere
    np.testing.assert_allclose(
        shot.marker_pixels()["tip"][::6],
        np.stack(
            [
                project_points(shot.camera_path(t), p)
                for t, p in zip(shot.frame_times[::6], shot.marker_world("tip")[::6])
            ]
        ),
        atol=1e-9,
    )


def test_sub_frame_camera_draws_the_moved_scene(handheld):
    """A sub-frame's picture, drawn through its camera on the frame's floor moved by the floor's
    homography, is the picture that camera takes."""
    shot = handheld["free-hand"]
    frame = shot.frame_rasterizer(10)
    nearby = shot.camera_path(shot.frame_times[10] + 0.01)
    pose = shot.frame_poses[10]
    warped = frame.render_near(nearby, pose).astype(float)
    direct = shot.rasterizer.moved(nearby).render(pose)[0].astype(float)
    border = 4
    inner = (slice(border, -border), slice(border, -border))
    assert np.mean(np.abs(warped - direct)[inner]) < 1.0
    for name in ("tip", "ring"):
        bgr = shot.markers[name].bgr
        a, b = blob(warped.astype(np.uint8), bgr)[0], blob(direct.astype(np.uint8), bgr)[0]
        assert np.linalg.norm(a - b) < 0.05


def test_moving_camera_blurs_the_picture(params):
    """The camera is placed anew for every sub-frame: a fast walk smears the floor's tiles."""
    blur_only = gr.PLAIN.replace(exposure=0.5)
    kwargs = dict(size=SIZE, t_end=6 / FPS, params=params, recording=blur_only, view="iso")
    walking = gr.make_shot(
        gyrofit.preset("ccw_top"), camera_path="walk-around", walk_deg=60.0, **kwargs
    )
    assert walking.n_subframes > 8
    k = 2
    ends = walking.camera_path(walking.frame_times[k] + walking.subframe_offsets[[0, -1]])
    assert np.max(np.abs(ends.R[0] - ends.R[1])) > 1e-3  # the camera turns during the exposure
    for i, frame in enumerate(walking.frames()):
        if i == k:
            blurred = frame.astype(float)
            break
    sharp = walking.plain_frame(k)[0].astype(float)

    def edges(image):
        gray = image.mean(axis=2)
        return np.mean(np.abs(np.diff(gray, axis=1))) + np.mean(np.abs(np.diff(gray, axis=0)))

    assert edges(blurred) < 0.8 * edges(sharp)


def test_moving_recording_markers(params):
    """Through the recording preset, a camera held on the elbows keeps the markers on their
    frames' projections (within the blur), and the sidecar records every frame's camera."""
    shot = preset_recording(params, seed=2, camera_path="elbows")
    assert shot.n_frames == 6 and np.ptp(shot.subframe_offsets) < 0.5 / FPS
    doc = shot.sidecar()
    assert np.all(np.asarray(doc["recording"]["shake"]) == 0.0)  # the path moves the camera
    assert doc["recording"]["settings"]["jitter_px"] == 0.0
    assert len(doc["frame_cameras"]["R"]) == 6 and doc["camera_path"]["turn_rms_deg"] == 0.22
    pixels = shot.marker_pixels()
    for k, frame in enumerate(shot.frames()):
        if k == 3:
            break
        for name in ("tip", "ring"):
            centroid, area = blob(frame, shot.markers[name].bgr)
            assert area > 0.5 * expected_area(shot, name, k)
            assert np.linalg.norm(centroid - pixels[name][k]) < 3.0


def test_camera_path_errors(params):
    camera = gr.view_camera("iso", 320, 240, 0.088)
    with pytest.raises(gyrofit.InputError, match="unknown camera path 'wobble'"):
        gr.camera_path("wobble", camera)
    with pytest.raises(gyrofit.InputError, match="walk's turn applies to the walk-around"):
        gr.camera_path("free-hand", camera, walk_deg=10.0)
    with pytest.raises(gyrofit.InputError, match=r"must be a finite number in -180\.\.180"):
        gr.camera_path("walk-around", camera, walk_deg=400.0)
    with pytest.raises(gyrofit.InputError, match="seed must be a non-negative integer"):
        gr.camera_path("elbows", camera, seed=-1)
    with pytest.raises(gyrofit.InputError, match="runs backwards"):
        gr.camera_path("elbows", camera, 1.0, 0.0)
    path = gr.camera_path("elbows", camera, 0.0, 1.0)
    with pytest.raises(gyrofit.InputError, match="either as camera or as camera_path"):
        gr.make_shot(gyrofit.preset("ccw_iso"), camera=camera, camera_path=path, params=params)


# --- a phone's frame clock ------------------------------------------------------------------------


def test_phone_clock_drops_and_jitters():
    clock = gr.frame_clock(120, 30.0, drop=0.03, jitter_s=0.25e-3, seed=1)
    assert clock.variable and clock.dropped.size == round(0.03 * 118) == 4
    assert clock.slots.size == 116 and clock.slots[0] == 0 and clock.slots[-1] == 119
    assert not set(clock.dropped) & set(clock.slots)
    jitter = clock.offsets - clock.slots / 30.0
    assert jitter[0] == 0.0 and np.max(np.abs(jitter)) <= 3 * 0.25e-3
    assert np.std(jitter[1:]) == pytest.approx(0.25e-3, rel=0.25)
    assert np.all(np.diff(clock.offsets) > 0.5 / 30)
    from gyrofit.render._timing import CLOCK_HZ

    assert clock.stamps()[0] == 0
    np.testing.assert_allclose(clock.stamps() / CLOCK_HZ, clock.offsets, atol=0.5 / CLOCK_HZ)
    again = gr.frame_clock(120, 30.0, drop=0.03, jitter_s=0.25e-3, seed=1)
    np.testing.assert_array_equal(again.offsets, clock.offsets)
    assert not np.array_equal(gr.frame_clock(120, 30.0, 0.03, 0.25e-3, seed=2).slots, clock.slots)
    steady = gr.frame_clock(30, 30.0)
    assert not steady.variable and steady.dropped.size == 0
    np.testing.assert_array_equal(steady.offsets, np.arange(30) / 30.0)
    with pytest.raises(gyrofit.InputError, match="at most 0.5"):
        gr.frame_clock(30, 30.0, drop=0.6)
    with pytest.raises(gyrofit.InputError, match="too large at 30 fps"):
        gr.frame_clock(30, 30.0, jitter_s=0.01)
    with pytest.raises(gyrofit.InputError, match="non-negative number"):
        gr.frame_clock(30, 30.0, drop=-0.1)


def test_phone_clock_is_written_and_read_back(tmp_path, params):
    """An mp4 of dropped and jittered frames: OpenCV reads each frame's time back, the sidecar
    holds the true times, the truth at them and the slots."""
    pytest.importorskip("av")
    from gyrofit.recording import read_sidecar
    from gyrofit.vision._video_reader import VideoReader

    shot = gr.make_shot(
        gyrofit.preset("cw_top"),
        view="top",
        size=(160, 120),
        t_end=33 / FPS,
        params=params,
        drop_frames=0.1,
        frame_jitter_s=0.25e-3,
        seed=3,
    )
    assert shot.n_frames == 33 - round(0.1 * 31) == 30
    side = read_sidecar(shot.write(tmp_path / "phone.mp4"))
    doc = side.document
    assert side.n_frames == shot.n_frames and side.fps == FPS
    assert doc["timing"]["kind"] == "phone" and doc["timing"]["dropped_slots"]
    np.testing.assert_allclose(
        doc["t"], np.asarray(doc["timing"]["slots"]) / FPS, atol=3 * 0.25e-3 + 1e-12
    )
    reader = VideoReader(tmp_path / "phone.mp4")
    times = reader.read_all_times()
    assert len(times) == shot.n_frames
    np.testing.assert_allclose(times, np.asarray(doc["t"]) - doc["t"][0], atol=1e-5)
    reference = np.asarray(
        gyrofit.simulate(gyrofit.preset("cw_top"), np.asarray(doc["t"]), params).ys
    )
    np.testing.assert_allclose(doc["truth"], reference, atol=1e-6)
    k, _, frame = next(iter(reader.frames()))
    assert np.mean(np.abs(frame.astype(float) - shot.plain_frame(0)[0])) < 4.0
    for name in ("clip.gif", "clip"):
        with pytest.raises(gyrofit.InputError, match="only an .mp4 keeps each frame's time"):
            shot.write(tmp_path / name)
    assert sorted(os.listdir(tmp_path)) == ["phone.json", "phone.mp4"]


def test_phone_clock_needs_pyav(tmp_path, params, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "av", None)  # import av fails
    with pytest.raises(gyrofit.InputError, match=r"needs PyAV \(pip install av\)"):
        gr.render_video(
            tmp_path / "clip.mp4",
            gyrofit.preset("cw_top"),
            size=(160, 120),
            t_end=3 / FPS,
            params=params,
            drop_frames=0.1,
        )
    assert os.listdir(tmp_path) == []


# --- command line ---------------------------------------------------------------------------------


def test_cli_render_preset_and_traj(tmp_path, capsys, params):
    out = tmp_path / "top.mp4"
    assert (
        run_cli(
            ["render", "--preset", "cw_top", "--t-end", "1", "--size", "320x240", "--out", str(out)]
        )
        == 0
    )
    doc = json.loads((tmp_path / "top.json").read_text())
    assert doc["view"] == "top" and doc["n_frames"] == 30 and doc["source"] == {"preset": "cw_top"}
    assert "wrote 30 frames" in capsys.readouterr().out

    traj = tmp_path / "traj.csv"
    assert (
        run_cli(
            [
                "simulate",
                "--preset",
                "ccw_front",
                "--t-end",
                "1",
                "--dt",
                "0.03",
                "--out",
                str(traj),
            ]
        )
        == 0
    )
    out = tmp_path / "front.gif"
    assert (
        run_cli(
            [
                "render",
                "--traj",
                str(traj),
                "--view",
                "front",
                "--size",
                "160x120",
                "--fps",
                "30",
                "--markers",
                "tip,ring",
                "--marker-color",
                "tip=0,0,255",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads((tmp_path / "front.json").read_text())
    assert doc["n_frames"] == 30 and set(doc["markers"]) == {"tip", "ring"}
    assert doc["markers"]["tip"]["bgr"] == [0, 0, 255]
    reference = np.asarray(
        gyrofit.simulate(gyrofit.preset("ccw_front"), np.arange(30) / FPS, params).ys
    )
    truth = np.asarray(doc["truth"])
    # quintic Hermite through 0.03 s rows: close, though the nutation is fast at that spacing
    np.testing.assert_allclose(truth[:, :4], reference[:, :4], atol=2e-4)
    np.testing.assert_allclose(truth[:, 4:7], reference[:, 4:7], atol=0.3)
    np.testing.assert_allclose(truth[:, 7], reference[:, 7], rtol=1e-6)
    # exact at the file's rows (frames 0, 9, ... at t = 0, 0.3, ...: rows 0, 10, ...)
    rows = gr.read_trajectory(traj)
    written = np.stack([rows[name] for name in gyrofit.STATE_NAMES], axis=1)
    np.testing.assert_allclose(truth[::9], written[::10][: len(truth[::9])], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--preset", "ccw_top", "--view", "side"], "invalid choice: 'side'"),
        (["--preset", "ccw_top", "--size", "0x480"], "the width must be positive"),
        (["--preset", "ccw_top", "--size", "640x481"], "the height must be even"),
        (["--preset", "ccw_top", "--size", "640"], "is not WIDTHxHEIGHT"),
        (["--preset", "ccw_top", "--fps", "0"], "must be a positive number"),
        (["--preset", "ccw_top", "--fps", "-30"], "must be a positive number"),
        (["--traj", "/nonexistent/traj.csv"], "cannot read trajectory"),
        (["--traj", "BADCSV"], "lacks column(s)"),
        (["--traj", "BACKWARDS"], "does not increase"),
        (["--traj", "SHORT", "--t-end", "5"], "shorter than the 5 s asked for"),
        (["--preset", "ccw_top", "--traj", "BADCSV"], "exactly one of --preset, --ic or --traj"),
        ([], "exactly one of --preset, --ic or --traj"),
        (["--preset", "ccw_top", "--view", "custom"], "needs an azimuth and an elevation"),
        (["--preset", "ccw_top", "--view", "iso", "--distance", "0.01"], "camera is too close"),
        (["--preset", "ccw_top", "--markers", "tip,nose"], "unknown marker 'nose'"),
        (["--preset", "ccw_top", "--marker-color", "tip=1,2"], "is not NAME=B,G,R"),
        (["--preset", "ccw_top", "--seed", "-1"], "must be a non-negative integer"),
    ],
)
def test_cli_render_errors(tmp_path, capsys, args, message):
    inputs = tmp_path / "in"
    inputs.mkdir()
    (inputs / "bad.csv").write_text("t,alpha\n0,1\n")
    header = "t,alpha,beta,gamma,delta,alpha_dot,beta_dot,gamma_dot,delta_dot\n"
    (inputs / "back.csv").write_text(header + "0,0,0.1,0,0,0,0,0,400\n0,0,0.1,0,0,0,0,0,400\n")
    (inputs / "short.csv").write_text(header + "0,0,0.1,0,0,0,0,0,400\n1,0,0.1,0,400,0,0,0,400\n")
    names = {"BADCSV": "bad.csv", "BACKWARDS": "back.csv", "SHORT": "short.csv"}
    args = [str(inputs / names[a]) if a in names else a for a in args]
    out = tmp_path / "out" / "video.mp4"
    out.parent.mkdir()
    code = run_cli(["render", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert os.listdir(out.parent) == []


@pytest.mark.parametrize(
    "target, message",
    [
        ("missing/video.mp4", "does not exist"),
        ("video.avi", "unknown output type '.avi'"),
        ("readonly/video.mp4", "is not writable"),
    ],
)
def test_cli_render_unwritable(tmp_path, capsys, target, message):
    (tmp_path / "readonly").mkdir()
    (tmp_path / "readonly").chmod(0o500)
    try:
        if os.access(tmp_path / "readonly", os.W_OK) and target.startswith("readonly"):
            pytest.skip("running as a user who can write anywhere")
        code = run_cli(["render", "--preset", "ccw_top", "--out", str(tmp_path / target)])
        err = capsys.readouterr().err
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1
        assert sorted(os.listdir(tmp_path)) == ["readonly"]
        assert os.listdir(tmp_path / "readonly") == []
    finally:
        (tmp_path / "readonly").chmod(0o700)


def test_cli_render_shows_its_progress(tmp_path, monkeypatch):
    """At a terminal, the render command shows a bar while it simulates the motion (where a
    first run compiles the simulation, which it names) and then one over the frames."""
    import io
    import sys

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    out = tmp_path / "clip.mp4"
    # a frame rate of its own: a simulation shape no other test has made, so it is compiled here
    args = ["render", "--preset", "cw_top", "--size", "96x72", "--fps", "23", "--t-end", "0.3"]
    assert run_cli([*args, "--out", str(out)]) == 0
    shown = terminal.getvalue()
    assert "render: simulating the motion" in shown
    assert "compiling the simulation (a first run only" in shown
    assert "0/6 [" in shown and "frame/s" in shown


def test_cli_render_handheld_and_phone_clock(tmp_path, capsys):
    from gyrofit.recording import read_sidecar

    out = tmp_path / "walk.mp4"
    args = ["render", "--preset", "cw_top", "--size", "160x120", "--out", str(out)]
    walk = ["--camera-path", "walk-around", "--walk-deg", "15", "--path-seed", "4"]
    assert run_cli([*args, *walk, "--fps", "60", "--t-end", "0.5"]) == 0
    assert "walk-around camera" in capsys.readouterr().out
    side = read_sidecar(tmp_path / "walk.json")
    assert side.fps == 60.0 and side.n_frames == 30 and side.frame_cameras.R.shape == (30, 3, 3)
    path = side.document["camera_path"]
    assert (path["kind"], path["seed"], path["walk_deg"]) == ("walk-around", 4, 15.0)
    assert path["turn_rms_deg"] == 0.9 and path["shift_rms_mm"] == 2.4
    np.testing.assert_allclose(side.document["t"], np.arange(30) / 60.0, atol=1e-12)

    pytest.importorskip("av")
    from gyrofit.vision._video_reader import VideoReader

    out = tmp_path / "phone.mp4"
    phone = ["--drop-frames", "0.1", "--frame-jitter", "0.25", "--t-end", "1.1"]
    assert run_cli([*args[:-1], str(out), *phone, "--camera-path", "elbows"]) == 0
    assert "3 frames dropped" in capsys.readouterr().out
    side = read_sidecar(tmp_path / "phone.json")
    timing = side.document["timing"]
    assert side.n_frames == 30 and len(timing["dropped_slots"]) == 3
    assert timing["jitter_s"] == 0.25e-3 and side.frame_cameras.t.shape == (30, 3)
    times = VideoReader(out).read_all_times()
    np.testing.assert_allclose(times, np.asarray(side.document["t"]), atol=1e-5)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--camera-path", "wobble"], "invalid choice: 'wobble'"),
        (["--walk-deg", "20"], "--walk-deg applies to --camera-path walk-around only"),
        (["--camera-path", "elbows", "--walk-deg", "20"], "--walk-deg applies to --camera-path"),
        (["--path-seed", "3"], "--path-seed applies to a moving --camera-path"),
        (["--camera-path", "elbows", "--path-seed", "-2"], "must be a non-negative integer"),
        (["--camera-path", "walk-around", "--walk-deg", "400"], "a finite number in -180..180"),
        (["--drop-frames", "0.7"], "the dropped fraction must be at most 0.5"),
        (["--drop-frames", "-0.1"], "must be a non-negative number"),
        (["--frame-jitter", "10"], "the frame time jitter 10 ms is too large at 30 fps"),
        (["--drop-frames", "0.03", "GIF"], "only an .mp4 keeps each frame's time"),
        (["--frame-jitter", "0.2", "FOLDER"], "only an .mp4 keeps each frame's time"),
    ],
)
def test_cli_render_handheld_errors(tmp_path, capsys, monkeypatch, args, message):
    import sys

    # without PyAV, as after a plain install: a wrong value is still named as such
    monkeypatch.setitem(sys.modules, "av", None)
    outputs = {"GIF": "video.gif", "FOLDER": "frames"}
    name = next((outputs[a] for a in args if a in outputs), "video.mp4")
    args = [a for a in args if a not in outputs]
    out = tmp_path / "out" / name
    out.parent.mkdir()
    code = run_cli(["render", "--preset", "ccw_top", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert os.listdir(out.parent) == []


# --- the shipped recordings -----------------------------------------------------------------------


def test_shipped_recordings(params):
    """data/videos: the study's four rows in their views, 7 s at 30 fps, recording preset,
    <= 2 MB."""
    from gyrofit._runtime.data import data_path

    ts = np.arange(210) / 30.0
    for name in gyrofit.PRESET_NAMES:
        video, side = data_path(f"videos/{name}.mp4"), data_path(f"videos/{name}.json")
        assert video.stat().st_size <= 2_000_000
        doc = json.loads(side.read_text())
        assert doc["view"] == gyrofit.preset_view(name) and doc["fps"] == 30.0
        assert doc["n_frames"] == len(doc["truth"]) == 210 and (doc["width"], doc["height"]) == (
            640,
            480,
        )
        assert doc["recording"]["settings"] == gr.RECORDING.as_dict()
        capture = cv2.VideoCapture(str(video))
        count = 0
        while capture.grab():
            count += 1
        capture.release()
        assert count == 210
        # the shot simulated on its sub-frame grid: equal to within the solver's dense output
        reference = np.asarray(gyrofit.simulate(gyrofit.preset(name), ts, params).ys)
        np.testing.assert_allclose(doc["truth"], reference, atol=1e-6)


@pytest.mark.parametrize(
    "name, tilt_range", [("handheld_top", (0.0, 10.0)), ("handheld_oblique", (45.0, 55.0))]
)
def test_handheld_test_recordings(name, tilt_range):
    """tests/data's hand-held recordings (tests/data/README.md): free-hand, 4 s at 30 fps,
    640x480, the recording preset, each with its sidecar under 1 MB; every frame's markers where
    its frame camera projects them."""
    from gyrofit.markers import marker_position
    from gyrofit.recording import read_sidecar

    folder = pathlib.Path(__file__).parent / "data"
    video, side_path = folder / f"{name}.mp4", folder / f"{name}.json"
    assert video.stat().st_size + side_path.stat().st_size < 1_000_000
    side = read_sidecar(side_path)
    doc = side.document
    assert (side.fps, side.n_frames, side.width, side.height) == (30.0, 120, 640, 480)
    assert (
        doc["recording"]["settings"]
        == gr.RECORDING.replace(jitter_px=0.0, jitter_deg=0.0).as_dict()
    )
    assert doc["camera_path"]["kind"] == "free-hand" and side.truth.shape == (120, 8)
    cameras = side.frame_cameras
    assert cameras.R.shape == (120, 3, 3)
    np.testing.assert_array_equal(cameras.R[0], side.camera.R)
    tilt = np.degrees(np.arccos(-cameras.R[:, 2, 2]))
    assert tilt_range[0] <= tilt.min() and tilt.max() <= tilt_range[1]
    capture = cv2.VideoCapture(str(video))
    k = 0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        if k % 20 == 0:
            tip = side.markers["tip"]
            world = marker_position(tip, *side.truth[k, :3])
            projected = project_points(cameras, world)[k]
            centroid, area = blob(frame, tip.bgr)
            assert area > 20 and np.linalg.norm(centroid - projected) < 1.5, (name, k)
        k += 1
    capture.release()
    assert k == 120
