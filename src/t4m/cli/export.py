"""``t4m-export CKPT OUT``: a trained checkpoint -> the encoder, per-frame step and decoder graphs of an
online mapper (ONNX or ``torch.export``) for a fixed image and map size
(:func:`t4m.online.export.export_mapper`)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from t4m.compat.loading import CheckpointMismatchError
from t4m.online.mapper import WINDOW

EXPORT_EXTRA = "pip install 't4m[export]' (from a checkout: pip install -e \".[export]\")"


def run_image_size(checkpoint: Mapping[str, Any]) -> tuple[int, int]:
    """(H, W) pixels of the frames a checkpoint's run mapped: its procedural-world preset's, else the
    ``paper`` preset's, SMNet's 480 x 640 (Matterport3D, Replica and published checkpoints)."""
    from omegaconf import OmegaConf

    from t4m.load import run_config
    from t4m.world.presets import get_preset

    preset = get_preset(OmegaConf.select(run_config(checkpoint), "data.preset", default=None) or "paper")
    return preset.height, preset.width


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="t4m-export",
        description="Export a t4m-train checkpoint as the graphs of an online mapper: encoder, step "
        "(projection + memory update of one frame) and decoder, with a mapper.json; "
        "examples/run_exported_mapper.py runs them with ONNX Runtime.",
    )
    parser.add_argument("ckpt", type=Path, help="t4m checkpoint (.ckpt of t4m-train or t4m-convert)")
    parser.add_argument("out", type=Path, help="folder to write the graphs and mapper.json to")
    parser.add_argument("--format", choices=("onnx", "torch-export"), default="onnx", help="graph format")
    sizes = (
        ("--image-size", ("H", "W"), "frame pixels (default: the run's frames; 480 x 640 for real data)"),
        ("--map-size", ("HM", "WM"), "map cells (default: the run's)"),
    )
    for flag, metavar, what in sizes:
        parser.add_argument(flag, type=int, nargs=2, default=None, metavar=metavar, help=what)
    parser.add_argument("--window", type=int, default=WINDOW, help="frames the backward direction reads")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    from t4m.compat.formats import read_t4m_checkpoint
    from t4m.load import build_task
    from t4m.online.export import export_mapper

    try:
        checkpoint = read_t4m_checkpoint(args.ckpt)
        model = build_task(checkpoint).eval().net
        image_size = args.image_size or run_image_size(checkpoint)
        map_size = args.map_size or model.map_size
        manifest = export_mapper(model, args.out, image_size, map_size, args.format, args.window)
    except ModuleNotFoundError as err:
        parser.exit(1, f"t4m-export: error: --format onnx needs {err.name}: {EXPORT_EXTRA}\n")
    except (FileNotFoundError, ValueError, TypeError, RuntimeError, CheckpointMismatchError) as err:
        parser.exit(1, f"t4m-export: error: {err}\n")
    files = ", ".join(sorted(p.name for p in manifest.parent.iterdir()))
    print(f"wrote {manifest.parent} ({files}) for {image_size[0]} x {image_size[1]} frames")


if __name__ == "__main__":
    main()
