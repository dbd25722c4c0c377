"""The camera's path from the static scene (gyrofit.vision._camera_path), on synthetic pictures: a
textured table filmed by a camera that turns and moves by known amounts (each frame the reference
picture warped by the table's plane-induced homography), with a moving blob standing in for the
toy."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from gyrofit.camera import Camera, along_path, intrinsics, look_at, project_points
from gyrofit.model._rotation import rotation_vector_matrix
from gyrofit.vision import MarkerTrack
from gyrofit.vision._camera_path import (
    scene_motion,
    solve_path,
    steady_by_homography,
    table_normal,
    toy_region,
    track_scene,
)

W, H = 640, 360
N = 24
TABLE = 0.05  # the table's height below the pivot, m


def _texture(seed: int) -> np.ndarray:
    """A wood-like grey texture: noise blurred at two scales, full contrast."""
    rng = np.random.default_rng(seed)
    fine = cv2.GaussianBlur(rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), 1.5)
    coarse = cv2.GaussianBlur(rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), 6.0)
    image = 3.0 * fine + 8.0 * coarse
    image = (image - image.mean()) / image.std()
    return np.clip(128 + 40 * image, 0, 255).astype(np.float32)


def _camera(tilt_deg: float) -> Camera:
    """A camera 30 cm from the pivot, ``tilt_deg`` from looking straight down."""
    t = math.radians(tilt_deg)
    position = (0.0, -0.3 * math.sin(t), 0.3 * math.cos(t))
    return look_at(position, (0.0, 0.0, 0.0), 0.9 * W, W, H)


def _motion(turn_deg: float, shift_mm: float, seed: int = 1):
    """Smooth random relative motions (a hand's drift and an 10 Hz tremor), frame 0 still."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) / 30.0
    phases = rng.uniform(0, 2 * math.pi, (2, 3))
    slow = np.sin(2 * math.pi * 0.7 * t[:, None] + phases[0]) - np.sin(phases[0])
    tremor = 0.3 * (np.sin(2 * math.pi * 10 * t[:, None] + phases[1]) - np.sin(phases[1]))
    wander = slow + tremor
    rotations = rotation_vector_matrix(math.radians(turn_deg) * wander * [1.0, 0.8, 0.3])
    translations = 1e-3 * shift_mm * wander[:, ::-1] * [1.0, 0.7, 0.4]
    return rotations, translations


def _film(camera: Camera, rotations, translations, toy_centre, seed: int = 2):
    """The reference picture of the table (at TABLE below O) warped into each frame's camera,
    with a bright blob circling inside the toy's disc and sensor noise."""
    rng = np.random.default_rng(seed)
    table = _texture(seed)
    K = np.asarray(camera.K)
    normal = table_normal(camera)
    distance = float(normal @ camera.t) + TABLE
    frames = []
    for k in range(N):
        Hk = K @ (rotations[k] + np.outer(translations[k] / distance, normal)) @ np.linalg.inv(K)
        image = cv2.warpPerspective(table, Hk, (W, H), flags=cv2.INTER_CUBIC)
        angle = 2 * math.pi * k / 12
        blob = toy_centre + 40 * np.array([math.cos(angle), math.sin(angle)])
        cv2.circle(image, (int(blob[0]), int(blob[1])), 25, 250.0, -1)
        image += rng.normal(0, 1.5, image.shape).astype(np.float32)
        frames.append(np.clip(image, 0, 255).astype(np.uint8))
    return frames


def _toy_tracks(centre, turn=2 * math.pi):
    """Marker tracks round the toy's centre (what toy_region reads), turning ``turn`` rad in
    12 frames."""
    angles = turn * np.arange(N) / 12
    ring = centre + 60 * np.stack([np.cos(angles), np.sin(angles)], 1)
    tip = centre + 30 * np.stack([np.sin(angles), np.cos(angles)], 1)
    area = np.full(N, 50.0)
    valid = np.ones(N, bool)
    return {
        "tip": MarkerTrack(name="tip", xy=tip, area=area, valid=valid),
        "ring": MarkerTrack(name="ring", xy=ring, area=area, valid=valid),
    }


@pytest.mark.parametrize("tilt_deg", [5.0, 50.0])
def test_path_of_a_moving_camera(tilt_deg):
    """A camera that turns by up to ~1.5 deg and moves by millimetres is posed in every frame: its
    rotations within 0.03 deg, its translations (over the table's distance) within 3% of their
    range, the pivot's and the tip's pixels through the frames' cameras within 0.2 px; the
    motion is found, and the toy's blob is never taken for the table."""
    camera = _camera(tilt_deg)
    rotations, translations = _motion(1.0, 3.0)
    centre = np.asarray(camera.pivot_px)
    frames = _film(camera, rotations, translations, centre)
    toy = toy_region(_toy_tracks(centre), W, H)
    assert toy[int(centre[1]), int(centre[0])] and not toy[5, 5]
    tracks = track_scene(enumerate(frames), toy, N)
    assert tracks.reference == 0 and tracks.tracked.all()
    motion = scene_motion(tracks)
    assert motion["moving"] and motion["peak_px"] > 5.0
    path = solve_path(tracks, camera)
    assert path.posed.all()
    turn_error = [
        math.degrees(
            math.acos(np.clip((np.trace(path.rotations[k] @ rotations[k].T) - 1) / 2, -1, 1))
        )
        for k in range(N)
    ]
    assert max(turn_error) < 0.03
    distance = path.distance(camera, TABLE)
    spread = np.ptp(translations, axis=0).max()
    assert np.abs(path.directions * distance - translations).max() < 0.03 * spread
    estimated = path.cameras(camera, TABLE)
    true = along_path(camera, rotations, translations)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.04]])
    for point in points:
        error = project_points(estimated, point[None], broadcast=True)
        error -= project_points(true, point[None], broadcast=True)
        assert np.abs(error).max() < 0.2
    # The homography alone takes the pivot (above the table) to the reference frame only up to
    # the parallax of the translation.
    seen = project_points(true, np.zeros((N, 3)), broadcast=True)
    back = steady_by_homography(tracks, seen)
    assert np.abs(back - centre).max() < 3.0


