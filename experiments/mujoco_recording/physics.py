"""The toy's motion in MuJoCo, and the study's 8-state read from it.

The model of ``experiments/bench_simulate.py`` (a ball joint at the pivot O for the frame {3}, a
hinge about z3 at G = (0, 0, L) for the rotor {4}, RK4, contacts and constraints off), with
optional viscous friction (hinge damping = bearing, ball-joint damping = pivot). Visual geoms carry
no mass (``inertiafromgeom="false"``, explicit inertials). Steps of at most 1e-4 s land exactly on
every sub-frame time; times before 0 (the first frame's exposure) are reached by time reversal
(velocities and damping negated). The study's angles are read from MuJoCo's frame quaternion
(R = Rz(alpha) Rx(beta) Rz(gamma)), alpha and gamma unwrapped on the dense sub-frame grid; delta is
the hinge angle (continuous).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .exposure import make_plan
from .rotations import body_rates, euler_from_matrix, euler_rates, quat_from_euler, quat_to_matrix

MAX_STEP_S = 1e-4  # RK4 step bound: ~20 steps per rotor turn at 480 rad/s


def initial_qpos_qvel(x0):
    a, b, g, d, ad, bd, gd, dd = (float(v) for v in x0)
    qpos = np.concatenate([quat_from_euler(a, b, g), [d]])
    qvel = np.concatenate([body_rates(b, g, ad, bd, gd), [dd]])
    return qpos, qvel


def _integrate(model, data, times, sign):
    """qpos, qvel at increasing ``times`` (>= 0) from data's state at 0, steps <= MAX_STEP_S."""
    qpos, qvel = [data.qpos.copy()], [data.qvel.copy()]
    previous = 0.0
    for t in times[1:]:
        span = t - previous
        n = max(1, math.ceil(span / MAX_STEP_S - 1e-9))
        model.opt.timestep = span / n
        mujoco.mj_step(model, data, nstep=n)
        qpos.append(data.qpos.copy())
        qvel.append(sign * data.qvel)
        previous = t
    return qpos, qvel


def simulate_mujoco(model, x0, times):
    """States at sorted ``times`` (which include 0) from x0 at 0: (qpos (n, 5), qvel (n, 4))."""
    times = np.asarray(times, float)
    i0 = int(np.argmin(np.abs(times)))
    assert abs(times[i0]) < 1e-12
    qpos0, qvel0 = initial_qpos_qvel(x0)
    data = mujoco.MjData(model)
    damping = model.dof_damping.copy()
    # Forward from 0.
    data.qpos[:], data.qvel[:] = qpos0, qvel0
    fwd_p, fwd_v = _integrate(model, data, np.concatenate([[0.0], times[i0 + 1 :]]), 1.0)
    # Backward (time reversal: negated velocities and damping, integrated forward).
    back_times = -times[:i0][::-1]
    back_p, back_v = [], []
    if len(back_times):
        model.dof_damping[:] = -damping
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = qpos0, -qvel0
        back_p, back_v = _integrate(model, data, np.concatenate([[0.0], back_times]), -1.0)
        back_p, back_v = back_p[1:][::-1], back_v[1:][::-1]
        model.dof_damping[:] = damping
    model.opt.timestep = MAX_STEP_S
    return np.array(back_p + fwd_p), np.array(back_v + fwd_v)


def study_states(times, qpos, qvel, x0):
    """The 8-state at each time; alpha, gamma unwrapped along ``times`` and matched to x0 at 0."""
    R = quat_to_matrix(qpos[:, :4])
    alpha, beta, gamma = euler_from_matrix(R)
    alpha, gamma = np.unwrap(alpha), np.unwrap(gamma)
    i0 = int(np.argmin(np.abs(times)))
    for arr, ref in ((alpha, x0[0]), (gamma, x0[2])):
        arr += 2 * np.pi * np.round((ref - arr[i0]) / (2 * np.pi))
    ad, bd, gd = euler_rates(beta, gamma, qvel[:, :3])
    return np.stack([alpha, beta, gamma, qpos[:, 4], ad, bd, gd, qvel[:, 3]], -1)


def run_physics(case, toy, model, fps, t_end, subframes):
    """The plan of the case's frames (its ``timing``'s, else k / fps) and the motion at them."""
    frame_times = None if case.timing is None else case.timing.frames(fps, t_end)[0]
    plan = make_plan(
        fps, t_end, subframes, case.shutter, frame_times=frame_times, opening=case.opening
    )
    qpos, qvel = simulate_mujoco(model, case.x0, plan.times)
    states = study_states(plan.times, qpos, qvel, case.x0)
    return plan, qpos, qvel, states
