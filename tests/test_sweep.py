"""gyrofit.sweep: grids, the batched solve, the heavy-top analytics, sharding, the CLI.

Every sweep here runs in chunks of CHUNK points, so the batched solve compiles once for the module
(t_end, tolerances and parameters are traced values, not compile-time constants).
"""

import json
import math
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gyrofit
from gyrofit._errors import InputError, ParamsError
from gyrofit._runtime.io import read_csv
from gyrofit.cli import main
from gyrofit.sweep import (
    SweepGrid,
    _sweep,
    batch_inputs,
    elliptic_f,
    heavy_top,
    make_axis,
    maxwell_klein_rotor_spin,
    parse_axis,
    plan_chunk,
    run_sweep,
    sweep_vector_field,
    transverse_inertia,
)

CHUNK = 32
T_END = 3.0


def symmetric(params):
    """The study's toy with the frame made axisymmetric (xx = yy = their mean)."""
    inertia = np.asarray(params.I_frame)
    mean = 0.5 * (inertia[0] + inertia[1])
    return params.replace(I_frame=jnp.array([mean, mean, inertia[2]]))


def sweep(grid, x0, params, **kw):
    kw.setdefault("t_end", T_END)
    return run_sweep(grid, x0, params, chunk_size=CHUNK, progress=False, **kw)


# ----------------------------------------------------------------------------- grids


def test_parse_axis_units_and_values():
    beta = parse_axis("beta:0:30:4")
    np.testing.assert_allclose(beta.spec_values, [0, 10, 20, 30])
    np.testing.assert_allclose(
        beta.values, np.radians([0, 10, 20, 30])
    )  # degrees in, radians inside
    assert beta.unit == "deg" and beta.is_angle and beta.is_state
    spin = parse_axis("delta_dot:100:400:4")
    np.testing.assert_allclose(spin.values, [100, 200, 300, 400])  # rates are never converted
    length = parse_axis("L_m:0.03:0.05:3")
    assert not length.is_state and length.unit == "m"
    assert len(parse_axis("gamma_dot:5:5:1")) == 1


