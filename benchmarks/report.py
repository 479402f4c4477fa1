"""Render the benchmark records (JSON lines, as the benchmarks' ``--record`` appends them) into Markdown: per
benchmark what it measures, how to rerun it, and a table of its records, newest first.

    python benchmarks/report.py                           # benchmarks/results.jsonl -> docs/benchmarks.md
    python benchmarks/report.py --results mine.jsonl --out -                    # another file, printed
    python benchmarks/report.py --results benchmarks/results.jsonl mine.jsonl   # both, merged

A record is one JSON object a line: ``benchmark`` (a script's name, e.g. ``bench_memory``, or ``t4m-train``),
``date`` (ISO, UTC), ``machine`` (the benchmark's description of it, or a name), ``command``, optionally
``code`` (the commit) and ``notes``; every other key is a figure (nested objects are shown as ``a.b``). A
figure that is a table (an object of rows, each an object of scalars, e.g. ``results`` of ``bench_online``)
gets a Markdown table of its own below the benchmark's list of records.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

from _record import META_KEYS, RESULTS  # benchmarks/_record.py, beside this script

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "benchmarks.md"
REQUIRED = ("benchmark", "date", "machine", "command")
WIDTH = 110
"""Line length of the page's prose."""


@dataclass(frozen=True)
class Section:
    """What the Markdown says about one benchmark above its table."""

    title: str
    intro: str
    rerun: str


