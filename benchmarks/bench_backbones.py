"""Parameters, forward time and peak memory of every backbone's encoder on a batch of frames.

    python benchmarks/bench_backbones.py                      # 4 frames of 480x640 (CPU: 1), all backbones
    python benchmarks/bench_backbones.py --quick              # 1 frame of 120x160, 1 timed run (CPU smoke)
    python benchmarks/bench_backbones.py --backbones mit_b2,swin_t --batch 8 --modality rgbd

Backbones are the options of ``conf/model/encoder`` (the encoders training builds, random weights).
Runs on CUDA when available (peak memory from ``torch.cuda.max_memory_allocated``), else on the CPU (peak
memory: the growth of the process's maximum resident set size during the timed runs, a rough figure).
Forward passes run under ``torch.inference_mode``. Prints a Markdown table, then one JSON line
``{"device": ..., "batch": ..., "height": ..., "width": ..., "results": {name: {...}}}`` beside the run's
record (benchmark, date, machine, command: ``benchmarks/_record.py``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import hydra
import torch
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script

import t4m  # noqa: F401  (registers t4m's backbones with timm)
from t4m.cli.config import model_option

CONF = Path(__file__).resolve().parents[1] / "conf" / "model" / "encoder"
DEFAULT_BACKBONES = (
    "rednet,convnext_t,convnext_s,fan_t,fan_s,swin_t,swin_s,mit_b0,mit_b1,mit_b2,mit_b3,mit_b4,mit_b5"
)


def build(name: str, modality: str | None, device: torch.device) -> torch.nn.Module:
    default = "rgbd" if name == "rednet" else "rgb"
    cfg = model_option("encoder", name, modality if modality and name != "rednet" else default)
    return hydra.utils.instantiate(cfg).to(device).eval()


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench(name: str, args: argparse.Namespace, device: torch.device) -> dict[str, float | str]:
    encoder = build(name, args.modality, device)
    params_m = sum(p.numel() for p in encoder.parameters()) / 1e6
    images = torch.randn(args.batch, 3, args.height, args.width, device=device)
    depth = torch.rand(args.batch, 1, args.height, args.width, device=device)
    run = (lambda: encoder(images, depth)) if encoder.modality == "rgbd" else (lambda: encoder(images))
    with torch.inference_mode():
        for _ in range(args.warmup):
            out = run()
        if device.type == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
        rss_before = peak_rss_mib()
        start = time.perf_counter()
        for _ in range(args.runs):
            out = run()
        if device.type == "cuda":
            torch.cuda.synchronize()
        elapsed = (time.perf_counter() - start) / args.runs
    if device.type == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:  # growth of this (fresh, one-backbone) process's high-water mark during the timed passes
        peak = peak_rss_mib() - rss_before
    return {
        "modality": encoder.modality,
        "params_m": round(params_m, 3),
        "forward_ms": round(elapsed * 1e3, 2),
        "ms_per_frame": round(elapsed * 1e3 / args.batch, 2),
        "peak_mib": round(peak, 1),
        "output": "x".join(str(s) for s in out.shape),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backbones", default=DEFAULT_BACKBONES, help="comma-separated backbone configs")
    parser.add_argument("--batch", type=int, default=None, help="frames per pass (default 4; 1 on the CPU)")
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--runs", type=int, default=None, help="timed passes (default 3; 1 on the CPU)")
    parser.add_argument("--warmup", type=int, default=None, help="untimed passes (default 1; CPU 0)")
    parser.add_argument("--modality", choices=("rgb", "rgbd"), default=None, help="override the configs'")
    parser.add_argument("--quick", action="store_true", help="1 frame of 120x160, 1 run, no warm-up")
    add_record_options(parser)
    args = parser.parse_args(argv)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    cuda = device.type == "cuda"
    if args.quick:
        args.batch, args.height, args.width, args.runs, args.warmup = 1, 120, 160, 1, 0
    args.batch = args.batch or (4 if cuda else 1)
    args.runs = args.runs or (3 if cuda else 1)
    args.warmup = args.warmup if args.warmup is not None else int(cuda)
    names = [n.strip() for n in args.backbones.split(",") if n.strip()]
    unknown = [n for n in names if not (CONF / f"{n}.yaml").is_file()]
    if unknown:
        options = sorted(p.stem for p in CONF.glob("[!_]*.yaml"))
        parser.error(f"unknown encoder configs {unknown}; choose from {options}")
    results = {}
    print(f"device {device}, batch {args.batch} x {args.height}x{args.width}, {args.runs} timed runs")
    print("| backbone | modality | params (M) | forward (ms) | ms/frame | peak (MiB) | output |")
    print("|---|---|---:|---:|---:|---:|---|")
    for name in names:
        if cuda:
            r = bench(name, args, device)
        else:
            # ru_maxrss only ever grows: each backbone runs in a fresh process so its peak is its own.
            with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
                r = pool.submit(bench, name, args, device).result()
        results[name] = r
        print(
            f"| {name} | {r['modality']} | {r['params_m']:.2f} | {r['forward_ms']:.1f} "
            f"| {r['ms_per_frame']:.1f} | {r['peak_mib']:.0f} | {r['output']} |"
        )
        if device.type == "cuda":
            torch.cuda.empty_cache()
    summary = {"device": str(device), "batch": args.batch, "height": args.height, "width": args.width}
    emit("bench_backbones", {**summary, "results": results}, args)


if __name__ == "__main__":
    main()
