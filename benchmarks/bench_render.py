"""Mesh rendering (:class:`t4m.render.MeshRenderer`, Embree) against the torch ray caster of the procedural
world (:func:`t4m.world.render`), on the same scene.

A large procedural house is exported in Matterport3D's format (``--levels`` stacked scenes, box faces split
into triangles of at most ``--max-edge`` metres: over a million triangles by default), read back with the
Matterport3D readers and rendered along level 0's tour: rgb + depth + labels at ``--height`` x ``--width``.

- ``mesh``: frames per second of the renderer for each thread count of ``--workers`` (the scaling);
- ``two casts``: the same with the semantic mesh cast separately, as Habitat's real files need (their
  ``_semantic.ply`` is not the ``.glb``'s triangles);
- ``ray caster``: the torch ray caster on the same scene's boxes (all torch threads, the ``paper`` preset's
  tiles), ``--raycast-frames`` frames.

Every row is the fastest of ``--repeats`` timed runs (the renderer and the ray caster alike), so that a
moment of contention on a shared machine does not decide the ratio.

    python benchmarks/bench_render.py                      # 480 x 640, 3 levels, 5 cm triangles
    python benchmarks/bench_render.py --workers 1 2 4      # the scaling with threads

Prints a table and, last, one JSON line (``speedup`` = mesh fps at the most workers / ray-caster fps). Beside
the wall-clock rate, the CPU seconds per frame (all threads): on a busy machine the wall clock measures the
share of the cores the benchmark got, ``cores / cpu_s_per_frame`` what the cores give when idle.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from collections.abc import Callable

import torch
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script

from t4m.render import MeshRenderer, load_house
from t4m.render.build import render_intrinsics
from t4m.render.renderer import available_cores
from t4m.world import get_preset, render
from t4m.world.export import export_matterport


def _cpu() -> float:
    """CPU seconds of this process (all its threads)."""
    t = os.times()
    return t.user + t.system


def _timed(run: Callable[[], object], frames: int, repeats: int) -> tuple[float, float]:
    """Frames per second and CPU seconds per frame of the fastest of ``repeats`` calls of ``run``."""
    best = (0.0, 0.0)
    for _ in range(repeats):
        start, cpu = time.perf_counter(), _cpu()
        run()
        fps = frames / (time.perf_counter() - start)
        if fps > best[0]:
            best = (fps, (_cpu() - cpu) / frames)
    return best


def _fps(
    renderer: MeshRenderer, pose: torch.Tensor, camera: torch.Tensor, size: tuple[int, int], repeats: int
) -> tuple[float, float]:
    """Frames per second and CPU seconds per frame of rendering ``pose`` (the fastest of ``repeats``)."""
    renderer.render(pose[:1], camera, *size)  # warm-up (first touch of the BVH pages)
    return _timed(lambda: renderer.render(pose, camera, *size), len(pose), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--height", type=int, default=480, help="image height (default: 480)")
    parser.add_argument("--width", type=int, default=640, help="image width (default: 640)")
    parser.add_argument("--frames", type=int, default=20, help="frames rendered per timing (default: 20)")
    parser.add_argument("--levels", type=int, default=3, help="levels of the exported house (default: 3)")
    parser.add_argument("--max-edge", type=float, default=0.05, help="longest triangle edge, metres (0.05)")
    parser.add_argument(
        "--workers",
        type=int,
        nargs="+",
        default=None,
        help="thread counts to time (default: 1 and all cores)",
    )
    parser.add_argument("--raycast-frames", type=int, default=2, help="frames of the ray caster (default: 2)")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed runs per row, the fastest is reported (default: 3)"
    )
    parser.add_argument("--no-two-casts", action="store_true", help="skip the separate-semantic-mesh timing")
    parser.add_argument("--seed", type=int, default=0, help="world seed (default: 0)")
    add_record_options(parser)
    args = parser.parse_args()
    size = (args.height, args.width)
    cores = available_cores()
    workers = args.workers or sorted({1, cores})
    camera = render_intrinsics(*size)

    with tempfile.TemporaryDirectory() as folder:
        exported = export_matterport(
            folder,
            {"train": 1},
            levels=args.levels,
            seed=args.seed,
            tour_frames=args.frames,
            max_edge=args.max_edge,
        )
        house = load_house(folder, exported[0].env.rpartition("_")[0])
    scene, pose = house.scene(0), exported[0].tour
    triangles = house.appearance.num_faces
    rows = []
    for count in workers:
        rows.append(
            ("mesh", count, *_fps(MeshRenderer(scene, workers=count), pose, camera, size, args.repeats))
        )
    if not args.no_two_casts:
        separate = dataclasses.replace(scene, face_object=None)
        timing = _fps(MeshRenderer(separate, workers=max(workers)), pose, camera, size, args.repeats)
        rows.append(("two casts", max(workers), *timing))
    threads = torch.get_num_threads()
    torch.set_num_threads(cores)
    preset = get_preset("paper")
    frames = pose[: args.raycast_frames]
    options = {"tile": preset.tile, "pairs_per_chunk": preset.pairs_per_chunk}
    raycast, raycast_cpu = _timed(
        lambda: render(exported[0].scene, frames, camera, *size, **options), len(frames), args.repeats
    )
    rows.append(("ray caster", cores, raycast, raycast_cpu))
    torch.set_num_threads(threads)

    print(f"{triangles:,} triangles, {args.height} x {args.width}, rgb + depth + labels, {cores} cores")
    print(f"{'renderer':<12} {'threads':>9} {'frames/s':>9} {'vs ray caster':>14} {'cpu s/frame':>12}")
    for name, count, fps, cpu_per_frame in rows:
        print(f"{name:<12} {count:>9} {fps:>9.2f} {fps / raycast:>13.1f}x {cpu_per_frame:>12.3f}")
    best = rows[len(workers) - 1]
    result = {
        "triangles": triangles,
        "height": args.height,
        "width": args.width,
        "cores": cores,
        "mesh_fps": {str(row[1]): round(row[2], 3) for row in rows if row[0] == "mesh"},
        "mesh_cpu_s_per_frame": {str(row[1]): round(row[3], 4) for row in rows if row[0] == "mesh"},
        "two_casts_fps": next((round(row[2], 3) for row in rows if row[0] == "two casts"), None),
        "two_casts_cpu_s_per_frame": next((round(row[3], 4) for row in rows if row[0] == "two casts"), None),
        "raycast_fps": round(raycast, 4),
        "raycast_cpu_s_per_frame": round(rows[-1][3], 3),
        "speedup": round(best[2] / raycast, 2),
        "idle_fps_estimate": round(cores / best[3], 2),
    }
    emit("bench_render", result, args)


if __name__ == "__main__":
    main()
