"""``t4m-eval ckpt_path=PATH [data=... split=...]``: evaluate a checkpoint and print the metric table.

Two modes, picked by ``whole_floor`` (``auto``: whole floor for ``split=test`` of a data module with
whole-floor tours, e.g. ``data=mp3d`` / ``data=replica``; crops otherwise):

- crops: Lightning validation over the split's crops (:class:`~t4m.metrics.MapMetrics`);
- whole floor: each test scene's tour streamed onto its floor map (:mod:`t4m.evaluation`), predictions in
  ``{output_dir}/semmap/{env}.h5``, MapMetrics + BoundaryF1 on the ground-truth observed mask.

Both write ``metrics.json`` and ``metrics.md`` in ``paths.output_dir`` and print a rich table.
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
from t4m.compat.formats import read_t4m_checkpoint
from t4m.constants import CLASS_NAMES
from t4m.evaluation import evaluate_tours, floor_tours, format_floor_rich, has_whole_floor, resolve_device
from t4m.files import atomic_write_text
from t4m.metrics import flatten_metrics, format_metrics_markdown, format_metrics_rich
from t4m.training.callbacks import CONFIG_KEY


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


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.split`` of ``cfg.data``; returns the metric results.

    Crop mode returns :meth:`MapMetrics.compute <t4m.metrics.MapMetrics.compute>`'s dict; whole-floor mode
    returns :func:`t4m.evaluation.evaluate_tours`'s (the same keys plus ``mbf1``, ``bf1``, ``scenes``).
    """
    configure_host(cfg)
    checkpoint = load_checkpoint(cfg.ckpt_path)
    run_cfg = OmegaConf.create(checkpoint[CONFIG_KEY])
    model_cfg = run_cfg.model
    if cfg.get("exclude_labels") is not None:
        model_cfg.exclude_labels = list(cfg.exclude_labels)
    data_cfg = run_cfg.data if cfg.get("data_from_checkpoint") else cfg.data
    L.seed_everything(cfg.seed, workers=True)
    task = hydra.utils.instantiate(model_cfg)
    task.load_state_dict(checkpoint["state_dict"])
    datamodule = hydra.utils.instantiate(data_cfg)
    datamodule.prepare_data()
    if use_whole_floor(cfg, datamodule):
        return evaluate_whole_floor(cfg, task, datamodule)
    trainer = build_trainer(cfg, callbacks=[], loggers=[])
    trainer.validate(task, dataloaders=datamodule.loader(cfg.split), verbose=False)
    results = task.last_results["val"]
    output_dir = Path(cfg.paths.output_dir)
    atomic_write_text(output_dir / "metrics.json", json.dumps(flatten_metrics(results), indent=2))
    atomic_write_text(output_dir / "metrics.md", format_metrics_markdown(results, CLASS_NAMES))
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
def _main(cfg: DictConfig) -> None:
    evaluate(cfg)


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