SECTIONS = {
    "t4m-train": Section(
        "The default run: `t4m-train`",
        "Validation mIoU and Acc (%) after the default 6 epochs of MiT-B0 + BAM on the embedded procedural "
        "world, the wall-clock time and the peak resident memory, measured as a new user meets them: a fresh "
        "clone and virtual environment, `pip install -e .`, then the command (the install and the world's "
        "build included where the record says so). Predicting the most frequent label everywhere scores "
        "3.23% mIoU. A 6-epoch run from scratch is short: the validation loss still falls at its end, and "
        "the mean moves in steps of 2-5 points with each of the 13 classes a run learns or not; which ones "
        "it learns changes with the seed and even with the order of floating-point sums (another CPU, one "
        "thread instead of two, bf16 rounding). Compare two settings by their means over seeds "
        "(`t4m-tables --mean-over seed`), not by one run each. On a CPU without bf16 instructions "
        "`trainer.precision=bf16-mixed` trains in fp32 (with one warning).",
        "t4m-train                                                   # fp32, seed 9876\n"
        "t4m-train trainer.precision=bf16-mixed\n"
        "t4m-train -m seed=1,2,3 model.class_balance=0.5             # a seed sweep\n"
        "t4m-tables logs/train/multiruns/<date> --mean-over seed     # its mean and sd per setting\n"
        "t4m-eval ckpt_path=RUN/checkpoints/last.ckpt data.root=data/tiny_val320 data.num_train=1 "
        "data.num_val=320   # 320 val crops",
    ),
    "rgb_only": Section(
        "Mapping from RGB alone: `t4m-train -m experiment=rgb_only`",
        "The three rows of `experiment=rgb_only` (MiT-B0 + BAM on the embedded procedural world, by "
        "default the default run's 6 epochs on 160 crops; each job trained, then tested on the validation "
        "crops): the sensor's depth projected by max height (the paper's), the sensor's depth through the "
        "soft projection, and the depth a depth head predicts from the frames (trained by the map loss "
        "through the soft projection plus the L1 depth loss; mapped and tested on predicted depth only). "
        "mIoU and Acc in %, the depth error over the pixels with sensor depth; one seed each, so "
        "differences of a few points are within what seeds move (see the default run above).",
        "t4m-train -m experiment=rgb_only\n"
        "t4m-tables logs/rgb_only/multiruns/<date>\n"
        "t4m-train -m experiment=rgb_only seed=1,2,3          # three seeds per row",
    ),
    "pano_vs_narrow": Section(
        "One panorama against four narrow frames: `t4m-train -m experiment=pano_vs_narrow`",
        "The two rows of `experiment=pano_vs_narrow` (MiT-B0 + BAM on the procedural world's tiny presets, "
        "trained, then tested on the validation crops): one 64 x 128 equirectangular panorama per waypoint "
        "(range depth, the encoder wrapping around the seam) against four 32 x 64 pinhole frames of 90 "
        "degrees per waypoint, the same pixels. Acc and mIoU in %; each row is scored on the cells its own "
        "frames observe (the panorama's reach farther), one seed each. Acc counts cells, most of them void "
        "(no object), which the panorama's far cells add many of; mIoU weighs the 13 classes alike.",
        "t4m-train -m experiment=pano_vs_narrow\nt4m-tables logs/pano_vs_narrow/multiruns/<date>",
    ),
    "bench_train_step": Section(
        "One training step: `bench_train_step.py`",
        "Forward, backward and the AdamW step of Trans4Map (MiT-B2 + BAM by default, synthetic frames), "
        "t4m's step against the published one (precomputed winners, the published memory update, head and "
        "direct convolutions, plain AdamW), same weights and inputs, in float32 and, where the CPU has bf16 "
        "instructions, under bf16 autocast. Each mode runs in a fresh process (2 untimed warm-up steps, one "
        "timed), the modes take turns; the ratios are against the published step in float32. Peak memory "
        "is the resident memory the step adds to the built model and inputs. t4m's modes keep freed host "
        "memory for reuse as `t4m-train` does, the published ones run with the allocator's defaults, as "
        "the published code does (`--keep-freed-memory all`: like for like); on a virtual machine that "
        "setting, not t4m's arithmetic, is most of the full step's gain. The phase figures say where the "
        "time goes; `--compile` adds the encoder compiled by `torch.compile`.",
        "python benchmarks/bench_train_step.py --frames 4 --repeats 1          # T = 4, as recorded here\n"
        "python benchmarks/bench_train_step.py --frames 4 --compile            # and the compiled encoder\n"
        "python benchmarks/bench_train_step.py --frames 4 --keep-freed-memory all   # like for like",
    ),
    "bench_memory": Section(
        "Memory + decoder: `bench_memory.py`",
        "Forward + backward of the memory (BAM) and the map decoder at the paper's size (T = 20 frames of "
        "64 x 120 x 160 features, a 250 x 250 map, hidden 256, a quarter of the cells observed a frame): "
        "t4m's fast path against the published memory update (features upsampled to 480 x 640, inlier "
        "gather, `nn.GRUCell` on the observed rows, both directions), `checkpoint` (the recurrence "
        "recomputed in segments) beside them. Fresh process per measurement, modes taking turns; FLOPs are "
        "counted with `torch.utils.flop_counter`, the GEMM peak is the best `torch.mm` rate of the same run. "
        "What t4m's formulation buys is memory (no full-size upsampled features) and a bf16 path that pays "
        "off in the memory; in float32 the fast path is bound by its arithmetic. Its backward recomputes "
        "each step's gates unless `--saved-gates-mib M` (`model.memory.saved_gates_mib`) lets the last "
        "steps keep them; rows a direction sees for the first time skip the zero state's products.",
        "python benchmarks/bench_memory.py --quick --repeats 1                 # as recorded here\n"
        "python benchmarks/bench_memory.py --quick --repeats 2 --saved-gates-mib 4096\n"
        "python benchmarks/bench_memory.py                                     # and the full scaling table",
    ),
    "bench_projection": Section(
        "Soft against max-height projection: `bench_projection.py`",
        "Forward + backward of the differentiable soft projection (`model/projector=soft`, "
        "`t4m.geometry.soft_splat_sequences`: bilinear splat under a soft z-buffer, gradients to features, "
        "depth and poses) against the paper's max-height winners (`model/projector=maxh`, "
        "`t4m.geometry.project_to_map`, no gradients), alone and followed by the same BAM memory, on "
        "ray-cast views of a box room at the paper's size (T = 20, 480 x 640 into 250 x 250). The soft "
        "projection runs on the features' grid (`--pixels image`: every pixel, the features upsampled); "
        "`entries` counts the (frame, cell) pairs it reads, `saved_mib` what its forward keeps for backward.",
        "python benchmarks/bench_projection.py --quick --repeats 1             # T = 10, 240 x 320\n"
        "python benchmarks/bench_projection.py --repeats 1 --pixels image      # paper size, every pixel",
    ),
    "bench_online": Section(
        "The online mapper: `bench_online.py`",
        "Frames per second of `OnlineMapper.step` (one 480 x 640 frame encoded, projected by max height and "
        "accumulated into a 500 x 500 map of 2 cm cells) and the seconds of `map()` on a 250 x 250 map after "
        "20 frames: the first call, which decodes the box of the seen cells (here nearly the whole map) "
        "and, for `bam`, runs the backward direction over the 20-frame window (`/window=N` rows: over N "
        "frames, after N), and the call after one more frame, which decodes only what changed and runs the "
        "backward direction again only on the cells of the frames entering and leaving the window. "
        "`memory_seconds` (torch) is `memory()` after a third frame: that backward direction and the "
        "memory's head, no decoder; `map_after_grow_seconds` (torch) is `map()` once the map has grown to "
        "500 x 500 around it (the seen cells' box decoded, the rest a blank map's scores). "
        "Random weights; "
        "`ran_in` says whether bf16 ran as bf16 (a CPU without native bf16 products maps in fp32). `onnx` "
        "is `examples/run_exported_mapper.py` on the graphs of `t4m-export` (the export extra).",
        "python benchmarks/bench_online.py                                     # as recorded here\n"
        "python benchmarks/bench_online.py --quick                             # 240 x 320 into 250 x 250\n"
        "python benchmarks/bench_online.py --memories gru --runtimes torch --precisions bf16\n"
        "python benchmarks/bench_online.py --memories bam --precisions fp32 --windows 20 8 4 2 1",
    ),
    "bench_refine": Section(
        "Pose refinement: `bench_refine.py`",
        "`t4m.geometry.refine_poses` on validation crops of the procedural world: one frame at a time is "
        "moved 10 cm along a random direction and turned 5 degrees about a random axis, then refined (150 "
        "Adam steps) against the crop's other frames, their one-hot labels as the features. Per plane "
        "weight (0: the map term alone; 10, the default: with the point-to-plane term), the distance and "
        "angle left from the true pose, median and worst, the share of cases within 2 cm and 1 degree, "
        "and the seconds per refinement.",
        "python benchmarks/bench_refine.py                                     # tiny world, 8 crops\n"
        "python benchmarks/bench_refine.py --preset paper --crops 2 --frames 1 10 19",
    ),
    "bench_decoder": Section(
        "The map decoder: `bench_decoder.py`",
        "Forward + backward of the map decoder, its convolutions direct (`nn.Conv2d`, the published "
        "decoder) or as t4m picks them: on the CPU in float32 the 7 x 7 convolution (256 -> 128 channels, "
        "the largest product of a CPU training step) by tiled FFT (`t4m.models.fft_conv`, overlap-save, "
        "the same convolution up to float rounding with about 12 times fewer operations), and the direct "
        "convolution under bf16 autocast and on GPUs. Modes alternate in one process; medians of 3.",
        "python benchmarks/bench_decoder.py                                    # 1 x 256 x 250 x 250\n"
        "python benchmarks/bench_decoder.py --batch 2 --map 100                # the CPU default's maps",
    ),
    "bench_render": Section(
        "Mesh rendering: `bench_render.py`",
        "The Embree mesh renderer (`t4m.render.MeshRenderer`: rays traced in packets of 16, shaded in "
        "numba-compiled loops) on a procedural house exported in Matterport3D's format, rgb + depth + "
        "labels, against the torch ray caster of the procedural world on the same scene; each figure is the "
        "fastest of `--repeats` runs. `two_casts` casts the semantic mesh separately, as Habitat's real "
        "files need. On a busy machine the wall clock measures the share of the cores the benchmark got; "
        "`idle_fps_estimate` (cores / CPU seconds per frame) what the cores give when idle.",
        "python benchmarks/bench_render.py                     # 480 x 640, 3 levels, 5 cm triangles\n"
        "python benchmarks/bench_render.py --levels 1 --repeats 1   # a smaller house",
    ),
    "bench_backbones": Section(
        "Backbones: `bench_backbones.py`",
        "Parameters, forward time and peak memory of every backbone's encoder (random weights, "
        "`torch.inference_mode`), on CUDA when present, else on the CPU (peak memory: the growth of the "
        "process's resident set, a rough figure).",
        "python benchmarks/bench_backbones.py                  # 480 x 640\n"
        "python benchmarks/bench_backbones.py --quick          # 1 frame of 120 x 160",
    ),
    "bench_bf1": Section(
        "Boundary F1: `bench_bf1.py`",
        "The vectorised boundary F1 metric (`t4m.metrics.BoundaryF1`) against the point-by-point reference "
        "on random blob maps; the run stops if the two disagree in any count or score.",
        "OMP_NUM_THREADS=1 python benchmarks/bench_bf1.py      # 250 x 250 and 1000 x 1000 maps",
    ),
    "gpu_check": Section(
        "A CUDA machine's checks: `gpu_check.py`",
        "What a CUDA machine has to show before t4m trains on it: the memory's forward + backward on the GPU "
        "against the CPU (float32 with TF32 off, and under bf16 autocast), a 2-GPU DDP step in which one "
        "process observes no cell, and `bench_memory.py` / `bench_train_step.py` in float32, bf16-mixed and "
        "with TF32 matrix products; `ok` says whether every check passed.",
        "python benchmarks/gpu_check.py --record               # T = 4 benchmarks\n"
        "python benchmarks/gpu_check.py --paper --record       # the benchmarks at the paper's size",
    ),
    "smoke": Section(
        "The paper tables at smoke size: `debug=smoke`",
        "Every row of a paper table in minutes on a CPU: the Matterport3D-like fixture (written on first "
        "use), 2 frames a crop, one training step, one validation batch, no pre-trained weights; the "
        "models stay the table's. The numbers only show that every row runs.",
        "t4m-train -m experiment=table1_mp3d debug=smoke\n"
        "t4m-train -m experiment=table2_replica debug=smoke weights_from=<the smoke Table 1 folder>",
    ),
    "build-mp3d": Section(
        "Building Matterport3D files from the meshes: `t4m-data build-mp3d`",
        "Rendering and writing every file `data=mp3d` reads (crops, maxH files, floor ground truth, "
        "whole-floor tours) from Habitat's Matterport3D meshes on the CPU: the time a frame takes and the "
        "disk it needs.",
        "t4m-data export-mp3d demo/ --train 1 --val 1 --test 1     # procedural houses in Habitat's format\n"
        "t4m-data build-mp3d demo/ data/demo --paths demo/paths.json --houses-dim demo/houses_dim.json \\\n"
        "    --envs-splits demo/envs_splits.json --samples 4",
    ),
}

