"""Every option of every config group composes, and everything it names instantiates."""

from __future__ import annotations

from pathlib import Path

import hydra
import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from t4m.cli import config
from t4m.cli.config import build_trainer, instantiate_group, model_option
from t4m.models.decoder import MapDecoder
from tests.conftest import CONFIG_DIR, compose_config


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml") if p.stem != "default")


def _compose(overrides: list[str], tmp_path: Path, name: str = "train") -> DictConfig:
    return compose_config(name, [*overrides, f"paths.output_dir={tmp_path}", f"paths.data_dir={tmp_path}"])


def test_model_option_reads_a_group_in_its_own_package_and_in_model_itself() -> None:
    gru = model_option("memory", "gru")  # model.memory, with its _base's keys
    assert gru["_target_"] == "t4m.models.memory.build_memory" and gru["name"] == "gru"
    assert model_option("optim", "paper")["optimizer"]["lr"] == 6.0e-5  # optim files: `# @package model`
    assert model_option("pretrain", "none") == {"encoder": {"pretrained": None}}


@pytest.mark.parametrize("option", _options("data"))
def test_data_options(option: str, tmp_path: Path) -> None:
    cfg = _compose([f"data={option}"], tmp_path)
    datamodule = hydra.utils.instantiate(cfg.data)
    assert isinstance(datamodule, L.LightningDataModule)
    assert tuple(cfg.model.projector.map_size) == tuple(cfg.data.map_size)


@pytest.mark.parametrize("option", _options("model/encoder"))
def test_encoder_options(option: str, tmp_path: Path) -> None:
    modality = ["model.modality=rgbd"] if option == "rednet" else []
    cfg = _compose([f"model/encoder={option}", *modality], tmp_path)
    encoder = hydra.utils.instantiate(cfg.model.encoder)
    assert encoder.head is not None and sum(p.numel() for p in encoder.parameters()) > 1e6


@pytest.mark.parametrize("option", _options("model/memory"))
def test_memory_options(option: str, tmp_path: Path) -> None:
    cfg = _compose([f"model/memory={option}"], tmp_path)
    task = hydra.utils.instantiate(cfg.model)
    assert isinstance(task, L.LightningModule)
    assert task.net.decoder.layer[0].in_channels == task.net.memory.out_channels


@pytest.mark.parametrize("option", sorted(p.stem for p in (CONFIG_DIR / "model/decoder").glob("*.yaml")))
@pytest.mark.parametrize("model", ["trans4map", "smnet"])
def test_decoder_options(model: str, option: str, tmp_path: Path) -> None:
    cfg = _compose(
        [f"model={model}", f"model/decoder={option}", "model/encoder=mit_b0", "model.modality=rgb"], tmp_path
    )
    decoder = hydra.utils.instantiate(cfg.model).net.decoder
    assert isinstance(decoder, MapDecoder)
    assert (decoder.in_channels, decoder.num_classes) == (cfg.model.memory.hidden_size, cfg.model.num_classes)
    assert decoder.layer[0].algorithm == cfg.model.decoder.conv_algorithm


@pytest.mark.parametrize("option", _options("model/projector"))
@pytest.mark.parametrize("depth", ["sensor", "predicted"])
def test_projector_and_depth_options(option: str, depth: str, tmp_path: Path) -> None:
    cfg = _compose([f"model/projector={option}", f"model.depth={depth}"], tmp_path)
    net = hydra.utils.instantiate(cfg.model).net
    assert type(net.projector).__name__ == {"maxh": "MapProjector", "soft": "SoftProjector"}[option]
    assert tuple(net.projector.map_size) == tuple(cfg.data.map_size)
    assert net.projector.resolution == cfg.data.resolution
    assert (net.depth_head is not None) == (depth == "predicted")
    assert net.projects_after_encoding == (option == "soft" or depth == "predicted")


def test_a_depth_head_nothing_trains_is_refused(tmp_path: Path) -> None:
    cfg = _compose(["model.depth=predicted", "model.depth_loss=0"], tmp_path)
    with pytest.raises(Exception, match="trains nothing of the depth head"):
        hydra.utils.instantiate(cfg.model)
    cfg = _compose(["model.depth=predicted", "model.depth_loss=0", "model/projector=soft"], tmp_path)
    assert hydra.utils.instantiate(cfg.model).predicts_depth


def test_the_soft_projector_is_refused_by_pipelines_that_fuse_labels(tmp_path: Path) -> None:
    cfg = _compose(["model=seg_gt_proj", "model/projector=soft"], tmp_path)
    with pytest.raises(Exception, match="model/projector=maxh"):
        hydra.utils.instantiate(cfg.model)


