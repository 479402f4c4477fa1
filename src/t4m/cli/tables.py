"""``t4m-tables DIR [DIR ...]``: a table of finished runs (multirun folders or run folders), one row per run.

A multirun folder holds ``DIR/<job>/.hydra/overrides.yaml`` (a list of ``key=value`` strings) and, once
training finished, ``DIR/<job>/metrics.json`` (a flat JSON object of fractions in [0, 1], e.g.
``{"acc": 0.9, "miou": 0.4, "iou/chair": 0.3}``, see :func:`t4m.metrics.flatten_metrics`).
``DIR/multirun.yaml`` may exist too.
The table has a "run" column, one column per override key and the chosen metrics in percent (2 decimals);
runs without metrics show "—" and are marked "(unfinished)".

Experiments that reproduce a paper table (``conf/experiment/table*.yaml``) describe it in a ``table`` node,
saved with every run in ``.hydra/config.yaml``; ``t4m-tables`` then renders that table instead: with ``rows``,
the paper's rows in its order, each measured value beside the paper's (:mod:`t4m.cli.paper_tables`; Table 3's
``kind: resources``); without, one row per run::

    table:
      title: "Table 5: ablation of the BAM"
      columns:
        - {header: Method, config: model.memory.name, labels: {gru: "GRU (SMNet)", bam: "our BAM"}}
        - {header: mIoU, metric: miou}

A ``config`` column shows the run's value at that dotted key (through ``labels`` when given), a ``metric``
column the value in ``metrics.json`` (in percent unless ``percent: false``, then with ``decimals``,
default 1). ``--format md|csv|latex`` picks the output (CSV puts the paper's values in their own columns).

``--mean-over KEY`` (e.g. ``seed``) pools the runs that differ only in the override ``KEY``: one row per
setting, with the finished runs' count, the mean of every metric and its sample standard deviation (``sd``,
over runs). Short runs move by points from seed to seed, so comparisons (``trainer.precision=32-true`` against
``bf16-mixed``, two memories) are read from their means over several seeds::

    t4m-train -m trainer.precision=32-true,bf16-mixed seed=1,2,3,4
    t4m-tables logs/train/multiruns/<date> --mean-over seed
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from t4m.cli.paper_tables import FORMATS, Cell, PaperTable, render, resources_table, row_table
from t4m.metrics.confusion import HEADERS, MISSING, format_percent, markdown_table

DEFAULT_METRICS: tuple[str, ...] = ("acc", "mrecall", "mprecision", "miou")
"""Metric columns of the paper's tables, in its order."""
RUN_COLUMN: str = "run"


@dataclass
class Run:
    """One job of a multirun.

    Attributes:
        name: the job's folder name (Hydra's job number).
        overrides: override key -> value, in the order of overrides.yaml.
        metrics: metric key -> fraction, empty when the run has no metrics.json.
        note: "(unfinished)" when metrics.json is missing, "(unreadable metrics.json)" when it is broken.
        config: the run's composed config (``.hydra/config.yaml``, unresolved), when present.
    """

    name: str
    overrides: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    note: str = ""
    config: DictConfig | None = None

    def row(self) -> dict[str, object]:
        """Cell values by column key: "run", the override keys and the metric keys."""
        label = f"{self.name} {self.note}" if self.note else self.name
        return {RUN_COLUMN: label, **self.overrides, **self.metrics}


def parse_overrides(lines: Sequence[str]) -> dict[str, str]:
    """Override strings split at the first "=".

    ``["model=mit_b2", "+x=1", "~y"]`` -> ``{"model": "mit_b2", "+x": "1", "~y": ""}``.
    """
    overrides = {}
    for line in lines:
        key, _, value = str(line).partition("=")
        overrides[key] = value
    return overrides


def _read_metrics(path: Path) -> tuple[dict[str, float], str]:
    if not path.is_file():
        return {}, "(unfinished)"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}, "(unreadable metrics.json)"
    if not isinstance(data, dict):
        return {}, "(unreadable metrics.json)"
    metrics = {}
    for key, value in data.items():
        if value is None:
            metrics[key] = math.nan
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            metrics[key] = float(value)
    return metrics, ""


