"""Make the programs installed with gyrofit (``gyrofit/_programs/``), so a first run compiles
its fit's program without tracing and lowering it first.

A program depends on the fit's code, the libraries' versions, which unknowns are fitted and the
arrays' shapes, not on the numbers in them. So the programs are made from two recordings,
their observations repeated to the length of each frame bucket (``frame_bucket``) that holds a
recording of 90 to 600 frames (3 to 20 s at 30 frames a second):

- ``tests/data/mujoco_top_tilted.mp4``, a camera gyrofit knows nothing of: self-calibrated,
  the shutter and the timestamps unknown (any recording without a sidecar);
- ``data/videos/cw_top.mp4`` with its sidecar: the camera and the shutter known (gyrofit's own
  renders);

each fitted without friction (the default's first fit) and with it (``--friction on``, and
the default's where the recording shows friction), and the demo's four fits. Nothing is
compiled: each fit stops where its program would be made (``stopping_at_new_programs``), and
that is exported, compressed and written beside a manifest of the source files loaded when
they were made and the libraries' versions. Where those change, the programs no longer serve
(a first run traces as before) and ``tests/test_kernels.py`` says to run this again.

    python experiments/ship_programs.py            # about 3 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import concurrent.futures
import hashlib
import json
import lzma
import multiprocessing
import os
import pathlib
import sys
import tempfile
import time

os.environ["EQX_ON_ERROR"] = "nan"  # as the command runs: kernels persist
REPO = pathlib.Path(__file__).resolve().parent.parent
SELF_CALIBRATED = REPO / "tests" / "data" / "mujoco_top_tilted.mp4"
CAMERA_KNOWN = REPO / "data" / "videos" / "cw_top.mp4"
DEMO = [
    REPO / "data" / "videos" / f"{name}.mp4"
    for name in ("cw_top", "ccw_top", "ccw_front", "ccw_iso")
]
FRAMES = (90, 600)  # 3 to 20 s at 30 fps


def _extract(path: str):
    """The observations of the recording at ``path`` as the command extracts them (in a child
    process: the vision code stays out of the programs' manifest)."""
    from gyrofit.vision import extract

    return extract(path, progress=False)


def stretched(observations, n_frames: int):
    """``observations`` repeated (or cut) to ``n_frames`` frames at the same frame interval."""
    import numpy as np

    t = np.asarray(observations.t)
    interval = float(np.median(np.diff(t)))
    index = np.arange(n_frames) % len(t)
    per_frame = {
        name: np.asarray(getattr(observations, name))[index]
        for name in ("alpha", "beta", "gamma", "valid_alpha", "valid_beta", "valid_gamma", "shake")
    }
    pixels = {name: np.asarray(xy)[index] for name, xy in observations.pixels.items()}
    return observations.replace(t=t[0] + interval * np.arange(n_frames), pixels=pixels, **per_frame)


def file_hash(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write(path: pathlib.Path, data: bytes) -> None:
    """``data`` into ``path`` through a temporary file beside it (never half-written)."""
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_bytes(data)
    os.replace(temporary, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "gyrofit" / "_programs"))
    args = parser.parse_args()
    out = pathlib.Path(args.out)

    started = time.perf_counter()
    recordings = [SELF_CALIBRATED, CAMERA_KNOWN, *DEMO[1:]]
    spawn = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
        extracted = dict(zip(recordings, pool.map(_extract, [str(p) for p in recordings])))
    print(f"extracted {len(extracted)} recordings in {time.perf_counter() - started:.0f} s")

    from tqdm import tqdm

    from gyrofit import _kernels
    from gyrofit._constants import DEMO_FIT
    from gyrofit.fit import fit
    from gyrofit.fit._problem import frame_bucket

    # (label, observations, fit arguments) for every program to make
    buckets = sorted({frame_bucket(n) for n in range(FRAMES[0], FRAMES[1] + 1)})
    jobs = []
    for label, path in (("self-calibrated", SELF_CALIBRATED), ("camera known", CAMERA_KNOWN)):
        for n in buckets:
            for friction in ("off", "on"):
                jobs.append(
                    (
                        f"{label}, {n} frames, friction {friction}",
                        stretched(extracted[path], n),
                        {"friction": friction},
                    )
                )
    for path in DEMO:
        for friction in ("off", "on"):
            jobs.append(
                (
                    f"demo {path.stem}, friction {friction}",
                    extracted[path],
                    {"friction": friction, "fit_names": DEMO_FIT},
                )
            )

    made = {}  # program file name -> (what the program needs, the fits that need it)
    with tempfile.TemporaryDirectory() as kept:
        _kernels.set_kernel_folder(kept)  # empty: every program is new
        for label, observations, options in tqdm(jobs, desc="programs", unit="fit"):
            try:
                with _kernels.stopping_at_new_programs():
                    fit(observations, progress=False, **options)
            except _kernels.NewProgram as needed:
                name = _kernels.shipped_file_name(needed.kernel, needed.described, needed.specs)
                made.setdefault(name, (needed, []))[1].append(label)
            else:
                raise SystemExit(f"{label}: the fit made no program")
    out.mkdir(parents=True, exist_ok=True)
    for name, (needed, _) in tqdm(made.items(), desc="exporting", unit="program"):
        write(out / name, lzma.compress(needed.export().serialize(), preset=9))
    # every source file loaded now, the programs' tracing's included: what they can depend on
    files = _kernels.loaded_sources()
    fingerprint = _kernels.source_fingerprint(files)
    programs = {name: fits for name, (_, fits) in made.items()}
    manifest = {
        "made_by": "experiments/ship_programs.py",
        "fingerprint": fingerprint,
        # (each file's own hash says which changed, where the programs no longer serve)
        "files": {name: file_hash(_kernels.PACKAGE / name) for name in files},
        "libraries": _kernels.library_versions(),
        "programs": programs,
    }
    for stale in set(out.glob("*.jax.xz")) - {out / name for name in programs}:
        stale.unlink()
    write(out / "manifest.json", (json.dumps(manifest, indent=1) + "\n").encode())
    size = sum((out / name).stat().st_size for name in programs)
    print(
        f"{len(programs)} programs for {len(jobs)} fits, {size / 1e6:.2f} MB, in {out} "
        f"({time.perf_counter() - started:.0f} s); {len(files)} source files"
    )


if __name__ == "__main__":
    sys.exit(main())