@pytest.mark.parametrize(
    "spec, message",
    [
        ("delta_dot:1:2", "must be NAME:START:STOP:N"),
        ("spin:1:2:3", "unknown sweep variable 'spin'"),
        ("delta_dot:a:2:3", "START = 'a' is not a number"),
        ("delta_dot:1:2:2.5", "N = '2.5' is not an integer"),
        ("delta_dot:1:2:0", "N = 0 must be an integer >= 1"),
        ("delta_dot:1:2:-4", "N = -4 must be an integer >= 1"),
        ("delta_dot:1:inf:3", "STOP = inf is not finite"),
        ("delta_dot:1:2:1", "N = 1 gives a single value"),
    ],
)
def test_parse_axis_errors(spec, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_axis(spec)


def test_parameter_axes_must_be_physical(params):
    with pytest.raises(ParamsError, match="L_m: value -0.01"):
        parse_axis("L_m:-0.01:0.05:4")
    with pytest.raises(ParamsError, match="m_rotor_kg: value 0"):
        parse_axis("m_rotor_kg:0:0.1:3")
    parse_axis("g_mps2:0:9.81:3")  # no gravity is allowed
    grid = SweepGrid(parse_axis("I_rotor_zz_kgm2:1e-5:1e-4:3"))
    with pytest.raises(ParamsError, match="triangle inequality"):
        _sweep.check_grid_params(grid, params)  # zz > xx + yy: no rigid body
    with pytest.raises(InputError, match="both sweep 'beta'"):
        SweepGrid(parse_axis("beta:0:1:2"), parse_axis("beta:0:2:2"))


def test_grid_order_and_batch_inputs(params):
    grid = SweepGrid(parse_axis("delta_dot:100:300:3"), parse_axis("L_m:0.04:0.05:2"))
    assert grid.shape == (2, 3) and grid.size == 6
    values = grid.point_values()
    np.testing.assert_allclose(values[:, 0], [100, 200, 300, 100, 200, 300])  # x inner
    np.testing.assert_allclose(values[:, 1], [0.04, 0.04, 0.04, 0.05, 0.05, 0.05])  # y outer
    x0 = gyrofit.preset("ccw_top")
    x0s, batch = batch_inputs(grid.axes, values, x0, params)
    np.testing.assert_allclose(x0s[:, 7], values[:, 0])
    np.testing.assert_allclose(x0s[:, :7], np.tile(np.asarray(x0)[:7], (6, 1)))
    np.testing.assert_allclose(batch.L, values[:, 1])
    assert batch.I_frame.shape == (6, 3) and batch.geometry.h_rod.shape == (6,)


# ----------------------------------------------------------------------------- memory


def test_chunks_bound_memory_and_huge_grids_are_refused(monkeypatch):
    assert plan_chunk(10_000, 1) == 512  # CPU default
    assert plan_chunk(10, 4) == 12  # never more than the grid needs, whole devices
    assert plan_chunk(10_000, 2, chunk_size=101) == 100  # a multiple of the device count
    limit_mb = 100 * _sweep.DEVICE_BYTES_PER_POINT / 2**20
    assert plan_chunk(10_000, 1, memory_limit_mb=limit_mb) == 100  # the limit caps the chunk
    with pytest.raises(InputError, match="fewer than one per device"):
        plan_chunk(10, 8, memory_limit_mb=0.01)
    monkeypatch.setattr(_sweep, "host_memory_bytes", lambda: 2**30)
    with pytest.raises(InputError, match="a grid of 4000000 points needs about"):
        plan_chunk(4_000_000, 1)


# ----------------------------------------------------------------------------- physics


def test_vector_field_equals_core(params):
    """The closed-form accelerations (what simulate and the sweeps integrate) equal the study's
    Newton-Euler equations solved by autodiff's reading of their matrix."""
    asymmetric = params.replace(
        I_rotor=jnp.array([1.2e-5, 1.6e-5, 2.6e-5]), bearing_damping=2e-6, pivot_damping=3e-6
    )
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    core = jax.jit(jax.vmap(gyrofit.body_vector_field, in_axes=(None, 0, None)))
    fast = jax.jit(jax.vmap(sweep_vector_field, in_axes=(None, 0, None)))
    ys = jax.vmap(lambda k: jax.random.normal(k, (10,)))(keys)
    ys = ys.at[:, 4:7].multiply(8.0).at[:, 8].multiply(400.0)
    for p in (params, asymmetric):
        a, b = np.asarray(core(0.0, ys, p)), np.asarray(fast(0.0, ys, p))
        np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-11 * np.abs(a).max())


def test_elliptic_integral_matches_scipy():
    special = pytest.importorskip("scipy.special")
    phi = np.array([0.1, 0.7, 1.2, np.pi / 2, np.pi / 2])
    m = np.array([0.0, 0.3, 0.9, 0.5, 0.999999])
    np.testing.assert_allclose(elliptic_f(phi, m), special.ellipkinc(phi, m), rtol=1e-13)
    assert elliptic_f(np.pi / 2, 1.0) == np.inf


