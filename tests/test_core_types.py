"""The core types both render and vision use: rotations, cameras, markers, the sidecar."""

import dataclasses
import json
import math

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gyrofit
from gyrofit.camera import (
    Camera,
    camera_from_dict,
    distort,
    intrinsics,
    look_at,
    moved_camera,
    normalized_coordinates,
    orbit_camera,
    pixel_rays,
    project_points,
    read_camera,
    stack_cameras,
)
from gyrofit.markers import default_markers, marker_position, tip_length
from gyrofit.model import _rotation as rot
from gyrofit.recording import read_sidecar, sidecar_from_dict, sidecar_path, write_sidecar


def test_rotations_agree_in_numpy_and_jax():
    rng = np.random.default_rng(0)
    a, b, g = rng.uniform(-3, 3, (3, 7))
    np_matrix = rot.frame_matrix(a, b, g)
    jax_matrix = rot.frame_matrix(jnp.asarray(a), jnp.asarray(b), jnp.asarray(g))
    assert isinstance(np_matrix, np.ndarray) and isinstance(jax_matrix, jax.Array)
    assert np_matrix.shape == (7, 3, 3)
    np.testing.assert_allclose(np_matrix, np.asarray(jax_matrix), atol=1e-14)
    # The quaternion of the same Euler angles gives the same matrix; its rows and columns too.
    q = rot.quat_from_euler(a, b, g)
    np.testing.assert_allclose(rot.quat_to_matrix(q), np_matrix, atol=1e-13)
    np.testing.assert_allclose(rot.quat_vertical(q), np_matrix[:, 2, :], atol=1e-13)
    np.testing.assert_allclose(rot.quat_axis(q), np_matrix[:, :, 2], atol=1e-13)
    # Products: composing quaternions composes matrices; the rate q (0, w) / 2 is that product.
    p = rot.quat_from_euler(g, a, b)
    np.testing.assert_allclose(
        rot.quat_to_matrix(rot.quat_multiply(q, p)), np_matrix @ rot.quat_to_matrix(p), atol=1e-13
    )
    omega = rng.normal(size=(7, 3))
    pure = np.concatenate([np.zeros((7, 1)), omega], axis=1)
    np.testing.assert_array_equal(rot.quat_rate(q, omega), 0.5 * rot.quat_multiply(q, pure))
    np.testing.assert_array_equal(
        np.asarray(rot.quat_rate(jnp.asarray(q), jnp.asarray(omega))), rot.quat_rate(q, omega)
    )
    # The axis and its angles are inverses (beta in (0, pi)).
    alpha, beta = rot.axis_angles(rot.axis_direction(a, np.abs(b)))
    np.testing.assert_allclose(rot.wrap_angle(alpha - a), 0.0, atol=1e-12)
    np.testing.assert_allclose(beta, np.abs(b), atol=1e-12)
    # Rotations are orthonormal and proper.
    for m in (rot.rot_x(0.3), rot.rot_y(-1.1), rot.rot_z(2.0)):
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(m) == pytest.approx(1.0)


def test_rotation_vectors_are_opencvs_in_numpy_and_jax():
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.normal(size=(6, 3)), [[0.0, 0.0, 0.0], [1e-10, -2e-10, 0.0]]])
    w = rng.normal(size=(8, 3))
    for skew in (rot.skew(v), np.asarray(rot.skew(jnp.asarray(v)))):
        np.testing.assert_allclose(skew @ w[..., None], np.cross(v, w)[..., None], atol=1e-15)
    matrices = rot.rotation_vector_matrix(v)
    assert matrices.shape == (8, 3, 3)
    for vector, matrix in zip(v, matrices, strict=True):
        np.testing.assert_allclose(matrix, cv2.Rodrigues(vector)[0], atol=1e-14)
    jax_matrices = rot.rotation_vector_matrix(jnp.asarray(v))
    assert isinstance(jax_matrices, jax.Array)
    np.testing.assert_allclose(np.asarray(jax_matrices), matrices, atol=1e-14)


