"""Forward + backward of the soft projection against the max-height one, alone and with the memory.

Paper size by default: B = 1, T = 20 frames of 480 x 640 depth (ray-cast views of a 5 m box room along a
walk) and 64 x 120 x 160 features (1/4 resolution, as the model's), a 250 x 250 map of 2 cm cells, memory
``bam`` (hidden 256). Modes, each timed as forward + backward (a sum of squares of the output as the loss):

- ``maxh_projection``: :func:`t4m.geometry.project_to_map` (under ``no_grad``, as the model runs it) and
  the winners' features read from the 1/4 features (:func:`t4m.models.memory.sampling.gather_observed`);
- ``soft_projection``: :func:`t4m.geometry.soft_project_to_map` on the features' grid, gradients to the
  features, depth and poses;
- ``maxh``: ``maxh_projection`` then the memory (``model/projector=maxh``, the paper's);
- ``soft``: the soft splat then the same memory on its entries (``model/projector=soft``:
  :func:`t4m.geometry.soft_splat_sequences`, then the memory's ``plan`` and ``accumulate``).

The modes take turns, ``--repeats`` rounds after one untimed warm-up round; each reports its median, the
MiB its forward saved for backward (distinct storages autograd keeps, the training memory beside the
inputs), and the observed (frame, cell) entries it read: the max-height projection observes the cells of
every image pixel, the soft one on the features' grid those its 16 times fewer pixels reach
(``--pixels image``: every pixel, the features upsampled).

    python benchmarks/bench_projection.py            # paper size
    python benchmarks/bench_projection.py --quick    # T = 10, 240 x 320 images into 125 x 125 cells of 4 cm

Prints a table and, last, one JSON line: the seconds of each mode, ``soft_vs_maxh`` = soft / maxh and
``soft_projection_vs_maxh_projection`` = soft_projection / maxh_projection.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import torch
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script

from t4m.geometry import SoftRule, project_to_map, smnet_intrinsics, soft_project_to_map, soft_splat_sequences
from t4m.models.memory import build_memory
from t4m.models.memory.sampling import gather_observed
from t4m.world.raycast import camera_rays, intersect_boxes

MODES = ("maxh_projection", "soft_projection", "maxh", "soft")
ROOM = 5.0
"""Side of the square room in metres (the map covers it)."""


def _walk(steps: int) -> torch.Tensor:
    """``(T, 4, 4)`` camera-to-world poses 1.5 m up, walking across the room and turning slowly."""
    poses = []
    for t in range(steps):
        yaw = 0.6 * math.sin(2 * math.pi * t / steps) + math.pi / 4
        forward = torch.tensor([math.sin(yaw), 0.0, math.cos(yaw)])
        down = math.radians(25)  # pitched down
        z = torch.cat(
            [forward[:1] * math.cos(down), torch.tensor([-math.sin(down)]), forward[2:] * math.cos(down)]
        )
        x = torch.linalg.cross(z, torch.tensor([0.0, -1.0, 0.0]))
        x = x / x.norm()
        pose = torch.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, torch.linalg.cross(z, x), z
        pose[:3, 3] = torch.tensor([1.0 + 2.5 * t / steps, 1.5, 1.0 + 1.5 * t / steps])
        poses.append(pose)
    return torch.stack(poses)


def make_inputs(steps: int, image: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Depth ``(1, T, H, W)`` metres ray-cast in a box room (floor, walls, two boxes), its poses
    ``(1, T, 4, 4)`` and SMNet's intrinsics ``(3, 3)`` for ``image`` ``(H, W)``."""
    lo = torch.tensor(
        [
            [0, -0.1, 0],
            [0, 0, 0],
            [ROOM - 0.1, 0, 0],
            [0, 0, 0],
            [0, 0, ROOM - 0.1],
            [1.5, 0, 3.0],
            [3.2, 0, 1.2],
        ]
    )
    hi = torch.tensor(
        [[ROOM, 0, ROOM], [0.1, 2.5, ROOM], [ROOM, 2.5, ROOM], [ROOM, 2.5, 0.1], [ROOM, 2.5, ROOM],
         [2.3, 0.75, 3.8], [4.0, 0.45, 2.0]]
    )  # fmt: skip
    pose = _walk(steps)
    intrinsics = smnet_intrinsics(*image)
    origins, directions = camera_rays(pose, intrinsics, *image)
    hit = intersect_boxes(origins.reshape(-1, 3), directions.reshape(-1, 3), lo, hi)
    depth = torch.where(torch.isfinite(hit.t), hit.t, 0).reshape(1, steps, *image)
    return depth, pose[None], intrinsics


