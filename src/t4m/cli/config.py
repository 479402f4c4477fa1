"""Locating the Hydra config folder and building objects from a composed config."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from hydra import compose, initialize_config_dir
from lightning.fabric.plugins.environments import SLURMEnvironment
from lightning.pytorch.callbacks import LearningRateMonitor
from lightning.pytorch.plugins.precision import Precision
from omegaconf import DictConfig, OmegaConf, open_dict

from t4m.constants import NUM_CLASSES
from t4m.host_memory import keep_freed_memory
from t4m.training.checkpoints import SafeCheckpointIO
from t4m.training.precision import (
    Float32MatmulPrecision,
    accelerator_device,
    deterministic_mode,
    resolve_precision,
)

CONFIG_DIR_ENV = "T4M_CONFIG_DIR"
PACKAGED_CONFIG_DIR = Path(__file__).resolve().parents[1] / "conf"
"""t4m's Hydra configs, shipped in the package (``t4m/conf``; a checkout's ``conf`` links here)."""

log = logging.getLogger(__name__)


def config_dir() -> str:
    """The Hydra config folder: ``$T4M_CONFIG_DIR`` if set (a whole edited copy), else the packaged one.

    Options of one's own go in a folder of their own on Hydra's search path instead (``--config-dir DIR``,
    docs/configuration.md).
    """
    override = os.environ.get(CONFIG_DIR_ENV)
    path = Path(override).resolve() if override else PACKAGED_CONFIG_DIR
    if not (path / "train.yaml").is_file():
        fix = (
            f"unset {CONFIG_DIR_ENV} to use the packaged configs ({PACKAGED_CONFIG_DIR}), or point it at a "
            "full copy of them"
            if override
            else "reinstall t4m (its wheel ships the configs in t4m/conf)"
        )
        raise FileNotFoundError(f"No t4m config folder at {path} (no train.yaml): {fix}.")
    return str(path)


def model_option(
    group: str, option: str, modality: str = "rgb", conf: str | Path | None = None
) -> dict[str, Any]:
    """The resolved node of ``conf/model/<group>/<option>.yaml`` composed by Hydra (with the defaults it
    extends, e.g. the group's ``_base``), its ``${model.modality}`` set to ``modality`` and
    ``${model.num_classes}`` to :data:`~t4m.constants.NUM_CLASSES`.

    For building one part (an encoder, a memory) outside a full training composition: benchmarks, counts.
    """
    root = Path(conf or config_dir()).resolve()
    path = root / "model" / group / f"{option}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"no config {path}: {group} options are the yaml files in {path.parent}")
    with initialize_config_dir(config_dir=str(root), version_base="1.3"):
        composed = compose(f"model/{group}/{option}").model
    # a group file in the default package lands under model.<group>; one with `# @package model` (optim)
    # in model itself
    node = composed.get(group, composed)
    tree = OmegaConf.create({"model": {"modality": modality, "num_classes": NUM_CLASSES, group: node}})
    return OmegaConf.to_container(tree.model[group], resolve=True)


def configure_host(cfg: DictConfig) -> None:
    """The run's process-wide settings: on the CPU, with ``keep_freed_memory`` (default true), freed host
    memory stays with the process for the next step instead of being mapped again page by page
    (:func:`t4m.host_memory.keep_freed_memory`; nothing changes on C libraries other than glibc). A run on a
    GPU keeps glibc's defaults: its large buffers live on the device."""
    device = accelerator_device(str(OmegaConf.select(cfg, "trainer.accelerator", default="auto")))
    on_cpu = device is not None and device.type == "cpu"
    if on_cpu and cfg.get("keep_freed_memory", True) and keep_freed_memory():
        log.debug("freed host memory is kept for reuse (glibc malloc: no mmap, no trimming)")


def instantiate_group(cfg: DictConfig | None) -> list[Any]:
    """Instantiate every entry with a ``_target_`` in a group such as ``callbacks`` or ``logger``."""
    if not cfg:
        return []
    return [hydra.utils.instantiate(node) for node in cfg.values() if node and "_target_" in node]


def build_trainer(cfg: DictConfig, callbacks: list[L.Callback], loggers: list[Any]) -> L.Trainer:
    """The Lightning trainer of ``cfg.trainer`` with the given callbacks and loggers.

    Checkpoints are written atomically and read with ``weights_only=True``
    (:class:`~t4m.training.checkpoints.SafeCheckpointIO`). Under SLURM, Lightning takes ranks and nodes
    from SLURM's environment; its auto-requeue is off because :class:`~t4m.training.preemption.Preemption`
    checkpoints and requeues between steps. Without a logger, a ``LearningRateMonitor`` (it needs one)
    is left out with a warning. The precision follows :func:`~t4m.training.precision.resolve_precision`
    (bf16 falls back to float32 where the device has no native bf16, decided on CUDA in the training process;
    ``bf16-true`` / ``16-true`` are refused here); ``trainer.float32_matmul_precision`` (not a Trainer
    argument) is set in every training process on CUDA
    (:class:`~t4m.training.precision.Float32MatmulPrecision`), where ``deterministic=true`` becomes ``"warn"``
    (:func:`~t4m.training.precision.deterministic_mode`). Building the trainer does not initialise CUDA.
    """
    if not loggers:
        monitors = [c for c in callbacks if isinstance(c, LearningRateMonitor)]
        if monitors:
            log.warning(
                "no logger (logger=none): leaving out the LearningRateMonitor callback, which needs one"
            )
            callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    plugins: list[Any] = [SafeCheckpointIO()]
    if SLURMEnvironment.detect():
        plugins.append(SLURMEnvironment(auto_requeue=False))
    trainer_cfg = cfg.trainer.copy()
    with open_dict(trainer_cfg):
        matmul_precision = trainer_cfg.pop("float32_matmul_precision", None)
    accelerator = trainer_cfg.get("accelerator", "auto")
    precision = resolve_precision(
        trainer_cfg.get("precision", "32-true"), accelerator, str(trainer_cfg.get("strategy", "auto"))
    )
    if isinstance(precision, Precision):
        plugins.append(precision)
        precision = None
    if matmul_precision is not None:
        callbacks = [*callbacks, Float32MatmulPrecision(matmul_precision)]
    trainer_cfg.deterministic = deterministic_mode(trainer_cfg.get("deterministic"), accelerator)
    return hydra.utils.instantiate(
        trainer_cfg, callbacks=callbacks, logger=loggers or False, plugins=plugins, precision=precision
    )