def test_heavy_top_turning_points_are_roots(params):
    rng = np.random.default_rng(1)
    x0 = np.zeros((50, 8))
    x0[:, 1] = rng.uniform(0.01, 1.2, 50)
    x0[:, 4:7] = rng.normal(0, 3, (50, 3))
    x0[:, 7] = rng.uniform(-600, 600, 50)
    p = symmetric(params)
    top = heavy_top(x0, p, math.radians(60))
    u0 = np.cos(x0[:, 1])
    assert np.all(top.u_low <= u0 + 1e-12) and np.all(u0 <= top.u_high + 1e-12)
    assert np.all(top.u_high <= 1.0) and np.all(top.u_third >= 1.0 - 1e-9)
    # The cubic f(u) = u_dot^2 vanishes at each turning point (Goldstein's reduction).
    I1 = transverse_inertia(p)
    m = float(p.m_total)
    I3f, I3r = float(p.I_frame[2]), float(p.I_rotor[2])
    w3 = x0[:, 4] * u0 + x0[:, 6]
    a = (I3f * w3 + I3r * (w3 + x0[:, 7])) / I1
    energy = (
        0.5 * I1 * (x0[:, 5] ** 2 + (x0[:, 4] * np.sin(x0[:, 1])) ** 2) + m * 9.81 * float(p.L) * u0
    )
    b = (I1 * x0[:, 4] * np.sin(x0[:, 1]) ** 2 + a * I1 * u0) / I1
    alpha_e, beta_c = 2 * energy / I1, 2 * m * 9.81 * float(p.L) / I1

    def f(u):
        return (1 - u**2) * (alpha_e - beta_c * u) - (b - a * u) ** 2

    scale = alpha_e + a**2 + beta_c
    for root in (top.u_low, top.u_high, top.u_third):
        assert np.all(np.abs(f(root)) < 1e-9 * scale)


def test_maxwell_klein_formula(params):
    """With the frame not spinning, the bound is omega3^2 > 4 I1 m g L / I3^2 (I1 about O)."""
    p = symmetric(params)
    I1 = float(p.I_frame[0] + p.I_rotor[0] + p.m_total * p.L**2)
    expected = math.sqrt(4 * I1 * float(p.m_total * p.g * p.L)) / float(p.I_rotor[2])
    assert float(maxwell_klein_rotor_spin(p)) == pytest.approx(expected, rel=1e-12)
    assert 140 < expected < 160  # the study's toy: about 151 rad/s


@pytest.fixture(scope="module")
def symmetric_map(params):
    """delta_dot x beta0 over the axisymmetrised toy: stable, falling and sleeping points."""
    grid = SweepGrid(parse_axis("delta_dot:60:600:16"), parse_axis("beta:0:63:8"))
    result = sweep(grid, gyrofit.preset("ccw_top"), symmetric(params))
    return grid, result


def _boundary_cells(fell: np.ndarray) -> np.ndarray:
    """Cells with a 4-neighbour of the other class (within one grid cell of the boundary)."""
    near = np.zeros_like(fell)
    for axis in (0, 1):
        differs = np.diff(fell.astype(int), axis=axis) != 0
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        near[tuple(lo)] |= differs
        near[tuple(hi)] |= differs
    return near


def test_sweep_agrees_with_heavy_top_boundary(symmetric_map):
    grid, result = symmetric_map
    assert result.analytic is not None and result.analytic_note == ""  # exact for this toy
    assert np.all(result["success"])
    predicted = result.analytic["fell"]
    fell = result.fell
    assert 0.1 < fell.mean() < 0.7  # the map holds both regions
    disagree = fell != predicted
    assert not np.any(disagree & ~_boundary_cells(predicted))
    assert disagree.mean() <= 0.03