def test_projection_equals_opencv_with_a_lens():
    camera = orbit_camera(-30.0, 35.0, 0.4, 900.0, 640, 480, target=(0.0, 0.0, 0.03))
    camera = camera.replace(dist=np.array([-0.12, 0.03, 1e-3, -5e-4, 0.01]))
    points = np.random.default_rng(1).uniform(-0.05, 0.05, (50, 3)) + [0, 0, 0.04]
    rvec, _ = cv2.Rodrigues(camera.R)
    expected, _ = cv2.projectPoints(points, rvec, camera.t, camera.K, camera.dist)
    np.testing.assert_allclose(project_points(camera, points), expected[:, 0], atol=1e-9)
    # The same through JAX (the pixel-space fit differentiates it).
    jax_camera = jax.tree_util.tree_map(jnp.asarray, camera)
    np.testing.assert_allclose(
        np.asarray(project_points(jax_camera, jnp.asarray(points))), expected[:, 0], atol=1e-9
    )
    # Rays back through those pixels pass through the points (the lens undone).
    origin, directions = pixel_rays(camera, expected[:, 0])
    to_points = points - origin
    along = np.sum(to_points * directions, axis=1, keepdims=True)
    np.testing.assert_allclose(to_points - along * directions, 0.0, atol=1e-9)
    xy = np.random.default_rng(2).uniform(-0.3, 0.3, (20, 2))
    uv = distort(camera.dist, xy) * camera.focal_px + camera.K[:2, 2]
    np.testing.assert_allclose(normalized_coordinates(camera, uv), xy, atol=1e-10)


def test_stacked_cameras_project_as_each_alone():
    # The calibration's forward differences project every moved camera together, stacked:
    # the pixels of each camera alone, lens distortion and points behind it
    rng = np.random.default_rng(3)
    cameras = []
    for i in range(4):
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        K = np.array([[600.0 + 10 * i, 0.5, 320.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])
        dist = np.array([-0.1 * i, 0.01, 0.001, -0.002, 0.0])
        cameras.append(
            Camera(K=K, R=R, t=np.array([0.01, -0.02, 0.3]), dist=dist, width=640, height=480)
        )
    points = rng.normal(scale=0.1, size=(5, 7, 3))
    points[0, 0] = -5.0 * cameras[0].R[2]  # 5 m behind the first camera
    stacked = project_points(stack_cameras(cameras), points)
    assert stacked.shape == (4, 5, 7, 2)
    for camera, pixels in zip(cameras, stacked, strict=True):
        np.testing.assert_allclose(pixels, project_points(camera, points), rtol=1e-12, atol=1e-9)
    assert np.isnan(stacked).any()  # (some points lie behind some cameras: no pixel)
    # in JAX too, and for a single point
    jax_cameras = jax.tree_util.tree_map(jnp.asarray, stack_cameras(cameras))
    np.testing.assert_allclose(
        np.asarray(project_points(jax_cameras, jnp.asarray(points))), stacked, rtol=1e-12
    )
    np.testing.assert_allclose(
        project_points(stack_cameras(cameras), points[1, 2]), stacked[:, 1, 2], rtol=1e-12
    )


def test_a_camera_moves_by_its_unknowns_in_numpy_and_jax():
    # zoom (fx, fy), tilt of the world (R Rx(a) Ry(b)), shift of O, k1: nothing else changes
    start = look_at([0.3, -0.4, 0.25], [0.0, 0.0, 0.03], 900.0, 640, 480, view="iso")
    start = start.replace(K=start.K + [[0.0, 0.5, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 0.0]])
    moves = dict(zoom=1.1, tilt=(0.02, -0.03), shift=np.array([0.001, -0.002, 0.01]), k1=-0.05)
    moved = moved_camera(start, **moves)
    assert (moved.width, moved.height, moved.view) == (640, 480, "iso")
    np.testing.assert_array_equal(moved.K[:, 2], start.K[:, 2])  # the principal point stays
    np.testing.assert_array_equal(moved.K[0, 1], start.K[0, 1])
    np.testing.assert_allclose(np.diag(moved.K)[:2], 1.1 * np.diag(start.K)[:2], rtol=1e-15)
    np.testing.assert_allclose(moved.R, start.R @ rot.rot_x(0.02) @ rot.rot_y(-0.03), rtol=1e-15)
    np.testing.assert_allclose(moved.t, start.t + moves["shift"], rtol=1e-15)
    np.testing.assert_array_equal(moved.dist, [-0.05, 0.0, 0.0, 0.0, 0.0])
    unmoved = moved_camera(start)  # nothing given: the start itself
    for name in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(unmoved, name), getattr(start, name))
    jax_start = jax.tree_util.tree_map(jnp.asarray, start)
    jax_moves = {k: jax.tree_util.tree_map(jnp.asarray, v) for k, v in moves.items()}
    jax_moved = moved_camera(jax_start, **jax_moves)
    for name in ("K", "R", "t", "dist"):
        assert isinstance(getattr(jax_moved, name), jax.Array)
        np.testing.assert_allclose(getattr(jax_moved, name), getattr(moved, name), rtol=1e-14)