def test_a_still_camera_has_no_path():
    """Frames that differ by sensor noise alone (and the toy) show no motion."""
    camera = _camera(10.0)
    still = np.broadcast_to(np.eye(3), (N, 3, 3)), np.zeros((N, 3))
    centre = np.asarray(camera.pivot_px)
    frames = _film(camera, *still, centre)
    toy = toy_region(_toy_tracks(centre), W, H)
    motion = scene_motion(track_scene(enumerate(frames), toy, N))
    assert not motion["moving"] and motion["peak_px"] < 0.2


def test_the_toy_over_part_of_a_turn_is_all_of_the_toy():
    """A clip that sees the ring marker over a quarter turn: the toy's region is the whole
    circle the ring traces about the pivot, not a disc about the arc it was seen on (where the
    rest of the spinning toy would be taken for the table, and the camera for moving)."""
    centre = np.array([W / 2, H / 2])
    angles = np.linspace(0, 2 * math.pi, 72, endpoint=False)
    circle = centre + 60 * np.stack([np.cos(angles), np.sin(angles)], 1)
    for turn in (0.25 * math.pi, 2 * math.pi):  # over the 24 frames: a quarter turn, two turns
        toy = toy_region(_toy_tracks(centre, turn), W, H)
        assert toy[int(centre[1]), int(centre[0])], turn
        assert all(toy[int(v), int(u)] for u, v in circle), turn
        assert not toy[5, 5]


def test_camera_per_frame_projection():
    """along_path's cameras project each frame's points as that frame's camera alone does, on
    NumPy arrays; pixel_rays of a camera per frame start at each frame's centre."""
    from gyrofit.camera import camera_of_frame, pixel_rays, relative_path

    camera = _camera(30.0)
    rotations, translations = _motion(2.0, 4.0)
    frames = along_path(camera, rotations, translations)
    points = np.random.default_rng(0).normal(0, 0.03, (N, 3))
    together = project_points(frames, points, broadcast=True)
    for k in (0, 7, N - 1):
        alone = project_points(camera_of_frame(frames, k), points[k])
        np.testing.assert_allclose(together[k], alone, rtol=0, atol=1e-9)
    origin, directions = pixel_rays(frames, together)
    for k in (3, 11):
        np.testing.assert_allclose(origin[k], camera_of_frame(frames, k).center, atol=1e-12)
        to_point = points[k] - origin[k]
        np.testing.assert_allclose(directions[k], to_point / np.linalg.norm(to_point), atol=1e-9)
    back = relative_path(camera, frames)
    np.testing.assert_allclose(back[0], rotations, atol=1e-12)
    np.testing.assert_allclose(back[1], translations, atol=1e-12)
    assert intrinsics(100.0, W, H)[0, 0] == 100.0
