"""``gyrofit demo``: the study's four Table 2.1 runs, summarised in one table."""

from __future__ import annotations

import argparse

import jax.numpy as jnp

from .._params import load_params
from .._presets import PRESET_NAMES, preset, preset_view
from .._simulate import simulate, summarize


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="simulate the study's four Table 2.1 runs and print a summary table",
        description="Simulate the four initial conditions of the study's Table 2.1 for 7 s and "
        "print the mean precession rate, the tilt range and the conservation checks.",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    params = load_params()
    ts = jnp.linspace(0.0, 7.0, 234)
    header = (
        f"{'preset':<10} {'view':<6} {'precession rad/s':>17} {'beta min deg':>13} "
        f"{'beta max deg':>13} {'energy drift':>13} {'Lz drift':>10}"
    )
    print(header)
    print("-" * len(header))
    for name in PRESET_NAMES:
        s = summarize(simulate(preset(name), ts, params))
        print(
            f"{name:<10} {preset_view(name):<6} {s['mean_precession_rate']:>+17.4f} "
            f"{s['beta_min_deg']:>13.3f} {s['beta_max_deg']:>13.3f} "
            f"{s['energy_drift']:>13.1e} {s['angular_momentum_drift']:>10.1e}"
        )
    return 0