def test_look_at_puts_the_target_at_the_centre():
    camera = look_at((0.05, -0.1, 0.25), (0.01, 0.02, 0.0), 800.0, 640, 480)
    np.testing.assert_allclose(project_points(camera, np.array([0.01, 0.02, 0.0])), [319.5, 239.5])
    # Image right is horizontal; the optical axis points at the target.
    assert abs(camera.R[0] @ np.array([0.0, 0.0, 1.0])) < 1e-12
    direction = np.array([0.01, 0.02, 0.0]) - camera.center
    np.testing.assert_allclose(camera.optical_axis, direction / np.linalg.norm(direction))
    tilt = math.degrees(math.atan2(math.hypot(0.04, 0.12), 0.25))
    assert camera.tilt_from_vertical_deg == pytest.approx(tilt)
    # A roll turns the picture about the centre, clockwise on screen.
    rolled = look_at((0.05, -0.1, 0.25), (0.01, 0.02, 0.0), 800.0, 640, 480, roll_deg=30.0)
    point = np.array([0.03, 0.02, 0.0])
    a = project_points(camera, point) - [319.5, 239.5]
    b = project_points(rolled, point) - [319.5, 239.5]
    assert np.linalg.norm(a) == pytest.approx(np.linalg.norm(b), rel=1e-9)
    turn = math.degrees(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))
    assert turn == pytest.approx(30.0)  # image y points down: positive is clockwise
    with pytest.raises(gyrofit.InputError, match="must differ"):
        look_at((0, 0, 0.1), (0, 0, 0.1), 800.0, 640, 480)


def test_camera_file_is_checked(tmp_path):
    good = Camera(
        K=intrinsics(700.0, 640, 480),
        R=np.eye(3),
        t=np.array([0, 0, 0.3]),
        dist=np.zeros(5),
        width=640,
        height=480,
        view="custom",
    )
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(good.as_dict()))
    back = read_camera(path)
    assert back.width == 640 and back.focal_px == 700.0
    with pytest.raises(gyrofit.InputError, match="640x480 image, the video is 1280x720"):
        read_camera(path, 1280, 720)
    bad = {**good.as_dict(), "R": (2 * np.eye(3)).tolist()}
    with pytest.raises(gyrofit.InputError, match="not a rotation"):
        camera_from_dict(bad)
    with pytest.raises(gyrofit.InputError, match="missing camera key 't'"):
        camera_from_dict({"K": good.as_dict()["K"], "R": np.eye(3).tolist()}, 640, 480)


def test_markers_and_their_positions(params):
    markers = default_markers(params)
    assert tip_length(markers) == pytest.approx(float(params.geometry.h_rod))
    alpha, beta, gamma, delta = 0.4, 0.1, -1.2, 2.0
    frame = rot.frame_matrix(alpha, beta, gamma)
    np.testing.assert_allclose(
        marker_position(markers["ring"], alpha, beta, gamma), frame @ markers["ring"].position_m
    )
    rotor = frame @ rot.rot_z(delta)
    np.testing.assert_allclose(
        marker_position(markers["rim"], alpha, beta, gamma, delta),
        rotor @ markers["rim"].position_m,
    )
    tilted = dataclasses.replace(markers["tip"], position_m=np.array([0.01, 0.0, 0.08]))
    with pytest.raises(gyrofit.InputError, match="axis"):
        tip_length({"tip": tilted})


