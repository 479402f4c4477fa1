"""One training step of Trans4Map (forward, backward, AdamW step): t4m against the published step.

Defaults are the paper's setting: MiT-B2 + BAM, 1 crop of 20 frames at 480x640 into 250x250 cells of
2 cm (synthetic frames: a camera turning on the spot in front of a random depth field). Modes:

- ``published``: the published training step: the winners are precomputed (the published maxH files: ranks
  among the frame's inlier pixels, here projected once before timing), then the encoder (t4m's MiT blocks,
  which skip the published token transposes, and the published SegFormer head,
  :meth:`~t4m.models.heads.SegFormerHead.forward_published`), the published memory update
  (:mod:`t4m.models.memory.published`: upsampling to image size, inlier gather, GRUCell on the observed
  rows), the decoder (``nn.Conv2d``'s direct convolutions, ``model/decoder=direct``), the loss on the observed
  cells, backward and AdamW;
- ``t4m``: ``Trans4Map.forward`` as ``t4m-train`` runs it (the projection of depth to the map is part of the
  step; the decoder's 7 x 7 convolution by tiled FFT on the CPU in float32, :mod:`t4m.models.fft_conv`), the
  same loss, backward and t4m's optimiser (``conf/model/optim/paper.yaml``: the same AdamW with
  the fused kernel);
- ``t4m_compiled`` (with ``--compile``): ``t4m`` with the encoder compiled by ``torch.compile``, as
  ``model.encoder.torch_compile=true`` builds it (the memory's recurrence stays eager:
  ``conf/trainer/gpu.yaml``); ``first_step_seconds`` in the JSON line gives each mode's first warm-up step,
  which for this mode includes compiling the encoder's forward and backward;

each in float32, and also under bf16 autocast (Lightning's ``bf16-mixed``) where the device has native bf16
(``--bf16`` forces it elsewhere, ``--no-bf16`` skips it). Same model, weights and inputs in every mode. Each
measurement runs in a fresh subprocess (``--warmup`` untimed steps, 2 by default, in the first of which AdamW
creates its state, then one timed step); the modes take turns, ``--repeats`` rounds of them, and each reports
its median round. t4m's modes keep freed host memory for reuse, as ``t4m-train`` does
(:mod:`t4m.host_memory`), the published modes run with the allocator's defaults, as the published code does;
``--keep-freed-memory all`` gives the published modes t4m's setting too (like for like), ``none`` no mode.

    python benchmarks/bench_train_step.py --frames 4            # the issue's CPU comparison (T = 4)
    python benchmarks/bench_train_step.py --frames 4 --compile  # and the compiled encoder beside it
    python benchmarks/bench_train_step.py                       # paper size (T = 20)
    python benchmarks/bench_train_step.py --backbone mit_b0 --frames 4 --height 96 --width 128 \\
        --map 100 --resolution 0.05                             # the tiny CPU preset

Prints where the time goes (projection, encoder, memory, decoder + loss, their backward passes, the
optimiser), a table and, last, one JSON line: ``speedup_vs_published`` = published / t4m (float32),
``bf16_speedup_vs_published`` = published (float32) / t4m (bf16), ``bf16_speedup_vs_published_bf16`` =
published (bf16) / t4m (bf16), ``compile_speedup`` = t4m / t4m_compiled (float32; ``compile_bf16_speedup``
the same under bf16), ``peak_memory_ratio`` = t4m / published extra memory of the step. Peak memory: the
resident memory the step adds to the built model and inputs (``ru_maxrss`` growth; on CUDA,
``max_memory_allocated`` growth), and the process peak.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time

import hydra
import torch
from _record import add_record_options, emit, significant  # benchmarks/_record.py, beside this script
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

import t4m  # noqa: F401  (registers the backbones)
from t4m.cli.config import model_option
from t4m.compat.maxh import pixels_to_published_indices
from t4m.devices import bf16_supported
from t4m.geometry import smnet_intrinsics
from t4m.models.memory.published import published_memory
from t4m.models.trans4map import Trans4Map, build_trans4map
from t4m.training.tasks.losses import observed_cross_entropy

MODES = ("published", "t4m", "t4m_compiled")
PHASES = (
    "projection", "encoder", "memory", "decoder_loss",
    "decoder_backward", "memory_backward", "encoder_backward", "optimizer",
)  # fmt: skip


def synthetic_inputs(args: argparse.Namespace, device: torch.device) -> dict[str, torch.Tensor]:
    """A camera at 1.25 m turning on the spot in front of a wall-like depth field."""
    g = torch.Generator().manual_seed(0)
    b, t, h, w = args.batch, args.frames, args.height, args.width
    depth = 1.0 + 3.0 * torch.rand(b, t, h, w, generator=g)
    yaw = torch.linspace(0, 0.157 * (t - 1), t)  # 9 degrees a frame
    pose = torch.eye(4).repeat(b, t, 1, 1)
    pose[..., 0, 0], pose[..., 0, 2] = torch.cos(yaw), torch.sin(yaw)
    pose[..., 2, 0], pose[..., 2, 2] = -torch.sin(yaw), torch.cos(yaw)
    pose[..., 1, 3] = 1.25
    extent = args.map * args.resolution
    return {
        "rgb": torch.randint(0, 256, (b, t, 3, h, w), generator=g, dtype=torch.uint8).to(device),
        "depth": depth.to(device),
        "pose": pose.to(device),
        "intrinsics": smnet_intrinsics(h, w).to(device),
        "world_shift": torch.tensor([[-extent / 2, 0.0, -extent / 2]]).repeat(b, 1).to(device),
        "semmap": torch.randint(0, 13, (b, args.map, args.map), generator=g).to(device),
    }


class Timeline:
    """Wall-clock marks of one step (synchronising CUDA first), set by module and gradient hooks."""

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.marks: dict[str, float] = {}

    def mark(self, name: str) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        self.marks[name] = time.perf_counter()

    def on_grad(self, tensor: torch.Tensor, name: str) -> None:
        """Mark ``name`` once the gradient of ``tensor`` is computed (its producer's backward starts)."""
        if tensor.requires_grad:
            tensor.register_hook(lambda grad: self.mark(name))

    def phases(self) -> dict[str, float]:
        """Seconds of each phase: from the mark before it in time (the model decides the order, e.g. t4m
        encodes before it projects) to its own mark; 0 for a phase without a mark."""
        present = sorted(self.marks, key=self.marks.__getitem__)
        out = {name: 0.0 for name in PHASES}
        for before, after in itertools.pairwise(present):
            out[after] = self.marks[after] - self.marks[before]
        return out


def attach(model: Trans4Map, timeline: Timeline) -> None:
    """Module hooks marking the end of the projection, encoder, memory and decoder forward passes and the
    backward passes of the decoder (gradient of the memory) and memory (gradient of the features)."""

    def after(name: str, backward: str | None = None):
        def hook(module, inputs, output):
            timeline.mark(name)
            if backward is not None:
                timeline.on_grad(output, backward)

        return hook

    model.projector.register_forward_hook(after("projection"))
    model.encoder.register_forward_hook(after("encoder", "memory_backward"))
    model.memory.register_forward_hook(after("memory", "decoder_backward"))


def worker(args: argparse.Namespace) -> dict[str, object]:
    """One measurement in this (fresh) process."""
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    kept = set_up_allocator(args, published=args.mode == "published")
    torch.manual_seed(0)
    published = args.mode == "published"  # the published decoder: nn.Conv2d's direct convolutions
    model = build_trans4map(
        args.backbone,
        args.memory,
        (args.map, args.map),
        args.resolution,
        encoder_kwargs={"torch_compile": args.mode == "t4m_compiled"},
        decoder_kwargs={"conv_algorithm": "direct" if published else "auto"},
    ).to(device)
    inputs = synthetic_inputs(args, device)
    map_size = (args.map, args.map)
    with torch.no_grad():  # the published step reads these from its precomputed files
        projection = model.projector(
            inputs["depth"], inputs["intrinsics"], inputs["pose"], inputs["world_shift"]
        )
    proj_indices = pixels_to_published_indices(projection.indices, ~projection.inlier)
    inliers, observed = projection.inlier, projection.observed
    if not published:  # t4m-train's optimiser (conf/model/optim/paper.yaml: fused AdamW)
        optimizer = hydra.utils.instantiate(model_option("optim", "paper")["optimizer"])(model.parameters())
    else:  # the published train.py: torch.optim.AdamW with the published settings
        optimizer = torch.optim.AdamW(model.parameters(), lr=6e-5, betas=(0.9, 0.999), weight_decay=1e-3)
        head = model.encoder.head  # the published head: D-channel maps resized, concatenated, fused
        head.forward = head.forward_published
    timeline = Timeline(device)
    attach(model, timeline)
    computed: dict[str, str] = {}

    def step() -> dict[str, float]:
        timeline.marks.clear()
        timeline.mark("start")
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.bf16):
            if not published:
                out = model(
                    inputs["rgb"],
                    inputs["depth"],
                    inputs["pose"],
                    inputs["intrinsics"],
                    inputs["world_shift"],
                )
                logits, seen = out.logits, out.observed
            else:
                timeline.mark("projection")  # precomputed
                features = model.encode(inputs["rgb"])
                memory = published_memory(model.memory, features, proj_indices, inliers, map_size)
                timeline.mark("memory")
                timeline.on_grad(memory, "decoder_backward")
                logits, seen = model.decoder(memory), observed
            loss = observed_cross_entropy(logits.float(), inputs["semmap"], seen)
        computed["logits_dtype"] = str(logits.dtype).removeprefix("torch.")
        timeline.mark("decoder_loss")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        timeline.mark("encoder_backward")
        optimizer.step()
        timeline.mark("optimizer")
        return timeline.phases()

    base = reset_peak(device)
    first_step = sum(step().values())  # untimed, as the other warm-up steps (AdamW creates its state)
    for _ in range(args.warmup - 1):
        step()
    runs = [step() for _ in range(args.steps)]
    totals = [sum(r.values()) for r in runs]
    median = totals.index(statistics.median_high(totals))  # the median step, with its phases
    return {
        "seconds": totals[median],
        "first_step_seconds": first_step,
        "phases": runs[median],
        "peak_bytes": max(peak_bytes(device) - base, 0),
        "process_peak_bytes": peak_bytes(device),
        "params_m": sum(p.numel() for p in model.parameters()) / 1e6,
        "keeps_freed_memory": kept,
        **computed,
    }


