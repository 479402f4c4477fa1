"""Forward + backward of memory + map decoder: the fast path against the plain formulation.

Paper size by default: B = 1, T = 20 frames of 64 x 120 x 160 features (480 x 640 images), a 250 x 250 map,
hidden 256, about a quarter of the cells observed per frame, memory ``bam``. Modes:

- ``plain``: the plain formulation (upsample every frame to image size, gather, one ``nn.GRUCell`` call per
  step over the whole map, ``torch.where`` on the mask; ``plain_memory`` in
  tests/models/test_memory_plain.py);
- ``fast``: the memory's own forward (observed cells only, one GEMM for all input-side products);
- ``checkpoint``: the fast path with ``checkpoint=True`` (recurrence recomputed in segments in backward).

Each measurement runs in a fresh subprocess. Peak memory = ``ru_maxrss`` at the end minus ``ru_maxrss``
after setup (inputs and modules built), i.e. the extra resident memory forward + backward needed; on CUDA,
``torch.cuda.max_memory_allocated`` minus the allocation after setup. FLOPs are counted with
``torch.utils.flop_counter.FlopCounterMode`` during the (untimed) warm-up run; the achieved fraction of
this machine's matrix-multiply peak uses the best GFLOP/s of float32 ``torch.mm`` measured here.

    python benchmarks/bench_memory.py            # everything (several minutes on 2 CPU cores)
    python benchmarks/bench_memory.py --quick    # fewer points for the scaling tables
    python benchmarks/bench_memory.py --map 100 --repeats 1 --quick   # a smaller map (same T, coverage)

The scaling table times the fast path for T = 4, 10, 20, 40 and maps of --map and 2 x --map cells a side.

If the plain formulation does not fit in memory at the requested size (at paper size it needs about 24 GB
on the CPU), it is measured at T = 4 and T / 2 and extrapolated linearly in T (time and memory are a
constant plus a per-step part); the JSON then names the frame counts used
(``plain_extrapolated_from_frames``).

Prints tables and, last, one JSON line: speedup = plain_time / fast_time, peak_memory_ratio =
fast_peak / plain_peak, checkpoint_peak_memory_ratio = checkpoint_peak / plain_peak,
checkpoint_time_ratio = checkpoint_time / fast_time.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def make_inputs(steps: int, map_side: int, observed: float, device: torch.device, seed: int = 0):
    """Features (1, T, 64, 120, 160) and winners (1, T, M): a random ``observed`` fraction of the cells per
    frame, each at a random pixel of the 480 x 640 image."""
    gen = torch.Generator().manual_seed(seed)
    cells = map_side * map_side
    features = torch.randn(1, steps, 64, 120, 160, generator=gen)
    pixels = torch.randint(0, 480 * 640, (1, steps, cells), generator=gen)
    seen = torch.rand(1, steps, cells, generator=gen) < observed
    indices = torch.where(seen, pixels, torch.full_like(pixels, -1))
    return features.to(device).requires_grad_(True), indices.to(device)


def peak_bytes(device: torch.device) -> int:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def worker(args: argparse.Namespace) -> dict[str, float]:
    """One measurement in this (fresh) process: median seconds, peak extra bytes, counted FLOPs."""
    from torch.utils.flop_counter import FlopCounterMode

    sys.path.insert(0, str(REPO))
    from t4m.models.decoder import MapDecoder
    from t4m.models.memory import build_memory
    from tests.models.test_memory_plain import plain_memory

    device = torch.device(args.device)
    if device.type == "cpu":
        limit_address_space()
    torch.manual_seed(0)
    memory = build_memory(args.memory, in_channels=64, hidden_size=256, checkpoint=args.mode == "checkpoint")
    decoder = MapDecoder(memory.out_channels)
    memory, decoder = memory.to(device), decoder.to(device)
    features, indices = make_inputs(args.frames, args.map, args.observed, device)
    map_size = (args.map, args.map)

    def step() -> None:
        if args.mode == "plain":
            out = plain_memory(memory, features, indices, (480, 640), map_size)
        else:
            out = memory(features, indices, (480, 640), map_size)
        decoder(out).square().mean().backward()
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    if device.type == "cuda":
        torch.cuda.synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
    base = torch.cuda.memory_allocated(device) if device.type == "cuda" else peak_bytes(device)
    counter = FlopCounterMode(display=False)
    with counter:
        step()  # warm-up, untimed
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return {
        "seconds": statistics.median(times),
        "peak_bytes": max(peak_bytes(device) - base, 0),
        "flops": float(counter.get_total_flops()),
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


def gemm_peak_gflops(device: torch.device) -> float:
    """Best float32 ``torch.mm`` GFLOP/s over a few square and GRU-like shapes."""
    best = 0.0
    for m, k, n in ((2048, 2048, 2048), (4096, 1024, 1024), (15625, 256, 768)):
        a, b = torch.randn(m, k, device=device), torch.randn(k, n, device=device)
        torch.mm(a, b)
        reps = 5
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        best = max(best, 2 * m * k * n * reps / (time.perf_counter() - start) / 1e9)
    return best


def measure(mode: str, frames: int, side: int, args: argparse.Namespace) -> dict[str, float] | None:
    """Run one measurement in a fresh subprocess; None if it failed (e.g. out of memory)."""
    cmd = [
        sys.executable, __file__, "--worker", "--mode", mode, "--frames", str(frames), "--map", str(side),
        "--memory", args.memory, "--observed", str(args.observed), "--repeats", str(args.repeats),
        "--device", args.device,
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        print(f"  [{mode} T={frames} map={side}] failed: {done.stderr.strip().splitlines()[-1:]}", flush=True)
        return None
    result = json.loads(done.stdout.strip().splitlines()[-1])
    print(
        f"  {mode:<10} T={frames:<3} map={side:<4} {result['seconds']:8.2f} s  "
        f"{result['peak_bytes'] / 2**20:9.0f} MiB  {result['flops'] / 1e9:9.1f} GFLOP",
        flush=True,
    )
    return result


def extrapolate_plain(args: argparse.Namespace) -> tuple[dict[int, dict[str, float]] | None, dict | None]:
    """The plain formulation at T = 4 and T / 2 frames, extrapolated linearly to T (its time and memory are
    a constant (decoder, setup) plus a per-step part), for when the full run does not fit in memory."""
    small = sorted({4, max(5, args.frames // 2)})
    points = {t: measure("plain", t, args.map, args) for t in small}
    if any(r is None for r in points.values()):
        return None, None
    (t0, r0), (t1, r1) = points.items()

    def line(key: str) -> float:
        slope = (r1[key] - r0[key]) / (t1 - t0)
        return r1[key] + slope * (args.frames - t1)

    estimate = {key: line(key) for key in ("seconds", "peak_bytes", "flops")}
    print(
        f"  plain      T={args.frames:<3} map={args.map:<4} {estimate['seconds']:8.2f} s  "
        f"{estimate['peak_bytes'] / 2**20:9.0f} MiB  (extrapolated from T = {t0} and {t1}: the full run does "
        "not fit in this machine's memory)",
        flush=True,
    )
    return points, estimate


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--memory", default="bam")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--map", type=int, default=250)
    parser.add_argument("--observed", type=float, default=0.25, help="fraction of cells observed per frame")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--quick", action="store_true", help="fewer points in the scaling tables")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument(
        "--mode", default="fast", choices=("plain", "fast", "checkpoint"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args)))
        return

    device = torch.device(args.device)
    print(
        f"memory {args.memory}, T={args.frames}, map {args.map}x{args.map}, features 64x120x160, "
        f"image 480x640, "
        f"hidden 256, {args.observed:.0%} of the cells observed per frame, {args.repeats} timed runs, "
        f"device {device}, {torch.get_num_threads()} threads",
        flush=True,
    )
    peak = gemm_peak_gflops(device)
    print(f"measured float32 GEMM peak: {peak:.1f} GFLOP/s", flush=True)
    results = {mode: measure(mode, args.frames, args.map, args) for mode in ("plain", "fast", "checkpoint")}
    plain_points = None
    if results["plain"] is None and args.frames > 4:
        plain_points, results["plain"] = extrapolate_plain(args)

    print("\n| mode | median time (s) | peak memory (MiB) | GFLOP | GFLOP/s | % of GEMM peak |")
    print("|---|---|---|---|---|---|")
    for mode, r in results.items():
        if r is None:
            print(f"| {mode} | failed | | | | |")
            continue
        rate = r["flops"] / r["seconds"] / 1e9
        print(
            f"| {mode} | {r['seconds']:.2f} | {r['peak_bytes'] / 2**20:.0f} | {r['flops'] / 1e9:.1f} | "
            f"{rate:.1f} | {100 * rate / peak:.1f} |"
        )

    frames_points = (4, args.frames) if args.quick else (4, 10, 20, 40)
    map_points = (args.map,) if args.quick else (args.map, 2 * args.map)
    print("\nfast path time against T and map size (seconds):")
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

    plain, fast, ckpt = results["plain"], results["fast"], results["checkpoint"]

    def ratio(a: dict | None, b: dict | None, key: str) -> float | None:
        return None if a is None or b is None else round(a[key] / b[key], 4)

    summary = {
        "memory": args.memory,
        "device": str(device),
        "frames": args.frames,
        "map": args.map,
        "gemm_peak_gflops": round(peak, 1),
        "plain_seconds": None if plain is None else round(plain["seconds"], 3),
        "fast_seconds": None if fast is None else round(fast["seconds"], 3),
        "checkpoint_seconds": None if ckpt is None else round(ckpt["seconds"], 3),
        "plain_peak_mib": None if plain is None else round(plain["peak_bytes"] / 2**20, 1),
        "fast_peak_mib": None if fast is None else round(fast["peak_bytes"] / 2**20, 1),
        "checkpoint_peak_mib": None if ckpt is None else round(ckpt["peak_bytes"] / 2**20, 1),
        "fast_gemm_peak_fraction": None
        if fast is None
        else round(fast["flops"] / fast["seconds"] / 1e9 / peak, 4),
        "plain_gemm_peak_fraction": None
        if plain is None
        else round(plain["flops"] / plain["seconds"] / 1e9 / peak, 4),
        "plain_extrapolated_from_frames": None if plain_points is None else sorted(plain_points),
        "speedup": ratio(plain, fast, "seconds"),
        "peak_memory_ratio": ratio(fast, plain, "peak_bytes"),
        "checkpoint_peak_memory_ratio": ratio(ckpt, plain, "peak_bytes"),
        "checkpoint_time_ratio": ratio(ckpt, fast, "seconds"),
        "scaling_seconds": scaling,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
