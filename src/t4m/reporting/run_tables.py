"""Tables of finished runs (:class:`~t4m.reporting.runs.Run`): one row per run, means over a swept key, or the
table an experiment's ``table`` node describes.

A ``table`` node without ``rows`` gives one row per run::

    table:
      title: "Table 5: ablation of the BAM"
      columns:
        - {header: Method, config: model.memory.name, labels: {gru: "GRU (SMNet)", bam: "our BAM"}}
        - {header: mIoU, metric: miou}

A ``config`` column shows the run's value at that dotted key (through ``labels`` when given), a ``metric``
column the value in ``metrics.json`` (in percent unless ``percent: false``, then with ``decimals``,
default 1). With ``rows`` (the paper's rows in its order) or ``kind: resources`` it is a paper table
(:mod:`t4m.reporting.paper_tables`).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence

from omegaconf import DictConfig, OmegaConf

from t4m.reporting.metric_tables import HEADERS
from t4m.reporting.paper_tables import resources_table, row_table
from t4m.reporting.runs import RUN_COLUMN, Run, same_key
from t4m.reporting.table import MISSING, Cell, Table

__all__ = [
    "DEFAULT_METRICS",
    "config_table",
    "header",
    "mean_table",
    "multirun_table",
    "paper_table",
    "records_table",
    "table_spec",
]

DEFAULT_METRICS: tuple[str, ...] = ("acc", "mrecall", "mprecision", "miou")
"""Metric columns of the paper's tables, in its order."""


def header(column: str) -> str:
    """Display name of a column key: "miou" -> "mIoU", "iou/chair" -> "IoU chair", others unchanged."""
    if column in HEADERS:
        return HEADERS[column]
    kind, _, name = column.partition("/")
    return f"{HEADERS[kind]} {name}" if name and kind in HEADERS else column


def _percent(value: object) -> float | None:
    """A fraction in percent; None for NaN and for anything that is not a number."""
    if not isinstance(value, (int, float)) or math.isnan(value):
        return None
    return 100.0 * value


def _record_cell(value: object, percent: bool) -> str | Cell:
    if percent:
        return Cell(_percent(value), None)
    return MISSING if value is None else str(value)


def records_table(
    rows: Sequence[Mapping[str, object]],
    columns: Sequence[str],
    headers: Mapping[str, str] | None = None,
    percent: Sequence[str] = (),
) -> Table:
    """A table of ``rows`` restricted to ``columns`` (in that order).

    Args:
        rows: cell values by column key, one mapping per row; missing keys show "—".
        columns: column keys in display order.
        headers: display names by column key (default :func:`header`).
        percent: columns holding fractions, written as percent with 2 decimals (NaN -> "—") and right-aligned.
    """
    headers = headers or {}
    cells = [[_record_cell(row.get(column), column in percent) for column in columns] for row in rows]
    names = [headers.get(column, header(column)) for column in columns]
    return Table("", names, [column in percent for column in columns], cells)


def multirun_table(runs: Sequence[Run], metrics: Sequence[str] = DEFAULT_METRICS) -> Table:
    """Runs as rows: "run", every override key (first-seen order), then ``metrics`` in percent."""
    override_keys = list(dict.fromkeys(key for run in runs for key in run.overrides))
    return records_table([run.row() for run in runs], [RUN_COLUMN, *override_keys, *metrics], percent=metrics)


def _override(run: Run, key: str) -> str:
    """The run's value of the override ``key`` (either spelling, :func:`same_key`), "—" when not given."""
    return next((value for k, value in run.overrides.items() if same_key(k, key)), MISSING)


def mean_table(runs: Sequence[Run], key: str, metrics: Sequence[str] = DEFAULT_METRICS) -> Table:
    """Runs pooled over the override ``key``: one row per setting of the other overrides (first-seen order)
    with ``key``'s values, the finished runs ("n", or "n of m" when some are unfinished) and, per metric,
    the mean and sample standard deviation over the finished runs, in percent ("—" where undefined)."""
    groups: dict[frozenset[tuple[str, str]], list[Run]] = {}
    for run in runs:
        rest = frozenset((k, v) for k, v in run.overrides.items() if not same_key(k, key))
        groups.setdefault(rest, []).append(run)
    other_keys = list(dict.fromkeys(k for run in runs for k in run.overrides if not same_key(k, key)))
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
    return Table("", headers, flags, rows)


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


def config_table(runs: Sequence[Run], spec: DictConfig) -> Table:
    """A ``table`` node without ``rows``: one row per run, in run order: its config and metric columns."""
    rows = [[_config_cell(run, column) for column in spec.columns] for run in runs]
    unfinished = [run.name for run in runs if not run.metrics]
    return Table(
        str(spec.get("title") or ""),
        [str(column.get("header", "")) for column in spec.columns],
        ["metric" in column for column in spec.columns],
        rows,
        [f"Unfinished runs: {', '.join(unfinished)}."] if unfinished else [],
    )


def paper_table(runs: Sequence[Run], spec: DictConfig) -> Table:
    """The table an experiment's ``table`` node describes (module docstring)."""
    if spec.get("kind") == "resources":
        return resources_table(runs, spec)
    if spec.get("rows") is not None:
        return row_table(runs, spec)
    return config_table(runs, spec)
