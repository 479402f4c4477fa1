"""Pose refinement on the procedural world: how close to its true pose a frame 10 cm / 5 degrees off ends.

For each of ``--crops`` validation crops of a freshly built procedural world (``--preset tiny``: 4 frames of
96 x 128 into 100 x 100 cells of 5 cm; ``--preset paper``: 20 frames of 480 x 640, read at every
``--stride``-th pixel, into 250 x 250 cells of 2 cm) and each frame of ``--frames``, the frame's pose is
moved by 10 cm along a random direction and turned by 5 degrees about a random axis (``--seed``), then
corrected by :func:`t4m.geometry.refine_poses` against the crop's other frames (their one-hot labels as the
features), once per ``--plane-weights`` (0: the map term alone; 10: the default, with the point-to-plane
term). Prints per weight the translation and rotation errors after refinement (median and worst), the share
of cases within 2 cm and 1 degree, and the seconds per refinement.

    python benchmarks/bench_refine.py                                # tiny world, 8 crops, frames 1 2
    python benchmarks/bench_refine.py --preset paper --crops 2 --frames 1 10 19

Prints a table and, last, one JSON line: the figures per plane weight.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script
from kornia.geometry.liegroup import Se3

from t4m.constants import NUM_CLASSES
from t4m.data.datamodule import SyntheticWorldDataModule
from t4m.geometry import SoftRule, refine_poses
from t4m.world import build_world_dataset

GRIDS = {"tiny": ((100, 100), 0.05), "paper": ((250, 250), 0.02)}
"""Per preset the map (cells) and its resolution (metres per cell)."""
TRANSLATION, ROTATION = 0.1, math.radians(5)
"""The perturbation: metres and radians."""


def _errors(pose: torch.Tensor, truth: torch.Tensor) -> tuple[float, float]:
    """Translation (cm) and rotation (degrees) of ``pose`` from ``truth``, camera-to-world (4, 4)."""
    rotation = truth[:3, :3].T @ pose[:3, :3]
    angle = torch.arccos(((torch.trace(rotation) - 1) / 2).clamp(-1, 1))
    return 100 * float((pose[:3, 3] - truth[:3, 3]).norm()), math.degrees(float(angle))


def _perturbation(generator: torch.Generator) -> torch.Tensor:
    """``(1, 6)`` se(3) ``[v, omega]``: 10 cm along a random direction, 5 degrees about a random axis."""
    direction, axis = torch.randn(2, 3, generator=generator, dtype=torch.float64)
    return torch.cat([TRANSLATION * direction / direction.norm(), ROTATION * axis / axis.norm()])[None]


def _crop(crop: dict, stride: int) -> tuple[torch.Tensor, ...]:
    """One-hot labels (T, C, h, w), depth (T, h, w) m and intrinsics (3, 3) of every ``stride``-th pixel."""
    labels = crop["semantic"][:, ::stride, ::stride].long()
    intrinsics = crop["intrinsics"].double().clone()
    intrinsics[:2] /= stride
    features = F.one_hot(labels, NUM_CLASSES).permute(0, 3, 1, 2).double()
    return features, crop["depth"][:, ::stride, ::stride].double(), intrinsics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=sorted(GRIDS), default="tiny", help="the world's preset")
    parser.add_argument("--crops", type=int, default=8, help="validation crops (a world of them is built)")
    parser.add_argument("--frames", type=int, nargs="+", default=[1, 2], help="frames moved, one at a time")
    parser.add_argument("--stride", type=int, default=None, help="pixel stride (default 1 tiny, 4 paper)")
    parser.add_argument("--plane-weights", type=float, nargs="+", default=[10.0, 0.0])
    parser.add_argument("--steps", type=int, default=150, help="Adam steps of each refinement")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbations' directions")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (small ops: 1 is fastest)")
    add_record_options(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    stride = args.stride or (1 if args.preset == "tiny" else 4)
    map_size, resolution = GRIDS[args.preset]
    rule = SoftRule(resolution, tau=1.0)
    generator = torch.Generator().manual_seed(args.seed)
    found: dict[float, list[tuple[float, float, float]]] = {w: [] for w in args.plane_weights}
    with tempfile.TemporaryDirectory() as folder:
        root = build_world_dataset(Path(folder), args.preset, sizes={"val": args.crops}, progress=False)
        data = SyntheticWorldDataModule(
            root, args.preset, num_train=0, num_val=args.crops, map_size=map_size, resolution=resolution
        )
        for k in range(args.crops):
            crop = data.dataset("val")[k]
            features, depth, intrinsics = _crop(crop, stride)
            truth, shift = crop["pose"].double(), crop["world_shift"].double()
            for frame in args.frames:
                perturbed = truth.clone()
                perturbed[frame] = truth[frame] @ Se3.exp(_perturbation(generator)).matrix()[0].detach()
                for weight in args.plane_weights:
                    start = time.perf_counter()
                    out = refine_poses(
                        features, depth, intrinsics, perturbed, shift, map_size, frames=[frame], rule=rule,
                        steps=args.steps, plane_weight=weight,
                    )  # fmt: skip
                    seconds = time.perf_counter() - start
                    found[weight].append((*_errors(out.pose[frame], truth[frame]), seconds))
    results = {}
    print(f"{len(found[args.plane_weights[0]])} cases of {args.preset} crops, 10 cm / 5 degrees off")
    print(f"{'plane_weight':>12}{'cm median':>11}{'cm worst':>10}{'deg median':>12}{'deg worst':>11}"
          f"{'within 2 cm, 1 deg':>20}{'s each':>8}")  # fmt: skip
    for weight, cases in found.items():
        cm, degrees, seconds = zip(*cases, strict=True)
        within = sum(c < 2 and d < 1 for c, d, _ in cases) / len(cases)
        figures = {
            "translation_cm_median": round(statistics.median(cm), 3),
            "translation_cm_worst": round(max(cm), 3),
            "rotation_deg_median": round(statistics.median(degrees), 3),
            "rotation_deg_worst": round(max(degrees), 3),
            "within_2cm_1deg": round(within, 3),
            "seconds_each": round(statistics.median(seconds), 2),
        }
        results[f"plane_weight={weight:g}"] = figures
        print(f"{weight:>12g}{figures['translation_cm_median']:>11.2f}{figures['translation_cm_worst']:>10.2f}"
              f"{figures['rotation_deg_median']:>12.2f}{figures['rotation_deg_worst']:>11.2f}"
              f"{within:>20.0%}{figures['seconds_each']:>8.1f}")  # fmt: skip
    emit(
        "bench_refine",
        {
            "preset": args.preset,
            "crops": args.crops,
            "frames": args.frames,
            "stride": stride,
            "steps": args.steps,
            "threads": args.threads,
            "cases": len(found[args.plane_weights[0]]),
            "results": results,
        },
        args,
    )


if __name__ == "__main__":
    main()
