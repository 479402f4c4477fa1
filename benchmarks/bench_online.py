"""Frames per second of the online mapper's step, and the latency of its map, in torch and ONNX Runtime.

For each backbone (MiT-B0, MiT-B2 by default, random weights), memory (``bam``, bidirectional, and
``gru``, causal: its map() runs no backward direction), each precision (``fp32``;
``bf16``: ``torch.autocast`` on the CPU, torch only) and each runtime (``torch``: :class:`t4m.OnlineMapper`;
``onnx``: the graphs of :func:`t4m.online.export.export_mapper` run by ``examples/run_exported_mapper.py``'s
ONNX Runtime mapper), ``--frames`` steps of 480 x 640 frames (depth ray-cast in a box room along a walk,
random RGB) are timed into a 500 x 500 map of 2 cm cells after ``--warmup`` untimed ones. Then ``map()``
(the backward direction over a full window of 20 frames, or of each ``--windows``, the memory's head, the
decoder) is timed on a 250 x 250 map after that many frames: the first call (the box of the seen cells
decoded, here nearly the whole map) and the call after one more frame (both runtimes decode only the part
of the map that changed, and run the backward direction again only on the cells of the frames entering and
leaving the window). After a third frame the torch mapper's ``memory()`` is timed too: the backward
direction and the memory's head without the decoder, what a bidirectional memory's window costs by itself;
then its map grows to twice its side and map() is timed once more (the seen cells' box decoded, the rest a
blank map's scores). On a CPU without native bf16 products the torch mapper runs ``bf16`` in fp32
(``ran_in``).

    python benchmarks/bench_online.py                         # as above
    python benchmarks/bench_online.py --quick                 # MiT-B0, 240 x 320 into 250 x 250, 3 frames
    python benchmarks/bench_online.py --runtimes torch --precisions bf16 --backbones mit_b0
    python benchmarks/bench_online.py --memories bam --windows 20 8 4 2   # map() against the window

Prints a table and, last, one JSON line: per ``backbone/memory/precision/runtime`` the frames per second
of step, the seconds of the two map() calls, and of memory() and map() after growing (torch only).
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from _record import HERE, add_record_options, emit, significant  # benchmarks/_record.py, beside this script
from bench_projection import make_inputs

from t4m.models.trans4map import build_trans4map
from t4m.online import WINDOW, OnlineMapper
from t4m.online.export import export_mapper

RESOLUTION = 0.02
"""Metres per cell of the maps (the paper's)."""


LATENCIES = ("map", "map_after_step", "memory", "map_after_grow")
"""The timed calls of :func:`_latency`, in the table's order."""


def _exported_mapper_class() -> type:
    """``ExportedMapper`` of examples/run_exported_mapper.py (the runtime that does not import t4m)."""
    path = HERE.parent / "examples" / "run_exported_mapper.py"
    spec = importlib.util.spec_from_file_location("run_exported_mapper", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ExportedMapper


def _has_onnx() -> bool:
    """Whether ONNX export and ONNX Runtime are installed (the ``export`` extra)."""
    return all(importlib.util.find_spec(name) for name in ("onnx", "onnxscript", "onnxruntime"))


def _frames(count: int, image: tuple[int, int]) -> list[tuple[torch.Tensor, ...]]:
    """``count`` frames (rgb (3, H, W) uint8, depth (H, W) m, pose (4, 4), intrinsics (3, 3))."""
    depth, pose, intrinsics = make_inputs(count, image)
    rgb = torch.randint(
        0, 256, (count, 3, *image), dtype=torch.uint8, generator=torch.Generator().manual_seed(0)
    )
    return [(rgb[t], depth[0, t], pose[0, t], intrinsics) for t in range(count)]


def _shift(map_side: int) -> torch.Tensor:
    """World shift of cell (0, 0) that centres a ``map_side`` map on the benchmark's room."""
    room_centre = 2.5
    return torch.tensor(
        [room_centre - map_side * RESOLUTION / 2, 0.0, room_centre - map_side * RESOLUTION / 2]
    )


def _timed(call: Callable[[], object]) -> float:
    """Seconds of one ``call()``."""
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def _latency(mapper, frames, steps) -> dict[str, float]:
    """Seconds of map() after ``steps`` frames (``map_seconds``: the first call, every seen cell decoded) and
    after one more frame (``map_after_step_seconds``: only the part that changed); for an
    :class:`OnlineMapper` also of memory() after a third frame (``memory_seconds``) and of map() after the
    map grows to twice its side around it (``map_after_grow_seconds``: the seen cells' box decoded, the new
    cells' scores those of a blank map). The exported runtime has neither memory() nor grow()."""
    for k in range(steps):
        mapper.step(*frames[k % len(frames)])
    seconds = {"map_seconds": _timed(mapper.map)}
    mapper.step(*frames[steps % len(frames)])
    seconds["map_after_step_seconds"] = _timed(mapper.map)
    if isinstance(mapper, OnlineMapper):
        mapper.step(*frames[(steps + 1) % len(frames)])
        seconds["memory_seconds"] = _timed(mapper.memory)
        height, width = mapper.map_size
        mapper.grow((2 * height, 2 * width), (height // 2, width // 2))
        seconds["map_after_grow_seconds"] = _timed(mapper.map)
    return seconds


def _step_rate(mapper, frames, warmup) -> float:
    """Frames per second of ``mapper.step`` over ``frames`` after ``warmup`` untimed ones."""
    for frame in frames[:warmup]:
        mapper.step(*frame)
    return (len(frames) - warmup) / _timed(lambda: [mapper.step(*frame) for frame in frames[warmup:]])


def time_torch(model, frames, map_side, latency_side, precision, warmup, windows) -> tuple:
    """Frames per second of step on a map_side map, the precision the mapper ran in, and per window the
    latencies of :func:`_latency` on a latency_side map after that many frames."""
    mapper = OnlineMapper(model, precision=precision)
    mapper.reset((map_side, map_side), _shift(map_side))
    fps = _step_rate(mapper, frames, warmup)
    latencies = {}
    for window in windows:
        mapper = OnlineMapper(model, window=window, precision=precision)
        mapper.reset((latency_side, latency_side), _shift(latency_side))
        latencies[window] = _latency(mapper, frames, window)
    return fps, mapper.precision, latencies


def time_onnx(model, frames, map_side, latency_side, warmup, image, windows) -> tuple:
    """As :func:`time_torch`, for the exported graphs in ONNX Runtime."""
    runtime = _exported_mapper_class()
    arrays = [tuple(x.numpy() for x in frame) for frame in frames]
    with tempfile.TemporaryDirectory() as folder:
        export_mapper(model, Path(folder) / "step", image, (map_side, map_side), "onnx")
        mapper = runtime(Path(folder) / "step")
        mapper.reset(_shift(map_side).numpy())
        fps = _step_rate(mapper, arrays, warmup)
        latencies = {}
        for window in windows:
            export_mapper(model, Path(folder) / "map", image, (latency_side, latency_side), "onnx", window)
            mapper = runtime(Path(folder) / "map")
            mapper.reset(_shift(latency_side).numpy())
            latencies[window] = _latency(mapper, arrays, window)
        return fps, "fp32", latencies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="MiT-B0, 240 x 320 into 250 x 250, 3 frames")
    parser.add_argument("--backbones", nargs="+", default=None, help="timm names (default mit_b0 mit_b2)")
    parser.add_argument(
        "--memories", nargs="+", default=["bam", "gru"], help="registered memories (bidirectional or causal)"
    )
    parser.add_argument("--precisions", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"])
    parser.add_argument(
        "--runtimes",
        nargs="+",
        choices=("torch", "onnx"),
        default=None,
        help="default: torch, and onnx where the export extra (pip install -e '.[export]') is installed",
    )
    parser.add_argument("--frames", type=int, default=None, help="timed steps (default 10; --quick 3)")
    parser.add_argument("--image", type=int, nargs=2, default=None, metavar=("H", "W"), help="frame pixels")
    parser.add_argument("--map", type=int, default=None, help="cells of the step's square map (500)")
    parser.add_argument("--latency-map", type=int, default=None, help="cells of map()'s square map (250)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps before them")
    parser.add_argument(
        "--windows",
        type=int,
        nargs="+",
        default=[WINDOW],
        help=f"frames a bidirectional memory's map() reads back (default {WINDOW}); map() is timed after "
        "that many frames, for each window given",
    )
    add_record_options(parser)
    args = parser.parse_args()
    image, map_side, latency_side = ((240, 320), 250, 250) if args.quick else ((480, 640), 500, 250)
    image = tuple(args.image) if args.image else image
    map_side, latency_side = args.map or map_side, args.latency_map or latency_side
    backbones = args.backbones or (["mit_b0"] if args.quick else ["mit_b0", "mit_b2"])
    timed = args.frames or (3 if args.quick else 10)
    runtimes = args.runtimes or ["torch", *(["onnx"] if _has_onnx() else [])]
    if "onnx" in runtimes and not _has_onnx():
        parser.error("--runtimes onnx needs the export extra: pip install -e '.[export]'")
    frames = _frames(timed + args.warmup, image)
    results: dict[str, dict[str, float]] = {}
    print(
        f"{image[0]} x {image[1]} frames into {map_side} x {map_side} cells of {RESOLUTION} m; map() on "
        f"{latency_side} x {latency_side} after {WINDOW} frames; {torch.get_num_threads()} threads"
    )
    header = ("ran in", "step frames/s", "map() s", "next map() s", "memory() s", "grown map() s")
    print(f"{'backbone/memory/precision/runtime':<32}" + "".join(f"{h:>15}" for h in header))
    for backbone, memory in itertools.product(backbones, args.memories):
        torch.manual_seed(0)
        model = build_trans4map(backbone, memory, map_size=(map_side, map_side), resolution=RESOLUTION).eval()
        for precision in args.precisions:
            for runtime in runtimes:
                if runtime == "onnx" and precision != "fp32":
                    continue  # the exported graphs are float32: ONNX Runtime's CPU kernels have no bf16 GEMM
                key = f"{backbone}/{memory}/{precision}/{runtime}"
                windows = args.windows if OnlineMapper(model).bidirectional else [WINDOW]
                if runtime == "torch":
                    fps, ran_in, latencies = time_torch(
                        model, frames, map_side, latency_side, precision, args.warmup, windows
                    )
                else:
                    fps, ran_in, latencies = time_onnx(
                        model, frames, map_side, latency_side, args.warmup, image, windows
                    )
                for window, seconds in latencies.items():
                    row = key if window == windows[0] else f"{key}/window={window}"
                    results[row] = {
                        "step_fps": round(fps, 3),
                        **{name: significant(value) for name, value in seconds.items()},
                        "ran_in": ran_in,
                        "window": window,
                    }
                    timings = [seconds.get(f"{name}_seconds") for name in LATENCIES]
                    cells = [f"{fps:.2f}", *("-" if t is None else f"{t:.3f}" for t in timings)]
                    print(f"{row:<32}{ran_in:>15}" + "".join(f"{cell:>15}" for cell in cells))
    emit(
        "bench_online",
        {
            "image": list(image),
            "map": map_side,
            "map_latency_cells": latency_side,
            "windows": args.windows,
            "frames": timed,
            "threads": torch.get_num_threads(),
            "results": results,
        },
        args,
    )


if __name__ == "__main__":
    main()
