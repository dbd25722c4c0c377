"""Render speed: frames per second at 640x480, plain and with the recording preset.

Goal (issue 3): >= 30 frames/s plain at 640x480 on the 2-core development machine.
Peer, in the same run: matplotlib's mplot3d (Poly3DCollection, its own painter's sort) drawing the
same quads at the same size, the obvious pure-Python way to animate a mesh.

    python experiments/bench_render.py            # about a minute
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import gyrofit
import gyrofit.render as gr


def time_frames(shot: gr.Shot, n: int | None = None) -> float:
    """Seconds per frame over the shot's frames (or the first n)."""
    frames = shot.frames()
    next(frames)  # warm-up: first-call allocations
    count, start = 0, time.perf_counter()
    for _ in frames:
        count += 1
        if n is not None and count >= n:
            break
    return (time.perf_counter() - start) / count


def matplotlib_seconds_per_frame(shot: gr.Shot, n: int = 5) -> float:
    """The same quads drawn by mplot3d into a 640x480 Agg canvas, with flat colours."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    scene = shot.rasterizer.scene
    fig = plt.figure(figsize=(6.4, 4.8), dpi=100)
    ax = fig.add_subplot(projection="3d")
    ax.set_axis_off()
    ax.set_xlim(-0.05, 0.05), ax.set_ylim(-0.05, 0.05), ax.set_zlim(-0.07, 0.1)
    ax.view_init(elev=30, azim=-37.5 - 90)
    collection = Poly3DCollection([], facecolors=scene.base_bgr[:, ::-1] / 255.0, edgecolors="none")
    ax.add_collection3d(collection)

    def world_quads(pose):
        verts = np.empty_like(scene.vertices)
        for b, (v0, v1) in enumerate(scene.vertex_ranges):
            verts[v0:v1] = scene.vertices[v0:v1] @ pose[b].T
        return verts[scene.quads]

    collection.set_verts(world_quads(shot.poses[0, 0]))
    fig.canvas.draw()
    start = time.perf_counter()
    for k in range(1, n + 1):
        collection.set_verts(world_quads(shot.poses[k, 0]))
        fig.canvas.draw()
        np.asarray(fig.canvas.buffer_rgba())
    plt.close(fig)
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=150, help="plain frames timed per case")
    parser.add_argument(
        "--recording-frames", type=int, default=12, help="recording-preset frames timed"
    )
    args = parser.parse_args()
    params = gyrofit.load_params()
    x0 = gyrofit.preset("ccw_iso")
    t_end = (args.frames + 2) / 30.0

    print(f"{'case':<34} {'ms/frame':>9} {'frames/s':>9}")
    rows = {}
    for view in ("top", "front", "iso"):
        for ss in (1, 2):
            shot = gr.make_shot(
                x0, view=view, size=(640, 480), t_end=t_end, supersample=ss, params=params
            )
            seconds = time_frames(shot, args.frames)
            rows[(view, ss)] = seconds
            print(
                f"{f'plain {view}, supersample {ss}':<34} {1e3 * seconds:>9.2f} {1 / seconds:>9.1f}"
            )

    start = time.perf_counter()
    rec = gr.make_shot(
        x0,
        view="iso",
        size=(640, 480),
        t_end=(args.recording_frames + 2) / 30.0,
        recording=gr.RECORDING,
        seed=0,
        params=params,
    )
    prep = time.perf_counter() - start
    seconds = time_frames(rec, args.recording_frames)
    print(
        f"{f'recording iso ({rec.n_subframes} sub-frames)':<34} {1e3 * seconds:>9.1f} "
        f"{1 / seconds:>9.2f}"
    )
    print(
        f"  (recording set-up, one simulation over all sub-frame times incl. compile: {prep:.1f} s)"
    )

    shot = gr.make_shot(x0, view="iso", size=(640, 480), t_end=0.4, supersample=1, params=params)
    peer = matplotlib_seconds_per_frame(shot)
    ours = rows[("iso", 1)]
    print(f"{'peer: matplotlib mplot3d, iso':<34} {1e3 * peer:>9.1f} {1 / peer:>9.1f}")
    print(
        f"\ngyrofit.render plain iso is {peer / ours:.0f}x faster than mplot3d on the same mesh "
        f"({shot.rasterizer.scene.n_faces} quads)"
    )
    slowest = max(rows.values())
    verdict = "meets" if 1 / slowest >= 30 else "MISSES"
    print(f"slowest plain case: {1 / slowest:.0f} frames/s, {verdict} the 30 frames/s goal")


if __name__ == "__main__":
    main()
