"""``t4m-params``: whole-model parameter counts of the rows of the paper's Table 4, beside the paper's values.

Every model is composed from the same configs training uses (``conf/model/encoder/<row>.yaml``,
``conf/model/memory/<memory>.yaml``, ``conf/model/decoder/default.yaml``: the 13-label map decoder), and built
on the meta device (no memory, no weights, a few seconds for all rows). Whole model = encoder + BAM memory +
map decoder; the SMNet row is RedNet (with its 13-class output convs, as published: 81.95 M) + GRU + map
decoder.

Where t4m differs from the paper's counts (all rows within 4%):

- FAN-T / FAN-S (-2.6% / -2.8%): the published model builds the whole FAN including its ImageNet
  classifier (``head``, 192 / 385 k) and final ``norm``, which the segmentation features never use; t4m's
  feature model drops them (timm's ``features_only``).
- MiT-B1 (+2.8%) and MiT-B2 (-2.3%) go opposite ways with the same head, so the paper's MiT counts are not
  one consistent formula of backbone + head + memory + decoder; t4m counts its modules exactly.
- ConvNeXt / Swin (+0.8 .. +1.2%): the published head width is 768 (``linear_c1..4`` to 768 channels);
  the per-level norms of the published segmentation backbones are included.

``t4m-params --json`` prints one JSON object ``{row: millions}`` on its last line.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from torch import nn

from t4m.cli.config import config_dir, model_option
from t4m.constants import NUM_CLASSES

__all__ = ["TABLE4_ROWS", "Table4Row", "count_parameters", "main", "row_parameters"]

TOLERANCE = 0.04
"""Largest relative difference to the paper's count that a row may have."""


@dataclass(frozen=True)
class Table4Row:
    """One row of Table 4.

    Attributes:
        name: the row's label (method and backbone).
        encoder: config name in ``conf/model/encoder``.
        memory: config name in ``conf/model/memory``.
        paper_m: the paper's parameter count, millions.
        overrides: extra encoder arguments for the count (RedNet: its 13-class output convs).
    """

    name: str
    encoder: str
    memory: str
    paper_m: float
    overrides: tuple[tuple[str, object], ...] = ()


TABLE4_ROWS: tuple[Table4Row, ...] = (
    Table4Row("SMNet (RedNet)", "rednet", "gru", 83.9, (("num_classes", NUM_CLASSES),)),
    Table4Row("ConvNeXt-T", "convnext_t", "bam", 31.1),
    Table4Row("ConvNeXt-S", "convnext_s", "bam", 52.7),
    Table4Row("FAN-T", "fan_t", "bam", 9.8),
    Table4Row("FAN-S", "fan_s", "bam", 31.3),
    Table4Row("Swin-T", "swin_t", "bam", 30.8),
    Table4Row("Swin-S", "swin_s", "bam", 52.1),
    Table4Row("MiT-B1", "mit_b1", "bam", 15.4),
    Table4Row("MiT-B2", "mit_b2", "bam", 27.5),
    Table4Row("MiT-B3", "mit_b3", "bam", 47.4),
    Table4Row("MiT-B4", "mit_b4", "bam", 64.1),
)
"""Table 4 of the paper, in its order."""


def count_parameters(module: nn.Module) -> int:
    """Number of parameter elements of ``module`` (trainable or not)."""
    return sum(p.numel() for p in module.parameters())


def row_parameters(row: Table4Row, conf: Path | None = None) -> int:
    """Whole-model parameter count of a Table 4 row, built from the configs on the meta device."""
    conf = Path(conf or config_dir())
    modality = "rgbd" if row.encoder == "rednet" else "rgb"  # the paper's RGB-D SMNet, RGB Trans4Map
    encoder_cfg = {**model_option("encoder", row.encoder, modality, conf), **dict(row.overrides)}
    encoder_cfg["pretrained"] = None
    memory_cfg = model_option("memory", row.memory, conf=conf)
    with torch.device("meta"):
        encoder = hydra.utils.instantiate(encoder_cfg)
        memory = hydra.utils.instantiate(memory_cfg)
        decoder = hydra.utils.instantiate(model_option("decoder", "default", conf=conf))(memory.out_channels)
    return count_parameters(encoder) + count_parameters(memory) + count_parameters(decoder)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="t4m-params",
        description="Whole-model parameter counts (M) of the paper's Table 4 rows beside the paper's values.",
    )
    parser.add_argument("--json", action="store_true", help="also print {row: millions} as JSON, last line")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``t4m-params``; returns 1 when a row is off the paper by more than 4%, else 0."""
    args = build_parser().parse_args(argv)
    counts = {row.name: row_parameters(row) / 1e6 for row in TABLE4_ROWS}
    cells = ("Row".ljust(15), "Backbone".ljust(10), "Memory", " t4m (M)", "Paper (M)", "  Diff")
    header = "| " + " | ".join(cells) + " |"
    print(header)
    print("|" + "|".join("-" * (len(cell)) for cell in header.split("|")[1:-1]) + "|")
    worst = 0.0
    for row in TABLE4_ROWS:
        diff = counts[row.name] / row.paper_m - 1.0
        worst = max(worst, abs(diff))
        print(
            f"| {row.name:<15} | {row.encoder:<10} | {row.memory:<6} | {counts[row.name]:>8.2f} | "
            f"{row.paper_m:>9.1f} | {diff:>+6.1%} |"
        )
    print(f"largest difference {worst:.1%} (tolerance {TOLERANCE:.0%})")
    if args.json:
        print(json.dumps({name: round(value, 4) for name, value in counts.items()}))
    return int(worst > TOLERANCE)


if __name__ == "__main__":
    raise SystemExit(main())
