"""Time one training step (forward + backward) of Trans4Map and report its peak memory.

Defaults are the paper's setting: MiT-B2 + BAM, 1 crop of 20 frames at 480x640 into 250x250 cells of
2 cm. Run on whatever device is present:

    python benchmarks/bench_train_step.py                       # paper size
    python benchmarks/bench_train_step.py --backbone mit_b0 --frames 4 --height 96 --width 128 \\
        --map 100 --resolution 0.05                             # the tiny CPU preset

Prints a table and, last, one JSON line with the numbers.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import torch

import t4m  # noqa: F401  (registers the backbones)
from t4m.geometry import smnet_intrinsics
from t4m.models.trans4map import build_trans4map
from t4m.training.module import observed_cross_entropy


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
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--bf16", action="store_true", help="bfloat16 autocast (Lightning's bf16-mixed)")
    args = parser.parse_args()

    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model = build_trans4map(args.backbone, args.memory, (args.map, args.map), args.resolution).to(device)
    inputs = synthetic_inputs(args, device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=6e-5)

    def step() -> float:
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        out = model(
            inputs["rgb"], inputs["depth"], inputs["pose"], inputs["intrinsics"], inputs["world_shift"]
        )
        loss = observed_cross_entropy(out.logits, inputs["semmap"], out.observed)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        return time.perf_counter() - start

    step()  # warm-up
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    times = [step() for _ in range(args.repeats)]
    if device.type == "cuda":
        peak_mib = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # process peak RSS
    params = sum(p.numel() for p in model.parameters()) / 1e6
    result = {
        "device": torch.cuda.get_device_name() if device.type == "cuda" else "cpu",
        "threads": torch.get_num_threads(),
        "backbone": args.backbone,
        "memory": args.memory,
        "batch": args.batch,
        "frames": args.frames,
        "image": [args.height, args.width],
        "map": args.map,
        "bf16": args.bf16,
        "params_m": round(params, 2),
        "step_s_median": round(statistics.median(times), 3),
        "peak_memory_mib": round(peak_mib, 1),
    }
    for key, value in result.items():
        print(f"{key:>16}: {value}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
