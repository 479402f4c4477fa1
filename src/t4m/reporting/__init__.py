"""Every table t4m prints or saves, written once as Markdown, CSV or LaTeX (and rich for the terminal).

- :mod:`~t4m.reporting.table`: the table model and the Markdown / CSV / LaTeX writers;
- :mod:`~t4m.reporting.metric_tables`: an evaluation's metric tables (``t4m-eval``, the ``t4m-train``
  summary, ``metrics.md`` / ``metrics.csv``);
- :mod:`~t4m.reporting.runs`: finished runs read from their folders;
- :mod:`~t4m.reporting.run_tables` and :mod:`~t4m.reporting.paper_tables`: the tables of runs and the
  paper's tables (``t4m-tables``).

Metrics are computed in :mod:`t4m.metrics`; this package only formats them (it imports metric keys from
there, never the other way round).
"""

from t4m.reporting.metric_tables import (
    CSV_COLUMNS,
    HEADERS,
    format_baseline,
    format_floor_markdown,
    format_floor_rich,
    format_metrics_csv,
    format_metrics_markdown,
    format_metrics_rich,
    format_scores,
)
from t4m.reporting.paper_tables import full_training_crops, resources_table, row_table
from t4m.reporting.run_tables import (
    DEFAULT_METRICS,
    config_table,
    header,
    mean_table,
    multirun_table,
    paper_table,
    records_table,
    table_spec,
)
from t4m.reporting.runs import RUN_COLUMN, Run, load_multirun, load_runs, parse_overrides, same_key, sort_runs
from t4m.reporting.table import (
    FORMATS,
    MISSING,
    Cell,
    Table,
    format_percent,
    latex_escape,
    markdown_table,
    render,
)

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_METRICS",
    "FORMATS",
    "HEADERS",
    "MISSING",
    "RUN_COLUMN",
    "Cell",
    "Run",
    "Table",
    "config_table",
    "format_baseline",
    "format_floor_markdown",
    "format_floor_rich",
    "format_metrics_csv",
    "format_metrics_markdown",
    "format_metrics_rich",
    "format_percent",
    "format_scores",
    "full_training_crops",
    "header",
    "latex_escape",
    "load_multirun",
    "load_runs",
    "markdown_table",
    "mean_table",
    "multirun_table",
    "paper_table",
    "parse_overrides",
    "records_table",
    "render",
    "resources_table",
    "row_table",
    "same_key",
    "sort_runs",
    "table_spec",
]
