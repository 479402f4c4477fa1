"""``t4m-tables DIR [DIR ...]``: a table of finished runs (multirun folders or run folders), one row per run.

A multirun folder holds ``DIR/<job>/.hydra/overrides.yaml`` (a list of ``key=value`` strings) and, once
training finished, ``DIR/<job>/metrics.json`` (a flat JSON object of fractions in [0, 1], e.g.
``{"acc": 0.9, "miou": 0.4, "iou/chair": 0.3}``, see :func:`t4m.metrics.flatten_metrics`).
``DIR/multirun.yaml`` may exist too.
The table has a "run" column, one column per override key and the chosen metrics in percent (2 decimals);
runs without metrics show "—" and are marked "(unfinished)".

Experiments that reproduce a paper table (``conf/experiment/table*.yaml``) describe it in a ``table`` node,
saved with every run in ``.hydra/config.yaml``; ``t4m-tables`` then renders that table instead: with ``rows``,
the paper's rows in its order, each measured value beside the paper's (:mod:`t4m.reporting.paper_tables`;
Table 3's ``kind: resources``); without, one row per run (:mod:`t4m.reporting.run_tables`). Those two
modules describe the node's keys. ``--format md|csv|latex`` picks the output (CSV puts the paper's values in
their own columns).

``--mean-over KEY`` (e.g. ``seed``) pools the runs that differ only in the override ``KEY``: one row per
setting, with the finished runs' count, the mean of every metric and its sample standard deviation (``sd``,
over runs). Short runs move by points from seed to seed, so comparisons (``trainer.precision=32-true`` against
``bf16-mixed``, two memories) are read from their means over several seeds::

    t4m-train -m trainer.precision=32-true,bf16-mixed seed=1,2,3,4
    t4m-tables logs/train/multiruns/<date> --mean-over seed
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from t4m.reporting import (
    DEFAULT_METRICS,
    FORMATS,
    RUN_COLUMN,
    load_runs,
    mean_table,
    multirun_table,
    paper_table,
    render,
    same_key,
    sort_runs,
    table_spec,
)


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
        same_key(key, args.mean_over) for run in runs for key in run.overrides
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
