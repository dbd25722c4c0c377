"""The study's initial-condition constraints (5) and (6), tested against stability sweeps.

Stage 2.2.1 of the study lists, among others,

    (5)  CW: delta_dot > 100 and for CCW: delta_dot < -100        ("or the system fails")
    (6)  delta_dot and gamma_dot have to be the same sign

and Table 2.1 then uses delta_dot = +400 / +500 for its CCW rows and -400 for CW. This script asks
the frictionless model (the study's own, via gyrofit.sweep) which of the two is physics:

A. Constraint (5): sweep delta_dot over both signs x the initial tilt beta0 (the rest from the
   ccw_top row), for two fall criteria (axis past 60 deg, and past the horizontal), and find the
   least |delta_dot| that keeps the toy up for 7 s; compare with 100 rad/s and with the heavy top
   (turning points; the sleeping-top Maxwell–Klein bound).
B. Constraint (6): sweep delta_dot x gamma_dot over all four sign combinations at beta0 = 4 deg.
C. Conventions: in gyrofit (z0 up, right-handed, delta about the upward axis) a positive rate is
   counter-clockwise seen from above. Which sense do the Table 2.1 rows precess in?
D. Friction (absent from the study's model): with a little bearing friction, where does the
   frame's own spin gamma_dot go when it starts against the rotor?

Writes constraints.json, constraints.md (the conclusions, with the numbers of this run) and two
heatmaps into --out (default experiments/out/constraints).

    python experiments/study_constraints.py [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time

import jax.numpy as jnp
import numpy as np

import gyrofit
from gyrofit.sweep import (
    SweepGrid,
    heavy_top,
    make_axis,
    maxwell_klein_rotor_spin,
    parse_axis,
    run_sweep,
)
from gyrofit.sweep._plot import plot_sweep
from gyrofit.sweep._result import write_result_files

T_END = 7.0
BETA0_DEG = (1.0, 4.0, 10.0, 20.0, 30.0)


def least_stable_spin(spins: np.ndarray, fell: np.ndarray, sign: int) -> float:
    """The least |delta_dot| of one sign above which every swept spin of that sign stayed up."""
    side = spins * sign > 0
    magnitude, down = np.abs(spins[side]), fell[side]
    order = np.argsort(magnitude)
    magnitude, down = magnitude[order], down[order]
    if down[-1]:
        return math.inf
    last_fall = np.nonzero(down)[0]
    return float(magnitude[last_fall[-1] + 1]) if last_fall.size else float(magnitude[0])


def analytic_threshold(x0, params, beta0, fall_deg, sign, symmetric) -> float:
    """The heavy-top spin threshold (falls within T_END) on a fine grid, axisymmetrised toy."""
    spins = sign * np.linspace(1.0, 600.0, 6000)
    states = np.tile(np.asarray(x0), (spins.size, 1))
    states[:, 1], states[:, 7] = math.radians(beta0), spins
    fell = heavy_top(states, symmetric, math.radians(fall_deg), T_END).fell
    return least_stable_spin(spins, fell, sign)


def symmetrised(params):
    inertia = np.asarray(params.I_frame)
    mean = 0.5 * (inertia[0] + inertia[1])
    return params.replace(I_frame=jnp.array([mean, mean, inertia[2]]))


def constraint_5(x0, params, out: pathlib.Path) -> dict:
    spins = make_axis("delta_dot", -600, 600, 241)  # 5 rad/s apart
    results = {}
    for fall_deg in (60.0, 90.0):
        rows = []
        for beta0 in BETA0_DEG:
            base = np.asarray(x0).copy()
            base[1] = math.radians(beta0)
            result = run_sweep(
                SweepGrid(spins),
                base,
                params,
                t_end=T_END,
                fall_deg=fall_deg,
                progress=False,
                analytic=False,
            )
            fell = result.fell
            rows.append(
                {
                    "beta0_deg": beta0,
                    "least_ccw_spin": least_stable_spin(spins.values, fell, +1),
                    "least_cw_spin": -least_stable_spin(spins.values, fell, -1),
                    "analytic_ccw": analytic_threshold(
                        x0, params, beta0, fall_deg, +1, symmetrised(params)
                    ),
                    "analytic_cw": -analytic_threshold(
                        x0, params, beta0, fall_deg, -1, symmetrised(params)
                    ),
                    "stayed_up_below_100": int(np.sum(~fell & (np.abs(spins.values) <= 100))),
                }
            )
        results[f"fall_{fall_deg:g}deg"] = rows
    grid = SweepGrid(make_axis("delta_dot", -600, 600, 121), parse_axis("beta:0:45:46"))
    result = run_sweep(grid, x0, params, t_end=T_END, fall_deg=60.0, progress=True, label="ccw_top")
    plot_sweep(result, out / "constraint5_delta_dot_beta.png")
    write_result_files(result, out / "constraint5")
    w3 = float(x0[4]) * math.cos(float(x0[1])) + float(x0[6])
    results["maxwell_klein_ccw"] = float(maxwell_klein_rotor_spin(symmetrised(params), w3))
    results["maxwell_klein_cw"] = -float(maxwell_klein_rotor_spin(symmetrised(params), -w3))
    return results


def constraint_6(x0, params, out: pathlib.Path) -> dict:
    base = np.asarray(x0).copy()
    base[1] = math.radians(4.0)
    grid = SweepGrid(make_axis("delta_dot", -600, 600, 121), make_axis("gamma_dot", -30, 30, 61))
    result = run_sweep(
        grid,
        base,
        params,
        t_end=T_END,
        fall_deg=60.0,
        progress=True,
        label="ccw_top at beta0 = 4 deg",
    )
    plot_sweep(result, out / "constraint6_delta_dot_gamma_dot.png")
    write_result_files(result, out / "constraint6")
    spin = np.broadcast_to(grid.x.values[None, :], grid.shape)
    frame = np.broadcast_to(grid.y.values[:, None], grid.shape)
    fell = result.fell
    opposite = spin * frame < 0
    fast = np.abs(spin) >= 200
    # The boundary on each side, per gamma_dot row: how far it moves per rad/s of gamma_dot.
    slopes = {}
    for sign, name in ((+1, "ccw"), (-1, "cw")):
        thresholds = np.array(
            [sign * least_stable_spin(grid.x.values, fell[i], sign) for i in range(grid.shape[0])]
        )
        ok = np.isfinite(thresholds)
        slopes[name] = float(np.polyfit(grid.y.values[ok], thresholds[ok], 1)[0])
    I_f3, I_r3 = float(params.I_frame[2]), float(params.I_rotor[2])
    up = ~fell
    L3 = (I_f3 + I_r3) * frame + I_r3 * spin  # axial momentum (alpha_dot0 cos beta0 is ~0.01)
    rate = result["mean_precession_rate"]
    same_sense = np.sign(rate[up]) == np.sign(L3[up])
    return {
        "points": grid.size,
        "opposite_sign_fast_points": int(np.sum(opposite & fast)),
        "opposite_sign_fast_stayed_up": int(np.sum(opposite & fast & ~fell)),
        "same_sign_fast_points": int(np.sum(~opposite & fast & (frame != 0))),
        "same_sign_fast_stayed_up": int(np.sum(~opposite & fast & (frame != 0) & ~fell)),
        "boundary_slope_ccw": slopes["ccw"],
        "boundary_slope_cw": slopes["cw"],
        "predicted_slope": -(I_f3 + I_r3) / I_r3,
        "precession_follows_L3_sign": float(np.mean(same_sense)),
        "precession_follows_rotor_sign": float(np.mean(np.sign(rate[up]) == np.sign(spin[up]))),
    }


def conventions(params) -> dict:
    ts = jnp.linspace(0.0, T_END, 701)
    rows = {}
    for name in gyrofit.PRESET_NAMES:
        x0 = gyrofit.preset(name)
        summary = gyrofit.summarize(gyrofit.simulate(x0, ts, params))
        rows[name] = {
            "delta_dot": float(x0[7]),
            "gamma_dot": float(x0[6]),
            "mean_precession_rate": summary["mean_precession_rate"],
            "beta_max_deg": summary["beta_max_deg"],
        }
    # ccw_top with gamma_dot reversed: still up? which way does it precess?
    x0 = gyrofit.preset("ccw_top").at[6].set(-4.0)
    summary = gyrofit.summarize(gyrofit.simulate(x0, ts, params))
    rows["ccw_top_gamma_dot_reversed"] = {
        "delta_dot": 400.0,
        "gamma_dot": -4.0,
        "mean_precession_rate": summary["mean_precession_rate"],
        "beta_max_deg": summary["beta_max_deg"],
    }
    return rows


def bearing_friction(params) -> dict:
    """Frame spin under bearing friction when it starts against the rotor
    (ccw_top, gamma_dot -4)."""
    damping = 1e-6  # N m s: the rotor's spin-down time I_rotor_zz / c is then ~28 s
    rubbing = params.replace(bearing_damping=damping)
    x0 = gyrofit.preset("ccw_top").at[6].set(-4.0)
    ts = jnp.linspace(0.0, 2.0, 201)
    traj = gyrofit.simulate(x0, ts, rubbing)
    gamma_dot = np.asarray(traj.gamma_dot)
    crossing = np.nonzero(gamma_dot > 0)[0]
    return {
        "bearing_damping_Nms": damping,
        "rotor_spin_down_time_s": float(params.I_rotor[2]) / damping,
        "gamma_dot_at": {
            f"{t:.2f}": float(g) for t, g in zip(np.asarray(ts)[::50], gamma_dot[::50])
        },
        "gamma_dot_turns_positive_at_s": float(np.asarray(ts)[crossing[0]])
        if crossing.size
        else None,
    }


def summary_text(c5, c6, conv, fric) -> str:
    r60, r90 = c5["fall_60deg"], c5["fall_90deg"]
    at4 = {r["beta0_deg"]: r for r in r60}[4.0]
    at4h = {r["beta0_deg"]: r for r in r90}[4.0]
    lines = [
        "# The study's constraints (5) and (6) against stability sweeps",
        "",
        "Frictionless model (the study's), rest of the state from Table 2.1's ccw_top row, 7 s.",
        "",
        "## Constraint (5): |delta_dot| > 100 rad/s",
        "",
        "Least |delta_dot| that keeps the toy up for 7 s (sweeps 5 rad/s apart; "
        "analytic: the heavy",
        "top with the frame's xx/yy moments averaged):",
        "",
        "| beta0 (deg) | fall past 60 deg: ccw / cw | analytic | "
        "past horizontal: ccw / cw | analytic |",
        "|---|---|---|---|---|",
    ]
    for a, b in zip(r60, r90):
        lines.append(
            f"| {a['beta0_deg']:g} | {a['least_ccw_spin']:.0f} / {a['least_cw_spin']:.0f} | "
            f"{a['analytic_ccw']:.0f} / {a['analytic_cw']:.0f} | {b['least_ccw_spin']:.0f} / "
            f"{b['least_cw_spin']:.0f} | {b['analytic_ccw']:.0f} / {b['analytic_cw']:.0f} |"
        )
    lines += [
        "",
        f"Sleeping-top (Maxwell–Klein) bound with the frame's spin gamma_dot = +4: "
        f"{c5['maxwell_klein_ccw']:.0f} / {c5['maxwell_klein_cw']:.0f} rad/s.",
        "",
        "**Physical, but not at 100 and not a fixed number.** A spin threshold is gyroscopic",
        "stabilisation itself (the lower turning point of the tilt moves past the fall angle "
        "below it).",
        f"For the study's beta0 = 4 deg the toy stays above 60 deg only for |delta_dot| >= "
        f"{at4['least_ccw_spin']:.0f} (ccw) / {abs(at4['least_cw_spin']):.0f} (cw) rad/s, "
        f"and keeps its axis above the horizontal for >= {at4h['least_ccw_spin']:.0f} / "
        f"{abs(at4h['least_cw_spin']):.0f}"
        " rad/s. The study's 100 is near, but below, the second: 'the top does not fall over'",
        "from a nearly upright start. The heavy top explains both numbers: as beta0 -> 0 it stays",
        "above a fall angle iff L3^2 > 2 I1 m g L (1 + cos fall), i.e. (frame not spinning)",
        "delta_dot > sqrt(2 I1 m g L (1 + cos fall)) / I_rotor_zz: sqrt(3)/2 of the Maxwell–Klein",
        "bound for 60 deg, 1/sqrt(2) of it for the horizontal. The threshold rises with the "
        "initial",
        "tilt (table), so '> 100 suffices' is wrong even for the horizontal criterion: between 100",
        "and ~110 rad/s the toy falls over. The two signs differ by ~12 rad/s because the "
        "frame's own",
        "spin gamma_dot = +4 adds (I_frame_zz + I_rotor_zz) gamma_dot to the axial momentum L3.",
        "",
        "**Sign convention.** Constraint (5) as printed ('CW: delta_dot > 100') contradicts "
        "the study's",
        "own Table 2.1 (CCW rows +400/+500, CW -400) and the right-hand rule: with z0 up, "
        "a positive",
        "rate is counter-clockwise seen from above. In gyrofit's conventions the table's CCW rows",
        "precess counter-clockwise: "
        + ", ".join(
            f"{k} delta_dot {v['delta_dot']:+.0f} -> "
            f"alpha_dot {v['mean_precession_rate']:+.2f} rad/s"
            for k, v in conv.items()
            if k in gyrofit.PRESET_NAMES
        )
        + ".",
        "So the constraint list has CW and CCW swapped; the table (and gyrofit) have "
        "ccw = positive.",
        "",
        "## Constraint (6): gamma_dot and delta_dot of the same sign",
        "",
        f"Sweep delta_dot -600..600 x gamma_dot -30..30 at beta0 = 4 deg ({c6['points']} points): "
        "of the opposite-sign points with |delta_dot| >= 200, "
        f"{c6['opposite_sign_fast_stayed_up']} of {c6['opposite_sign_fast_points']} stayed up "
        f"(same sign: {c6['same_sign_fast_stayed_up']} of {c6['same_sign_fast_points']}). "
        f"The fall boundary moves by {c6['boundary_slope_ccw']:+.2f} "
        f"(ccw side) / {c6['boundary_slope_cw']:+.2f} (cw side) rad/s of delta_dot per rad/s of "
        "gamma_dot, as the axial momentum predicts (-(I_frame_zz + I_rotor_zz) / I_rotor_zz = "
        f"{c6['predicted_slope']:+.2f}): gamma_dot only shifts the spin threshold a little. "
        "The Table 2.1 ccw_top state with gamma_dot reversed to -4 stays up (beta max "
        f"{conv['ccw_top_gamma_dot_reversed']['beta_max_deg']:.1f} deg) and still precesses "
        + (
            "counter-clockwise"
            if conv["ccw_top_gamma_dot_reversed"]["mean_precession_rate"] > 0
            else "clockwise"
        )
        + ".",
        "The precession sense follows the rotor's at "
        f"{100 * c6['precession_follows_rotor_sign']:.1f}% of "
        "the points that stayed up (the axial momentum's at "
        f"{100 * c6['precession_follows_L3_sign']:.1f}%).",
        "",
        "**Not physical as a requirement: it came from tuning.** In the frictionless model any",
        "gamma_dot works with a fast enough rotor. What the videos show is friction, absent from "
        "the",
        "study's model: with an assumed (not measured) bearing friction of "
        f"{fric['bearing_damping_Nms']:g} N m s "
        f"(rotor spin-down ~{fric['rotor_spin_down_time_s']:.0f} s), "
        "a frame started at gamma_dot = -4 against a +400 rad/s rotor is dragged round and turns "
        "with "
        f"the rotor after {fric['gamma_dot_turns_positive_at_s']} s. A real toy's frame therefore",
        "plausibly turns in the rotor's sense, and matching that by hand would make (6) look "
        "necessary.",
    ]
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/out/constraints", help="output folder")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for sub in ("constraint5", "constraint6"):
        (out / sub).mkdir(exist_ok=True)
    params = gyrofit.load_params()
    x0 = gyrofit.preset("ccw_top")
    start = time.perf_counter()
    c5 = constraint_5(x0, params, out)
    c6 = constraint_6(x0, params, out)
    conv = conventions(params)
    fric = bearing_friction(params)
    report = {
        "constraint_5": c5,
        "constraint_6": c6,
        "conventions": conv,
        "bearing_friction": fric,
        "elapsed_s": time.perf_counter() - start,
    }
    (out / "constraints.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    text = summary_text(c5, c6, conv, fric)
    (out / "constraints.md").write_text(text)
    print(text)
    print(f"wrote {out / 'constraints.json'}, {out / 'constraints.md'} and heatmaps in {out}")


if __name__ == "__main__":
    main()
