"""Self-calibration: the camera from the video alone, on pictures gyrofit did not draw and on
gyrofit's own renders from cameras that are not aimed at the pivot; the pixel-space fit."""

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from conftest import fresh_env

import gyrofit
import gyrofit.render as gr
import gyrofit.vision as gv
from gyrofit import fit as gf
from gyrofit.camera import camera_from_dict, moved_camera
from gyrofit.cli import main
from gyrofit.fit._adequacy import MAX_HALVES_Z
from gyrofit.model._rotation import wrap_angle

DATA = pathlib.Path(__file__).resolve().parent / "data"
# An independent recording: MuJoCo's physics and OpenGL renderer (experiments/
# mujoco_recordings.py), a brass and chrome toy on a wooden table, shadows, 1/60 s shutter, noise,
# mp4. The camera is 6 deg off vertical, turned 30 deg, the pivot 60 px from the image centre.
MUJOCO_CLIP = DATA / "mujoco_top_tilted.mp4"


def errors(obs, truth):
    """alpha RMS after the constant offset (the camera's unknown turn), beta RMS; degrees."""
    d = wrap_angle(obs.alpha - truth[:, 0])
    ok = np.isfinite(d)
    offset = np.angle(np.mean(np.exp(1j * d[ok])))
    alpha = math.degrees(np.sqrt(np.mean(wrap_angle(d[ok] - offset) ** 2)))
    beta = math.degrees(np.sqrt(np.nanmean((obs.beta - truth[:, 1]) ** 2)))
    return alpha, beta, math.degrees(offset)


@pytest.fixture(scope="module")
def mujoco():
    doc = json.loads(MUJOCO_CLIP.with_suffix("").with_suffix(".truth.json").read_text())
    camera = camera_from_dict(doc["camera"], doc["width"], doc["height"])
    return doc, camera, np.asarray(doc["truth"], float)


