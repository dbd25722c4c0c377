"""`gyrofit fit` and `gyrofit demo` from the command line: outputs, exit codes, bad input."""

import json
import math

import numpy as np
import pytest
from conftest import first_and_second_run
from test_fit import AT_REST, CASES, N_FRAMES, observe

import gyrofit.render as gr
from gyrofit import fit as gf
from gyrofit._runtime.data import data_path
from gyrofit._runtime.io import write_csv
from gyrofit.cli import build_parser, main


def run_cli(args):
    try:
        return main(args)
    except SystemExit as stop:
        return stop.code


def write_obs(path, data):
    write_csv(
        path,
        {
            "t": data.t,
            "alpha": data.alpha,
            "beta": data.beta,
            "gamma": data.gamma,
            "valid": data.valid_alpha,
        },
    )


def test_fit_csv(tmp_path, params, capsys):
    truth = CASES["fast_cw"]
    write_obs(tmp_path / "obs.csv", observe(truth, params, seed=5))
    out = tmp_path / "fit"
    # simulated instants (--exposure-ms 0): the fit programs of tests/test_fit.py serve
    args = ["fit", str(tmp_path / "obs.csv"), "--view", "top", "--exposure-ms", "0"]
    assert run_cli([*args, "--out", str(out)]) == 0
    doc = json.loads((out / "fit.json").read_text())
    for key in ("fitted", "stderr", "converged", "loss", "rmse_deg", "iterations", "seconds"):
        assert key in doc
    # the push at the release beside them where the data call for it (released from rest here)
    asked = {"beta", "gamma_dot", "delta_dot"} | set(doc["release"]["freed"])
    assert set(doc["fitted"]) == asked == set(doc["stderr"])
    assert set(doc["held"]) >= {"delta", "t_offset", "L"} and "beta" not in doc["held"]
    assert doc["converged"] is True
    assert doc["fitted"]["delta_dot"] == pytest.approx(truth[7], rel=0.01)
    low, high = doc["interval95"]["delta_dot"]
    assert low < truth[7] < high
    assert doc["shutter"]["exposure_from"] == "given" and doc["shutter"]["exposure_s"] == 0
    assert doc["uncertainty"]["bandwidth_frames"] >= 0 and doc["friction"]["fitted"] == []
    assert (out / "fit.png").stat().st_size > 10_000
    assert "delta_dot" in capsys.readouterr().out


def test_second_fit_loads_its_program_and_imports_no_tracing_library(tmp_path, params):
    """The command exports the fit's program into its cache folder; a second run of the same
    recording loads it instead of tracing, writes the same fit, and never imports diffrax,
    optimistix, optax nor lineax (what tracing needs: the solvers are built where a program is
    traced). The first run is ``python -m gyrofit``, which keeps its programs as the console
    script does."""
    write_obs(tmp_path / "obs.csv", observe(CASES["fast_cw"], params, seed=5))
    runs = first_and_second_run(
        lambda run: ["fit", str(tmp_path / "obs.csv"), "--view", "top", "--exposure-ms", "0",
                     "--out", str(tmp_path / f"fit{run}")],
        tmp_path, "fit",
    )  # fmt: skip
    docs = []
    for run in range(2):
        doc = json.loads((tmp_path / f"fit{run}" / "fit.json").read_text())
        docs.append({k: v for k, v in doc.items() if k not in ("seconds", "timings_s")})
    assert docs[0] == docs[1]
    assert runs[1].imported == "imported: equinox"  # loaded: no library of tracing imported


def test_fit_not_converged_exits_3(tmp_path, params, capsys):
    data = observe(CASES["slow_ccw"], params)
    data.alpha[:] += np.where(np.arange(N_FRAMES) % 10 < 5, 0.3, -0.3)
    write_obs(tmp_path / "bad.csv", data)
    out = tmp_path / "fit"
    assert run_cli(["fit", str(tmp_path / "bad.csv"), "--exposure-ms", "0", "--out", str(out)]) == 3
    doc = json.loads((out / "fit.json").read_text())
    assert doc["converged"] is False and "residual RMS" in doc["reason"]
    assert "not converged" in capsys.readouterr().err