def test_decoder_follows_the_memory_and_the_labels(tmp_path: Path) -> None:
    cfg = _compose(["model/memory=bigru_concat"], tmp_path)
    task = hydra.utils.instantiate(cfg.model)
    assert task.net.decoder.in_channels == task.net.memory.out_channels == 2 * cfg.model.memory.hidden_size
    assert _compose(["model.num_classes=5"], tmp_path).model.decoder.num_classes == 5


def test_default_decoder_keeps_the_initialisation(tmp_path: Path) -> None:
    """model/decoder=default builds the decoder the task built without one, after the same parts: the same
    random initial weights for the same seed."""
    cfg = _compose([], tmp_path)
    torch.manual_seed(0)
    configured = hydra.utils.instantiate(cfg.model).state_dict()
    torch.manual_seed(0)
    plain = hydra.utils.instantiate(cfg.model, decoder=None).state_dict()
    assert list(configured) == list(plain)
    assert all(torch.equal(configured[k], plain[k]) for k in plain)


@pytest.mark.parametrize("option", _options("model/optim"))
def test_optim_options(option: str, tmp_path: Path) -> None:
    cfg = _compose([f"model/optim={option}"], tmp_path)
    task = hydra.utils.instantiate(cfg.model)
    optimizer = task.optimizer_factory(params=task.parameters())
    scheduler = task.scheduler_factory(
        optimizer=optimizer, **({"total_steps": 100} if task.scheduler_interval == "step" else {})
    )
    assert optimizer.param_groups[0]["lr"] > 0 and scheduler.get_last_lr()


@pytest.mark.parametrize("option", _options("trainer"))
def test_trainer_options(option: str, tmp_path: Path) -> None:
    # GPU configs are built on the CPU here (without CUDA initialised); everything else they set is kept.
    cfg = _compose([f"trainer={option}", "trainer.accelerator=cpu", "trainer.devices=1"], tmp_path)
    if "precision" in cfg.trainer and "16" in str(cfg.trainer.precision):
        cfg.trainer.precision = "bf16-mixed"
    trainer = build_trainer(cfg, callbacks=[], loggers=[])
    assert isinstance(trainer, L.Trainer) and not torch.cuda.is_initialized()


def test_gpu_trainers_share_one_policy(tmp_path: Path) -> None:
    policy = ("precision", "benchmark", "float32_matmul_precision", "deterministic", "accelerator")
    gpu, ddp = (_compose([f"trainer={option}"], tmp_path) for option in ("gpu", "ddp"))
    assert {k: gpu.trainer[k] for k in policy} == {k: ddp.trainer[k] for k in policy}
    assert gpu.trainer.precision == "bf16-mixed" and gpu.trainer.benchmark is True
    assert gpu.trainer.float32_matmul_precision == "high" and ddp.trainer.strategy == "ddp"
    assert gpu.data.num_workers == ddp.data.num_workers > 0  # data loading in worker processes
    cpu = _compose(["trainer=cpu"], tmp_path)
    assert cpu.trainer.float32_matmul_precision is None and cpu.data.num_workers == 0
    assert _compose(["trainer=gpu", "data.num_workers=2"], tmp_path).data.num_workers == 2


def test_freed_host_memory_is_kept_on_cpu_runs_only(monkeypatch, tmp_path: Path) -> None:
    calls = []
    monkeypatch.setattr(config, "keep_freed_memory", lambda: calls.append(True) or True)
    for option in ("gpu", "ddp", "cpu"):
        config.configure_host(_compose([f"trainer={option}"], tmp_path))
    assert calls == [True]


def test_half_true_precision_is_refused_when_the_trainer_is_built(tmp_path: Path) -> None:
    cfg = _compose(["trainer.precision=bf16-true"], tmp_path)
    with pytest.raises(ValueError, match=r"use trainer\.precision=bf16-mixed"):
        build_trainer(cfg, callbacks=[], loggers=[])


@pytest.mark.parametrize("group", ["logger", "callbacks"])
def test_logger_and_callback_options(group: str, tmp_path: Path) -> None:
    for option in [*_options(group), "default"]:
        cfg = _compose([f"{group}={option}"], tmp_path)
        objects = instantiate_group(cfg.get(group))
        assert (option == "none") == (not objects)