HEADER = """# Benchmarks

Generated by `python benchmarks/report.py` from `benchmarks/results.jsonl`; do not edit by hand. Every
benchmark under `benchmarks/` prints a table and, last, one JSON line: which benchmark, the date (UTC), the
machine, the command, the commit and every figure. `--record` appends that line to `benchmarks/results.jsonl`
(`--record FILE`: another file), `--note TEXT` keeps a remark with it; then rerun `report.py`. Figures that
form a table (a row per model, mode or setting) follow their benchmark's list of records as tables of their
own, newest first.

A recorded machine's load average says how busy it was as the run ended. Records dated by the day only come
from the README's measurement notes of the time: their machine is named as the notes named it (2-core
virtual machines: an Intel Xeon with AMX, an AMD EPYC Zen 4 with AVX512-BF16 and no AMX, an AMD EPYC Zen 3
with AVX2 only), their date is the day the figure first appeared there, and `code` says which state of the
code ran. The virtual machines' speed moved by 2-4x within an hour: compare the figures of one record (the
modes of one run, which take turns) rather than records.
"""


def load(paths: list[Path]) -> list[dict]:
    """The records of ``paths`` in file order; a line that is not a record stops with its file and line."""
    records = []
    for path in paths:
        if not path.is_file():
            raise SystemExit(f"{path}: no such results file (write one with a benchmark's --record FILE)")
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as error:
                raise SystemExit(f"{path}:{number}: not a JSON line ({error})") from None
            missing = [key for key in REQUIRED if not isinstance(record, dict) or key not in record]
            if missing:
                raise SystemExit(
                    f"{path}:{number}: the record lacks {missing} (every record needs {REQUIRED})"
                )
            records.append(record)
    return records


