"""Forward + backward of memory + map decoder: t4m's fast path against the published memory update.

Paper size by default: B = 1, T = 20 frames of 64 x 120 x 160 features (480 x 640 images), a 250 x 250 map,
hidden 256, about a quarter of the cells observed per frame, memory ``bam``, then the map decoder. Modes:

- ``published``: what the published Trans4Map ``memory_update`` does, step by step
  (:mod:`t4m.models.memory.published`): upsample the frame's features to 480 x 640 (bilinear,
  ``align_corners=True``), keep the inlier pixels, gather the winners, ``nn.GRUCell`` on the observed rows
  only, write them back; the backward direction the same over t = T-1..0; concatenate, 1x1 fuse; the
  decoder with ``nn.Conv2d``'s direct convolutions. The inlier mask of a frame holds its winners and 30 % of
  the other pixels;
- ``fast``: t4m's memory (winners read straight from the 1/4 features, one hand-written recurrence) and
  decoder (its 7 x 7 convolution by tiled FFT on the CPU in float32, :mod:`t4m.models.fft_conv`); with
  ``--saved-gates-mib M`` its last forward steps keep their gates in up to M MiB for backward, which then
  skips recomputing them (default 0, t4m's default: every step's recomputed);
- ``checkpoint``: the fast path with ``checkpoint=True`` (recurrence recomputed in segments in backward);

each in float32, and ``published`` and ``fast`` also under bf16 autocast (Lightning's ``bf16-mixed``) where
the device has native bf16 (``--bf16`` forces it elsewhere, ``--no-bf16`` skips it). The published code
trains in float32: the ratios that answer "how much faster than what I would otherwise run" are against
``published`` in float32; ``published`` under autocast is shown beside them.

Each measurement runs in a fresh subprocess: ``--warmup`` untimed steps (2), then one timed step; the modes
take turns, ``--repeats`` rounds of them (so that a change of load on a shared machine hits every mode alike),
and each mode reports its median round. t4m's modes keep freed host memory for reuse, as ``t4m-train`` does
(:mod:`t4m.host_memory`), the published modes run with the allocator's defaults, as the published code does;
``--keep-freed-memory all`` times the published modes with t4m's setting too (like for like), ``none`` every
mode with the defaults. Peak memory = ``ru_maxrss`` at the end minus ``ru_maxrss``
after setup (inputs and modules built), i.e. the extra resident memory forward + backward needed; on CUDA,
``torch.cuda.max_memory_allocated`` minus the allocation after setup. FLOPs are counted with
``torch.utils.flop_counter.FlopCounterMode`` during the first (untimed) warm-up step; the achieved fraction of
the machine's matrix-multiply peak uses the best float32 (bf16) ``torch.mm`` GFLOP/s measured here (bf16
only where it is native: an emulated peak would take minutes to measure and mean nothing).

    python benchmarks/bench_memory.py            # everything (several minutes on 2 CPU cores)
    python benchmarks/bench_memory.py --quick    # fewer points for the scaling table
    python benchmarks/bench_memory.py --map 100 --repeats 1 --quick   # a smaller map (same T, coverage)

The scaling table times the fast path (float32) for T = 4, 10, 20, 40 and maps of --map and 2 x --map
cells a side (--quick: T = 4 and --frames, map --map only).

Prints tables and, last, one JSON line: ``speedup_vs_published`` = published / fast (float32),
``bf16_speedup_vs_published`` = published (float32) / fast (bf16), ``bf16_speedup_vs_published_bf16`` =
published (bf16) / fast (bf16), ``peak_memory_ratio`` = fast / published peak (float32),
``bf16_peak_memory_ratio`` = fast (bf16) / published (float32) peak, ``checkpoint_peak_memory_ratio`` =
checkpoint / published peak, ``checkpoint_time_ratio`` = checkpoint / fast time.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

import torch
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script
from workers import (  # benchmarks/workers.py, beside this script
    add_run_options,
    allocator_summary,
    figure,
    interleaved,
    label,
    peak_bytes,
    ratio,
    reset_peak,
    run_worker,
    serve_worker,
    set_up_allocator,
    worker_options,
)

from t4m.compat.maxh import pixels_to_published_indices
from t4m.devices import bf16_supported
from t4m.models.decoder import MapDecoder
from t4m.models.memory import build_memory
from t4m.models.memory.published import published_memory

IMAGE = (480, 640)
INLIER_FRACTION = 0.3
"""Pixels besides the winners that are inliers of a frame in the published layout."""

MODES = ("published", "fast", "checkpoint")
BF16_MODES = ("published", "fast")


def make_inputs(steps: int, map_side: int, observed: float, device: torch.device, seed: int = 0):
    """Features (1, T, 64, 120, 160) and winners (1, T, M): a random ``observed`` fraction of the cells per
    frame, each at a random pixel of the 480 x 640 image; and the published layout of the same winners
    (inlier masks (1, T, 480, 640) holding them, their ranks among the inliers)."""
    gen = torch.Generator().manual_seed(seed)
    cells = map_side * map_side
    features = torch.randn(1, steps, 64, IMAGE[0] // 4, IMAGE[1] // 4, generator=gen)
    pixels = torch.randint(0, IMAGE[0] * IMAGE[1], (1, steps, cells), generator=gen)
    seen = torch.rand(1, steps, cells, generator=gen) < observed
    indices = torch.where(seen, pixels, torch.full_like(pixels, -1))
    inliers = torch.rand(1, steps, *IMAGE, generator=gen) < INLIER_FRACTION
    inliers.view(1, steps, -1).scatter_(2, indices.clamp(min=0), True)
    proj_indices = pixels_to_published_indices(indices, ~inliers)
    return (
        features.to(device).requires_grad_(True),
        indices.to(device),
        proj_indices.to(device),
        inliers.to(device),
    )


def worker(args: argparse.Namespace) -> dict[str, float]:
    """One measurement in this (fresh) process: median seconds, peak extra bytes, counted FLOPs."""
    from torch.utils.flop_counter import FlopCounterMode, mm_flop, register_flop_formula

    @register_flop_formula(torch.ops.aten.addmm_)
    def _(self_shape, a_shape, b_shape, *args, **kwargs) -> int:  # the fast path accumulates in place
        return mm_flop(a_shape, b_shape)

    device = torch.device(args.device)
    kept = set_up_allocator(args, published=args.mode == "published")
    if device.type == "cpu":
        limit_address_space()
    torch.manual_seed(0)
    memory = build_memory(
        args.memory,
        in_channels=64,
        hidden_size=256,
        checkpoint=args.mode == "checkpoint",
        saved_gates_mib=args.saved_gates_mib if args.mode == "fast" else 0.0,
    )
    # the published decoder: nn.Conv2d's direct convolutions; t4m's: the 7 x 7 one by FFT on the CPU
    decoder = MapDecoder(memory.out_channels, conv_algorithm="direct" if args.mode == "published" else "auto")
    memory, decoder = memory.to(device), decoder.to(device)
    features, indices, proj_indices, inliers = make_inputs(args.frames, args.map, args.observed, device)
    map_size = (args.map, args.map)
    computed = {}

    def step() -> None:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.bf16):
            if args.mode == "published":
                out = published_memory(memory, features, proj_indices, inliers, map_size)
            else:
                out = memory(features, indices, IMAGE, map_size)
            logits = decoder(out)
        computed["logits_dtype"] = str(logits.dtype).removeprefix("torch.")
        logits.float().square().mean().backward()
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    base = reset_peak(device)
    counter = FlopCounterMode(display=False)
    with counter:
        step()  # warm-up, untimed
    for _ in range(args.warmup - 1):
        step()
    times = []
    for _ in range(args.steps):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return {
        "seconds": statistics.median(times),
        "peak_bytes": max(peak_bytes(device) - base, 0),
        "flops": float(counter.get_total_flops()),
        "keeps_freed_memory": kept,
        **computed,
    }


def limit_address_space(fraction: float = 0.85) -> None:
    """Let allocations beyond ``fraction`` of the available RAM fail (MemoryError) instead of swapping or
    invoking the OOM killer on a shared machine."""
    info = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines())
    status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
    available = int(info["MemAvailable"].split()[0]) * 1024
    mapped = int(status["VmSize"].split()[0]) * 1024
    limit = mapped + int(fraction * available)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def gemm_peak_gflops(device: torch.device, dtype: torch.dtype) -> float:
    """Best ``torch.mm`` GFLOP/s in ``dtype`` over a few square and GRU-like shapes (outputs preallocated)."""
    best = 0.0
    for m, k, n in ((2048, 2048, 2048), (4096, 1024, 1024), (15625, 256, 768)):
        a = torch.randn(m, k, device=device, dtype=dtype)
        b = torch.randn(k, n, device=device, dtype=dtype)
        out = torch.mm(a, b)
        reps = 5
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b, out=out)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        best = max(best, 2 * m * k * n * reps / (time.perf_counter() - start) / 1e9)
    return best


def measure(
    mode: str, frames: int, side: int, args: argparse.Namespace, bf16: bool = False
) -> dict[str, float] | None:
    """Run one measurement in a fresh subprocess; None if it failed (e.g. out of memory)."""
    cmd = [
        sys.executable, __file__, "--worker", "--mode", mode, "--frames", str(frames), "--map", str(side),
        "--memory", args.memory, "--observed", str(args.observed), "--steps", "1",
        "--saved-gates-mib", str(args.saved_gates_mib),
        "--device", args.device, "--bf16" if bf16 else "--no-bf16", *worker_options(args),
    ]  # fmt: skip
    name = label(mode, bf16)
    result = run_worker(cmd, f"{name} T={frames} map={side}")
    if result is None:
        return None
    print(
        f"  {name:<16} T={frames:<3} map={side:<4} {result['seconds']:8.2f} s  "
        f"{result['peak_bytes'] / 2**20:9.0f} MiB  {result['flops'] / 1e9:9.1f} GFLOP",
        flush=True,
    )
    return result


def extrapolate(mode: str, args: argparse.Namespace, bf16: bool) -> tuple[list[int] | None, dict | None]:
    """``mode`` at T = 4 and T / 2 frames, extrapolated linearly to T (its time and memory are a constant
    (decoder, setup) plus a per-step part), for when the full run does not fit in memory."""
    small = sorted({4, max(5, args.frames // 2)})
    points = {t: measure(mode, t, args.map, args, bf16) for t in small}
    if any(r is None for r in points.values()):
        return None, None
    (t0, r0), (t1, r1) = points.items()

    def line(key: str) -> float:
        slope = (r1[key] - r0[key]) / (t1 - t0)
        return r1[key] + slope * (args.frames - t1)

    estimate = {key: line(key) for key in ("seconds", "peak_bytes", "flops")}
    print(
        f"  {label(mode, bf16):<16} T={args.frames:<3} map={args.map:<4} {estimate['seconds']:8.2f} s  "
        f"{estimate['peak_bytes'] / 2**20:9.0f} MiB  (extrapolated from T = {t0} and {t1}: the full run does "
        "not fit in this machine's memory)",
        flush=True,
    )
    return sorted(points), estimate


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--memory", default="bam")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--map", type=int, default=250)
    parser.add_argument("--observed", type=float, default=0.25, help="fraction of cells observed per frame")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also time published and fast under bf16 autocast (default: where the device has native bf16)",
    )
    parser.add_argument("--quick", action="store_true", help="fewer points in the scaling table")
    parser.add_argument(
        "--saved-gates-mib",
        type=float,
        default=0.0,
        help="MiB in which fast's last forward steps keep their gates for backward (default 0: none)",
    )
    add_run_options(parser, MODES, "fast")
    add_record_options(parser)
    args = parser.parse_args()
    if serve_worker(args, worker):
        return

    device = torch.device(args.device)
    with_bf16 = bf16_supported(device) if args.bf16 is None else args.bf16
    print(
        f"memory {args.memory} + decoder, T={args.frames}, map {args.map}x{args.map}, features 64x120x160, "
        f"image 480x640, hidden 256, {args.observed:.0%} of the cells observed per frame, {args.repeats} "
        f"rounds, device {device}, {torch.get_num_threads()} threads, bf16 runs: {with_bf16}, {args.warmup} "
        f"warm-up steps, freed host memory kept by: {args.keep_freed_memory}, fast's saved gates: "
        f"{args.saved_gates_mib:g} MiB",
        flush=True,
    )
    peaks = {False: gemm_peak_gflops(device, torch.float32)}
    if with_bf16 and bf16_supported(device):  # emulated bf16 (forced by --bf16): no peak worth minutes
        peaks[True] = gemm_peak_gflops(device, torch.bfloat16)
    print(", ".join(f"{'bf16' if k else 'float32'} GEMM peak {v:.1f} GFLOP/s" for k, v in peaks.items()))
    runs = [(mode, False) for mode in MODES] + ([(mode, True) for mode in BF16_MODES] if with_bf16 else [])
    results = interleaved(
        [label(mode, bf16) for mode, bf16 in runs],
        lambda name: measure(name.removesuffix("_bf16"), args.frames, args.map, args, name.endswith("_bf16")),
        args.repeats,
    )
    extrapolated = {}
    for mode, bf16 in runs:
        if results[label(mode, bf16)] is None and args.frames > 4 and mode == "published":
            frames, results[label(mode, bf16)] = extrapolate(mode, args, bf16)
            extrapolated[label(mode, bf16)] = frames

    print("\n| mode | median time (s) | peak memory (MiB) | GFLOP | GFLOP/s | % of GEMM peak |")
    print("|---|---|---|---|---|---|")
    for mode, bf16 in runs:
        r = results[label(mode, bf16)]
        if r is None:
            print(f"| {label(mode, bf16)} | failed | | | | |")
            continue
        rate = r["flops"] / r["seconds"] / 1e9
        fraction = f"{100 * rate / peaks[bf16]:.1f}" if bf16 in peaks else "-"
        print(
            f"| {label(mode, bf16)} | {r['seconds']:.2f} | {r['peak_bytes'] / 2**20:.0f} | "
            f"{r['flops'] / 1e9:.1f} | {rate:.1f} | {fraction} |"
        )

    frames_points = tuple(dict.fromkeys((4, args.frames))) if args.quick else (4, 10, 20, 40)  # T=4 once
    map_points = (args.map,) if args.quick else (args.map, 2 * args.map)
    print("\nfast path (float32) time against T and map size (seconds):")
    scaling = {}
    for side in map_points:
        for frames in frames_points:
            same = frames == args.frames and side == args.map and results["fast"] is not None
            r = results["fast"] if same else measure("fast", frames, side, args)
            scaling[f"T{frames}_map{side}"] = None if r is None else round(r["seconds"], 3)
    print("| map \\ T | " + " | ".join(str(t) for t in frames_points) + " |")
    print("|---|" + "---|" * len(frames_points))
    for side in map_points:
        cells = [scaling[f"T{t}_map{side}"] for t in frames_points]
        print(f"| {side}x{side} | " + " | ".join("failed" if c is None else f"{c:.2f}" for c in cells) + " |")

    def peak_fraction(name: str, bf16: bool) -> float | None:
        r = results.get(name)
        if r is None or bf16 not in peaks:
            return None
        return round(r["flops"] / r["seconds"] / 1e9 / peaks[bf16], 4)

    summary = {
        "memory": args.memory,
        "device": str(device),
        "threads": torch.get_num_threads(),
        "frames": args.frames,
        "saved_gates_mib": args.saved_gates_mib,
        "map": args.map,
        "gemm_peak_gflops": round(peaks[False], 1),
        "bf16_gemm_peak_gflops": round(peaks[True], 1) if True in peaks else None,
        "published_seconds": figure(results, "published", "seconds"),
        "fast_seconds": figure(results, "fast", "seconds"),
        "checkpoint_seconds": figure(results, "checkpoint", "seconds"),
        "published_bf16_seconds": figure(results, "published_bf16", "seconds"),
        "bf16_seconds": figure(results, "fast_bf16", "seconds"),
        "published_peak_mib": figure(results, "published", "peak_bytes", 2**20, 1),
        "fast_peak_mib": figure(results, "fast", "peak_bytes", 2**20, 1),
        "checkpoint_peak_mib": figure(results, "checkpoint", "peak_bytes", 2**20, 1),
        "published_bf16_peak_mib": figure(results, "published_bf16", "peak_bytes", 2**20, 1),
        "bf16_peak_mib": figure(results, "fast_bf16", "peak_bytes", 2**20, 1),
        "fast_gemm_peak_fraction": peak_fraction("fast", False),
        "bf16_gemm_peak_fraction": peak_fraction("fast_bf16", True) if with_bf16 else None,
        "published_gemm_peak_fraction": peak_fraction("published", False),
        "extrapolated_from_frames": extrapolated or None,
        **allocator_summary(args, results),
        "speedup_vs_published": ratio(results, "published", "fast", "seconds"),
        "bf16_speedup_vs_published": ratio(results, "published", "fast_bf16", "seconds"),
        "bf16_speedup_vs_published_bf16": ratio(results, "published_bf16", "fast_bf16", "seconds"),
        "peak_memory_ratio": ratio(results, "fast", "published", "peak_bytes"),
        "bf16_peak_memory_ratio": ratio(results, "fast_bf16", "published", "peak_bytes"),
        "checkpoint_peak_memory_ratio": ratio(results, "checkpoint", "published", "peak_bytes"),
        "checkpoint_time_ratio": ratio(results, "checkpoint", "fast", "seconds"),
        "logits_dtype": {
            k: r["logits_dtype"] for k, r in results.items() if r is not None and "logits_dtype" in r
        },
        "scaling_seconds": scaling,
        "gflop": {k: round(r["flops"] / 1e9, 1) for k, r in results.items() if r is not None},
    }
    emit("bench_memory", summary, args)


if __name__ == "__main__":
    main()
