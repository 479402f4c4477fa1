"""``t4m-convert PUBLISHED.pth OUT.ckpt``: a published Trans4Map checkpoint -> a checkpoint t4m-eval reads.

The architecture (MiT size, BAM or GRU memory, widths, classes) is read from the checkpoint's keys; the
flags override it. The output has t4m-train's structure: ``state_dict`` (the ``net.*`` keys of
:class:`~t4m.training.tasks.Trans4MapTask`) and ``t4m_config`` (the resolved Hydra config whose
``model`` node instantiates that task), so ``t4m-eval ckpt_path=OUT.ckpt`` evaluates it.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf import OmegaConf

from t4m.cli.config import config_dir
from t4m.cli.evaluate import fitting_data
from t4m.compat.formats import T4M_CONFIG_KEY, read_checkpoint, unwrap_state_dict
from t4m.compat.loading import load_state_dict
from t4m.compat.trans4map import infer_published_config, published_to_t4m
from t4m.constants import MAP_RESOLUTION

SOURCE_KEY = "t4m_converted_from"
"""Checkpoint entry recording the published file and its epoch, iteration and best IoU."""


def compose_config(
    arch: dict[str, Any],
    map_size: Sequence[int],
    resolution: float,
    output_dir: Path,
    overrides: Sequence[str],
) -> dict[str, Any]:
    """The resolved t4m-train config for ``arch`` (see :func:`t4m.compat.infer_published_config`).

    ``paths.output_dir`` (``${hydra:runtime.output_dir}`` outside a Hydra run) is set to ``output_dir``.
    """
    settings = [
        f"model/encoder={arch['backbone']}",
        f"model/memory={arch['memory']}",
        f"data.map_size=[{int(map_size[0])},{int(map_size[1])}]",
        f"data.resolution={resolution}",
        f"paths.output_dir={output_dir}",
        f"model.num_classes={arch['num_classes']}",
        f"model.encoder.out_channels={arch['ego_channels']}",
        f"model.memory.in_channels={arch['ego_channels']}",
        f"model.memory.hidden_size={arch['hidden_size']}",
    ]
    if arch.get("head_dim") is not None:
        settings.append(f"model.encoder.head_dim={arch['head_dim']}")
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        cfg = compose("train", overrides=[*settings, *overrides])
    return OmegaConf.to_container(cfg, resolve=True)


def convert(
    published: str | Path,
    out: str | Path,
    encoder: str | None = None,
    memory: str | None = None,
    map_size: Sequence[int] = (250, 250),
    resolution: float = MAP_RESOLUTION,
    overrides: Sequence[str] = (),
    trusted: bool = False,
) -> Path:
    """Convert a published Trans4Map training checkpoint into a t4m checkpoint.

    Args:
        published: the published ``.pth`` file (``model_state`` with ``module.*`` keys).
        out: where to write the t4m checkpoint (folders are created).
        encoder, memory: override the inferred architecture: ``model/encoder`` and ``model/memory`` options
            (e.g. ``"mit_b2"``, ``"bam"``).
        map_size: (Hm, Wm) cells of the predicted maps (stored as ``data.map_size``).
        resolution: metres per cell (``data.resolution``).
        overrides: extra Hydra overrides of the stored config (e.g. ``data=...``).
        trusted: allow full unpickling if the safe reader refuses the file.

    Returns:
        The path written.

    Raises:
        FileNotFoundError / ValueError: unreadable file, or no MiT encoder and no ``encoder`` given.
        t4m.compat.CheckpointMismatchError: the weights do not fit the (inferred or given) architecture.
    """
    published, out = Path(published), Path(out)
    raw = read_checkpoint(published, trusted=trusted)
    state = published_to_t4m(unwrap_state_dict(raw, source=str(published)))
    arch = infer_published_config(state)
    arch.update({k: v for k, v in dict(backbone=encoder, memory=memory).items() if v is not None})
    if arch["backbone"] is None:
        raise ValueError(
            f"{published} holds no MiT encoder (SMNet checkpoints keep only the memory and decoder); "
            "pass --encoder for a Trans4Map checkpoint whose encoder keys were not recognised"
        )
    config = compose_config(arch, map_size, resolution, out.parent.resolve(), overrides)
    task = hydra.utils.instantiate(OmegaConf.create(config["model"]))
    load_state_dict(task.net, state, strict=True, source=str(published))
    extras = raw if isinstance(raw, dict) else {}
    source = {"path": str(published.resolve()), **arch}
    source.update({k: int(extras[k]) for k in ("epoch", "iter") if k in extras})
    if "best_iou" in extras:
        source["best_iou"] = float(extras["best_iou"])
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": task.state_dict(), T4M_CONFIG_KEY: config, SOURCE_KEY: source}, out)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="t4m-convert",
        description="Convert a published Trans4Map training checkpoint into a t4m checkpoint for t4m-eval. "
        "The architecture is read from the checkpoint; the flags override it.",
    )
    parser.add_argument("published", type=Path, help="published checkpoint (.pth with model_state)")
    parser.add_argument("out", type=Path, help="t4m checkpoint to write (.ckpt)")
    parser.add_argument("--encoder", help="model/encoder option, e.g. mit_b2 (default: inferred)")
    parser.add_argument("--memory", help="memory config name, bam or gru (default: inferred)")
    parser.add_argument(
        "--map-size", type=int, nargs=2, default=(250, 250), metavar=("HM", "WM"), help="map cells"
    )
    parser.add_argument("--resolution", type=float, default=MAP_RESOLUTION, help="metres per map cell")
    parser.add_argument(
        "--override", action="append", default=[], metavar="KEY=VALUE", help="extra Hydra override"
    )
    parser.add_argument(
        "--trust", action="store_true", help="allow full unpickling (only for files you trust)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        out = convert(
            args.published,
            args.out,
            encoder=args.encoder,
            memory=args.memory,
            map_size=args.map_size,
            resolution=args.resolution,
            overrides=args.override,
            trusted=args.trust,
        )
    except (FileNotFoundError, ValueError, RuntimeError, HydraException) as err:
        parser.exit(1, f"t4m-convert: error: {err}\n")
    fits = fitting_data({"map_size": tuple(args.map_size), "resolution": float(args.resolution)})
    data = f" data={fits[0]}" if fits else " data=DATA (a data config of its map size and resolution)"
    print(f"wrote {out}; evaluate it with: t4m-eval ckpt_path={out}{data}")


if __name__ == "__main__":
    main()
