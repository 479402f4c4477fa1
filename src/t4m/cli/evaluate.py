"""``t4m-eval ckpt_path=PATH [data=... split=...]``: evaluate a checkpoint and print the metric table.

Two modes, picked by ``whole_floor`` (``auto``: whole floor for ``split=test`` of a data module with
whole-floor tours, e.g. ``data=mp3d`` / ``data=replica``; crops otherwise):

- crops: Lightning validation over the split's crops (:class:`~t4m.metrics.MapMetrics`);
- whole floor: each test scene's tour streamed onto its floor map (:mod:`t4m.evaluation`), predictions in
  ``{output_dir}/semmap/{env}.h5``, MapMetrics + BoundaryF1 on the ground-truth observed mask.

Both write ``metrics.json``, ``metrics.md`` and ``metrics.csv`` (the per-class table) in ``paths.output_dir``
and print a rich table; whole floors also draw ``semmap/{env}.png``. The model is rebuilt as
:func:`t4m.load_model` does (:func:`t4m.load.build_task`); a checkpoint whose map size or resolution is not
the data's is refused, naming the data configs that fit it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from t4m.cli.config import build_trainer, config_dir, configure_host
from t4m.cli.errors import UsageError, one_line_errors, run_hydra_command
from t4m.cli.help import register_help_resolver
from t4m.compat.formats import read_t4m_checkpoint
from t4m.constants import CLASS_NAMES
from t4m.evaluation import evaluate_tours, floor_tours, has_whole_floor, resolve_device, write_metrics_csv
from t4m.files import atomic_write_text
from t4m.load import build_task, run_config
from t4m.metrics import flatten_metrics
from t4m.reporting import format_floor_rich, format_metrics_markdown, format_metrics_rich

MISSING_CKPT = "t4m-eval needs ckpt_path=PATH (a t4m-train checkpoint: RUN/checkpoints/last.ckpt)"


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a t4m checkpoint (written by ``t4m-train`` or ``t4m-convert``) from a local file.

    See :func:`t4m.compat.read_t4m_checkpoint` (FileNotFoundError / ValueError naming the path).
    """
    return read_t4m_checkpoint(path)


def use_whole_floor(cfg: DictConfig, datamodule: Any) -> bool:
    """``cfg.whole_floor``: ``auto`` (whole floor for split=test of a data module with tours), true, false."""
    mode = cfg.get("whole_floor", "auto")
    if mode is None or str(mode) == "auto":
        return cfg.split == "test" and has_whole_floor(datamodule)
    if mode is True and not has_whole_floor(datamodule):
        raise ValueError(
            f"whole_floor=true but data {type(datamodule).__name__} has no whole-floor tours; use a data "
            "config with them (data=mp3d, data=replica, data=mp3d_fixture) or whole_floor=auto."
        )
    if mode not in (True, False):
        raise ValueError(f"whole_floor must be auto, true or false, got {mode!r}.")
    return bool(mode)


def data_configs(conf: str | Path | None = None) -> dict[str, DictConfig]:
    """``{name: node}`` of the ``data/`` options (their own ``map_size`` / ``resolution``, unresolved)."""
    folder = Path(conf or config_dir()) / "data"
    return {path.stem: OmegaConf.load(path) for path in sorted(folder.glob("*.yaml"))}


def _geometry(node: Any, key: str) -> Any:
    """``map_size`` as a tuple of ints or ``resolution`` as a float of a data node; None when absent."""
    value = node.get(key) if isinstance(node, DictConfig) else None
    if value is None:
        return None
    return tuple(int(v) for v in value) if key == "map_size" else float(value)


def fitting_data(geometry: dict[str, Any]) -> list[str]:
    """Names of the ``data/`` options whose ``map_size`` / ``resolution`` equal ``geometry``'s values."""
    return [
        name
        for name, node in data_configs().items()
        if all(_geometry(node, key) == value for key, value in geometry.items())
    ]