def _job_order(path: Path) -> tuple[int, int, str]:
    return (0, int(path.name), "") if path.name.isdigit() else (1, 0, path.name)


def load_multirun(directory: Path) -> list[Run]:
    """The runs of a multirun folder: every sub-folder holding ``.hydra/overrides.yaml`` or ``metrics.json``,
    numeric job names in numeric order first."""
    runs = []
    children = sorted((p for p in directory.iterdir() if p.is_dir()), key=_job_order)
    for child in children:
        overrides_file = child / ".hydra" / "overrides.yaml"
        metrics_file = child / "metrics.json"
        if not overrides_file.is_file() and not metrics_file.is_file():
            continue
        overrides = {}
        if overrides_file.is_file():
            loaded = OmegaConf.to_container(OmegaConf.load(overrides_file))
            overrides = parse_overrides(loaded if isinstance(loaded, list) else [])
        metrics, note = _read_metrics(metrics_file)
        config_file = child / ".hydra" / "config.yaml"
        config = OmegaConf.load(config_file) if config_file.is_file() else None
        runs.append(Run(child.name, overrides, metrics, note, config))
    return runs


def _is_run(folder: Path) -> bool:
    return (folder / ".hydra" / "overrides.yaml").is_file() or (folder / "metrics.json").is_file()


def load_runs(folders: Sequence[Path]) -> list[Run]:
    """The runs of several folders, in order: a run folder (``.hydra/`` or ``metrics.json`` in it) is one run
    named after the folder; any other folder is a multirun (:func:`load_multirun`)."""
    runs: list[Run] = []
    for folder in folders:
        if _is_run(folder):
            runs += [run for run in load_multirun(folder.parent) if run.name == folder.name]
        else:
            runs += load_multirun(folder)
    return runs


def header(column: str) -> str:
    """Display name of a column key: "miou" -> "mIoU", "iou/chair" -> "IoU chair", others unchanged."""
    if column in HEADERS:
        return HEADERS[column]
    kind, _, name = column.partition("/")
    return f"{HEADERS[kind]} {name}" if name and kind in HEADERS else column


def render_table(
    rows: Sequence[Mapping[str, object]],
    columns: Sequence[str],
    headers: Mapping[str, str] | None = None,
    percent: Sequence[str] = (),
) -> str:
    """A Markdown table of ``rows`` restricted to ``columns`` (in that order).

    Args:
        rows: cell values by column key, one mapping per row; missing keys show "—".
        columns: column keys in display order.
        headers: display names by column key (default :func:`header`).
        percent: columns holding fractions, written as percent with 2 decimals (NaN -> "—") and right-aligned.
    """
    headers = headers or {}
    cells = []
    for row in rows:
        line = []
        for column in columns:
            value = row.get(column)
            if column in percent:
                line.append(format_percent(value if isinstance(value, (int, float)) else None))
            else:
                line.append(MISSING if value is None else str(value))
        cells.append(line)
    return markdown_table(
        [headers.get(column, header(column)) for column in columns],
        cells,
        align=["r" if column in percent else "l" for column in columns],
    )


def _sort_key(value: object) -> tuple[int, float | str]:
    """Numbers (and numeric strings) before other strings; absent or NaN values are handled by the caller."""
    if isinstance(value, (int, float)):
        return 0, float(value)
    try:
        return 0, float(str(value))
    except ValueError:
        return 1, str(value)


def sort_runs(runs: Sequence[Run], key: str, reverse: bool = False) -> list[Run]:
    """Runs ordered by a metric (best, i.e. highest, first) or an override / "run" (ascending).

    Runs lacking the key (or with NaN) go last; ``reverse`` flips the order of the others.
    """

    def value(run: Run) -> object:
        if key == RUN_COLUMN:
            return run.name
        return run.metrics.get(key, run.overrides.get(key))

    def present(run: Run) -> bool:
        v = value(run)
        return v is not None and not (isinstance(v, float) and math.isnan(v))

    is_metric = any(key in run.metrics for run in runs)
    ranked = sorted(
        (run for run in runs if present(run)),
        key=lambda run: _sort_key(value(run)),
        reverse=is_metric != reverse,
    )
    return ranked + [run for run in runs if not present(run)]