@pytest.mark.parametrize(
    "content, message",
    [
        ("t,alpha\n0,0\n", "lacks column(s) valid"),
        (
            "t,alpha,valid\n" + "".join(f"{k / 30},{k * 0.1},false\n" for k in range(40)),
            "every frame is invalid",
        ),
        (
            "t,alpha,valid\n" + "".join(f"{k / 30},{k * 0.1},true\n" for k in range(4)),
            "only 4 valid frames",
        ),
        ("t,alpha,valid\n0,zero,true\n", "alpha = 'zero' is not a number"),
    ],
)
def test_fit_bad_csv(tmp_path, capsys, content, message):
    (tmp_path / "obs.csv").write_text(content)
    out = tmp_path / "fit"
    assert run_cli(["fit", str(tmp_path / "obs.csv"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (out / "fit.json").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fit", "beta,spin"], "cannot fit 'spin'"),
        (["--fix", "beta"], "expected NAME=VALUE"),
        (["--fix", "alpha_dot=fast"], "'fast' is not a number"),
        (["--starts", "0"], "must be a positive integer"),
    ],
)
def test_fit_bad_options(tmp_path, params, capsys, args, message):
    write_obs(tmp_path / "obs.csv", observe(CASES["slow_ccw"], params))
    assert run_cli(["fit", str(tmp_path / "obs.csv"), *args, "--out", str(tmp_path / "fit")]) == 2
    assert message in capsys.readouterr().err


def test_fit_missing_video(tmp_path, capsys):
    assert run_cli(["fit", str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "fit")]) == 2
    assert "nope.mp4" in capsys.readouterr().err
    assert not (tmp_path / "fit" / "fit.json").exists()


def test_fit_video(tmp_path):
    # The whole pipeline on a shipped recording: extract (camera from the sidecar), then fit.
    out = tmp_path / "fit"
    video = data_path("videos/ccw_iso.mp4")
    assert run_cli(["fit", str(video), "--out", str(out)]) == 0
    doc = json.loads((out / "fit.json").read_text())
    truth = json.loads(video.with_suffix(".json").read_text())["truth"][0]
    assert doc["view"] == "iso"
    assert doc["fitted"]["delta_dot"] == pytest.approx(truth[7], rel=0.01)
    assert abs(math.degrees(doc["fitted"]["beta"] - truth[1])) < 0.3
    assert (out / "obs.csv").read_text().startswith("t,alpha,beta,gamma,valid")


def test_a_sticker_seen_off_its_mark_is_absorbed_by_a_refined_camera(params):
    # A hard light moves a sticker's seen centre off its mark by a few pixels (3-9 px on
    # MuJoCo's renders): with the sidecar's camera held the fit misses and says how to refine
    # the camera; refined with the motion, the camera absorbs it and the bars hold the truth.
    import gyrofit.vision as gv

    video = data_path("videos/ccw_iso.mp4")
    truth = json.loads(video.with_suffix(".json").read_text())["truth"][0]
    observations = gv.extract(video, progress=False)
    offsets = {"tip": np.array([-3.0, 8.0]), "ring": np.array([-2.0, 5.0])}
    pixels = {name: seen + offsets.get(name, 0.0) for name, seen in observations.pixels.items()}
    lit = observations.replace(pixels=pixels)
    held = gf.fit(lit, params, progress=False)
    assert not held.converged and "--refine-camera" in held.reason, held.reason
    refined = gf.fit(lit, params, fit_camera=True, progress=False)
    assert refined.converged and refined.trusted, refined.reason
    for name, index in (("beta", 1), ("delta_dot", 7)):
        low, high = refined.interval95[name]
        assert low <= truth[index] <= high, (name, refined.interval95[name], truth[index])
    parsed = build_parser().parse_args(["fit", str(video), "--out", "fit", "--refine-camera"])
    assert parsed.refine_camera is True


def test_refining_the_camera_in_angles_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "fit"
    args = ["fit", str(data_path("videos/cw_top.mp4")), "--residuals", "angles"]
    assert run_cli([*args, "--refine-camera", "--out", str(out)]) == 2
    assert "--refine-camera" in capsys.readouterr().err
    assert not out.exists()