def cell(text: str, code: bool = False) -> str:
    """``text`` safe inside a Markdown table cell (``code``: inside a code span, where only the pipe is
    special)."""
    text = text.replace("\n", " ")
    if not code:
        text = text.replace("&", "&amp;").replace("<", "&lt;")
    return text.replace("|", "\\|")


def machine_text(machine: object) -> str:
    """A recorded machine (the benchmarks' dict, or a name) in words."""
    if not isinstance(machine, dict):
        return str(machine)
    features = ", ".join(machine.get("cpu_features") or []) or "no AVX2"
    text = f"{machine.get('cpu')}, {machine.get('cores')} cores ({features}), torch {machine.get('torch')}"
    text += f", {machine['gpu']}" if machine.get("gpu") else ""
    load = machine.get("load_average")
    return text if load is None else f"{text}; load average {load} as it ended"


def shown(value: object) -> str:
    """A scalar figure (or a list of them) as text: booleans as JSON, lists comma-separated."""
    if isinstance(value, list):
        return ", ".join(map(shown, value))
    return json.dumps(value) if isinstance(value, bool) else str(value)


def is_table(value: object) -> bool:
    """Whether a figure is a table: a non-empty object whose values (its rows) are objects of scalars."""
    return (
        isinstance(value, dict)
        and bool(value)
        and all(
            isinstance(row, dict) and not any(isinstance(v, dict) for v in row.values())
            for row in value.values()
        )
    )