def test_sidecar_is_read_and_checked(tmp_path):
    from gyrofit._runtime.data import data_path

    side = read_sidecar(sidecar_path(data_path("videos/ccw_top.mp4")))
    assert side.view == "top" and side.camera.width == 640 and set(side.markers) >= {"tip", "ring"}
    assert side.exposure_s == pytest.approx(0.5 / 30.0)
    assert side.truth.shape == (side.n_frames, 8) and side.shake.shape == (side.n_frames, 3)
    doc = dict(side.document)
    del doc["camera"]
    with pytest.raises(gyrofit.InputError, match="no 'camera'"):
        sidecar_from_dict(doc, "sidecar x")
    doc = {**side.document, "fps": -1}
    with pytest.raises(gyrofit.InputError, match="fps must be a positive number"):
        sidecar_from_dict(doc, "sidecar x")


def test_sidecar_frame_cameras_round_trip(tmp_path):
    """A moving camera's per-frame cameras: written under frame_cameras as K, R, t, dist lists,
    read back as stacked cameras, checked frame by frame; absent for a still camera."""
    from gyrofit._runtime.data import data_path

    still = read_sidecar(sidecar_path(data_path("videos/ccw_top.mp4")))
    assert still.frame_cameras is None and "frame_cameras" not in still.document
    n = still.n_frames
    base = still.camera
    cameras = stack_cameras(
        [
            moved_camera(base, tilt=(0.002 * np.sin(k / 9), -0.001 * k / n), shift=[0, 1e-4 * k, 0])
            for k in range(n)
        ]
    )
    cameras = cameras.replace(dist=np.tile([-0.01, 0.001, 0.0, 0.0, 0.0], (n, 1)))
    doc = {
        **still.document,
        "frame_cameras": {
            key: np.asarray(getattr(cameras, key)).tolist() for key in ("K", "R", "t", "dist")
        },
    }
    path = tmp_path / "moving.json"
    write_sidecar(path, doc)
    assert set(json.loads(path.read_text())["frame_cameras"]) == {"K", "R", "t", "dist"}
    back = read_sidecar(path).frame_cameras
    assert (back.width, back.height, back.view) == (base.width, base.height, base.view)
    assert back.K.shape == (n, 3, 3) and back.R.shape == (n, 3, 3)
    assert back.t.shape == (n, 3) and back.dist.shape == (n, 5)
    for key in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(back, key), getattr(cameras, key))
    np.testing.assert_allclose(
        project_points(back, np.zeros(3)), project_points(cameras, np.zeros(3)), rtol=0
    )
    # the lens's coefficients may be given as OpenCV's 4 (k3 = 0), or left out
    four = {**doc["frame_cameras"], "dist": [d[:4] for d in doc["frame_cameras"]["dist"]]}
    assert sidecar_from_dict({**doc, "frame_cameras": four}).frame_cameras.dist.shape == (n, 5)
    none = {k: v for k, v in doc["frame_cameras"].items() if k != "dist"}
    assert not np.any(sidecar_from_dict({**doc, "frame_cameras": none}).frame_cameras.dist)

    def broken(key, k, value):
        column = list(doc["frame_cameras"][key])
        column[k] = value
        return {**doc, "frame_cameras": {**doc["frame_cameras"], key: column}}

    bad_R = (2 * np.eye(3)).tolist()
    for changed, message in (
        (broken("R", 3, bad_R), r"frame_cameras\[3\]: camera R is not a rotation matrix"),
        (broken("t", 5, [0.0, np.nan, 0.3]), r"frame_cameras\[5\]: camera t must be 3 finite"),
        (broken("K", 0, [[1.0, 0.0], [0.0, 1.0]]), r"frame_cameras\[0\]: camera K must be 3x3"),
        (
            {**doc, "frame_cameras": {**doc["frame_cameras"], "R": doc["frame_cameras"]["R"][:-1]}},
            rf"frame_cameras R must be a list of one entry per frame \({n}\), got {n - 1}",
        ),
        (
            {**doc, "frame_cameras": {k: v for k, v in doc["frame_cameras"].items() if k != "t"}},
            "frame_cameras t must be a list of one entry per frame",
        ),
        ({**doc, "frame_cameras": [1, 2]}, "frame_cameras must be an object"),
    ):
        with pytest.raises(gyrofit.InputError, match=message):
            sidecar_from_dict(changed, "sidecar x")
        with pytest.raises(gyrofit.InputError, match=message):
            write_sidecar(tmp_path / "bad.json", changed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["moving.json"]
