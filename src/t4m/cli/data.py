"""``t4m-data``: dataset commands. ``t4m-data synth`` builds the embedded synthetic world; ``t4m-data
synth-mp3d ROOT`` writes a small Matterport3D-like folder in SMNet's published layout; ``t4m-data check
PATH`` validates a dataset folder in the SMNet layout; ``build-mp3d`` / ``build-replica`` render the layout
from Habitat-format meshes (:mod:`t4m.render.build`); ``gt-maps`` computes ground-truth floor maps from
semantic meshes; ``export-mp3d`` / ``export-replica`` write procedural scenes as such meshes."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from t4m.files import build_once


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="t4m-data", description="Build and inspect t4m datasets.")
    commands = parser.add_subparsers(dest="command", required=True)
    synth = commands.add_parser(
        "synth", help="generate the procedural indoor world in the SMNet layout (deterministic for a seed)"
    )
    synth.add_argument(
        "--preset",
        default="tiny",
        help="world preset: tiny (CPU), paper, tiny_pano (panoramas) or tiny_narrow (default: tiny)",
    )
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
    _mesh_parsers(commands)
    return parser


def _mesh_parsers(commands: argparse._SubParsersAction) -> None:
    for name, what in (("build-mp3d", "Matterport3D"), ("build-replica", "Replica")):
        build = commands.add_parser(
            name,
            help=f"render SMNet's layout (crops, maxH, floor maps, tours) from {what}'s Habitat meshes",
        )
        build.add_argument(
            "source", type=Path, help=f"{what} folder (Habitat's release, one folder per scene)"
        )
        build.add_argument("out", type=Path, help="dataset folder to write (an interrupted build resumes)")
        build.add_argument("--paths", type=Path, required=True, help="SMNet's paths.json (the tours)")
        build.add_argument(
            "--houses-dim", type=Path, default=None, help="SMNet's houses_dim.json (floor maps)"
        )
        build.add_argument("--scenes", nargs="+", default=None, help="only these scenes (default: all)")
        build.add_argument("--height", type=int, default=480, help="image height in pixels (default: 480)")
        build.add_argument("--width", type=int, default=640, help="image width in pixels (default: 640)")
        build.add_argument("--hfov", type=float, default=90.0, help="horizontal field of view, degrees (90)")
        build.add_argument(
            "--intrinsics",
            choices=("smnet", "true"),
            default="smnet",
            help="project with SMNet's preset (vfov 67.5, as its files) or the render camera (smnet)",
        )
        build.add_argument("--workers", type=int, default=1, help="scenes built at once, a process each (1)")
        build.add_argument("--no-progress", action="store_true", help="no progress bars")
        build.add_argument("--resolution", type=float, default=0.02, help="metres per cell (0.02)")
        build.add_argument(
            "--map-size", type=int, nargs=2, default=[250, 250], help="model crop cells (250 250)"
        )
        if name == "build-mp3d":
            build.add_argument(
                "--envs-splits", type=Path, default=None, help="split lists (default: SMNet's, shipped)"
            )
            build.add_argument(
                "--splits", nargs="+", default=["train", "val", "test"], help="splits to build"
            )
            build.add_argument(
                "--samples", type=int, default=50, help="crops per train/val scene (default: 50)"
            )
            build.add_argument("--frames", type=int, default=20, help="waypoints per crop (default: 20)")
            build.add_argument("--seed", type=int, default=0, help="seed of the crops' starts (default: 0)")
            build.add_argument(
                "--no-points",
                action="store_true",
                help="leave out the crops' projection_indices (world points; no t4m loader reads them, they "
                "are about 80%% of the disk)",
            )
    gt = commands.add_parser(
        "gt-maps",
        help="ground-truth floor maps from semantic meshes (SMNet's point sampling), optionally compared "
        "with downloaded ones",
    )
    gt.add_argument("source", type=Path, help="Matterport3D (or, with --replica, Replica) mesh folder")
    gt.add_argument("out", type=Path, help="folder for semmap/{env}.h5 and semmap_GT_info.json")
    gt.add_argument("--houses-dim", type=Path, required=True, help="SMNet's houses_dim.json")
    gt.add_argument(
        "--scenes", nargs="+", default=None, help="only these scenes (default: every scene listed)"
    )
    gt.add_argument("--replica", action="store_true", help="the folder holds Replica scenes")
    gt.add_argument("--resolution", type=float, default=0.02, help="metres per cell (default: 0.02)")
    gt.add_argument(
        "--compare",
        type=Path,
        default=None,
        help="folder of downloaded GT maps (semmap/{env}.h5, semmap_GT_info.json) to diff labels, "
        "map_heights and y_min_value against",
    )
    for name, what in (("export-mp3d", "Matterport3D"), ("export-replica", "Replica")):
        export = commands.add_parser(
            name, help=f"write procedural scenes as {what}'s Habitat meshes, with tours (paths.json)"
        )
        export.add_argument("out", type=Path, help="output folder")
        export.add_argument("--seed", type=int, default=0, help="world seed (default: 0)")
        export.add_argument("--tour-frames", type=int, default=40, help="waypoints per tour (default: 40)")
        export.add_argument(
            "--max-edge", type=float, default=None, help="longest triangle edge, metres (default: box faces)"
        )
        if name == "export-mp3d":
            export.add_argument("--train", type=int, default=1, help="training houses (default: 1)")
            export.add_argument("--val", type=int, default=1, help="validation houses (default: 1)")
            export.add_argument("--test", type=int, default=1, help="test houses (default: 1)")
            export.add_argument("--levels", type=int, default=1, help="levels per house (default: 1)")
        else:
            export.add_argument("--scenes", type=int, default=2, help="scenes (default: 2)")


def synth(args: argparse.Namespace) -> int:
    from t4m.world import PRESETS, build_world_dataset, dataset_is_complete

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
    built = build_once(
        root,
        lambda: not args.force and dataset_is_complete(root, args.preset, sizes),
        lambda: build_world_dataset(root, args.preset, sizes=sizes, seed=args.seed, progress=True),
    )
    if not built:
        print(f"{root} already holds a complete '{args.preset}' world; pass --force to rebuild it.")
        return 0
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
    try:
        built = build_once(
            args.root,
            lambda: not args.force and mp3d_like_is_complete(args.root, **options),
            lambda: write_mp3d_like(args.root, **options),
        )
    except (ValueError, FileExistsError) as err:
        print(f"t4m-data: {err}", file=sys.stderr)
        return 2
    if not built:
        print(f"{args.root} already holds this Matterport3D-like folder; pass --force to rewrite it.")
        return 0
    scenes = args.train + args.val + args.test
    crops = (args.train + args.val) * args.crops_per_env
    print(f"wrote {scenes} scene{'s' * (scenes != 1)} ({crops} crops and a tour each) to {args.root}")
    return 0


def check(args: argparse.Namespace) -> int:
    from t4m.data.validate import check_dataset, summarise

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


def build(args: argparse.Namespace) -> int:
    from rich.console import Console

    from t4m.render.build import BuildOptions, build_mesh_dataset

    replica = args.command == "build-replica"
    crops = {} if replica else {"samples": args.samples, "frames": args.frames, "seed": args.seed}
    if not replica:
        crops["points"] = not args.no_points
    try:
        options = BuildOptions(
            dataset="replica" if replica else "mp3d",
            height=args.height,
            width=args.width,
            hfov=args.hfov,
            intrinsics=args.intrinsics,
            resolution=args.resolution,
            map_size=tuple(args.map_size),
            **crops,
        )
        report = build_mesh_dataset(
            args.source,
            args.out,
            args.paths,
            options,
            splits=("test",) if replica else tuple(args.splits),
            scenes=args.scenes,
            envs_splits=None if replica else args.envs_splits,
            houses_dim=args.houses_dim,
            workers=args.workers,
            progress=not args.no_progress,
        )
    except (FileNotFoundError, ValueError) as err:
        print(f"t4m-data: {err}", file=sys.stderr)
        return 2
    console = Console()
    rate = report.frames / report.seconds if report.seconds > 0 else 0.0
    console.print(
        f"{args.out}: {len(report.built)} scenes built ({report.frames} frames, {rate:.1f} frames/s), "
        f"{len(report.skipped)} complete already"
    )
    if report.without_tour:
        console.print(
            f"{len(report.without_tour)} scenes have no tour in {args.paths}: {report.without_tour[:5]}"
        )
    for env, drop in report.off_floor.items():
        console.print(
            f"[yellow]warning[/]: {env}: the tour's sensors are {drop:.2f} m above the mesh below them, not "
            "1.25 m: check that the tour and the mesh's rotation fit (docs/data.md, Coordinate frames)"
        )
    for env, error in report.failed.items():
        print(f"t4m-data: scene {env} failed: {error}", file=sys.stderr)
    return 1 if report.failed else 0


def gt_maps(args: argparse.Namespace) -> int:
    from t4m.render.gtmaps import build_gt_maps

    try:
        failed = build_gt_maps(
            args.source, args.out, args.houses_dim, args.scenes, args.replica, args.resolution, args.compare
        )
    except (FileNotFoundError, ValueError) as err:
        print(f"t4m-data: {err}", file=sys.stderr)
        return 2
    for env, error in failed.items():
        print(f"t4m-data: scene {env} failed: {error}", file=sys.stderr)
    return 1 if failed else 0


def export(args: argparse.Namespace) -> int:
    from t4m.world.export import export_matterport, export_replica

    if args.command == "export-mp3d":
        envs = {"train": args.train, "val": args.val, "test": args.test}
        scenes = export_matterport(
            args.out, envs, args.levels, args.seed, args.tour_frames, max_edge=args.max_edge
        )
    else:
        scenes = export_replica(args.out, args.scenes, args.seed, args.tour_frames, max_edge=args.max_edge)
    print(f"wrote {len(scenes)} scenes to {args.out} (tours in {args.out / 'paths.json'})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    commands = {
        "synth": synth,
        "synth-mp3d": synth_mp3d,
        "check": check,
        "build-mp3d": build,
        "build-replica": build,
        "gt-maps": gt_maps,
        "export-mp3d": export,
        "export-replica": export,
    }
    return commands[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