def test_heatmap_layout_keeps_its_parts_apart(symmetric_map):
    """The 2-D figure's panels, colorbars, title and legend, each with its labels, lie inside
    the figure and apart (its margins are set by hand: no layout engine checks them)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from gyrofit.sweep._plot import sweep_figure

    _, result = symmetric_map
    fig = sweep_figure(result)
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw_without_rendering()
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]  # 4 panels, then 4 colorbars
    assert len(boxes) == 8
    boxes += [fig._suptitle.get_window_extent(renderer)]
    boxes += [legend.get_window_extent(renderer) for legend in fig.legends]
    width, height = fig.bbox.width, fig.bbox.height
    for box in boxes:
        assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height, box
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a, b)


def test_fall_time_and_turning_points_match_analytic(symmetric_map):
    grid, result = symmetric_map
    top = result.analytic
    beta0 = np.broadcast_to(grid.y.values[:, None], grid.shape)
    fell, started_fallen = result.fell, beta0 >= result.fall_angle
    moving = fell & ~started_fallen & top["fell"]
    assert moving.sum() >= 10
    np.testing.assert_allclose(result["t_fall"][moving], top["t_fall"][moving], atol=2e-5)
    up = ~fell & ~top["fell"] & (beta0 > 0)
    assert up.sum() >= 40
    tol = math.radians(2e-3)
    np.testing.assert_allclose(result["max_beta"][up], top["beta_max"][up], atol=tol)
    np.testing.assert_allclose(result["min_beta"][up], top["beta_min"][up], atol=tol)
    np.testing.assert_allclose(
        result["nutation_amplitude"][up], top["nutation_amplitude"][up], atol=tol
    )
    # Starting beyond the fall angle counts as fallen at t = 0.
    assert np.all(result["t_fall"][started_fallen] == 0) and np.all(fell[started_fallen])
    assert np.all(np.isnan(result["t_fall"][~fell]))


def test_sleeping_top_row(symmetric_map):
    """beta0 = 0 works: the vertical top is an equilibrium, regular in the quaternion state."""
    grid, result = symmetric_map
    row = slice(0, 1)
    assert np.all(result["success"][row]) and not np.any(result.fell[row])
    np.testing.assert_array_equal(result["max_beta"][row], 0.0)
    np.testing.assert_array_equal(result["mean_precession_rate"][row], 0.0)


def test_precession_follows_the_spin(symmetric_map):
    """Slow precession of a fast top: alpha_dot ~ m g L / L3, same sense as the spin."""
    grid, result = symmetric_map
    p = result.params
    spin = np.broadcast_to(grid.x.values[None, :], grid.shape)
    fast = (~result.fell) & (spin > 400) & (np.broadcast_to(grid.y.values[:, None], grid.shape) > 0)
    L3 = float(p.I_rotor[2]) * spin[fast]  # the frame's own axial spin is small here
    slow = float(p.m_total * p.g * p.L) / L3
    rate = result["mean_precession_rate"][fast]
    assert np.all(rate > 0)
    np.testing.assert_allclose(rate, slow, rtol=0.25)


def test_beta0_to_zero_reproduces_maxwell_klein(params):
    """A nearly sleeping top with a small fall angle falls iff the rotor spin is below the bound."""
    p = symmetric(params)
    critical = float(maxwell_klein_rotor_spin(p))
    grid = SweepGrid(make_axis("delta_dot", 0.8 * critical, 1.2 * critical, CHUNK))
    x0 = np.zeros(8)
    x0[1] = math.radians(0.3)
    result = sweep(grid, x0, p, t_end=4.0, fall_deg=5.0)
    spins, fell = grid.x.values, result.fell
    cell = spins[1] - spins[0]
    assert fell[0] and not fell[-1]
    # One boundary: every spin below it falls, every spin above stays up.
    first_up = int(np.argmin(fell))
    assert np.all(fell[:first_up]) and not np.any(fell[first_up:])
    boundary = 0.5 * (spins[first_up - 1] + spins[first_up])
    assert abs(boundary - critical) <= cell


def test_tolerances_justified_by_the_core(params):
    """rtol = atol = 1e-7 reproduces the core's tight (1e-9) solve to map precision."""
    grid = SweepGrid(parse_axis("delta_dot:120:600:8"), parse_axis("beta:4:44:4"))
    x0 = gyrofit.preset("ccw_top")
    result = sweep(grid, x0, params, analytic=False)
    ts = np.linspace(0.0, T_END, 6001)
    x0s, _ = batch_inputs(grid.axes, grid.point_values(), x0, params)
    checked_fall = checked_up = 0
    for k in (0, 1, 5, 9, 21, 31):
        traj = gyrofit.simulate(x0s[k], ts, params)
        beta, alpha = np.asarray(traj.beta), np.asarray(traj.alpha)
        i, j = np.unravel_index(k, grid.shape)
        if np.any(beta >= result.fall_angle):
            n = int(np.argmax(beta >= result.fall_angle))
            t_fall = np.interp(result.fall_angle, beta[n - 1 : n + 1], ts[n - 1 : n + 1])
            assert result.fell[i, j]
            assert result["t_fall"][i, j] == pytest.approx(t_fall, abs=2e-5)
            checked_fall += 1
        else:
            assert not result.fell[i, j]
            assert math.degrees(result["max_beta"][i, j] - beta.max()) == pytest.approx(0, abs=2e-3)
            assert math.degrees(result["min_beta"][i, j] - beta.min()) == pytest.approx(0, abs=2e-3)
            core_rate = (alpha[-1] - alpha[0]) / T_END
            assert result["mean_precession_rate"][i, j] == pytest.approx(core_rate, abs=1e-4)
            checked_up += 1
    assert checked_fall >= 1 and checked_up >= 3