def measure(mode: str, bf16: bool, args: argparse.Namespace) -> dict | None:
    """Run one measurement in a fresh subprocess; None if it failed (e.g. out of memory)."""
    cmd = [sys.executable, __file__, "--worker", "--mode", mode, "--bf16" if bf16 else "--no-bf16"]
    cmd += worker_options(args)
    for key in ("backbone", "memory", "batch", "frames", "height", "width", "map", "resolution"):
        cmd += [f"--{key}", str(getattr(args, key))]
    result = run_worker(cmd, label(mode, bf16))
    if result is None:
        return None
    print(
        f"  {label(mode, bf16):<14} {result['seconds']:8.2f} s  {result['peak_bytes'] / 2**20:8.0f} MiB "
        f"step, {result['process_peak_bytes'] / 2**20:8.0f} MiB process",
        flush=True,
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backbone", default="mit_b2")
    parser.add_argument("--memory", default="bam")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--map", type=int, default=250)
    parser.add_argument("--resolution", type=float, default=0.02)
    parser.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also time both modes under bf16 autocast (default: where the device has native bf16)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="also time t4m_compiled: t4m with its encoder compiled by torch.compile (first step: minutes)",
    )
    add_run_options(parser, MODES, "t4m")
    add_record_options(parser)
    args = parser.parse_args()
    if serve_worker(args, worker):
        return

    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    with_bf16 = bf16_supported(device) if args.bf16 is None else args.bf16
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(
        f"{args.backbone} + {args.memory}, batch {args.batch} x {args.frames} frames of "
        f"{args.height}x{args.width}, map {args.map}x{args.map} at {args.resolution} m, {args.repeats} "
        f"rounds, device {name}, {torch.get_num_threads()} threads, bf16 runs: {with_bf16}, {args.warmup} "
        f"warm-up steps, freed host memory kept by: {args.keep_freed_memory}, t4m_compiled: {args.compile}",
        flush=True,
    )
    modes = MODES if args.compile else MODES[:2]
    runs = [(mode, False) for mode in modes] + ([(mode, True) for mode in modes] if with_bf16 else [])
    results = interleaved(
        [label(mode, bf16) for mode, bf16 in runs],
        lambda name: measure(name.removesuffix("_bf16"), name.endswith("_bf16"), args),
        args.repeats,
    )

    done = [k for k, r in results.items() if r is not None]
    print("\nwhere the time goes (seconds, the median step):")
    print("| phase | " + " | ".join(done) + " |")
    print("|---|" + "---|" * len(done))
    for phase in PHASES:
        print(f"| {phase} | " + " | ".join(f"{results[k]['phases'][phase]:.2f}" for k in done) + " |")
    print("| **step** | " + " | ".join(f"**{results[k]['seconds']:.2f}**" for k in done) + " |")
    print(
        "| step memory (MiB) | " + " | ".join(f"{results[k]['peak_bytes'] / 2**20:.0f}" for k in done) + " |"
    )

    summary = {
        "device": name,
        "threads": torch.get_num_threads(),
        "backbone": args.backbone,
        "memory": args.memory,
        "batch": args.batch,
        "frames": args.frames,
        "image": [args.height, args.width],
        "map": args.map,
        "params_m": next((round(r["params_m"], 2) for r in results.values() if r is not None), None),
        **allocator_summary(args, results),
        "published_seconds": figure(results, "published", "seconds"),
        "t4m_seconds": figure(results, "t4m", "seconds"),
        "published_bf16_seconds": figure(results, "published_bf16", "seconds"),
        "bf16_seconds": figure(results, "t4m_bf16", "seconds"),
        "compiled_seconds": figure(results, "t4m_compiled", "seconds"),
        "compiled_bf16_seconds": figure(results, "t4m_compiled_bf16", "seconds"),
        "published_peak_mib": figure(results, "published", "peak_bytes", 2**20, 1),
        "t4m_peak_mib": figure(results, "t4m", "peak_bytes", 2**20, 1),
        "bf16_peak_mib": figure(results, "t4m_bf16", "peak_bytes", 2**20, 1),
        "published_process_peak_mib": figure(results, "published", "process_peak_bytes", 2**20, 1),
        "t4m_process_peak_mib": figure(results, "t4m", "process_peak_bytes", 2**20, 1),
        "speedup_vs_published": ratio(results, "published", "t4m", "seconds"),
        "bf16_speedup_vs_published": ratio(results, "published", "t4m_bf16", "seconds"),
        "bf16_speedup_vs_published_bf16": ratio(results, "published_bf16", "t4m_bf16", "seconds"),
        "compile_speedup": ratio(results, "t4m", "t4m_compiled", "seconds"),
        "compile_bf16_speedup": ratio(results, "t4m_bf16", "t4m_compiled_bf16", "seconds"),
        "peak_memory_ratio": ratio(results, "t4m", "published", "peak_bytes"),
        "first_step_seconds": {k: round(results[k]["first_step_seconds"], 2) for k in done},
        "step_peak_mib": {k: round(results[k]["peak_bytes"] / 2**20, 1) for k in done},
        "phases": {k: {p: significant(v) for p, v in results[k]["phases"].items()} for k in done},
        "logits_dtype": {k: results[k]["logits_dtype"] for k in done},
    }
    emit("bench_train_step", summary, args)


if __name__ == "__main__":
    main()