def multirun_table(runs: Sequence[Run], metrics: Sequence[str] = DEFAULT_METRICS) -> PaperTable:
    """Runs as rows: "run", every override key (first-seen order), then ``metrics`` in percent."""
    override_keys = list(dict.fromkeys(key for run in runs for key in run.overrides))
    rows: list[list[str | Cell]] = []
    for run in runs:
        cells = run.row()
        rows.append(
            [str(cells.get(key, MISSING)) for key in (RUN_COLUMN, *override_keys)]
            + [Cell(_percent(run.metrics.get(key)), None) for key in metrics]
        )
    columns = [RUN_COLUMN, *override_keys, *metrics]
    return PaperTable("", [header(c) for c in columns], [c in metrics for c in columns], rows)


def _same_key(a: str, b: str) -> bool:
    """Override keys naming the same config key (``+seed`` / ``seed``)."""
    return a.lstrip("+") == b.lstrip("+")


def _override(run: Run, key: str) -> str:
    """The run's value of the override ``key`` (either spelling, :func:`_same_key`), "—" when not given."""
    return next((value for k, value in run.overrides.items() if _same_key(k, key)), MISSING)


def mean_table(runs: Sequence[Run], key: str, metrics: Sequence[str] = DEFAULT_METRICS) -> PaperTable:
    """Runs pooled over the override ``key``: one row per setting of the other overrides (first-seen order)
    with ``key``'s values, the finished runs ("n", or "n of m" when some are unfinished) and, per metric,
    the mean and sample standard deviation over the finished runs, in percent ("—" where undefined)."""
    groups: dict[frozenset[tuple[str, str]], list[Run]] = {}
    for run in runs:
        rest = frozenset((k, v) for k, v in run.overrides.items() if not _same_key(k, key))
        groups.setdefault(rest, []).append(run)
    other_keys = list(dict.fromkeys(k for run in runs for k in run.overrides if not _same_key(k, key)))
    rows: list[list[str | Cell]] = []
    for rest, members in groups.items():
        given = dict(rest)
        finished = [run for run in members if run.metrics]
        count = str(len(finished)) + ("" if len(finished) == len(members) else f" of {len(members)}")
        values = [_override(run, key) for run in members]
        row: list[str | Cell] = [*(given.get(k, MISSING) for k in other_keys), ", ".join(values), count]
        for metric in metrics:
            pooled = [_percent(run.metrics.get(metric)) for run in finished]
            pooled = [value for value in pooled if value is not None]
            row.append(Cell(statistics.fmean(pooled) if pooled else None, None))
            row.append(Cell(statistics.stdev(pooled) if len(pooled) > 1 else None, None))
        rows.append(row)
    metric_headers = [name for metric in metrics for name in (header(metric), f"{header(metric)} sd")]
    headers = [*other_keys, key, "runs", *metric_headers]
    flags = [False] * (len(other_keys) + 2) + [True] * len(metric_headers)
    return PaperTable("", headers, flags, rows)


def _percent(value: float | None) -> float | None:
    return None if value is None or math.isnan(value) else 100.0 * value


def table_spec(runs: Sequence[Run]) -> DictConfig | None:
    """The ``table`` node of the first run whose config has one (see the module docstring)."""
    for run in runs:
        if run.config is not None and OmegaConf.select(run.config, "table") is not None:
            return run.config.table
    return None


def _config_cell(run: Run, column: DictConfig) -> str | Cell:
    if "metric" in column:
        value = run.metrics.get(column.metric)
        if column.get("percent", True):
            return Cell(_percent(value), None)
        return Cell(
            None if value is None or math.isnan(value) else value, None, int(column.get("decimals", 1))
        )
    if "config" in column:
        value = OmegaConf.select(run.config, column.config, throw_on_resolution_failure=False)
        labels = column.get("labels") or {}
        return MISSING if value is None else str(labels.get(str(value), value))
    raise ValueError(f"table column {dict(column)} needs a 'metric' or a 'config' key")


