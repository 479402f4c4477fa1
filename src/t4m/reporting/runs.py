"""Finished runs read from their folders: overrides, metrics and composed config, for the tables of runs.

A multirun folder holds ``DIR/<job>/.hydra/overrides.yaml`` (a list of ``key=value`` strings) and, once
training finished, ``DIR/<job>/metrics.json`` (a flat JSON object of fractions in [0, 1], e.g.
``{"acc": 0.9, "miou": 0.4, "iou/chair": 0.3}``, see :func:`t4m.metrics.flatten_metrics`); a run folder is
one such job.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

__all__ = ["RUN_COLUMN", "Run", "load_multirun", "load_runs", "parse_overrides", "same_key", "sort_runs"]

RUN_COLUMN: str = "run"
"""Column key of the run's name."""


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


def same_key(a: str, b: str) -> bool:
    """Override keys naming the same config key (``+seed`` / ``seed``)."""
    return a.lstrip("+") == b.lstrip("+")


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