# ----------------------------------------------------------------------------- sharding

SHARD_SCRIPT = textwrap.dedent(
    """
    import json, math, os, sys
    os.environ["EQX_ON_ERROR"] = "nan"  # (as the command sets it: programs persist)
    import numpy as np
    import jax
    import gyrofit
    from gyrofit._runtime.programs import program_seconds, set_program_folder
    from gyrofit.sweep import SweepGrid, parse_axis, run_sweep
    assert len(jax.devices()) == 4, jax.devices()
    set_program_folder(sys.argv[1])
    grid = SweepGrid(parse_axis("delta_dot:60:600:6"), parse_axis("beta:0:63:4"))
    x0 = gyrofit.preset("ccw_top")
    kw = dict(t_end=0.6, chunk_size=8, progress=False, analytic=False)
    sharded = run_sweep(grid, x0, **kw)
    single = run_sweep(grid, x0, devices=jax.devices()[:1], **kw)
    same = {k: bool(np.array_equal(sharded[k], single[k], equal_nan=True)) for k in sharded.metrics}
    print(json.dumps({"devices": sharded.n_devices, "chunk": sharded.chunk_size, "same": same,
                      "fell": int(sharded.fell.sum()), "spent": program_seconds(),
                      "metrics": {k: np.asarray(sharded[k]).tolist() for k in sharded.metrics}}))
    """
)


def test_sharded_run_equals_unsharded(tmp_path):
    """Four devices against one, the same numbers; a second process loads both programs, the
    sharded one's exported for the four devices and the other's for the one, traces neither,
    and gets the same numbers."""
    env = dict(
        os.environ,
        XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4",
        JAX_PLATFORMS="cpu",
    )
    reports, made = [], []
    for _ in range(2):
        proc = subprocess.run(
            [sys.executable, "-c", SHARD_SCRIPT, str(tmp_path)],
            capture_output=True, text=True, env=env, timeout=300,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-3000:]
        reports.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        made.append({p.name: p.stat().st_ino for p in tmp_path.iterdir()})
    first, second = reports
    assert first["devices"] == 4 and first["chunk"] == 8
    assert 0 < first["fell"] < 24
    assert all(first["same"].values()), first["same"]
    assert len(list(tmp_path.glob("sweep-sharded-*.jax"))) == 1
    assert len(list(tmp_path.glob("sweep-*.jax"))) == 2  # and the one-device program
    assert made[1] == made[0]  # loaded, not made again
    assert second["spent"]["tracing"] < 0.2 * first["spent"]["tracing"]
    assert second["metrics"] == first["metrics"] and all(second["same"].values())


# ----------------------------------------------------------------------------- CLI


def run_cli(args):
    try:
        return main(args)
    except SystemExit as stop:
        return stop.code


@pytest.fixture(autouse=True)
def _no_compilation_cache(monkeypatch):
    monkeypatch.setenv("GYROFIT_CACHE_DIR", "")