class SavedBytes:
    """Bytes of the distinct storages autograd saves for backward while active (what a training forward
    holds until its backward, beside the inputs)."""

    def __init__(self) -> None:
        self.storages: dict[int, int] = {}
        self.hooks = torch.autograd.graph.saved_tensors_hooks(self.pack, lambda tensor: tensor)

    def pack(self, tensor: torch.Tensor) -> torch.Tensor:
        storage = tensor.untyped_storage()
        self.storages[storage.data_ptr()] = storage.nbytes()
        return tensor

    @property
    def total(self) -> int:
        return sum(self.storages.values())


def run(
    mode: str, inputs, memory, map_size: tuple[int, int], resolution: float, pixels: str
) -> tuple[float, int, int]:
    """Seconds of one forward + backward of ``mode``, the observed (frame, cell) entries it read and the
    bytes its forward saved for backward."""
    saved = SavedBytes()
    with saved.hooks:
        seconds, entries = _run(mode, inputs, memory, map_size, resolution, pixels)
    return seconds, entries, saved.total


def _run(
    mode: str, inputs, memory, map_size: tuple[int, int], resolution: float, pixels: str
) -> tuple[float, int]:
    depth, pose, intrinsics, features = inputs
    shift = torch.zeros(1, 3)
    features = features.detach().requires_grad_(True)
    depth = depth.detach().requires_grad_(mode.startswith("soft"))
    pose = pose.detach().requires_grad_(mode.startswith("soft"))
    start = time.perf_counter()
    if mode.startswith("maxh"):
        with torch.no_grad():
            indices = project_to_map(depth, intrinsics, pose, shift, map_size, resolution).indices
        if mode == "maxh":
            out = memory(features, indices, tuple(depth.shape[2:]), map_size)
        else:
            out = gather_observed(features, indices, tuple(depth.shape[2:])).values
        entries = int((indices >= 0).sum())
    elif mode == "soft":
        rule = SoftRule(resolution, pixels=pixels)
        splat = soft_splat_sequences(depth, intrinsics, pose, shift, map_size, rule, features.shape[-2:])
        out = memory.accumulate(features, memory.plan(splat, map_size))
        entries = sum(splat.counts)
    else:
        soft = soft_project_to_map(
            features, depth, intrinsics, pose, shift, map_size, SoftRule(resolution, pixels=pixels)
        )
        out, entries = soft.values, sum(soft.counts)
    out.square().sum().backward()
    return time.perf_counter() - start, entries


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="T = 10, 240 x 320 into 125 x 125 cells of 4 cm")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds of all modes (median reported)")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.add_argument(
        "--pixels",
        choices=("features", "image"),
        default="features",
        help="soft projection of the pixels on the features' grid (default) or of every image pixel",
    )
    add_record_options(parser)
    args = parser.parse_args()
    steps, image, map_side = (10, (240, 320), 125) if args.quick else (20, (480, 640), 250)
    resolution = ROOM / map_side
    torch.manual_seed(0)
    memory = build_memory("bam", in_channels=64, hidden_size=256, saved_gates_mib=0.0)
    depth, pose, intrinsics = make_inputs(steps, image)
    features = torch.randn(1, steps, 64, image[0] // 4, image[1] // 4)
    inputs = (depth, pose, intrinsics, features)
    map_size = (map_side, map_side)
    times: dict[str, list[float]] = {mode: [] for mode in args.modes}
    entries: dict[str, int] = {}
    saved: dict[str, float] = {}
    for round_ in range(args.repeats + 1):
        for mode in args.modes:
            seconds, entries[mode], saved_bytes = run(mode, inputs, memory, map_size, resolution, args.pixels)
            saved[mode] = round(saved_bytes / 2**20, 1)
            if round_ > 0:
                times[mode].append(seconds)
    median = {mode: statistics.median(values) for mode, values in times.items()}
    print(
        f"T = {steps}, {image[0]} x {image[1]} images, 64 x {image[0] // 4} x {image[1] // 4} features, "
        f"{map_side} x {map_side} map, soft pixels: {args.pixels}, {torch.get_num_threads()} threads"
    )
    print(f"{'mode':<18}{'seconds':>10}{'entries':>10}{'saved MiB':>11}")
    for mode, seconds in median.items():
        print(f"{mode:<18}{seconds:>10.3f}{entries[mode]:>10}{saved[mode]:>11.1f}")
    figures: dict[str, object] = {
        "frames": steps,
        "image": list(image),
        "map": map_side,
        "pixels": args.pixels,
        "threads": torch.get_num_threads(),
        "seconds": median,
        "entries": entries,
        "saved_mib": saved,
    }
    if "soft" in median and "maxh" in median:
        figures["soft_vs_maxh"] = round(median["soft"] / median["maxh"], 3)
    if "soft_projection" in median and "maxh_projection" in median:
        figures["soft_projection_vs_maxh_projection"] = round(
            median["soft_projection"] / median["maxh_projection"], 3
        )
    emit("bench_projection", figures, args)


if __name__ == "__main__":
    main()