def test_the_verdict_does_not_hang_on_xlas_rounding(tmp_path):
    """Under XLA's default fusion emitters (a notebook's, where the command compiles with the
    loop emitters) the fit's numbers differ in their last digits, and where the cost's rounding
    hides a half's last decrease, that half must still end at its answer: a half that reads as
    not fitted would leave the fit unchecked (exit 4). The fit is checked and trusted."""
    out = tmp_path / "fit"
    done = subprocess.run(
        [sys.executable, "-m", "gyrofit", "fit", str(MUJOCO_CLIP), "--out", str(out)],
        env=fresh_env(XLA_FLAGS="--xla_cpu_use_fusion_emitters=true"),
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    adequacy = json.loads((out / "fit.json").read_text())["adequacy"]
    assert adequacy["checked"] and not adequacy["untrusted"]


def test_independent_recording_calibrates_itself(mujoco, tmp_path):
    doc, true, truth = mujoco
    out = tmp_path / "obs.csv"
    assert main(["extract", str(MUJOCO_CLIP), "--out", str(out)]) == 0
    obs = gv.extract(MUJOCO_CLIP, progress=False)
    assert obs.metadata["calibration"] == "self-calibrated"
    assert obs.metadata["calibration_details"]["converged"]
    assert "warning" not in obs.metadata["calibration_details"]
    alpha, beta, offset = errors(obs, truth)
    assert alpha <= 0.5 and beta <= 0.3, (alpha, beta)
    assert offset == pytest.approx(-doc["camera_pose"]["turn_deg"], abs=2.0)
    camera = obs.camera
    assert camera.focal_px == pytest.approx(true.focal_px, rel=0.03)
    assert abs(camera.tilt_from_vertical_deg - true.tilt_from_vertical_deg) <= 0.5
    np.testing.assert_allclose(camera.pivot_px, true.pivot_px, atol=2.0)
    # The camera file written beside the CSV is reusable as --camera: the same angles back.
    camera_file = tmp_path / "obs.camera.json"
    assert json.loads(camera_file.read_text())["source"] == "self-calibrated"
    again = gv.extract(MUJOCO_CLIP, camera=camera_file, progress=False)
    np.testing.assert_allclose(again.alpha, obs.alpha, atol=0.01)


@pytest.fixture(scope="module")
def oblique(tmp_path_factory):
    # gyrofit's renderer, but from a camera a person would hold: oblique, rolled, off-centre,
    # a dim room, glossy stickers; both spins' kinds of motion are covered elsewhere.
    truth = np.array([0.6, math.radians(7.0), 0.2, 0.0, 0.0, 0.0, -3.0, 380.0])
    path = tmp_path_factory.mktemp("oblique") / "clip.mp4"
    shot = gr.make_shot(
        truth,
        camera_preset="handheld-oblique",
        lighting="dim",
        glossy_markers=True,
        t_end=3.0,
        recording=gr.RECORDING.replace(max_subframes=8),
        seed=5,
    )
    shot.write(path)
    (path.with_suffix(".json")).unlink()  # no sidecar: the camera must come from the video
    return path, shot


def test_with_the_push_free_the_time_shift_is_held(oblique, params):
    # The whole seen state free, a shift of the frames' times is another start: fitted beside it
    # the problem is singular (every error bar infinite), so it is held, its spread in the bars.
    path, _ = oblique
    obs = gv.extract(path, progress=False)
    result = gf.fit(obs, params, fit_names=gf.DEFAULT_FIT + ("alpha_dot", "beta_dot"),
                    progress=False)  # fmt: skip
    assert result.shutter.time_shift_sd_s > 0  # the timestamps are unknown ...
    assert "time_shift" not in result.nuisance  # ... and held
    assert result.converged and result.trusted, (result.reason, result.untrusted)
    assert result.uncertainty.stderr_systematic["timestamps"]["beta"] > 0
    assert all(np.isfinite(list(result.stderr.values())))
    # the camera refined with the motion against the camera as calibrated: the bars widened
    # exactly where the two differ beyond the noise
    camera = result.adequacy.camera
    assert set(camera) == set(result.names)
    assert result.adequacy.camera_widened == any(
        abs(c["z"]) > MAX_HALVES_Z for c in camera.values()
    )
    assert ("camera" in result.uncertainty.stderr_systematic) == result.adequacy.camera_widened


def test_a_camera_calibrated_off_the_vertical_widens_the_bars(oblique, params):
    # The calibration tilted by 0.6 deg: the dynamics, which know where down is, tilt the
    # refined camera back; held where it was calibrated, the fit's tilt follows the camera's.
    path, shot = oblique
    obs = gv.extract(path, progress=False)
    tilted = obs.replace(camera=moved_camera(obs.camera, tilt=(0.01, 0.0)))
    result = gf.fit(tilted, params, fit_names=gf.DEFAULT_FIT + ("alpha_dot", "beta_dot"),
                    progress=False)  # fmt: skip
    assert result.converged and result.trusted, (result.reason, result.untrusted)
    beta = result.adequacy.camera["beta"]
    assert result.adequacy.camera_widened and abs(beta["z"]) > 2 * MAX_HALVES_Z
    beta0 = shot.truth[0, 1]  # (the truth at the first frame, the release)
    assert abs(beta["calibrated"] - beta0) > abs(beta["refined"] - beta0)
    part = result.uncertainty.stderr_systematic["camera"]["beta"]
    assert part == pytest.approx(abs(beta["refined"] - beta["calibrated"]))
    low, high = result.interval95["beta"]
    assert low < beta0 < high


def test_oblique_view_calibrates_itself_and_fits_in_pixels(oblique, params, monkeypatch):
    path, shot = oblique
    obs = gv.extract(path, progress=False)
    alpha, beta, _ = errors(obs, shot.truth)
    assert alpha <= 1.5 and beta <= 1.0, (alpha, beta)
    assert obs.camera.focal_px == pytest.approx(shot.camera.focal_px, rel=0.05)
    # The pixel-space fit refines the camera with the motion; the dynamics fix the vertical.
    from gyrofit.fit import _fit

    refined, refine = [], _fit.refine_over_windows

    def spied(thetas, problem, *rest):  # (each stage's problem and answers)
        refined.append((problem, refine(thetas, problem, *rest)))
        return refined[-1][1]

    monkeypatch.setattr(_fit, "refine_over_windows", spied)
    # held at rest (as released): with the push free the frames' time shift is not fitted
    at_rest = {"alpha_dot": 0.0, "beta_dot": 0.0}
    result = gf.fit(obs, params, fixed=at_rest, progress=False)
    assert result.residual_kind == "pixels" and result.converged, result.reason
    # Its Jacobian, taken in two parts (through the ODE solve only for the unknowns that move
    # the simulation, the camera's and the time shift's with it held), is one jacfwd's
    problem, answers = refined[-1]
    assert {"camera_log_focal", "time_shift", "beta"} <= set(problem.names)
    import diffrax
    import jax

    best = int(np.argmin(answers.cost))
    theta = jax.numpy.asarray(answers.theta[best])
    whole = jax.jit(jax.jacfwd(lambda th: gf.residuals(th, problem, diffrax.ForwardMode())))
    expected = np.asarray(whole(theta))
    np.testing.assert_allclose(answers.jacobian[best], expected, rtol=1e-8, atol=1e-10)
    assert np.abs(expected[:, list(problem.names).index("camera_log_focal")]).max() > 1.0
    # The error bars' columns, taken in the same jacfwd as the camera's: a shift of the frames'
    # times is the time shift's column (released before the first frame), per unit of it; a
    # marker moved on the toy, central differences of the residuals.
    import equinox as eqx

    shift = list(problem.names).index("time_shift")
    per_second = jax.jacfwd(problem.values)(theta)[shift, shift]
    np.testing.assert_allclose(
        answers.systematic[best][:, 1] * per_second, expected[:, shift], rtol=1e-9, atol=1e-9
    )
    step = np.zeros(problem.pixels.body.shape)
    step[0, 2] = 1e-6  # 1 um along the tip's axis

    @jax.jit
    @jax.vmap
    def with_body(body):  # (one program: the solve does not depend on the markers)
        return gf.residuals(theta, eqx.tree_at(lambda p: p.pixels.body, problem, body))

    plus, minus = with_body(
        jax.numpy.stack([problem.pixels.body + step, problem.pixels.body - step])
    )
    central = (plus - minus) / 2e-6
    column = 2 + 2  # (shutter, timestamps, tip x, y, z)
    assert np.abs(central).max() > 1.0
    np.testing.assert_allclose(answers.systematic[best][:, column], central, rtol=1e-5, atol=1e-4)
    x0 = shot.truth[0]
    assert result.fitted["delta_dot"] == pytest.approx(x0[7], rel=0.01)
    assert abs(math.degrees(result.fitted["beta"] - x0[1])) <= 0.3
    assert result.fitted["gamma_dot"] == pytest.approx(x0[6], rel=0.10)
    assert "camera_tilt_x" in result.nuisance
    tilt = result.camera.tilt_from_vertical_deg
    assert abs(tilt - shot.camera.tilt_from_vertical_deg) <= 0.5, tilt
    # No sidecar: the shutter is assumed and carried in the error bars, the frames' times
    # against the release fitted (the recording's are centred on their exposures: ~0 ms), and
    # the truth lies inside the 95% intervals.
    assert result.shutter.exposure_sd_s > 0 and "unknown" in result.shutter.exposure_from
    assert abs(result.nuisance["time_shift"]["value"]) < 0.003
    assert result.uncertainty.stderr_systematic["markers"]["beta"] > 0
    for name, index in (("beta", 1), ("gamma_dot", 6), ("delta_dot", 7)):
        low, high = result.interval95[name]
        assert low < x0[index] < high, name


def test_too_short_an_arc_says_so(tmp_path, capsys):
    # 1.4 s: the tip turns about 210 degrees, too little to find the vertical.
    shot = gr.make_shot(gyrofit.preset("ccw_top"), view="top", t_end=1.4)
    shot.write(tmp_path / "short.mp4")
    (tmp_path / "short.json").unlink()
    code = main(["extract", str(tmp_path / "short.mp4"), "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "too little to find the vertical" in err[0] and "--camera FILE" in err[0]
    assert not (tmp_path / "o.csv").exists()


def test_bundle_adjustment_jacobian_is_the_derivative_of_the_resolved_pixels():
    # Kaufman's variable-projection Jacobian (the camera's columns with the attitudes held,
    # their attitude part projected out) against central differences of the residuals with
    # every attitude solved again, tightly, at each camera: an oblique view, a nutating top.
    from gyrofit.camera import look_at, project_points
    from gyrofit.model._rotation import frame_matrix, rotation_vector_matrix
    from gyrofit.vision import _self_calibration as sc
    from gyrofit.vision._calibration import layout_from_params
    from gyrofit.vision._least_squares import least_squares

    markers = layout_from_params(None)
    camera = look_at([0.25, -0.35, 0.3], [0.0, 0.0, 0.03], 900.0, 640, 480)
    t = np.arange(90) / 30.0
    attitudes = frame_matrix(0.3 + 2.0 * t, 0.12 + 0.02 * np.sin(21 * t), 1.0 + 14 * t)
    noise = np.random.default_rng(1).normal(0, 0.1, (2, len(t), 2))
    tracks = sc.Tracks(
        t,
        project_points(camera, attitudes @ np.array([0, 0, gyrofit.markers.tip_length(markers)]))
        + noise[0],
        project_points(camera, attitudes @ np.asarray(markers["ring"].position_m)) + noise[1],
        markers,
        640,
        480,
    )
    model = sc.CameraModel(camera, with_k1=False)
    adjustment = sc.Adjustment(model, tracks, attitudes, tracks.has_ring)
    c = model.vector(camera)  # where the pixels fit to their noise, as at a solution
    adjustment(c)
    kaufman = adjustment.jacobian(c)

    def resolved(vector):
        cam, base = model.camera(vector), adjustment.base

        def residuals(v):
            r = tracks.residuals(cam, rotation_vector_matrix(v) @ base, adjustment.used)
            return np.concatenate([r, sc.ATTITUDE_PRIOR * v], axis=1)

        def jacobian(v):
            return adjustment.attitude_jacobian(cam, rotation_vector_matrix(v) @ base)

        start = np.zeros((len(base), 3))
        solved = least_squares(
            residuals, start, jacobian_fn=jacobian, max_iterations=60, xtol=0, ftol=0, gtol=0
        )
        return solved.residuals.ravel()

    columns = []
    for j in range(len(c)):
        h = np.zeros_like(c)
        h[j] = 1e-5 * max(abs(c[j]), 1.0)
        columns.append((resolved(c + h) - resolved(c - h)) / (2 * h[j]))
    differences = np.stack(columns, axis=1)
    relative = np.linalg.norm(kaufman - differences, axis=0) / np.linalg.norm(differences, axis=0)
    assert relative.max() < 0.01, relative
    # and the standard errors it gives (the covariance of the camera) agree to 1%
    errors = [np.sqrt(np.diag(np.linalg.inv(J.T @ J))) for J in (kaufman, differences)]
    np.testing.assert_allclose(errors[0], errors[1], rtol=0.01)


def test_a_bundle_adjustment_that_does_not_converge_says_so(monkeypatch, tmp_path, capsys):
    from gyrofit.vision import _self_calibration as sc

    adjust = sc.bundle_adjust

    def unconverged(*args, **kwargs):
        *rest, _ = adjust(*args, **kwargs)
        return (*rest, False)

    monkeypatch.setattr(sc, "bundle_adjust", unconverged)
    assert main(["extract", str(MUJOCO_CLIP), "--out", str(tmp_path / "obs.csv")]) == 0
    err = capsys.readouterr().err
    assert "warning: the camera's self-calibration did not converge" in err
    assert "--camera FILE" in err


def test_the_calibrations_stacked_cameras_are_each_rows_camera():
    # A forward difference's moved cameras, built together, are each row's camera to the bit,
    # for every layout of the unknowns (tilt, k1, a held pivot pixel, a held scale).
    from gyrofit.camera import look_at
    from gyrofit.vision import _self_calibration as sc

    camera = look_at([0.25, -0.35, 0.3], [0.0, 0.0, 0.03], 900.0, 640, 480)
    layouts = [
        dict(with_k1=False),
        dict(with_k1=True, with_tilt=True),
        dict(with_k1=False, pivot_px=(330.0, 250.0)),
        dict(with_k1=True, pivot_px=(330.0, 250.0), scale_px_per_m=2400.0, with_tilt=True),
    ]
    for layout in layouts:
        model = sc.CameraModel(camera, **layout)
        c = model.vector(camera)
        rows = c + np.diag(1e-3 * (1.0 + np.arange(model.size)))
        stacked = model.camera(rows)
        for i, row in enumerate(rows):
            alone = model.camera(row)
            for name in ("K", "R", "t", "dist"):
                each = np.broadcast_to(
                    getattr(stacked, name), (len(rows), *np.shape(getattr(alone, name)))
                )
                np.testing.assert_array_equal(
                    each[i], getattr(alone, name), err_msg=f"{layout} {name}"
                )