@pytest.mark.parametrize("option", _options("hydra/launcher"))
def test_launcher_options(option: str, tmp_path: Path) -> None:
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install hydra-submitit-launcher")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("train", overrides=[f"hydra/launcher={option}"], return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher.tasks_per_node == (launcher.gpus_per_node or 1)  # one process per GPU
    hydra.utils.instantiate(launcher)


@pytest.mark.parametrize("option", _options("experiment"))
def test_experiment_options(option: str, tmp_path: Path) -> None:
    cfg = _compose([f"experiment={option}"], tmp_path)
    hydra.utils.instantiate(cfg.data)
    assert cfg.task_name == option


def test_eval_config_composes(tmp_path: Path) -> None:
    cfg = _compose(["ckpt_path=x.ckpt"], tmp_path, name="eval")
    assert cfg.split == "val"


def test_modality_switch_builds_the_dual_modal_encoder(tmp_path: Path) -> None:
    task = hydra.utils.instantiate(_compose(["model.modality=rgbd"], tmp_path).model)
    assert task.net.encoder.modality == "rgbd"
    with pytest.raises(Exception, match=r"model\.modality"):
        hydra.utils.instantiate(_compose(["model/encoder=rednet"], tmp_path).model)
    mismatch = _compose(["model.encoder.modality=rgbd"], tmp_path)
    with pytest.raises(Exception, match=r"model\.modality is 'rgb'"):
        hydra.utils.instantiate(mismatch.model)


def test_unknown_option_lists_the_valid_ones(tmp_path: Path) -> None:
    with pytest.raises(Exception, match="mit_b0"):
        _compose(["model/encoder=mit_b9"], tmp_path)


def _rows(table: str) -> list[str]:
    return sorted(f"{table}/{p.stem}" for p in (CONFIG_DIR / "row" / table).glob("*.yaml"))


@pytest.mark.parametrize(
    ("experiment", "row"),
    [("table1_mp3d", row) for row in _rows("table1")]
    + [("table6_sources", row) for row in _rows("table6")]
    + [("rgb_only", row) for row in _rows("rgb_only")]
    + [("pano_vs_narrow", row) for row in _rows("pano_vs_narrow")],
)
def test_every_table_row_builds_its_model(experiment: str, row: str, tmp_path: Path) -> None:
    """Each row of the paper tables composes (with and without debug=smoke) and builds its pipeline (on the
    meta device: no memory, no initialisation); the paper's rows name local pre-trained weight files, smoke
    runs none."""
    paper = _compose([f"experiment={experiment}", f"row={row}"], tmp_path)
    assert paper.table_row == row.split("/")[1] and paper.data.frames in (None, 4, 20)
    from_scratch = ("rgb_only", "pano_vs_narrow")  # experiments that train from scratch
    if paper.model.encoder is not None and experiment not in from_scratch:
        assert str(paper.model.encoder.pretrained).startswith(str(Path(paper.paths.weights_dir)))
    cfg = _compose([f"experiment={experiment}", f"row={row}", "debug=smoke"], tmp_path)
    assert cfg.data.frames == 2 and cfg.trainer.accelerator == "cpu" and cfg.debug_mode == "smoke"
    with torch.device("meta"):
        task = hydra.utils.instantiate(cfg.model)
    assert isinstance(task, L.LightningModule)
    assert task.hparams.get("exclude_labels", []) == []


def test_table_sweeps_name_existing_rows(tmp_path: Path) -> None:
    experiments = (
        "table1_mp3d",
        "table2_replica",
        "table3_resources",
        "table6_sources",
        "rgb_only",
        "pano_vs_narrow",
    )
    for experiment in experiments:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose("train", overrides=[f"experiment={experiment}"], return_hydra_config=True)
        rows = str(cfg.hydra.sweeper.params.row).split(",")
        assert all((CONFIG_DIR / "row" / f"{row}.yaml").is_file() for row in rows), rows
        keys = {str(row.key) for row in cfg.table.rows}
        assert {row.split("/")[1] for row in rows} == keys, experiment


@pytest.mark.parametrize("source", ["imagenet", "ade20k", "sunrgbd"])
def test_pretrain_options_name_a_weight_file_per_backbone(source: str, tmp_path: Path) -> None:
    cfg = _compose([f"model/pretrain={source}", "model/encoder=mit_b3"], tmp_path)
    assert cfg.model.encoder.pretrained == f"{cfg.paths.weights_dir}/{source}/mit_b3.pth"
    with pytest.raises(Exception, match="pretrained backbone weights not found"):
        hydra.utils.instantiate(cfg.model)