def figures(record: dict, prefix: str = "") -> list[str]:
    """``name: value`` for every figure of ``record`` (nested objects as ``outer.inner``; null left out); a
    top-level table figure as its number of rows, the table itself being rendered by :func:`row_table`."""
    out = []
    for key, value in record.items():
        if not prefix and key in META_KEYS:
            continue
        name = f"{prefix}{key}"
        if not prefix and is_table(value):
            out.append(f"{name}: {len(value)} rows, below")
        elif isinstance(value, dict):
            out += figures(value, f"{name}.")
        elif value is not None:
            out.append(f"{name}: {shown(value)}")
    return out


def newest_first(records: list[dict]) -> list[dict]:
    """``records`` by date, newest first (records of a date in file order)."""
    return sorted(records, key=lambda r: str(r["date"]), reverse=True)


def table(records: list[dict]) -> list[str]:
    """The Markdown table of one benchmark's records, newest first."""
    lines = ["| date | machine | code | command | figures | notes |", "|---|---|---|---|---|---|"]
    for record in newest_first(records):
        row = [
            cell(str(record["date"])),
            cell(machine_text(record["machine"])),
            cell(str(record.get("code") or "")),
            f"`{cell(str(record['command']), code=True)}`",
            "<br>".join(cell(f) for f in figures(record)),
            cell(str(record.get("notes") or "")),
        ]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def row_table(name: str, rows: dict[str, dict]) -> list[str]:
    """A table figure as Markdown: a row per entry, a column per figure the rows have (first seen first)."""
    columns = list(dict.fromkeys(column for row in rows.values() for column in row))
    lines = [f"| {cell(name)} | " + " | ".join(map(cell, columns)) + " |", "|---" * (len(columns) + 1) + "|"]
    for key, row in rows.items():
        values = ["" if row.get(c) is None else cell(shown(row[c])) for c in columns]
        lines.append(f"| {cell(key)} | " + " | ".join(values) + " |")
    return lines


def row_tables(records: list[dict]) -> list[str]:
    """Per record with table figures, newest first: a line naming the record (date, code, command), then
    each table."""
    lines: list[str] = []
    for record in newest_first(records):
        tables = {key: value for key, value in record.items() if key not in META_KEYS and is_table(value)}
        if not tables:
            continue
        code = f" ({record['code']})" if record.get("code") else ""
        lines += [
            "",
            f"{cell(str(record['date']) + code)}: `{cell(str(record['command']), code=True)}`",
            "",
        ]
        for key, rows in tables.items():
            lines += [*row_table(key, rows), ""]
        lines.pop()
    return lines


def render(records: list[dict]) -> str:
    """The whole Markdown page: the header, then per benchmark (known ones first, in order) its text and
    table."""
    by_name: dict[str, list[dict]] = {}
    for record in records:
        by_name.setdefault(str(record["benchmark"]), []).append(record)
    lines = [HEADER.rstrip("\n")]
    for name in [*(n for n in SECTIONS if n in by_name), *sorted(set(by_name) - set(SECTIONS))]:
        section = SECTIONS.get(name)
        lines += ["", f"## {section.title if section else name}", ""]
        if section:
            lines += [textwrap.fill(section.intro, WIDTH), "", "```bash", section.rerun, "```", ""]
        lines += table(by_name[name])
        lines += row_tables(by_name[name])
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--results",
        type=Path,
        nargs="+",
        default=[RESULTS],
        help="JSON-lines files of records, merged (default: benchmarks/results.jsonl)",
    )
    parser.add_argument(
        "--out",
        default=str(OUT),
        help="the Markdown file to write, - for stdout (default: docs/benchmarks.md)",
    )
    args = parser.parse_args(argv)
    text = render(load(args.results))
    if args.out == "-":
        sys.stdout.write(text)
        return
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out} ({len(text.splitlines())} lines)")


if __name__ == "__main__":
    main()
