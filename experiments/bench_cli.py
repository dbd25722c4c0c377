"""How long the command line takes, first run and second run, against the floor no work avoids.

The floor is ``python -c "import jax, diffrax"``, timed just before each run (this machine's
speed drifts by 3x from day to day and by 1.5x within minutes, so only ratios to it mean
anything; each ratio is of a run and its own floor). Each command runs in a fresh process
with its own empty cache folder for the first run; the second run reuses it. ``gyrofit fit`` is
also run on a copy of the recording under a new name each time: its programs are shared, but
its extraction is not (a rerun of the same recording reads its extraction back). ``gyrofit
fit`` writes where its seconds went into ``fit.json`` (``timings_s``: start-up, imports,
extraction, the fit's tracing, lowering, compiling, cache loading and computing, and drawing
``fit.png``); the rest of the wall time is the other files and the process's exit.

    python experiments/bench_cli.py [--video data/videos/cw_top.mp4] [--repeats 3] [--first-runs 1]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parent.parent
# the installed command itself (it sets up the caches the way a user gets them)
GYROFIT = [shutil.which("gyrofit", path=str(pathlib.Path(sys.executable).parent)) or "gyrofit"]


def timed(command: list[str], env: dict[str, str], cwd: str) -> float:
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr}")
    return seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", default=str(REPO / "data" / "videos" / "cw_top.mp4"))
    parser.add_argument("--repeats", type=int, default=3, help="second runs (median reported)")
    parser.add_argument(
        "--first-runs",
        type=int,
        default=1,
        help="first runs, each with a fresh cache (the median of their ratios reported)",
    )
    parser.add_argument(
        "--only",
        choices=("fit", "simulate", "sweep", "sweep-sharded"),
        action="append",
        help="these commands",
    )
    parser.add_argument("--out", default=str(REPO / "experiments" / "out" / "bench_cli.json"))
    args = parser.parse_args()
    # gyrofit's bytecode as `pip install` leaves it: a source file newer than its .pyc would
    # otherwise be compiled again in every run (PYTHONDONTWRITEBYTECODE, as on this machine)
    import compileall

    compileall.compile_dir(str(REPO / "gyrofit"), quiet=1)
    work = tempfile.mkdtemp(prefix="gyrofit-bench-cli-")
    base_env = {k: v for k, v in os.environ.items() if not k.startswith(("GYROFIT_", "JAX_"))}

    def floor_s() -> float:
        return timed([sys.executable, "-c", "import jax, diffrax"], base_env, work)

    help_s = statistics.median(timed([*GYROFIT, "--help"], base_env, work) for _ in range(3))
    numpy_s = statistics.median(
        timed([sys.executable, "-c", "import numpy"], base_env, work) for _ in range(3)
    )
    # inside the floor: JAX's numeric types (1.1 s for ml_dtypes 0.7.0, 0.1 s for 0.6.0)
    ml_dtypes_s = statistics.median(
        timed([sys.executable, "-c", "import numpy, ml_dtypes"], base_env, work) for _ in range(3)
    )
    video = pathlib.Path(args.video).resolve()  # the runs start in a folder of their own

    def copy_of_video(i: int) -> str:
        """The recording under another name (its sidecar too): a recording gyrofit has not read,
        of the same length (its programs are shared, its extraction is not)."""
        copy = pathlib.Path(work) / f"recording-{i}{video.suffix}"
        shutil.copyfile(video, copy)
        if (sidecar := video.with_suffix(".json")).is_file():
            shutil.copyfile(sidecar, copy.with_suffix(".json"))
        return str(copy)

    jobs = {
        "fit": lambda i: [*GYROFIT, "fit", str(video), "--out", "fit-out"],
        "simulate": lambda i: [*GYROFIT, "simulate", "--preset", "ccw_top", "--out", "traj.csv"],
        # a small map (one device): the exported sweep program against tracing it anew
        "sweep": lambda i: [
            *GYROFIT, "sweep", "--preset", "ccw_top", "--x", "delta_dot:100:600:16",
            "--y", "beta:0:40:8", "--t-end", "2", "--no-progress", "--out", "sweep-out",
        ],
        # the same map sharded over two CPU devices (jax.shard_map: its own program)
        "sweep-sharded": lambda i: [
            *GYROFIT, "sweep", "--preset", "ccw_top", "--x", "delta_dot:100:600:16",
            "--y", "beta:0:40:8", "--t-end", "2", "--no-progress", "--cpu-devices", "2",
            "--out", "sweep-out",
        ],
    }  # fmt: skip
    # each variant: the environment it adds and the recording of each run (None: the same)
    variants = {
        "": ({}, None),  # the same command again
        " (compilation cache only)": ({"GYROFIT_PROGRAM_DIR": ""}, None),
    }
    # The machine's speed drifts within minutes: every run is paired with a floor timed just
    # before it, and the ratios are of those pairs.
    rows, timings, floors = {}, {}, []
    for name, job in jobs.items():
        if args.only and name not in args.only:
            continue
        runs = dict(variants)
        if name == "fit":  # and each second run on a recording it has not read yet
            runs[" (another recording each run)"] = ({}, copy_of_video)
        for suffix, (settings, recording) in runs.items():
            cache = pathlib.Path(work) / f"cache-{name}-{len(rows)}"
            env = {**base_env, "GYROFIT_CACHE_DIR": str(cache), **settings}

            def command(i, job=job, recording=recording):
                argv = job(i)
                if recording is None:
                    return argv
                return [recording(i) if a == str(video) else a for a in argv]

            label = name + suffix
            firsts, first_ratios = [], []
            for _ in range(args.first_runs):  # (the last one's cache serves the second runs)
                shutil.rmtree(cache, ignore_errors=True)
                floors.append(floor_s())
                firsts.append(timed(command(0), env, work))
                first_ratios.append(firsts[-1] / floors[-1])
            if name == "fit":
                timings[f"{label} first"] = fit_timings(work)
            seconds, ratios = [], []
            for i in range(1, args.repeats + 1):
                floors.append(floor_s())
                seconds.append(timed(command(i), env, work))
                ratios.append(seconds[-1] / floors[-1])
            if name == "fit":
                timings[f"{label} second"] = fit_timings(work)
            rows[label] = {
                "first_s": statistics.median(firsts),
                "first_ratio": statistics.median(first_ratios),
                "first_ratios": first_ratios,
                "second_s": statistics.median(seconds),
                "second_ratio": statistics.median(ratios),
            }
            shutil.rmtree(cache, ignore_errors=True)
            print(label, json.dumps(rows[label]), flush=True)
    floor = statistics.median(floors)
    result = {
        "floor_import_jax_diffrax_s": floor,
        "floor_range_s": [min(floors), max(floors)],
        "import_numpy_s": numpy_s,
        "import_numpy_ml_dtypes_s": ml_dtypes_s,
        "ml_dtypes_version": importlib.metadata.version("ml_dtypes"),
        "help_s": help_s,
        "rows": rows,
        "fit_timings_s": timings,
    }
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(
        f"\nfloor (python -c 'import jax, diffrax'): median {floor:.2f} s "
        f"({min(floors):.2f}-{max(floors):.2f} s over the run); numpy: {numpy_s:.2f} s"
    )
    print(f"numpy and ml_dtypes {result['ml_dtypes_version']}: {ml_dtypes_s:.2f} s")
    print(f"gyrofit --help: {help_s:.2f} s ({help_s / numpy_s:.1f}x numpy's import)\n")
    print("| command | first run | second run (median) |")
    print("|---|---|---|")
    for label, r in rows.items():
        print(
            f"| {label} | {r['first_s']:.1f} s ({r['first_ratio']:.1f}x floor) | "
            f"{r['second_s']:.1f} s ({r['second_ratio']:.1f}x floor) |"
        )
    if timings:
        keys = list(next(iter(timings.values())))
        print("\n| fit run | " + " | ".join(keys) + " |")
        print("|---|" + "---|" * len(keys))
        for label, t in timings.items():
            print(f"| {label} | " + " | ".join(f"{t[k]:.2f}" for k in keys) + " |")
    shutil.rmtree(work, ignore_errors=True)


def fit_timings(work: str) -> dict[str, float]:
    return json.loads((pathlib.Path(work) / "fit-out" / "fit.json").read_text())["timings_s"]


if __name__ == "__main__":
    main()
