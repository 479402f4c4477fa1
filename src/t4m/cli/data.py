"""``t4m-data``: dataset commands. ``t4m-data synth`` builds the embedded synthetic world; ``t4m-data
synth-mp3d ROOT`` writes a small Matterport3D-like folder in SMNet's published layout; ``t4m-data check
PATH`` validates a dataset folder in the SMNet layout."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="t4m-data", description="Build and inspect t4m datasets.")
    commands = parser.add_subparsers(dest="command", required=True)
    synth = commands.add_parser(
        "synth", help="generate the procedural indoor world in the SMNet layout (deterministic for a seed)"
    )
    synth.add_argument("--preset", default="tiny", help="world preset: tiny (CPU) or paper (default: tiny)")
    synth.add_argument(
        "--root", type=Path, default=None, help="output folder (default: data/synthetic_PRESET)"
    )
    synth.add_argument("--train", type=int, default=None, help="training crops (default: the preset's)")
    synth.add_argument("--val", type=int, default=None, help="validation crops (default: the preset's)")
    synth.add_argument("--test", type=int, default=0, help="test crops (default: none)")
    synth.add_argument("--seed", type=int, default=0, help="world seed (default: 0)")
    synth.add_argument("--force", action="store_true", help="rebuild even if a complete dataset exists")
    mp3d = commands.add_parser(
        "synth-mp3d",
        help="write a small Matterport3D-like folder (SMNet's published layout: crops, maxH files, floor "
        "maps, tours) from the procedural world",
    )
    mp3d.add_argument("root", type=Path, help="output folder (empty, new, or written by synth-mp3d before)")
    mp3d.add_argument("--preset", default="tiny", help="world preset: tiny (CPU) or paper (default: tiny)")
    mp3d.add_argument("--seed", type=int, default=0, help="world seed (default: 0)")
    mp3d.add_argument("--train", type=int, default=1, help="training scenes (default: 1)")
    mp3d.add_argument("--val", type=int, default=1, help="validation scenes (default: 1)")
    mp3d.add_argument("--test", type=int, default=1, help="test scenes, whole floors only (default: 1)")
    mp3d.add_argument("--crops-per-env", type=int, default=2, help="crops per train/val scene (default: 2)")
    mp3d.add_argument("--tour-frames", type=int, default=12, help="frames of each scene's tour (default: 12)")
    mp3d.add_argument(
        "--crop-frames", type=int, default=None, help="frames per crop (default: the preset's, 4 for tiny)"
    )
    mp3d.add_argument("--force", action="store_true", help="rewrite even if the folder is already complete")
    check = commands.add_parser(
        "check",
        help="validate a dataset folder in the SMNet layout: report every missing, corrupt or malformed file",
    )
    check.add_argument("path", type=Path, help="dataset folder (holding smnet_training_data/)")
    return parser


def synth(args: argparse.Namespace) -> int:
    from t4m.world import PRESETS, build_dataset, dataset_is_complete

    if args.preset not in PRESETS:
        print(f"t4m-data: unknown preset '{args.preset}'; choose one of {sorted(PRESETS)}.", file=sys.stderr)
        return 2
    preset = PRESETS[args.preset]
    root = args.root or Path("data") / f"synthetic_{args.preset}"
    sizes = {
        "train": preset.sizes["train"] if args.train is None else args.train,
        "val": preset.sizes["val"] if args.val is None else args.val,
    }
    if args.test:
        sizes["test"] = args.test
    if dataset_is_complete(root, args.preset, sizes) and not args.force:
        print(f"{root} already holds a complete '{args.preset}' world; pass --force to rebuild it.")
        return 0
    build_dataset(root, args.preset, sizes=sizes, seed=args.seed, progress=True)
    print(f"wrote {sum(sizes.values())} crops to {root}")
    return 0


def synth_mp3d(args: argparse.Namespace) -> int:
    from t4m.world import PRESETS
    from t4m.world.mp3d_like import mp3d_like_is_complete, write_mp3d_like

    if args.preset not in PRESETS:
        print(f"t4m-data: unknown preset '{args.preset}'; choose one of {sorted(PRESETS)}.", file=sys.stderr)
        return 2
    options = {
        "preset": args.preset,
        "envs": {"train": args.train, "val": args.val, "test": args.test},
        "crops_per_env": args.crops_per_env,
        "tour_frames": args.tour_frames,
        "seed": args.seed,
        "crop_frames": args.crop_frames,
    }
    if mp3d_like_is_complete(args.root, **options) and not args.force:
        print(f"{args.root} already holds this Matterport3D-like folder; pass --force to rewrite it.")
        return 0
    try:
        write_mp3d_like(args.root, **options)
    except (ValueError, FileExistsError) as err:
        print(f"t4m-data: {err}", file=sys.stderr)
        return 2
    scenes = args.train + args.val + args.test
    crops = (args.train + args.val) * args.crops_per_env
    print(f"wrote {scenes} scene{'s' * (scenes != 1)} ({crops} crops and a tour each) to {args.root}")
    return 0


def check(args: argparse.Namespace) -> int:
    from t4m.data.checks import check_dataset, summarise

    problems = check_dataset(args.path)
    for problem in problems:
        print(problem)
    if problems:
        files = len({problem.file for problem in problems})
        plural = "s" if len(problems) > 1 else ""
        print(
            f"{args.path}: {len(problems)} problem{plural} in {files} file{'s' * (files > 1)}",
            file=sys.stderr,
        )
        return 1
    print(summarise(args.path))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return {"synth": synth, "synth-mp3d": synth_mp3d, "check": check}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