def config_table(runs: Sequence[Run], spec: DictConfig) -> PaperTable:
    """A ``table`` node without ``rows``: one row per run, in run order: its config and metric columns."""
    rows = [[_config_cell(run, column) for column in spec.columns] for run in runs]
    unfinished = [run.name for run in runs if not run.metrics]
    return PaperTable(
        str(spec.get("title") or ""),
        [str(column.get("header", "")) for column in spec.columns],
        ["metric" in column for column in spec.columns],
        rows,
        [f"Unfinished runs: {', '.join(unfinished)}."] if unfinished else [],
    )


def paper_table(runs: Sequence[Run], spec: DictConfig) -> PaperTable:
    """The table an experiment's ``table`` node describes (module docstring)."""
    if spec.get("kind") == "resources":
        return resources_table(runs, spec)
    if spec.get("rows") is not None:
        return row_table(runs, spec)
    return config_table(runs, spec)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="t4m-tables",
        description="Table of finished runs: an experiment's paper table (each value beside the paper's), "
        "or a row per run with its overrides and final metrics.",
    )
    parser.add_argument(
        "directories",
        metavar="DIR",
        type=Path,
        nargs="+",
        help="multirun folders (holding 0/, 1/, ...) or run folders; their runs form one table",
    )
    parser.add_argument("--format", choices=FORMATS, default="md", help="Markdown (default), CSV or LaTeX")
    parser.add_argument(
        "--metrics",
        default=None,
        help="comma-separated metric keys of metrics.json to show, e.g. acc,miou,iou/chair "
        f"(default: {','.join(DEFAULT_METRICS)}); giving it also bypasses an experiment's paper table",
    )
    parser.add_argument(
        "--sort",
        metavar="KEY",
        help="order rows by a metric (highest first), an override key or 'run' (ascending)",
    )
    parser.add_argument("--reverse", action="store_true", help="flip the order given by --sort")
    parser.add_argument(
        "--mean-over",
        metavar="KEY",
        help="pool the runs that differ only in the override KEY (e.g. seed): per setting, the mean and "
        "sample standard deviation of every metric; bypasses an experiment's paper table",
    )
    parser.add_argument("--output", metavar="FILE", type=Path, help="also write the table to FILE")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``t4m-tables``; returns the exit code (argument errors exit with 2)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    for directory in args.directories:
        if not directory.exists():
            parser.error(f"multirun directory {str(directory)!r} does not exist")
        if not directory.is_dir():
            parser.error(f"{str(directory)!r} is not a directory; give the multirun folder")
    metric_arg = args.metrics if args.metrics is not None else ",".join(DEFAULT_METRICS)
    metrics = [key.strip() for key in metric_arg.split(",") if key.strip()]
    if not metrics:
        parser.error("--metrics needs at least one metric key, e.g. --metrics acc,miou")
    runs = load_runs(args.directories)
    if not runs:
        where = ", ".join(repr(str(d)) for d in args.directories)
        print(
            f"t4m-tables: no runs in {where}: expected sub-folders like 0/.hydra/overrides.yaml "
            "or 0/metrics.json (is this a Hydra multirun folder?)",
            file=sys.stderr,
        )
        return 1
    if args.sort is not None:
        known = {RUN_COLUMN} | {key for run in runs for key in (*run.overrides, *run.metrics)}
        if args.sort not in known:
            parser.error(
                f"--sort {args.sort!r} is neither 'run', an override key nor a metric key of these runs"
            )
        runs = sort_runs(runs, args.sort, reverse=args.reverse)
    if args.mean_over is not None and not any(
        _same_key(key, args.mean_over) for run in runs for key in run.overrides
    ):
        parser.error(
            f"--mean-over {args.mean_over!r} is not an override key of these runs: sweep it, e.g. "
            f"t4m-train -m {args.mean_over}=1,2,3"
        )
    spec = table_spec(runs) if args.metrics is None and args.mean_over is None else None
    finished = [run for run in runs if run.metrics]
    for key in metrics if spec is None else ():
        if finished and not any(key in run.metrics for run in finished):
            print(f"t4m-tables: warning: no run has metric {key!r}", file=sys.stderr)
    if spec is not None:
        table = render(paper_table(runs, spec), args.format)
    elif args.mean_over is not None:
        table = render(mean_table(runs, args.mean_over, metrics), args.format)
    else:
        table = render(multirun_table(runs, metrics), args.format)
    print(table)
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
