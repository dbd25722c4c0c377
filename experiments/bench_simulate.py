"""Benchmark: gyrofit.simulate against SciPy DOP853 (NumPy right-hand side) and MuJoCo, at \
matched accuracy.

One run, same machine, same problem: the study's ccw_iso row, 7 s, outputs every 0.03 s. Accuracy is
chart-free: the largest rotation angle between a run's frame orientation and a tight reference
(gyrofit at rtol = atol = 1e-13), together with the rotor angle error. Each peer gets the loosest
setting (SciPy rtol, MuJoCo RK4 timestep) whose error is no worse than gyrofit's at its defaults,
and is then timed. Prints a table and the speed ratios; `--json FILE` also writes them.

    python experiments/bench_simulate.py [--repeats 5] [--json out.json]

MuJoCo is optional (`pip install ".[bench]"`); without it that row is skipped.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import gyrofit


# --- NumPy right-hand side: the same Newton–Euler model, with the constraint forces eliminated
# by hand (total angular momentum about O, plus the rotor's axial equation), body-rate state.
# Written for speed as a careful NumPy user would: 3-vectors as small arrays, cross products by
# hand (np.cross costs ~10 us a call on vectors this small), one 4 x 4 np.linalg.solve.
def _cross(a, b):
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def numpy_rhs_factory(params):
    I_f = np.asarray(params.I_frame)
    I_r = np.asarray(params.I_rotor)
    m, g, L = float(params.m_total), float(params.g), float(params.L)
    c_b, c_p = float(params.bearing_damping), float(params.pivot_damping)
    J = np.diag(I_f) + m * L**2 * np.diag([1.0, 1.0, 0.0])
    S = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    D = np.diag(I_r)

    def rhs(t, y):
        w, x, yq, z = y[0:4] / np.sqrt(y[0] ** 2 + y[1] ** 2 + y[2] ** 2 + y[3] ** 2)
        up = (2 * (x * z - w * yq), 2 * (yq * z + w * x), 1 - 2 * (x * x + yq * yq))
        omega, delta, delta_dot = y[4:7], y[7], y[8]
        c, s = np.cos(delta), np.sin(delta)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        I_r3 = Rz @ D @ Rz.T
        I_r3_dot = delta_dot * (S @ I_r3 - I_r3 @ S)
        omega_rotor = omega.copy()
        omega_rotor[2] += delta_dot
        h_rotor = I_r3 @ omega_rotor
        H = J @ omega + h_rotor
        # gravity's moment about O: r_OG x (m g), r_OG = (0, 0, L), g = -g up
        torque = np.array([m * g * L * up[1], -m * g * L * up[0], 0.0]) - c_p * omega
        A = np.empty((4, 4))
        A[:3, :3] = J + I_r3
        A[:3, 3] = I_r3[:, 2]
        A[3, :3] = I_r3[2, :]
        A[3, 3] = I_r3[2, 2]
        spin_terms = I_r3_dot @ omega_rotor
        b = np.empty(4)
        b[:3] = torque - spin_terms - _cross(omega, H)
        b[3] = -c_b * delta_dot - spin_terms[2] - _cross(omega, h_rotor)[2]
        acc = np.linalg.solve(A, b)
        o0, o1, o2 = omega
        q_dot = 0.5 * np.array(
            [
                -x * o0 - yq * o1 - z * o2,
                w * o0 + yq * o2 - z * o1,
                w * o1 - x * o2 + z * o0,
                w * o2 + x * o1 - yq * o0,
            ]
        )
        sum_rate = o2 + (o0 * up[0] + o1 * up[1]) / (1.0 + up[2])
        return np.concatenate([q_dot, acc[:3], [delta_dot, acc[3], sum_rate]])

    return rhs


def rotation_error(quats_a, quats_b):
    """Largest angle (rad) of the rotation between two sequences of unit quaternions.

    From the relative quaternion's vector part with atan2: arccos of a dot product near 1 would
    floor at ~4e-8 rad in float64.
    """
    a, b = np.asarray(quats_a), np.asarray(quats_b)
    w = np.sum(a * b, axis=1)
    v = a[:, :1] * b[:, 1:] - b[:, :1] * a[:, 1:] - np.cross(a[:, 1:], b[:, 1:])
    return float(np.max(2 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))))


def error_against(reference, quats, deltas):
    return max(
        rotation_error(reference.quaternion, quats),
        float(np.max(np.abs(np.asarray(deltas) - np.asarray(reference.delta)))),
    )


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def run_scipy(params, y0, ts, rtol):
    rhs = numpy_rhs_factory(params)
    sol = solve_ivp(rhs, (ts[0], ts[-1]), y0, method="DOP853", t_eval=ts, rtol=rtol, atol=rtol)
    quats = sol.y[0:4].T / np.linalg.norm(sol.y[0:4].T, axis=1, keepdims=True)
    return quats, sol.y[7]


def mujoco_model(params):
    import mujoco

    I_f, I_r = np.asarray(params.I_frame), np.asarray(params.I_rotor)
    L = float(params.L)
    diag_f = f"{I_f[0]} {I_f[1]} {I_f[2]}"
    diag_r = f"{I_r[0]} {I_r[1]} {I_r[2]}"
    xml = f"""
    <mujoco>
      <option gravity="0 0 {-float(params.g)}" integrator="RK4" timestep="1e-4">
        <flag contact="disable" constraint="disable" energy="enable"/>
      </option>
      <worldbody>
        <body name="frame">
          <joint name="pivot" type="ball" pos="0 0 0" damping="0"/>
          <inertial pos="0 0 {L}" mass="{float(params.m_frame)}" diaginertia="{diag_f}"/>
          <body name="rotor" pos="0 0 {L}">
            <joint name="bearing" type="hinge" axis="0 0 1" damping="0"/>
            <inertial pos="0 0 0" mass="{float(params.m_rotor)}" diaginertia="{diag_r}"/>
          </body>
        </body>
      </worldbody>
    </mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def run_mujoco(model, y0, ts, timestep):
    import mujoco

    model.opt.timestep = timestep
    data = mujoco.MjData(model)
    data.qpos[:4] = y0[0:4]
    data.qpos[4] = y0[7]
    data.qvel[:3] = y0[4:7]  # ball-joint velocity: angular velocity in the child (frame) body
    data.qvel[3] = y0[8]
    quats, deltas = [data.qpos[:4].copy()], [data.qpos[4]]
    steps = np.rint(np.diff(ts) / timestep).astype(int)
    for n in steps:
        mujoco.mj_step(model, data, nstep=int(n))
        quats.append(data.qpos[:4].copy())
        deltas.append(data.qpos[4])
    quats = np.asarray(quats)
    return quats / np.linalg.norm(quats, axis=1, keepdims=True), np.asarray(deltas)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()

    params = gyrofit.load_params()
    x0 = gyrofit.preset("ccw_iso")
    ts_np = np.round(np.arange(0, 7.0 + 1e-9, 0.03), 10)
    ts = jnp.asarray(ts_np)
    y0 = np.asarray(gyrofit.model._simulate.body_state(x0))

    start = time.perf_counter()
    traj = gyrofit.simulate(x0, ts, params)
    traj.ys.block_until_ready()
    compile_s = time.perf_counter() - start
    reference = gyrofit.simulate(x0, ts, params, rtol=1e-13, atol=1e-13)
    gyro_err = error_against(reference, traj.quaternion, traj.delta)
    gyro_s = best_of(lambda: gyrofit.simulate(x0, ts, params).ys.block_until_ready(), args.repeats)
    rows = [
        (
            "gyrofit (diffrax Dopri8, jit)",
            f"rtol=atol={gyrofit.model._simulate.DEFAULT_RTOL:g}",
            gyro_err,
            gyro_s,
        )
    ]

    chosen = None
    for rtol in (1e-8, 1e-9, 1e-10, 1e-11, 1e-12):
        quats, deltas = run_scipy(params, y0, ts_np, rtol)
        err = error_against(reference, quats, deltas)
        if err <= gyro_err:
            chosen = (rtol, err)
            break
    if chosen is None:
        chosen = (rtol, err)
    scipy_s = best_of(lambda: run_scipy(params, y0, ts_np, chosen[0]), max(1, args.repeats // 2))
    rows.append(
        ("SciPy solve_ivp DOP853, NumPy RHS", f"rtol=atol={chosen[0]:g}", chosen[1], scipy_s)
    )

    mujoco_s = None
    try:
        model = mujoco_model(params)
    except ImportError:
        model = None
        print("mujoco not installed: skipping (pip install '.[bench]')")
    if model is not None:
        picked = None
        for timestep in (4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5, 1.25e-5):
            quats, deltas = run_mujoco(model, y0, ts_np, timestep)
            err = error_against(reference, quats, deltas)
            if err <= gyro_err:
                picked = (timestep, err)
                break
        if picked is None:
            picked = (timestep, err)
        mujoco_s = best_of(
            lambda: run_mujoco(model, y0, ts_np, picked[0]), max(1, args.repeats // 2)
        )
        rows.append(
            ("MuJoCo RK4 (mj_step, nstep)", f"timestep={picked[0]:g} s", picked[1], mujoco_s)
        )

    print(
        f"ccw_iso, 7 s, {len(ts_np)} outputs; accuracy = max orientation/rotor-angle error vs "
        "gyrofit at 1e-13"
    )
    print(f"{'method':<36} {'setting':<22} {'error rad':>10} {'seconds':>9} {'ratio':>7}")
    for name, setting, err, seconds in rows:
        print(f"{name:<36} {setting:<22} {err:>10.2e} {seconds:>9.4f} {seconds / gyro_s:>6.1f}x")
    print(f"gyrofit compile + first run: {compile_s:.2f} s; steps: {int(traj.num_steps)}")
    figures = {
        "gyrofit_s": gyro_s,
        "gyrofit_compile_s": compile_s,
        "gyrofit_error_rad": gyro_err,
        "scipy_s": scipy_s,
        "scipy_rtol": chosen[0],
        "scipy_ratio": scipy_s / gyro_s,
        "mujoco_s": mujoco_s,
        "mujoco_ratio": None if mujoco_s is None else mujoco_s / gyro_s,
        "devices": [str(d) for d in jax.devices()],
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(figures, fh, indent=2)
    return figures


if __name__ == "__main__":
    main()