def test_cli_writes_csv_npz_json_png(tmp_path, capsys):
    out = tmp_path / "map"
    code = run_cli(
        [
            "sweep",
            "--preset",
            "ccw_top",
            "--x",
            "delta_dot:60:600:8",
            "--y",
            "beta:0:60:4",
            "--t-end",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    table = read_csv(
        out / "sweep.csv",
        required=(
            "delta_dot",
            "beta",
            "beta_deg",
            "fell",
            "t_fall",
            "max_beta_deg",
            "nutation_amplitude_deg",
            "mean_precession_rate",
            "analytic_fell",
        ),
    )
    assert len(table["fell"]) == 32
    np.testing.assert_allclose(table["beta_deg"][::8], [0, 20, 40, 60])
    np.testing.assert_allclose(table["beta"], np.radians(table["beta_deg"]))
    assert np.all(np.isnan(table["t_fall"][table["fell"] == 0]))
    npz = np.load(out / "sweep.npz")
    assert npz["fell"].shape == (4, 8) and str(npz["x_name"]) == "delta_dot"
    np.testing.assert_allclose(npz["y"], [0, 20, 40, 60])
    np.testing.assert_array_equal(npz["fell"].reshape(-1), table["fell"] == 1)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["axes"]["y"]["unit"] == "deg" and meta["points"] == 32
    assert meta["analytic"].startswith("approximate")  # the study's frame is not axisymmetric
    png = (out / "heatmap.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    printed = capsys.readouterr().out
    assert "32 points" in printed and "heavy-top prediction agrees" in printed


def test_cli_one_axis_over_a_parameter(tmp_path):
    out = tmp_path / "length"
    code = run_cli(
        [
            "sweep",
            "--ic",
            "96,10,45,0,0,0,0,300",
            "--degrees",
            "--x",
            "L_m:0.02:0.2:32",
            "--t-end",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    table = read_csv(out / "sweep.csv", required=("L_m", "fell"))
    fell = table["fell"]
    assert fell[-1] == 1 and fell[0] == 0  # a longer lever arm topples the same spin
    assert (out / "heatmap.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, message",
    [
        (["--x", "delta_dot:1:2"], "must be NAME:START:STOP:N"),
        (["--x", "omega:1:2:3"], "unknown sweep variable 'omega'"),
        (["--x", "delta_dot:1:2:0"], "N = 0 must be an integer >= 1"),
        (["--x", "beta:0:1:2", "--y", "beta:0:2:2"], "both sweep 'beta'"),
        (["--x", "L_m:-1:1:3"], "L_m: value -1"),
        (["--x", "delta_dot:1:2:100000", "--y", "beta:0:1:100000"], "points needs about"),
        (["--x", "delta_dot:1:2:4", "--fall-deg", "200"], "--fall-deg 200 must be below 180"),
        (["--x", "delta_dot:1:2:4", "--max-memory-mb", "0.001"], "fewer than one per device"),
    ],
)
def test_cli_errors(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    code = run_cli(["sweep", "--preset", "ccw_top", *args, "--no-progress", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_out_parent_must_exist(tmp_path, capsys):
    code = run_cli(
        [
            "sweep",
            "--preset",
            "ccw_top",
            "--x",
            "delta_dot:1:2:4",
            "--out",
            str(tmp_path / "missing" / "map"),
        ]
    )
    assert code == 2 and "does not exist" in capsys.readouterr().err


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_multi_process_run_equals_unsharded(tmp_path):
    """Two processes joined by jax.distributed (CPU, gloo), two CPU devices each (--cpu-devices),
    give the single-process results."""
    spec = ["--x", "delta_dot:60:600:8", "--y", "beta:0:63:4", "--t-end", "0.6"]
    out = tmp_path / "mp"
    env = dict(
        os.environ,
        JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{_free_port()}",
        JAX_NUM_PROCESSES="2",
        JAX_PLATFORMS="cpu",
        GYROFIT_CACHE_DIR="",
        XLA_FLAGS="",
    )
    command = [
        sys.executable,
        "-m",
        "gyrofit",
        "sweep",
        "--preset",
        "ccw_top",
        *spec,
        "--chunk",
        "8",
        "--cpu-devices",
        "2",
        "--no-progress",
        "--out",
        str(out),
    ]
    procs = [
        subprocess.Popen(
            command,
            env=dict(env, JAX_PROCESS_ID=str(k)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in range(2)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    for p, (_, stderr) in zip(procs, outputs):
        assert p.returncode == 0, stderr[-3000:]
    assert "on 4 device(s)" in outputs[0][0]
    table = read_csv(out / "sweep.csv")
    grid = SweepGrid(parse_axis("delta_dot:60:600:8"), parse_axis("beta:0:63:4"))
    single = sweep(
        grid, gyrofit.preset("ccw_top"), gyrofit.load_params(), t_end=0.6, analytic=False
    )
    for name, column in (
        ("fell", "fell"),
        ("t_fall", "t_fall"),
        ("max_beta", "max_beta_deg"),
        ("mean_precession_rate", "mean_precession_rate"),
    ):
        expected = single[name].reshape(-1).astype(float)
        if column.endswith("_deg"):
            expected = np.degrees(expected)
        # The CSV keeps 12 significant digits.
        np.testing.assert_allclose(table[column], expected, rtol=1e-11, atol=1e-12, equal_nan=True)


def test_analytic_model_declines_friction(params):
    grid = SweepGrid(parse_axis("delta_dot:100:400:4"))
    fields, note = _sweep.analytic_on_grid(
        grid, gyrofit.preset("ccw_top"), params.replace(bearing_damping=1e-6), 1.0, 7.0
    )
    assert fields is None and note.startswith("not applicable: friction")
    fields, note = _sweep.analytic_on_grid(grid, gyrofit.preset("ccw_top"), params, 1.0, 7.0)
    assert fields["fell"].shape == (4,) and note.startswith(
        "approximate: x and y moments about O differ by 4.5%"
    )


@pytest.mark.parametrize("beta_dot0", [3.0, -3.0])
def test_fall_time_with_initial_tilt_rate(params, beta_dot0):
    """Starting mid-nutation (tilting down, or up first): the elliptic-integral time to fall."""
    x0 = np.asarray(gyrofit.preset("ccw_top")).copy()
    x0[5] = beta_dot0
    grid = SweepGrid(parse_axis("delta_dot:60:600:8"), parse_axis("beta:2:50:4"))
    result = sweep(grid, x0, symmetric(params))
    top = result.analytic
    np.testing.assert_array_equal(result.fell, top["fell"])
    both = result.fell & (result["t_fall"] > 0)
    assert both.sum() >= 4
    np.testing.assert_allclose(result["t_fall"][both], top["t_fall"][both], atol=2e-5)
    up = ~result.fell
    np.testing.assert_allclose(result["max_beta"][up], top["beta_max"][up], atol=math.radians(2e-3))


def test_host_work_on_a_grid_goes_in_pieces_with_the_same_answer(params, monkeypatch):
    """The cost order and the heavy-top prediction are worked out a piece of the grid at a
    time (a huge grid's batched parameters would not fit in memory): the same numbers."""
    from gyrofit.sweep import _sweep

    grid = SweepGrid(parse_axis("delta_dot:60:600:9"), parse_axis("beta:0:50:5"))
    x0 = gyrofit.preset("ccw_top")
    whole, whole_note = _sweep.analytic_on_grid(grid, x0, params, 1.0, 7.0)
    cost = _sweep.estimated_cost(grid, grid.point_values(), x0, params, 1.0, 7.0)
    monkeypatch.setattr(_sweep, "PIECE", 7)  # 45 points: seven pieces, the last of three
    pieces, note = _sweep.analytic_on_grid(grid, x0, params, 1.0, 7.0)
    assert note == whole_note and pieces.keys() == whole.keys()
    for name in whole:
        np.testing.assert_array_equal(pieces[name], whole[name])
    joined = _sweep.in_pieces(
        lambda v: _sweep.estimated_cost(grid, v, x0, params, 1.0, 7.0), grid.point_values()
    )
    np.testing.assert_array_equal(joined, cost)