def check_geometry(trained: DictConfig, data: DictConfig, ckpt_path: Any, whole_floor: bool) -> None:
    """Refuse data whose map cells are not the checkpoint's (``trained``: its run's data node): another
    ``resolution`` (metres per cell), or for crops another ``map_size`` (floors take the floor maps' size).

    Raises:
        UsageError: naming both and the ``data=`` options at the checkpoint's size and resolution.
    """
    keys = ("resolution",) if whole_floor else ("map_size", "resolution")
    ours = {key: _geometry(trained, key) for key in keys}
    theirs = {key: _geometry(data, key) for key in keys}
    differ = [key for key in keys if None not in (ours[key], theirs[key]) and ours[key] != theirs[key]]
    if not differ:
        return
    fits = [f"data={name}" for name in fitting_data(ours)]
    said = ", ".join(f"data.{key} {theirs[key]} (the checkpoint's: {ours[key]})" for key in differ)
    hint = f"evaluate it on data of its maps: {' or '.join(fits)}" if fits else "evaluate it on such data"
    raise UsageError(f"{ckpt_path} predicts other maps than the data holds: {said}; {hint}")


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.split`` of ``cfg.data``; returns the metric results.

    Crop mode returns :meth:`MapMetrics.compute <t4m.metrics.MapMetrics.compute>`'s dict; whole-floor mode
    returns :func:`t4m.evaluation.evaluate_tours`'s (the same keys plus ``mbf1``, ``bf1``, ``scenes``).
    """
    if OmegaConf.is_missing(cfg, "ckpt_path"):
        raise UsageError(MISSING_CKPT)
    configure_host(cfg)
    checkpoint = load_checkpoint(cfg.ckpt_path)
    run_cfg = run_config(checkpoint)
    data_cfg = run_cfg.data if cfg.get("data_from_checkpoint") else cfg.data
    datamodule = hydra.utils.instantiate(data_cfg)
    whole_floor = use_whole_floor(cfg, datamodule)
    check_geometry(run_cfg.data, data_cfg, cfg.ckpt_path, whole_floor)
    L.seed_everything(cfg.seed, workers=True)
    task = build_task(checkpoint, cfg.get("exclude_labels"))
    datamodule.prepare_data()
    if whole_floor:
        return evaluate_whole_floor(cfg, task, datamodule)
    trainer = build_trainer(cfg, callbacks=[], loggers=[])
    trainer.validate(task, dataloaders=datamodule.loader(cfg.split), verbose=False)
    results = task.last_results["val"]
    output_dir = Path(cfg.paths.output_dir)
    atomic_write_text(output_dir / "metrics.json", json.dumps(flatten_metrics(results), indent=2))
    atomic_write_text(output_dir / "metrics.md", format_metrics_markdown(results, CLASS_NAMES))
    write_metrics_csv(output_dir, results, CLASS_NAMES, exclude_labels=task.val_metrics.exclude_labels)
    Console().print(format_metrics_rich(results, CLASS_NAMES))
    return results


def evaluate_whole_floor(cfg: DictConfig, task: torch.nn.Module, datamodule: Any) -> dict[str, Any]:
    """Whole-floor mode of :func:`evaluate`: ``cfg.split`` scenes of ``datamodule`` on ``cfg.device``.

    Labels removed from the metrics: ``cfg.exclude_labels`` when set, else the data module's
    ``exclude_labels`` (Replica: 5), else none.
    """
    exclude = cfg.get("exclude_labels")
    if exclude is None:
        exclude = getattr(datamodule, "exclude_labels", None) or ()
    device = resolve_device(cfg.get("device", "auto"))
    tours = floor_tours(datamodule, cfg.split, cfg.get("chunk_frames", 20))
    model = task.net.to(device).eval()
    console = Console()
    console.print(f"whole-floor evaluation of {len(tours)} '{cfg.split}' scenes on {device}")
    results = evaluate_tours(
        model, tours, Path(cfg.paths.output_dir), exclude_labels=list(exclude), device=device, console=console
    )
    console.print(format_floor_rich(results, CLASS_NAMES))
    return results


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="eval")
@one_line_errors
def _main(cfg: DictConfig) -> None:
    evaluate(cfg)


def main() -> None:
    register_help_resolver()
    run_hydra_command("t4m-eval", _main)


if __name__ == "__main__":
    main()
