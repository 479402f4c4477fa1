"""``t4m-train``: the Hydra entry point that trains a mapper (defaults: MiT-B0 + BAM, tiny world, CPU).

Every pipeline (``model=trans4map|smnet|seg_proj|proj_seg|seg_gt_proj``) runs through the same steps: fit
(pipelines that learn nothing are only validated), then with ``test=true`` the test: whole floors when the
test data has them (``data=mp3d``, ``mp3d_fixture``, ``replica``; ``test_data`` picks other test data than
``data``), the test crops (or val crops) otherwise; then ``metrics.json``.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from lightning.fabric.plugins.environments import SLURMEnvironment
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from t4m.cli.config import build_trainer, config_dir, configure_host, instantiate_group
from t4m.cli.errors import one_line_errors, run_hydra_command
from t4m.cli.help import register_help_resolver
from t4m.compat.formats import read_t4m_checkpoint
from t4m.constants import CLASS_NAMES
from t4m.evaluation import evaluate_tours, flatten_floor_metrics, floor_tours, has_whole_floor
from t4m.files import atomic_write_text
from t4m.metrics import flatten_metrics
from t4m.reporting import format_baseline, format_metrics_rich, format_scores, load_multirun
from t4m.training.callbacks import SkippedCrops, StopOnNonFiniteLoss, StoreConfig
from t4m.training.checkpoints import CHECKPOINT_DIR, find_checkpoint
from t4m.training.label_stats import majority_label_results
from t4m.training.preemption import Preemption, ResumeState
from t4m.training.resources import ResourceMonitor
from t4m.training.tasks import MapTask

METRICS_FILE = "metrics.json"
TEST_DIR = "test"
"""Folder of the run holding the whole-floor test's predictions (``semmap/``) and reports."""
TEST_PREFIX = "test/"

