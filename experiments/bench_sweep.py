"""Benchmark: a 128 x 64 stability map of 7 s trajectories, gyrofit.sweep against per-point loops.

The grid is the one a user draws first: rotor spin delta_dot 50..600 rad/s x tilt beta0 0..45 deg
over the study's ccw_top state, fall angle 60 deg. gyrofit runs it batched (jax.vmap, chunks,
sharded over the CPU devices) after one compilation, which is timed separately. The peers run the
same ODE, tolerance and fall event point by point:

- SciPy ``solve_ivp`` (DOP853, rtol = atol = 1e-7, terminal event at the fall angle) with the
  closed-form right-hand side in plain Python floats (the fastest a NumPy user gets without a
  compiler); its per-point summaries come from the solver's own steps (less work than gyrofit's);
- MuJoCo (C engine, RK4 at a 1e-4 s step, the fall checked every 0.01 s), when installed;
- MuJoCo MJX (batched in JAX), when installed (``mujoco-mjx`` matching ``mujoco``), else skipped.

A loop costs the same per point anywhere on the grid, so each peer runs a random subsample and
its time is EXTRAPOLATED to the full grid (printed as such), after checking that it classifies
those points like gyrofit. Other engineers share this machine's cores: the load average is
printed with each timing, and ratios within one run are what to compare.

    python experiments/bench_sweep.py [--scipy-points 48] [--mujoco-points 8] [--host-devices 2]
                                      [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nx", type=int, default=128, help="delta_dot points (default 128)")
    parser.add_argument("--ny", type=int, default=64, help="beta0 points (default 64)")
    parser.add_argument("--t-end", type=float, default=7.0)
    parser.add_argument("--scipy-points", type=int, default=48, help="SciPy subsample (default 48)")
    parser.add_argument("--mujoco-points", type=int, default=8, help="MuJoCo subsample (default 8)")
    parser.add_argument(
        "--host-devices",
        type=int,
        default=0,
        help="split the CPU into this many JAX devices (default: JAX's default, 1)",
    )
    parser.add_argument("--json", help="also write the figures to this JSON file")
    return parser.parse_args()


ARGS = parse_args()
if ARGS.host_devices:  # must precede the first `import jax`
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "")
        + f" --xla_force_host_platform_device_count={ARGS.host_devices}"
    )

import jax  # noqa: E402
import numpy as np  # noqa: E402

import gyrofit  # noqa: E402
from gyrofit.model._simulate import body_state  # noqa: E402
from gyrofit.sweep import SweepGrid, batch_inputs, make_axis, parse_axis, plan_chunk, run_sweep  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_simulate import mujoco_model  # noqa: E402  (the same MJCF model in both benchmarks)

FALL_DEG = 60.0
TOL = 1e-7


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.2f} (1 min) {five:.2f} (5 min) on {os.cpu_count()} cores"


def python_rhs(params):
    """The closed-form equations of gyrofit.sweep._field in Python floats (for SciPy)."""
    m, L, g = float(params.m_total), float(params.L), float(params.g)
    mL2, mgL = m * L * L, m * g * L
    If = [float(v) for v in params.I_frame]
    Ix, Iy, Iz = (float(v) for v in params.I_rotor)
    ax, ay, az = If[0] + mL2, If[1] + mL2, If[2]
    cb, cp = float(params.bearing_damping), float(params.pivot_damping)

    def rhs(t, y):
        qw, qx, qy, qz, wx, wy, wz, delta, dd, _ = y
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w, x, yq, z = qw / n, qx / n, qy / n, qz / n
        up0, up1, up2 = 2 * (x * z - w * yq), 2 * (yq * z + w * x), 1 - 2 * (x * x + yq * yq)
        c, s = math.cos(delta), math.sin(delta)
        Jxx, Jyy, Jxy = Ix * c * c + Iy * s * s, Ix * s * s + Iy * c * c, (Ix - Iy) * c * s
        hx, hy, hz = Jxx * wx + Jxy * wy, Jxy * wx + Jyy * wy, Iz * (wz + dd)
        Hx, Hy, Hz = ax * wx + hx, ay * wy + hy, az * wz + hz
        bearing = -cb * dd
        rx = mgL * up1 - cp * wx - (wy * Hz - wz * Hy) - dd * (-2 * Jxy * wx + (Jxx - Jyy) * wy)
        ry = -mgL * up0 - cp * wy - (wz * Hx - wx * Hz) - dd * ((Jxx - Jyy) * wx + 2 * Jxy * wy)
        Axx, Ayy = ax + Jxx, ay + Jyy
        det = Axx * Ayy - Jxy * Jxy
        wdx, wdy = (Ayy * rx - Jxy * ry) / det, (Axx * ry - Jxy * rx) / det
        wdz = (-cp * wz - (ay - ax) * wx * wy - bearing) / az
        ddd = (bearing - (wx * hy - wy * hx)) / Iz - wdz
        return [
            0.5 * (-qx * wx - qy * wy - qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            wdx,
            wdy,
            wdz,
            dd,
            ddd,
            wz + (wx * up0 + wy * up1) / (1.0 + up2),
        ]

    return rhs


def scipy_point(rhs, y0, t_end, cos_fall):
    from scipy.integrate import solve_ivp

    def fallen(t, y):
        n = y[0] ** 2 + y[1] ** 2 + y[2] ** 2 + y[3] ** 2
        return 1 - 2 * (y[1] ** 2 + y[2] ** 2) / n - cos_fall

    fallen.terminal, fallen.direction = True, -1
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=TOL, atol=TOL, events=fallen)
    fell = sol.status == 1
    return fell, (float(sol.t_events[0][0]) if fell else math.nan)


def mujoco_point(model, y0, t_end, cos_fall, timestep=1e-4, check=0.01):
    import mujoco

    model.opt.timestep = timestep
    data = mujoco.MjData(model)
    data.qpos[:4], data.qpos[4] = y0[0:4], y0[7]
    data.qvel[:3], data.qvel[3] = y0[4:7], y0[8]
    block = int(round(check / timestep))
    for k in range(int(round(t_end / check))):
        mujoco.mj_step(model, data, nstep=block)
        w, x, y, z = data.qpos[:4] / np.linalg.norm(data.qpos[:4])
        if 1 - 2 * (x * x + y * y) <= cos_fall:
            return True, (k + 1) * check
    return False, math.nan


def time_loop(name, run_point, indices, y0s, sweep_fell, sweep_t_fall, n_total):
    start = time.perf_counter()
    outcomes = [run_point(y0s[k]) for k in indices]
    elapsed = time.perf_counter() - start
    fell = np.array([o[0] for o in outcomes])
    t_fall = np.array([o[1] for o in outcomes])
    agree = float(np.mean(fell == sweep_fell[indices]))
    both = fell & sweep_fell[indices]
    dt = (
        float(np.max(np.abs(t_fall[both] - sweep_t_fall[indices][both])))
        if both.any()
        else math.nan
    )
    per_point = elapsed / len(indices)
    print(
        f"{name}: {len(indices)} random points in {elapsed:.2f} s = {1 / per_point:.1f} traj/s; "
        f"EXTRAPOLATED to {n_total} points: {per_point * n_total:.0f} s; classifies "
        f"{100 * agree:.0f}% like gyrofit (max |t_fall diff| {dt:.2g} s); {load()}"
    )
    return {
        "points": len(indices),
        "elapsed_s": elapsed,
        "traj_per_s": 1 / per_point,
        "extrapolated_full_grid_s": per_point * n_total,
        "agreement": agree,
        "max_t_fall_diff_s": dt,
    }


def main():
    params = gyrofit.load_params()
    x0 = gyrofit.preset("ccw_top")
    grid = SweepGrid(parse_axis(f"delta_dot:50:600:{ARGS.nx}"), parse_axis(f"beta:0:45:{ARGS.ny}"))
    devices = jax.devices()
    print(
        f"grid: {grid.x.name} 50..600 rad/s x {grid.y.name} 0..45 deg = {grid.size} points of "
        f"{ARGS.t_end:g} s; JAX on {len(devices)} {devices[0].platform} device(s); {load()}"
    )

    # Compile once on a grid of one chunk's size, so that the timed run reuses the program.
    expected = plan_chunk(grid.size, len(devices), platform=devices[0].platform)
    warm = SweepGrid(make_axis("delta_dot", 50, 600, expected))
    start = time.perf_counter()
    chunk = run_sweep(warm, x0, params, t_end=ARGS.t_end, progress=False, analytic=False).chunk_size
    compile_s = time.perf_counter() - start
    before = load()
    result = run_sweep(grid, x0, params, t_end=ARGS.t_end, fall_deg=FALL_DEG, progress=True)
    gyro_s = result.elapsed_s
    rate = grid.size / gyro_s
    print(
        f"gyrofit.sweep: {grid.size} trajectories in {gyro_s:.1f} s = {rate:.0f} traj/s "
        f"after compile (warm-up with compile {compile_s:.1f} s; chunk {chunk}); "
        f"{int(result.fell.sum())} fell; {before} before, {load()} after"
    )
    if result.analytic is not None:
        agree = float(np.mean(result.analytic["fell"] == result.fell))
        print(
            f"  heavy-top prediction (x/y moments averaged) agrees at {100 * agree:.2f}% of points"
        )
    print(
        f"  goal: <= 60 s ({'met' if gyro_s <= 60 else 'NOT met'}), aim >= 500 traj/s "
        f"({'met' if rate >= 500 else 'not met'})"
    )
    figures = {
        "grid_points": grid.size,
        "t_end_s": ARGS.t_end,
        "devices": len(devices),
        "gyrofit": {
            "elapsed_s": gyro_s,
            "traj_per_s": rate,
            "compile_s": compile_s,
            "chunk": chunk,
        },
    }

    x0s, batch = batch_inputs(grid.axes, grid.point_values(), x0, params)
    y0s = [np.asarray(body_state(jax.numpy.asarray(x))) for x in x0s]
    sweep_fell = result.fell.reshape(-1)
    sweep_t_fall = result["t_fall"].reshape(-1)
    rng = np.random.default_rng(0)
    cos_fall = math.cos(math.radians(FALL_DEG))

    rhs = python_rhs(params)
    picks = rng.choice(grid.size, size=min(ARGS.scipy_points, grid.size), replace=False)
    scipy = time_loop(
        "SciPy solve_ivp DOP853 loop",
        lambda y0: scipy_point(rhs, y0, ARGS.t_end, cos_fall),
        picks,
        y0s,
        sweep_fell,
        sweep_t_fall,
        grid.size,
    )
    figures["scipy"] = scipy
    print(f"  ratio: gyrofit is {rate / scipy['traj_per_s']:.0f}x the SciPy loop's throughput")

    try:
        model = mujoco_model(params)
    except ImportError:
        print("MuJoCo: not installed (pip install mujoco); skipped")
    else:
        picks = rng.choice(grid.size, size=min(ARGS.mujoco_points, grid.size), replace=False)
        mj = time_loop(
            "MuJoCo C loop (RK4, 1e-4 s)",
            lambda y0: mujoco_point(model, y0, ARGS.t_end, cos_fall),
            picks,
            y0s,
            sweep_fell,
            sweep_t_fall,
            grid.size,
        )
        figures["mujoco"] = mj
        print(f"  ratio: gyrofit is {rate / mj['traj_per_s']:.0f}x the MuJoCo loop's throughput")
    try:
        from mujoco import mjx  # noqa: F401
    except ImportError:
        print("MuJoCo MJX: not installed (needs mujoco-mjx matching the installed mujoco); skipped")
        figures["mjx"] = None
    else:
        print(
            "MuJoCo MJX: importable, but no batched MJX fall map is written here yet (it could not "
            "be installed next to mujoco 4 to test one); skipped"
        )
        figures["mjx"] = None

    if ARGS.json:
        with open(ARGS.json, "w", encoding="utf-8") as fh:
            json.dump(figures, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