def test_fit_rendered_recording_of_opposite_spins(tmp_path, params):
    # Not a Table 2.1 row: frame and rotor spinning opposite ways, filmed as a lab camera would
    # (motion blur, noise, compression, shake), extracted with OpenCV and fitted. The same frame
    # count as test_fit's observations, so the compiled fit is shared.
    truth = np.array([1.2, math.radians(9.0), 0.7, 0.0, 0.0, 0.0, -4.0, 280.0])
    shot = gr.make_shot(
        truth,
        view="top",
        t_end=N_FRAMES / 30.0,
        recording=gr.RECORDING.replace(max_subframes=8),
        seed=3,
        params=params,
    )
    shot.write(tmp_path / "clip.mp4")
    # released from rest, and held so: the extraction is what this test is about
    video = tmp_path / "clip.mp4"
    result, observations = gf.fit_video(video, params, fixed=AT_REST, progress=False)
    assert observations.n_frames == N_FRAMES
    assert result.converged, result.reason
    assert result.fitted["delta_dot"] == pytest.approx(truth[7], rel=0.01)
    assert abs(math.degrees(result.fitted["beta"] - truth[1])) < 0.3
    assert result.fitted["gamma_dot"] == pytest.approx(truth[6], rel=0.10)


@pytest.mark.slow
def test_demo(tmp_path, capsys):
    assert run_cli(["demo", "--out", str(tmp_path / "demo")]) == 0
    printed = capsys.readouterr().out
    assert "Table 2.1" in printed and printed.count("converged") >= 4
    for name in ("ccw_top", "cw_top", "ccw_front", "ccw_iso"):
        assert (tmp_path / "demo" / name / "fit.json").is_file()


def test_a_camera_that_does_not_match_stops_the_fit_at_once(tmp_path, capsys):
    """Another view's camera file for a recording: every screened start misses the markers by
    tens of pixels, and the best still does after a few steps, so the fit stops before
    refining, with one line and exit 2 (the screening's miss is 0.3-3 px where the camera is
    right)."""
    out = tmp_path / "fit"
    video, camera = data_path("videos/cw_top.mp4"), data_path("videos/ccw_front.json")
    assert run_cli(["fit", str(video), "--camera", str(camera), "--out", str(out)]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert len(errors) == 1 and errors[0].startswith("gyrofit fit: error: the camera or the"), (
        errors
    )
    assert "markers do not match the recording" in errors[0] and " px RMS" in errors[0]
    assert not (out / "fit.json").exists()


def test_an_assumption_that_makes_most_of_an_error_bar_is_named_with_its_option():
    from types import SimpleNamespace

    from gyrofit.cli.fit import assumption_notes
    from gyrofit.fit._shutter import Shutter

    def result(exposure_sd, shift_sd, shutter_beta=0.1):
        parts = {
            "timestamps": {"beta": 0.1, "gamma_dot": 0.9},
            "shutter": {"beta": shutter_beta, "gamma_dot": 0.1},
            "blur": {"beta": 0.15, "gamma_dot": 0.2},
        }
        return SimpleNamespace(
            names=("beta", "gamma_dot"),
            stderr={"beta": 0.3, "gamma_dot": 1.0},
            uncertainty=SimpleNamespace(stderr_systematic=parts),
            shutter=Shutter(1 / 60, exposure_sd, 0.0, shift_sd, "assumed", "assumed"),
        )

    notes = assumption_notes(result(0.01, 0.01))
    # gamma_dot's bar is mostly the timestamps' (0.81 of 1.0); beta's is mostly nothing alone
    assert notes == [
        "the unknown where a frame's time lies in its exposure makes most of the error bar of "
        "gamma_dot: give --timestamps middle|opening|close if you know it"
    ]
    # known, they are not named, even where their part is large
    assert assumption_notes(result(0.0, 0.0)) == []
    # the shutter with the seen exposure it scales: 0.01 + 0.0225 of beta's 0.09 is under half,
    # 0.04 + 0.0225 is over
    assert not any("shutter" in note for note in notes)
    assert assumption_notes(result(0.01, 0.0, shutter_beta=0.2)) == [
        "the unknown shutter time makes most of the error bar of beta: give --exposure-ms if you "
        "know it"
    ]
