"""The pipeline tasks on the Matterport3D-like fixture: Seg. GT -> Proj. against a hand projection, the
segmenters learning, SMNet's offline feature cache and the resource callback."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import h5py
import hydra
import lightning as L
import numpy as np
import pytest
import torch
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import default_collate

from t4m.training.callbacks import CONFIG_KEY, StoreConfig
from t4m.training.resources import ResourceMonitor
from t4m.training.tasks import SMNetTask
from tests.conftest import compose_config

FRAMES = 2


def _compose(root: Path, tmp_path: Path, overrides: list[str]) -> DictConfig:
    return compose_config(
        "train",
        [
            "data=mp3d_fixture",
            f"data.root={root}",
            f"data.frames={FRAMES}",
            "data.batch_size=1",
            f"paths.output_dir={tmp_path}",
            f"paths.data_dir={tmp_path}",
            f"paths.cache_dir={tmp_path / 'cache'}",
            *overrides,
        ],
    )


def _batch(cfg: DictConfig, split: str = "train", index: int = 0) -> dict:
    datamodule = hydra.utils.instantiate(cfg.data)
    return default_collate([datamodule.dataset(split)[index]])


def hand_projection(
    crop: Path, sample: dict, frames: int, map_size: tuple[int, int], res: float
) -> np.ndarray:
    """The max-height rule by hand on the crop file's stored world points (``projection_indices``): per
    cell, the label of the highest inlier pixel of all frames (ties: the later frame, the later pixel);
    -1 where none. Float32 arithmetic, as the model."""
    with h5py.File(crop, "r") as f:
        points = np.asarray(f["projection_indices"][:frames], dtype=np.float32)
        labels = np.asarray(f["semantic"][:frames]).astype(np.int64).reshape(-1)
    depth = sample["depth"][0].numpy()
    camera_y = sample["pose"][0, :, 1, 3].numpy()
    shift = sample["world_shift"][0].numpy()
    rows = np.round((points[..., 2] - shift[2]) / np.float32(res)).astype(np.int64)
    cols = np.round((points[..., 0] - shift[0]) / np.float32(res)).astype(np.int64)
    inside = (rows >= 0) & (rows < map_size[0]) & (cols >= 0) & (cols < map_size[1])
    below_ceiling = points[..., 1] <= camera_y[:, None, None] + np.float32(0.5)
    inlier = ((depth > 0) & inside & below_ceiling).reshape(-1)
    cell = (rows * map_size[1] + cols).reshape(-1)[inlier]
    height = points[..., 1].reshape(-1)[inlier]
    index = np.arange(inlier.size)[inlier]
    order = np.lexsort((index, height, cell))  # by cell, then height, then pixel: the last of a cell wins
    last = np.r_[cell[order][1:] != cell[order][:-1], True]
    out = np.full(map_size[0] * map_size[1], -1, dtype=np.int64)
    out[cell[order][last]] = labels[index[order][last]]
    return out.reshape(map_size)


def test_seg_gt_proj_is_the_hand_projection_of_the_labels(mp3d_like: Path, tmp_path: Path) -> None:
    cfg = _compose(mp3d_like, tmp_path, ["model=seg_gt_proj"])
    task = hydra.utils.instantiate(cfg.model)
    assert not task.learns and sum(p.numel() for p in task.parameters()) == 0
    batch = _batch(cfg, "val", 1)
    out = task(batch)
    crop = mp3d_like / "smnet_training_data" / f"{batch['name'][0]}.h5"
    expected = hand_projection(crop, batch, FRAMES, tuple(cfg.data.map_size), cfg.data.resolution)
    assert torch.equal(out.observed[0], torch.from_numpy(expected >= 0))
    labels = out.logits.argmax(1)[0]
    observed = out.observed[0]
    assert torch.equal(labels[observed], torch.from_numpy(expected)[observed])
    assert len(torch.unique(labels[observed])) > 2  # furniture, not only void


def _losses(task: L.LightningModule, batch: dict, steps: int = 6) -> list[float]:
    torch.manual_seed(0)
    optimizer = torch.optim.AdamW([p for p in task.parameters() if p.requires_grad], lr=1e-3)
    task.train()
    losses = []
    for _ in range(steps):
        loss = task.training_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss))
    return losses


@pytest.mark.parametrize("model", ["seg_proj", "proj_seg"])
def test_segmentation_networks_learn_a_fixed_batch(mp3d_like: Path, tmp_path: Path, model: str) -> None:
    torch.manual_seed(0)
    cfg = _compose(mp3d_like, tmp_path, [f"model={model}", "model.encoder.drop_path_rate=0"])
    task = hydra.utils.instantiate(cfg.model)
    batch = _batch(cfg)
    assert model != "seg_proj" or batch["semantic"].dtype == torch.uint8  # as stored, long in the loss
    losses = _losses(task, batch)
    assert losses[-1] < 0.8 * losses[0], losses
    with torch.no_grad():
        out = task.eval()(batch)
    assert out.logits.shape == (1, 13, *cfg.data.map_size)


def _fit_smnet(cfg: DictConfig, folder: Path) -> tuple[SMNetTask, ResourceMonitor, Path]:
    torch.manual_seed(0)
    task = hydra.utils.instantiate(cfg.model)
    monitor = ResourceMonitor(rss_every_n_steps=1)
    checkpoint = L.pytorch.callbacks.ModelCheckpoint(dirpath=folder, save_last=True)
    trainer = L.Trainer(
        accelerator="cpu",
        max_epochs=1,
        limit_train_batches=2,
        limit_val_batches=1,
        num_sanity_val_steps=0,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[monitor, checkpoint, StoreConfig(OmegaConf.to_container(cfg, resolve=True))],
    )
    trainer.fit(task, datamodule=hydra.utils.instantiate(cfg.data))
    return task, monitor, folder / "last.ckpt"


def _bytes_on_disk(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*.npy"))


def test_offline_features_are_stored_once_then_reused(mp3d_like: Path, tmp_path: Path) -> None:
    cfg = _compose(mp3d_like, tmp_path, ["model=smnet", "model/encoder=mit_b0", "model.chunk_frames=3"])
    first, monitor, last = _fit_smnet(cfg, tmp_path / "run1")
    stats = first.store.stats
    cache = Path(cfg.model.feature_cache)
    on_disk = _bytes_on_disk(cache)
    assert stats.files_written == 4 and stats.files_reused == 0  # 2 train + 2 val crops
    assert stats.bytes_written == on_disk > 0 and stats.frames_written == 4 * 8  # every frame of the files
    summary = monitor.summary()
    assert summary["resources/storage_bytes"] == on_disk
    assert summary["resources/offline_bytes_written"] == on_disk
    for key in ("train_seconds_per_epoch", "load_seconds_per_epoch", "peak_rss_bytes", "params"):
        assert summary[f"resources/{key}"] > 0, key
    assert summary["resources/train_crops_per_epoch"] == 2 and summary["resources/frames_per_crop"] == FRAMES
    assert summary["resources/trainable_params"] < summary["resources/params"]  # the encoder is frozen

    second, monitor, _ = _fit_smnet(cfg, tmp_path / "run2")
    assert second.store.stats.bytes_written == 0 and second.store.stats.files_reused == 4
    assert monitor.summary()["resources/storage_bytes"] == _bytes_on_disk(cache) == on_disk
    # the frozen encoder did not change, and the loader serves its features of the crops' frames
    encoder = {k: v for k, v in first.state_dict().items() if k.startswith("net.encoder.")}
    assert all(torch.equal(v, second.state_dict()[k]) for k, v in encoder.items())
    served = next(iter(second.trainer.datamodule.loader("train")))  # in order: crop 0 first
    assert "rgb" not in served and served["features"].shape[:2] == (1, FRAMES)
    raw = default_collate([second.trainer.datamodule.dataset("train")[0]])
    with torch.no_grad():
        online = second.eval().net.encode(raw["rgb"], raw["depth"])
    assert torch.allclose(online, served["features"], atol=1e-5)

    checkpoint = torch.load(last, weights_only=True)  # plain hyper-parameters only
    assert checkpoint["hyper_parameters"]["feature_cache"] == str(cache)
    assert CONFIG_KEY in checkpoint


def test_encoder_from_a_finished_segmenter_run(mp3d_like: Path, tmp_path: Path) -> None:
    torch.manual_seed(1)
    seg_cfg = _compose(mp3d_like, tmp_path, ["model=seg_proj", "model.modality=rgbd"])
    segmenter = hydra.utils.instantiate(seg_cfg.model)
    path = tmp_path / "seg_proj.ckpt"
    torch.save({"state_dict": segmenter.state_dict(), CONFIG_KEY: {}}, path)
    cfg = _compose(mp3d_like, tmp_path, ["model=smnet", "model/encoder=mit_b0", f"model.encoder_from={path}"])
    task = hydra.utils.instantiate(cfg.model)
    ours = task.net.encoder.state_dict()
    theirs = segmenter.net.segmenter.encoder.state_dict()
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)
    assert not any(p.requires_grad for p in task.net.encoder.parameters())


@pytest.mark.parametrize(
    ("model", "labelled"), [("trans4map", False), ("seg_proj", True), ("seg_gt_proj", True)]
)
def test_loaders_read_pixel_labels_only_for_pipelines_that_use_them(
    mp3d_like: Path, tmp_path: Path, model: str, labelled: bool
) -> None:
    cfg = _compose(mp3d_like, tmp_path, [f"model={model}"])
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.trainer = SimpleNamespace(
        lightning_module=hydra.utils.instantiate(cfg.model),
        world_size=1,
        global_rank=0,
        strategy=SimpleNamespace(root_device=torch.device("cpu")),
    )
    batch = next(iter(datamodule.loader("val")))
    assert ("semantic" in batch) == labelled
    if labelled:
        assert batch["semantic"].dtype == torch.uint8 and batch["semantic"].shape == batch["depth"].shape