log = logging.getLogger(__name__)


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and optionally test) the model of ``cfg``; returns the final validation results.

    Writes ``metrics.json`` (flat final val metrics as fractions, the most-frequent-label reference
    ``baseline/miou``, the parameter count ``params_m`` in millions, the test metrics under ``test/`` with
    ``test=true`` and the training resources under ``resources/``, see
    :class:`~t4m.training.resources.ResourceMonitor`) into the run folder for ``t4m-tables``.
    """
    configure_host(cfg)
    L.seed_everything(cfg.seed, workers=True)
    output_dir = Path(cfg.paths.output_dir)
    ckpt_path = resume_checkpoint(cfg.get("ckpt_path"), output_dir)
    datamodule: L.LightningDataModule = hydra.utils.instantiate(cfg.data)
    task: MapTask = hydra.utils.instantiate(cfg.model)
    resources = ResourceMonitor()
    preemption = Preemption(output_dir / CHECKPOINT_DIR)
    callbacks = [
        *instantiate_group(cfg.get("callbacks")),
        StoreConfig(OmegaConf.to_container(cfg, resolve=True)),
        resources,
        ResumeState(),
        StopOnNonFiniteLoss(),
        SkippedCrops(),
        preemption,  # last: the others finish their epoch-end work before it stops the run
    ]
    trainer = build_trainer(cfg, callbacks, instantiate_group(cfg.get("logger")))
    weights = row_checkpoint(cfg.weights_from, cfg.get("table_row")) if cfg.get("weights_from") else None
    if weights is not None:
        load_weights(task, weights)
    elif getattr(task, "learns", True):
        fit(trainer, task, datamodule, ckpt_path, preemption, output_dir)
    else:
        validate_and_save(trainer, task, datamodule)
    results = task.last_results.get("val", {})
    tested = run_test(cfg, trainer, task, datamodule) if cfg.get("test") else {}
    if trainer.is_global_zero and (results or tested):
        report(cfg, task, datamodule, results, output_dir, {**tested, **resources.summary()})
    return results


def resume_checkpoint(ckpt_path: str | None, output_dir: Path) -> Path | None:
    """The checkpoint to resume from (:func:`t4m.training.checkpoints.find_checkpoint`).

    ``ckpt_path=last`` in a sweep's job only looks in the job's own folder. With no ``ckpt_path``, a SLURM
    job that finds ``checkpoints/last.ckpt`` in its run folder was requeued after a preemption and
    resumes from it.
    """
    multirun = HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
    if ckpt_path is None and SLURMEnvironment.detect():
        found = find_checkpoint("last", output_dir, search_siblings=False)
        if found is not None:
            log.warning("SLURM job restarted: resuming from %s", found)
        return found
    return find_checkpoint(ckpt_path, output_dir, search_siblings=not multirun)


def fit(
    trainer: L.Trainer,
    task: MapTask,
    datamodule: L.LightningDataModule,
    ckpt_path: Path | None,
    preemption: Preemption,
    output_dir: Path,
) -> None:
    """``trainer.fit``; a run stopped by a signal (:class:`~t4m.training.preemption.Preemption`) says where
    its checkpoint is and exits with ``128 + signal``."""
    try:
        trainer.fit(task, datamodule=datamodule, ckpt_path=ckpt_path)
    except SIGTERMException:
        signum = preemption.received or signal.SIGTERM
        if trainer.is_global_zero:
            resume = (
                f"checkpoint {preemption.saved}; resume with ckpt_path={preemption.saved} (or ckpt_path=last "
                f"and hydra.run.dir={output_dir})"
                if preemption.saved is not None
                else "before training started: no checkpoint written"
            )
            Console(stderr=True).print(
                f"stopped by {signal.Signals(signum).name} at epoch {trainer.current_epoch}, global step "
                f"{trainer.global_step}: {resume}"
            )
        raise SystemExit(128 + int(signum)) from None


def row_checkpoint(sweep_dir: str | Path, row: str | None) -> Path:
    """The last checkpoint of the job of ``sweep_dir`` (a finished multirun) that ran table row ``row``.

    Raises:
        ValueError: no row is set (``weights_from`` takes the checkpoint of the same row).
        FileNotFoundError: no job of the sweep ran that row, or it left no ``checkpoints/last.ckpt``.
    """
    if not row:
        raise ValueError(
            "weights_from takes the checkpoint of the same table row of another sweep, but this run has no "
            "table_row: use it with a paper-table experiment (e.g. experiment=table2_replica)."
        )
    folder = Path(sweep_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"weights_from={folder} is not a folder: give a finished multirun folder.")
    jobs = [
        run for run in load_multirun(folder) if run.config is not None and run.config.get("table_row") == row
    ]
    if not jobs:
        raise FileNotFoundError(
            f"no job of {folder} ran table row {row!r} (their .hydra/config.yaml table_row)."
        )
    path = folder / jobs[-1].name / "checkpoints" / "last.ckpt"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: the job of row {row!r} in {folder} did not finish training."
        )
    return path


def load_weights(task: MapTask, path: Path) -> None:
    """Load the weights of a t4m checkpoint (one of this user's runs) into ``task``."""
    task.load_state_dict(read_t4m_checkpoint(path)["state_dict"])


def validate_and_save(trainer: L.Trainer, task: MapTask, datamodule: L.LightningDataModule) -> None:
    """For a pipeline that learns nothing: validate it, and save its checkpoint as ``last.ckpt`` (config and
    an empty state) where a checkpoint callback would, so that ``t4m-eval`` and ``weights_from`` find it."""
    trainer.validate(task, datamodule=datamodule, verbose=False)
    checkpoint = trainer.checkpoint_callback
    if checkpoint is not None and getattr(checkpoint, "dirpath", None):
        trainer.save_checkpoint(Path(checkpoint.dirpath) / "last.ckpt")


def _best_weights(trainer: L.Trainer, task: MapTask) -> None:
    """Load the best checkpoint (by the checkpoint callback's monitor) into ``task``, when there is one."""
    checkpoint = trainer.checkpoint_callback
    best = getattr(checkpoint, "best_model_path", "") if checkpoint is not None else ""
    if best and Path(best).is_file():
        load_weights(task, Path(best))


def run_test(cfg: DictConfig, trainer: L.Trainer, task: MapTask, datamodule: L.LightningDataModule) -> dict:
    """Test the trained task (its best checkpoint) on ``cfg.test_data`` (default: ``cfg.data``).

    Whole floors when the test data has them (:func:`t4m.evaluation.evaluate_tours`, outputs in
    ``{output_dir}/test/``; labels left out: the test data's ``exclude_labels``, e.g. Replica's fireplace,
    else the model's); else the crops of its test split, or of its val split when it has no test crops.

    Returns:
        Flat ``{"test/<metric>": fraction}`` (whole floors add ``test/mbf1``), empty on other DDP ranks.
    """
    data = hydra.utils.instantiate(cfg.test_data) if cfg.get("test_data") else datamodule
    if data is not datamodule:
        data.prepare_data()
    if trainer.checkpoint_callback is not None and getattr(task, "learns", True):
        _best_weights(trainer, task)
    console = Console()
    if has_whole_floor(data):
        if not trainer.is_global_zero:
            return {}
        exclude = list(getattr(data, "exclude_labels", None) or cfg.model.get("exclude_labels") or ())
        tours = floor_tours(data, "test", int(cfg.get("test_chunk_frames", 20)))
        console.print(f"whole-floor test of {len(tours)} scenes of {type(data).__name__}")
        results = evaluate_tours(
            task.net,
            tours,
            Path(cfg.paths.output_dir) / TEST_DIR,
            exclude,
            device=task.device,
            console=console,
        )
        flat = flatten_floor_metrics(results, CLASS_NAMES)
    else:
        split = "test" if "test" in _split_names(data) else "val"
        console.print(f"test on the {split} crops ({type(data).__name__} has no whole-floor tours)")
        trainer.test(task, dataloaders=data.loader(split), verbose=False)
        flat = flatten_metrics(task.last_results["test"])
    console.print("test: " + format_scores(flat, ("acc", "miou", "mbf1")))
    return {TEST_PREFIX + key: value for key, value in flat.items()}


def _split_names(data: Any) -> list[str]:
    try:
        return list(data.split_names())
    except (FileNotFoundError, ValueError):
        return []


def report(
    cfg: DictConfig,
    task: L.LightningModule,
    datamodule: L.LightningDataModule,
    results: dict,
    output_dir: Path,
    extra: dict[str, float] | None = None,
) -> None:
    """Print the metric table beside the most-frequent-label reference and save ``metrics.json`` (with the
    ``extra`` entries: test metrics and resources)."""
    console = Console()
    output_dir.mkdir(parents=True, exist_ok=True)
    flat = flatten_metrics(results) if results else {}
    if results:
        console.print(format_metrics_rich(results, CLASS_NAMES))
        baseline = majority_label_results(datamodule, exclude_labels=cfg.model.get("exclude_labels", ()))
        console.print(format_baseline(results, baseline))
        flat["baseline/miou"] = float(baseline["miou"])
    flat["params_m"] = sum(p.numel() for p in task.parameters()) / 1e6
    flat.update(extra or {})
    atomic_write_text(output_dir / METRICS_FILE, json.dumps(flat, indent=2))
    console.print(f"metrics: {output_dir / METRICS_FILE}")


HYDRA_OUTPUT = ".hydra"
"""Hydra's own folder in every run folder (the composed config, its overrides)."""
RANK_VARIABLES = ("RANK", "LOCAL_RANK", "NODE_RANK", "SLURM_PROCID")
"""Where torch, Lightning and SLURM give a process its rank: only rank 0 removes an empty run folder."""


def remove_empty_run(cfg: DictConfig) -> bool:
    """After a failed run: delete its run folder if Hydra made it and it holds nothing but Hydra's
    ``.hydra/`` and the job's log; returns whether it did.

    Kept: folders with anything else (checkpoints, maps, logger files), a resumed run's (``ckpt_path``
    set), a ``paths.output_dir`` other than the Hydra run folder, and every folder on DDP ranks other
    than 0.
    """
    if not HydraConfig.initialized() or cfg.get("ckpt_path") is not None:
        return False
    if any(int(os.environ.get(name, 0)) != 0 for name in RANK_VARIABLES):
        return False
    hydra_cfg = HydraConfig.get()
    folder = Path(hydra_cfg.runtime.output_dir)
    if not folder.is_dir() or folder.resolve() != Path(cfg.paths.output_dir).resolve():
        return False
    log_file = f"{hydra_cfg.job.name}.log"
    if any(entry.name not in (HYDRA_OUTPUT, log_file) for entry in folder.iterdir()):
        return False
    hydra_dir = folder / HYDRA_OUTPUT
    if hydra_dir.is_dir() and any(not entry.is_file() for entry in hydra_dir.iterdir()):
        return False
    shutil.rmtree(folder, ignore_errors=True)
    return True


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="train")
@one_line_errors
def _main(cfg: DictConfig) -> float | None:
    try:
        results = train(cfg)
    except Exception:
        remove_empty_run(cfg)
        raise
    return float(results["miou"]) if results else None


def main() -> None:
    register_help_resolver()
    run_hydra_command("t4m-train", _main)


if __name__ == "__main__":
    main()
