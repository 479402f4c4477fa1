"""The paper's tables from finished runs, each measured value beside the paper's (written by
:func:`t4m.reporting.render` as Markdown, CSV or LaTeX).

An experiment that reproduces a table (``conf/experiment/table*.yaml``) describes it in a ``table`` node with
the paper's rows in the paper's order::

    table:
      title: "Table 1: ..."
      match: table_row                 # the run config key whose value names the run's row
      columns:
        - {header: Method, field: method}          # a text field of every row
        - {header: mIoU, metric: test/miou}        # a metrics.json key, fractions shown in percent
        - {header: "#Param (M)", metric: params_m, percent: false, decimals: 1}
      rows:
        - {key: trans4map, method: "One-stage Trans4Map", paper: [40.02]}  # one per metric column
      note: "printed under the table"

Every run whose ``match`` value equals a row's ``key`` fills that row (several runs: one line each); runs of
no row follow, rows without a run show "—". Table 3 (``kind: resources``) has fixed columns computed from the
runs' ``resources/*`` metrics (:class:`t4m.training.resources.ResourceMonitor`) and extrapolated to the full
Matterport3D training set (:func:`resources_table`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from omegaconf import DictConfig, OmegaConf

from t4m.data.reference import scene_splits
from t4m.reporting.runs import Run
from t4m.reporting.table import Cell, Table

__all__ = [
    "CROPS_PER_SCENE",
    "FULL_FRAMES",
    "FULL_PIXELS",
    "full_training_crops",
    "resources_table",
    "row_table",
]

CROPS_PER_SCENE = 50
"""Training crops SMNet samples per scene (50 sets of consecutive waypoints, paper Sec. 4.1)."""
FULL_FRAMES = 20
"""Frames of a published crop file (what the two-stage pipeline stores)."""
FULL_PIXELS = 480 * 640
"""Pixels of a published frame."""


# -- tables from runs --------------------------------------------------------------------------------------


def _run_key(run: Run, match: str) -> str | None:
    if run.config is None:
        return None
    value = OmegaConf.select(run.config, match, throw_on_resolution_failure=False)
    return None if value is None else str(value)


def _paper_values(row: Mapping[str, Any], count: int) -> list[float | None]:
    values = list(row.get("paper") or [])
    if values and len(values) != count:
        raise ValueError(
            f"table row {row.get('key')!r} has {len(values)} paper values for {count} metric columns"
        )
    return [None if v is None else float(v) for v in values] or [None] * count


def _measured(run: Run | None, column: Mapping[str, Any]) -> float | None:
    if run is None:
        return None
    value = run.metrics.get(str(column["metric"]))
    if value is None or math.isnan(value):
        return None
    return 100.0 * value if column.get("percent", True) else value


def _decimals(column: Mapping[str, Any]) -> int:
    return int(column.get("decimals", 2 if column.get("percent", True) else 1))


def _matched(
    runs: Sequence[Run], spec: DictConfig
) -> tuple[list[tuple[Mapping, Run | None, bool]], list[Run]]:
    """(spec row, its run or None, whether the row has several runs) in the paper's order, and the runs no
    row takes."""
    match = str(spec.get("match", "table_row"))
    taken: set[int] = set()
    pairs: list[tuple[Mapping, Run | None, bool]] = []
    for row in (OmegaConf.to_container(row) for row in spec.rows):
        mine = [i for i, run in enumerate(runs) if _run_key(run, match) == str(row["key"])]
        taken.update(mine)
        pairs += [(row, runs[i], len(mine) > 1) for i in mine] or [(row, None, False)]
    return pairs, [run for i, run in enumerate(runs) if i not in taken]


def _text(row: Mapping[str, Any], run: Run | None, name: str, first: bool, several: bool) -> str:
    """Text cell ``name`` of a row; the first text column names the run where a row has several, and runs
    of no paper row."""
    if row.get("extra"):
        return f"{row['key']} (run {run.name}, not a paper row)" if first and run is not None else ""
    text = str(row.get(name, ""))
    return f"{text} [run {run.name}]" if first and several and run is not None else text


def row_table(runs: Sequence[Run], spec: DictConfig) -> Table:
    """The table a row-mode ``table`` spec describes (module docstring)."""
    columns = [OmegaConf.to_container(column) for column in spec.columns]
    metrics = [column for column in columns if "metric" in column]
    first = next((column.get("field") for column in columns if "field" in column), None)
    pairs, others = _matched(runs, spec)
    match = str(spec.get("match", "table_row"))
    pairs += [({"key": _run_key(run, match), "extra": True}, run, False) for run in others]
    lines: list[list[str | Cell]] = []
    for row, run, several in pairs:
        paper = iter(_paper_values(row, len(metrics)) if not row.get("extra") else [None] * len(metrics))
        lines.append(
            [
                Cell(_measured(run, column), next(paper), _decimals(column))
                if "metric" in column
                else _text(row, run, str(column.get("field")), column.get("field") == first, several)
                for column in columns
            ]
        )
    return Table(
        str(spec.get("title", "")),
        [str(column.get("header", "")) for column in columns],
        ["metric" in column for column in columns],
        lines,
        _notes(runs, spec),
    )


def _notes(runs: Sequence[Run], spec: DictConfig) -> list[str]:
    has_paper = any(row.get("paper") for row in spec.get("rows") or [])
    notes = ["Each value: t4m's measurement (the paper's value)."] if has_paper else []
    unfinished = [run.name for run in runs if not run.metrics]
    if unfinished:
        notes.append(f"Unfinished runs: {', '.join(unfinished)}.")
    if any(run.config is not None and run.config.get("debug_mode") for run in runs):
        notes.append(
            "debug=smoke runs: tiny data and one or two training steps; the numbers check that every row "
            "runs, they are not the paper's experiment."
        )
    if spec.get("note"):
        notes.append(str(spec.note))
    return notes


# -- Table 3: resources ----------------------------------------------------------------------------------

RESOURCE_COLUMNS = ("Storage (TB)", "Train (h)", "Load (h)", "RAM (GB)", "#Param (M)", "mIoU (%)")
RESOURCE_DECIMALS = (3, 2, 2, 1, 1, 2)


def full_training_crops() -> int:
    """Training crops of the full Matterport3D set: train scenes of ``envs_splits.json`` x 50."""
    return len(scene_splits()["train"]) * CROPS_PER_SCENE


def _resources(run: Run | None, crops_full: int) -> list[float | None]:
    """The six Table 3 values of a run, extrapolated to ``crops_full`` training crops (the formula is the
    rendered table's note)."""
    if run is None or not run.metrics:
        return [None] * 6
    m = run.metrics

    def get(key: str) -> float | None:
        value = m.get(f"resources/{key}")
        return None if value is None or math.isnan(value) else value

    crops, pixels = get("train_crops_per_epoch"), get("image_pixels")
    storage, frames = get("storage_bytes"), get("storage_frames")
    per_crop = crops_full / crops if crops else None
    if storage is None:
        storage_tb = None
    elif storage == 0 or not frames or not pixels:
        storage_tb = 0.0 if storage == 0 else None
    else:
        storage_tb = storage / (frames * pixels) * crops_full * FULL_FRAMES * FULL_PIXELS / 1e12
    train, load = get("train_seconds_per_epoch"), get("load_seconds_per_epoch")
    rss, params = get("peak_rss_bytes"), get("params")
    miou = m.get("test/miou", m.get("miou"))
    return [
        storage_tb,
        None if train is None or per_crop is None else train * per_crop / 3600.0,
        None if load is None or per_crop is None else load * per_crop / 3600.0,
        None if rss is None else rss / 1e9,
        params / 1e6 if params is not None else m.get("params_m"),
        None if miou is None or math.isnan(miou) else 100.0 * miou,
    ]


def _change(two: float | None, one: float | None) -> float | None:
    if two is None or one is None or two == 0:
        return None
    return 100.0 * (one - two) / two


def _measured_table(pairs: Sequence[tuple[Mapping, Run | None, bool]]) -> Table:
    headers = [
        "Method",
        "Storage (MB)",
        "Stored frames",
        "Train (s/epoch)",
        "Load (s/epoch)",
        "Crops/epoch",
        "Frames/crop",
        "Pixels/frame",
        "Offline stage (s)",
        "GPU peak (GB)",
    ]
    keys = [
        ("storage_bytes", 1e-6, 1),
        ("storage_frames", 1, 0),
        ("train_seconds_per_epoch", 1, 2),
        ("load_seconds_per_epoch", 1, 3),
        ("train_crops_per_epoch", 1, 0),
        ("frames_per_crop", 1, 0),
        ("image_pixels", 1, 0),
        ("offline_seconds", 1, 2),
        ("peak_accelerator_bytes", 1e-9, 2),
    ]
    rows: list[list[str | Cell]] = []
    for row, run, _ in pairs:
        line: list[str | Cell] = [str(row.get("method", row.get("key")))]
        for key, scale, decimals in keys:
            value = run.metrics.get(f"resources/{key}") if run is not None else None
            line.append(Cell(None if value is None else value * scale, None, decimals))
        rows.append(line)
    return Table("Measured on these runs", headers, [False] + [True] * len(keys), rows)


def resources_table(runs: Sequence[Run], spec: DictConfig) -> Table:
    """Table 3: storage, train and load time per epoch, RAM, #params and mIoU of the spec's two rows (the
    two-stage row first), a Change row (one-stage vs two-stage, in percent) and the measured raw figures.

    Storage, train and load time are extrapolated to the full Matterport3D training set: ``C`` = train scenes
    of ``envs_splits.json`` x 50 crops; storage = stored bytes / (stored frames x pixels per frame) x C x 20
    frames x 480 x 640 pixels (the features scale with frames and pixels); train / load time = per-epoch
    seconds x C / the run's crops per epoch (the run's per-crop cost, so a run on smaller frames or maps than
    the paper's understates them). RAM is the run's peak resident memory (process and DataLoader workers);
    #Param counts every parameter (frozen ones too).
    """
    pairs, others = _matched(runs, spec)
    crops_full = full_training_crops()
    values = [_resources(run, crops_full) for _, run, _ in pairs]
    lines: list[list[str | Cell]] = []
    for (row, run, _), measured in zip(pairs, values, strict=True):
        paper = _paper_values(row, len(RESOURCE_COLUMNS))
        label = str(row.get("method", row.get("key")))
        lines.append(
            [
                label if run is None else f"{label} ({row['key']}, run {run.name})",
                *(Cell(v, p, d) for v, p, d in zip(measured, paper, RESOURCE_DECIMALS, strict=True)),
            ]
        )
    if len(values) >= 2:
        paper_change = [None if v is None else float(v) for v in (spec.get("change") or [None] * 6)]
        changes = [_change(two, one) for two, one in zip(values[0], values[1], strict=True)]
        lines.append(
            ["Change", *(Cell(c, p, 1, signed=True) for c, p in zip(changes, paper_change, strict=True))]
        )
    notes = _notes(runs, spec)
    notes.insert(
        1,
        f"Storage, Train and Load are extrapolated to the full Matterport3D training set: C = "
        f"{len(scene_splits()['train'])} train scenes x {CROPS_PER_SCENE} crops = {crops_full}; "
        f"storage = stored bytes / (stored frames x pixels) x C x {FULL_FRAMES} frames x 480 x 640 px; "
        "train, load = seconds per epoch x C / crops per epoch (the run's per-crop cost: smaller frames or "
        "maps than the paper's understate them). RAM: peak resident memory of the run (process + workers); "
        "the paper's machines and batch sizes differ.",
    )
    if others:
        notes.append("Runs of no row: " + ", ".join(run.name for run in others) + ".")
    return Table(
        str(spec.get("title", "")),
        ["Method", *RESOURCE_COLUMNS],
        [False] + [True] * 6,
        lines,
        notes,
        extra=[_measured_table(pairs)],
    )
