"""The `gyrofit simulate` and `gyrofit demo` commands: outputs and every error path."""

import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from conftest import GYROFIT, REPO, first_and_second_run, fresh_env

from gyrofit._runtime.io import read_csv
from gyrofit.cli import main

HEADER = "t,alpha,beta,gamma,delta,alpha_dot,beta_dot,gamma_dot,delta_dot"


def run_cli(args):
    try:
        return main(args)
    except SystemExit as stop:  # argparse's own errors
        return stop.code


def test_simulate_writes_csv(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    code = run_cli(
        ["simulate", "--preset", "ccw_top", "--t-end", "1", "--dt", "0.1", "--out", str(out)]
    )
    assert code == 0
    lines = out.read_text().splitlines()
    assert lines[0] == HEADER
    table = read_csv(out)
    np.testing.assert_allclose(table["t"], np.linspace(0, 1, 11), atol=1e-12)
    assert table["beta"][0] == pytest.approx(np.radians(4))
    printed = capsys.readouterr().out
    assert "mean precession rate" in printed and "energy drift" in printed


def test_ic_in_degrees(tmp_path):
    out = tmp_path / "traj.csv"
    ic = "96,4,45,0.01,0.01,0,4,400"
    assert run_cli(["simulate", "--ic", ic, "--degrees", "--t-end", "0.3", "--out", str(out)]) == 0
    table = read_csv(out)
    assert table["alpha"][0] == pytest.approx(np.radians(96))
    assert table["delta_dot"][0] == 400  # rates are never converted
    assert table["t"][-1] == pytest.approx(0.3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--preset", "ccw_side"], "unknown preset 'ccw_side'"),
        (["--ic", "1,2,3"], "needs 8 comma-separated values"),
        (["--ic", "1,2,3,4,5,6,7,x"], "delta_dot is not a number: 'x'"),
        (["--preset", "ccw_top", "--t-end", "0"], "must be a positive number"),
        (["--preset", "ccw_top", "--t-end", "-1"], "must be a positive number"),
        (["--preset", "ccw_top", "--dt", "0"], "must be a positive number"),
        (["--preset", "ccw_top", "--dt", "8"], "--dt 8.0 is larger than --t-end 7.0"),
        (["--preset", "ccw_top", "--params", "/nonexistent.toml"], "cannot read parameters file"),
        (["--preset", "ccw_top", "--degrees"], "--degrees applies to --ic only"),
        (["--preset", "ccw_top", "--rtol", "abc"], "'abc' is not a number"),
        ([], "one of the arguments --preset --ic is required"),
    ],
)
def test_simulate_errors(tmp_path, capsys, args, message):
    out = tmp_path / "traj.csv"
    code = run_cli(["simulate", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert os.listdir(tmp_path) == []


def test_unwritable_out(tmp_path, capsys):
    code = run_cli(["simulate", "--preset", "ccw_top", "--out", str(tmp_path / "no" / "t.csv")])
    assert code == 2
    assert "does not exist" in capsys.readouterr().err
    read_only = tmp_path / "ro"
    read_only.mkdir()
    read_only.chmod(0o500)
    try:
        if os.access(read_only, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        assert run_cli(["simulate", "--preset", "ccw_top", "--out", str(read_only / "t.csv")]) == 2
    finally:
        read_only.chmod(0o700)


def test_bad_params_file(tmp_path, capsys):
    bad = tmp_path / "toy.toml"
    bad.write_text("[measured]\nm_rotor_g = 45\n")
    out = tmp_path / "t.csv"
    assert (
        run_cli(["simulate", "--preset", "ccw_top", "--params", str(bad), "--out", str(out)]) == 2
    )
    assert "missing key 'r_rot_mm'" in capsys.readouterr().err
    assert not out.exists()


def test_installed_entry_point_from_another_folder(tmp_path):
    # The real command line, from a folder that is not the checkout: finds its data files.
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "gyrofit",
            "simulate",
            "--preset",
            "cw_top",
            "--t-end",
            "0.5",
            "--out",
            "t.csv",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "GYROFIT_CACHE_DIR": ""},
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "t.csv").read_text().startswith(HEADER)
    bad = subprocess.run(
        [sys.executable, "-m", "gyrofit", "simulate", "--preset", "nope", "--out", "x.csv"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "unknown preset" in bad.stderr


def test_every_command_has_help(capsys):
    from gyrofit.cli import COMMAND_MODULES

    for name in COMMAND_MODULES:
        assert run_cli([name, "--help"]) == 0
        assert "usage: gyrofit" in capsys.readouterr().out


LIGHT_CHECK = """
import sys
from gyrofit.cli import main
for argv in {argvs!r}:
    try:
        main(argv)
    except SystemExit:
        pass
heavy = sorted(m for m in ("jax", "cv2", "matplotlib", "diffrax", "equinox") if m in sys.modules)
print(",".join(heavy) or "none")
"""


def test_help_and_argument_errors_load_nothing_heavy(tmp_path):
    # --help, and an argument that is wrong, answer before JAX, OpenCV or matplotlib load.
    argvs = [
        ["--help"],
        ["fit", "--help"],
        ["extract", "--help"],
        ["simulate", "--ic", "1,2", "--out", "x.csv"],
        ["render", "--preset", "nope", "--out", "x.mp4"],
        ["sweep", "--preset", "ccw_top", "--x", "spin:1:2:3", "--out", "m"],
        ["fit", "obs.csv", "--out", "o", "--fix", "beta"],
        ["fit", "v.mp4", "--out", "o", "--fit", "beta,gama_dot"],
        ["extract", "v.mp4", "--out", "o.csv", "--marker-hsv", "tip=1,2"],
        ["simulate", "--preset", "ccw_top", "--dt", "8", "--out", "x.csv"],
    ]
    result = subprocess.run(
        [sys.executable, "-c", LIGHT_CHECK.format(argvs=argvs)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "none", result.stdout


def test_negative_numbers_parse_as_written(tmp_path):
    out = tmp_path / "neg.csv"
    ic = "-30,4,0,0,0,0,-4,-400"
    assert run_cli(["simulate", "--ic", ic, "--degrees", "--t-end", "0.1", "--out", str(out)]) == 0
    table = read_csv(out)
    assert table["alpha"][0] == pytest.approx(np.radians(-30))
    assert table["delta_dot"][0] == -400
    # Lists and single values alike, wherever a number-list option takes them.
    from gyrofit.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(
        [
            "render",
            "--preset",
            "ccw_top",
            "--camera-pos",
            "-0.05,-0.08,0.26",
            "--look-at",
            "-1e-2,0,0.02",
            "--roll",
            "-10",
            "--out",
            "x.mp4",
        ]
    )
    assert args.camera_pos == (-0.05, -0.08, 0.26) and args.look_at == (-0.01, 0.0, 0.02)
    assert args.roll == -10.0
    args = parser.parse_args(["extract", "v.mp4", "--pivot-px", "-5,12.5", "--out", "o.csv"])
    assert args.pivot_px == (-5.0, 12.5)
    args = parser.parse_args(["fit", "o.csv", "--fix", "alpha_dot=-2", "--out", "f"])
    assert args.fix == [("alpha_dot", -2.0)]
    args = parser.parse_args(
        ["sweep", "--preset", "ccw_top", "--x", "delta_dot:-600:-100:6", "--out", "m"]
    )
    assert args.x == "delta_dot:-600:-100:6"


def test_second_run_reuses_the_exported_program(tmp_path):
    """The command exports its traced programs into its cache folder; a second process loads
    them instead of tracing, gets the same numbers, and never imports diffrax, optimistix nor
    optax (what tracing needs)."""
    outs = [tmp_path / f"run{run}.csv" for run in range(2)]
    runs = first_and_second_run(
        lambda run: ["simulate", "--preset", "ccw_top", "--t-end", "0.5", "--out", str(outs[run])],
        tmp_path, "simulate",
    )  # fmt: skip
    for run, out in zip(runs, outs):
        assert f"rows to {out}" in run.done.stdout  # flushed before the process ended
    assert list((tmp_path / "cache" / "xla").iterdir())  # and its compilation kept by JAX
    assert outs[0].read_bytes() == outs[1].read_bytes()
    assert runs[1].imported == "imported: equinox"  # loaded: no library of tracing imported


def test_lazy_module_imports_on_first_use():
    """gyrofit._runtime.lazy.lazy_module: the module is imported at its first attribute, is the same
    object as a plain import's, and a missing one is an ImportError at once."""
    check = """
import sys
from gyrofit._runtime.lazy import lazy_module
colorsys = lazy_module("colorsys")
before = type(sys.modules["colorsys"]).__name__
value = colorsys.rgb_to_hsv(1.0, 0.0, 0.0)
import colorsys as plain
print(before, type(colorsys).__name__, plain is colorsys, value, lazy_module("sys") is sys)
try:
    lazy_module("no_such_module_here")
except ModuleNotFoundError as err:
    print(err.name)
"""
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [
        "_LazyModule", "module", "True", "(0.0,", "1.0,", "1.0)", "True", "no_such_module_here"
    ]  # fmt: skip


def test_the_program_reports_an_unexpected_error_and_exits_1():
    """run_command ends every run with os._exit, an unexpected error too: its traceback, then
    status 1 (Python's own shutdown would abort while a thread is inside XLA)."""
    check = """
import gyrofit.cli as cli
def broken(argv=None):
    raise RuntimeError("a bug")
cli.main = broken
cli.run_command()
"""
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert "Traceback" in done.stderr and "RuntimeError: a bug" in done.stderr


def test_quicker_compiles_give_the_same_numbers(tmp_path):
    """The command compiles with XLA's CPU loop emitters (gyrofit._runtime.xla_flags): a
    simulation's table is XLA's default fusion emitters' to rounding (1e-12), far inside the
    solver's 1e-9."""
    tables = []
    for flags in ("--xla_cpu_use_fusion_emitters=true", ""):  # XLA's default; the command's
        env = fresh_env(GYROFIT_CACHE_DIR="", XLA_FLAGS=flags)
        out = tmp_path / f"run{len(tables)}.csv"
        done = subprocess.run(
            [sys.executable, "-m", "gyrofit", "simulate", "--preset", "ccw_top", "--t-end", "1",
             "--out", str(out)],
            env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        tables.append(np.genfromtxt(out, delimiter=",", names=True))
    default, quick = tables
    assert default.dtype.names == quick.dtype.names and default.shape == quick.shape
    for name in default.dtype.names:
        np.testing.assert_allclose(quick[name], default[name], rtol=1e-11, atol=1e-11)


def test_the_suite_keeps_to_a_cache_of_its_own(suite_cache, tmp_path):
    """A command the suite runs keeps its programs in the suite's own folder and leaves the
    user's cache as it was. Were the suite to use the user's ``~/.cache/gyrofit`` (warm after
    ``gyrofit demo``), the run would load its program from there (and mark it used), or add
    one there, and leave none here."""
    user_cache = pathlib.Path.home() / ".cache" / "gyrofit"

    def state():
        return sorted((str(p), p.stat().st_mtime_ns) for p in user_cache.rglob("*"))

    before = state()
    out = tmp_path / "traj.csv"
    done = subprocess.run(
        [GYROFIT, "simulate", "--preset", "cw_top", "--t-end", "0.3", "--out", str(out)],
        env=fresh_env(), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert state() == before
    assert suite_cache.is_relative_to(tempfile.gettempdir())
    assert list((suite_cache / "programs").glob("simulate-*.jax"))


def test_a_simulation_too_long_to_write_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "big.csv"
    assert run_cli(["simulate", "--preset", "ccw_top", "--t-end", "1e6", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "33,333,334 rows" in err and "--dt" in err and "--t-end" in err
    assert not out.exists()


def test_a_step_budget_too_small_names_max_steps(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    code = run_cli(
        ["simulate", "--preset", "ccw_top", "--t-end", "1", "--max-steps", "10", "--out", str(out)]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "max_steps=10" in err[0] and "--max-steps" in err[0]
    assert not out.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "data/videos/cw_top.mp4"],
        ["sweep", "--preset", "ccw_top", "--x", "delta_dot:100:600:4"],
        ["demo"],
    ],
    ids=["fit", "sweep", "demo"],
)
def test_an_output_folder_on_a_read_only_file_system_is_refused_first(
    argv, tmp_path, monkeypatch, capsys
):
    """Every command that writes a folder checks it can, before any work: one line and exit 2
    (a read-only mount, which permission bits do not show, stood in for by the probe failing)."""
    import errno

    import gyrofit._runtime.io as io

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(io.tempfile, "TemporaryFile", read_only)
    monkeypatch.chdir(REPO)
    out = tmp_path / "out"
    assert run_cli([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"gyrofit {argv[0]}: error: --out {str(out)!r}: cannot write in {str(tmp_path)!r} "
        "(Read-only file system)"
    ]
    assert not out.exists()
