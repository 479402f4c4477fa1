"""The Matterport3D crops reader, its data modules and ``t4m-data check`` on the Matterport3D-like fixture."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import h5py
import pytest
import torch
from torch.utils.data import default_collate

from t4m.cli.data import main
from t4m.data.mp3d import Matterport3DDataModule, ReplicaDataModule, floor_crop_shift
from t4m.data.smnet import DatasetFormatError
from t4m.data.validate import check_dataset
from t4m.geometry import project_to_map
from tests.conftest import MP3D_LIKE, compose_config

MAP = (100, 100)
RES = 0.05
SAMPLE_KEYS = {"rgb", "depth", "pose", "intrinsics", "world_shift", "semmap", "observed", "name", "semantic"}


def _module(root: Path, **kwargs) -> Matterport3DDataModule:
    return Matterport3DDataModule(root, map_size=MAP, resolution=RES, **kwargs)


@pytest.fixture
def copy(mp3d_like: Path, tmp_path: Path) -> Path:
    root = tmp_path / "mp3d"
    shutil.copytree(mp3d_like, root)
    return root


def test_splits_come_from_envs_splits(mp3d_like: Path) -> None:
    module = _module(mp3d_like)
    assert module.crop_names("train") == ["synth0000_0_0", "synth0000_0_1"]
    assert module.crop_names("val") == ["synth8000_0_0", "synth8000_0_1"]
    assert module.split_envs("test") == ["synth9000_0"]
    with pytest.raises(ValueError, match="whole floors"):
        module.dataset("test")
    assert module.exclude_labels == () and module.resolution == RES and module.root == mp3d_like


@pytest.mark.parametrize("projection", ["online", "precomputed"])
def test_sample_keys_shapes_and_world_shift(mp3d_like: Path, projection: str) -> None:
    sample = _module(mp3d_like, projection=projection).dataset("val")[1]
    extra = {"indices"} if projection == "precomputed" else set()
    assert set(sample) == SAMPLE_KEYS | extra
    assert sample["rgb"].shape == (4, 3, 96, 128) and sample["rgb"].dtype == torch.uint8
    assert sample["depth"].shape == (4, 96, 128) and 0 < float(sample["depth"].max()) <= 10.0
    assert sample["pose"].shape == (4, 4, 4) and sample["intrinsics"].shape == (3, 3)
    assert sample["semmap"].shape == MAP and sample["observed"].dtype == torch.bool
    assert sample["semantic"].shape == (4, 96, 128) and sample["semantic"].dtype == torch.uint8
    assert int(sample["semantic"].min()) >= 0 and int(sample["semantic"].max()) < 13
    if projection == "precomputed":
        assert sample["indices"].shape == (4, MAP[0] * MAP[1]) and sample["indices"].dtype == torch.long
    floor = json.loads((mp3d_like / "semmap_GT_info.json").read_text())["synth8000_0"]["map_world_shift"]
    min_y, _, min_x, _ = json.loads((mp3d_like / "info_training_data_crops.json").read_text())[
        "synth8000_0_1.h5"
    ]["dim"]
    assert torch.equal(sample["world_shift"], floor_crop_shift(floor, min_y, min_x, RES))
    expected = torch.tensor([floor[0] + min_x * RES, floor[1], floor[2] + min_y * RES])
    assert torch.allclose(sample["world_shift"], expected)


@pytest.mark.parametrize("frames", [4, None])
def test_online_and_precomputed_projection_give_identical_indices(
    mp3d_like: Path, frames: int | None
) -> None:
    for split in ("train", "val"):
        online = _module(mp3d_like, frames=frames, projection="online").dataset(split)
        stored = _module(mp3d_like, frames=frames, projection="precomputed").dataset(split)
        for i in range(len(online)):
            a, b = online[i], stored[i]
            projection = project_to_map(
                a["depth"][None], a["intrinsics"], a["pose"][None], a["world_shift"][None], MAP, RES
            )
            assert torch.equal(projection.indices[0], b["indices"]), a["name"]
            if frames is None:  # the stored observed mask is that of all the crop's frames
                assert torch.equal(projection.observed[0], a["observed"])


def test_frames_four_or_all(mp3d_like: Path) -> None:
    for projection in ("online", "precomputed"):
        assert _module(mp3d_like, frames=4, projection=projection).dataset("train")[0]["rgb"].shape[0] == 4
        every = _module(mp3d_like, frames=None, projection=projection).dataset("train")[0]
        assert every["rgb"].shape[0] == every["pose"].shape[0] == 8
        with pytest.raises(DatasetFormatError, match=r"data\.frames asks for 20"):
            _module(mp3d_like, frames=20, projection=projection).dataset("train")
    with pytest.raises(ValueError, match=r"data\.frames"):
        _module(mp3d_like, frames=0)
    with pytest.raises(ValueError, match=r"data\.projection"):
        _module(mp3d_like, projection="offline")


def test_observed_without_stored_masks(copy: Path) -> None:
    reference = _module(copy, frames=None).dataset("train")[0]["observed"]
    with h5py.File(copy / "smnet_training_data_semmap.h5", "r+") as f:
        del f["observed_masks"]
    for projection in ("online", "precomputed"):
        module = _module(copy, frames=None, projection=projection)
        assert torch.equal(module.dataset("train")[0]["observed"], reference)
        _, observed = next(iter(module.dataset("train").ground_truth()))
        assert torch.equal(observed, reference)


def test_missing_layout_pieces_raise_clear_errors(copy: Path, tmp_path: Path) -> None:
    (copy / "smnet_training_data_maxHIndices_train" / "synth0000_0_0.h5").unlink()
    with pytest.raises(FileNotFoundError, match=r"data\.projection=online"):
        _module(copy, projection="precomputed").dataset("train")
    assert _module(copy, projection="online").dataset("train")[0]["name"] == "synth0000_0_0"
    info = json.loads((copy / "info_training_data_crops.json").read_text())
    del info["synth8000_0_0.h5"]
    (copy / "info_training_data_crops.json").write_text(json.dumps(info))
    with pytest.raises(DatasetFormatError, match=r"no entry for synth8000_0_0\.h5"):
        _module(copy).dataset("val")
    with pytest.raises(ValueError, match="map_size"):
        Matterport3DDataModule(copy, map_size=(250, 250), resolution=RES).dataset("train")
    with pytest.raises(FileNotFoundError, match="smnet_training_data"):
        _module(tmp_path / "nothing").dataset("train")


def test_skip_bad_leaves_out_a_crop_with_a_broken_maxh_file(copy: Path) -> None:
    with h5py.File(copy / "smnet_training_data_maxHIndices_train" / "synth0000_0_1.h5", "r+") as f:
        del f["indices"]
    module = _module(copy, projection="precomputed", skip_bad=True)
    with pytest.warns(UserWarning, match="skipping 1 of 2"):
        crops = module.dataset("train")
    assert crops.names == ["synth0000_0_0"]


def _batch(module: Matterport3DDataModule) -> dict:
    crops = module.dataset("train")
    return default_collate([crops[0], crops[1]])


def test_augmentation_changes_rgb_of_training_batches_only(mp3d_like: Path) -> None:
    assert _module(mp3d_like).augment is None  # off unless configured
    augment = {
        "enabled": True,
        "color_jitter": {"p": 1.0, "brightness": 0.3},
        "noise": {"p": 1.0, "std": 0.05},
    }
    module = _module(mp3d_like, projection="precomputed", augment=augment)
    batch = _batch(module)
    module.trainer = SimpleNamespace(training=False)  # validation: untouched
    assert module.on_after_batch_transfer(batch, 0) is batch
    module.trainer = SimpleNamespace(training=True)
    torch.manual_seed(0)
    out = module.on_after_batch_transfer(batch, 0)
    assert out["rgb"].dtype == torch.uint8 and out["rgb"].shape == batch["rgb"].shape
    assert not torch.equal(out["rgb"], batch["rgb"])
    for key in ("depth", "pose", "intrinsics", "world_shift", "semmap", "observed", "indices"):
        assert out[key] is batch[key]
    with pytest.raises(ValueError, match="unknown keys"):
        _module(mp3d_like, augment={"rotate": 10})


def test_replica_is_test_only(mp3d_like: Path) -> None:
    module = ReplicaDataModule(mp3d_like, map_size=MAP, resolution=RES)
    assert module.exclude_labels == (5,)
    assert module.split_envs("test") == ["synth0000_0", "synth8000_0", "synth9000_0"]
    assert module.exclude_envs == ("room_2",)  # left out as in the published evaluation
    fewer = ReplicaDataModule(mp3d_like, map_size=MAP, resolution=RES, exclude_envs=["synth8000_0"])
    assert fewer.split_envs("test") == ["synth0000_0", "synth9000_0"]
    for split in ("train", "val"):
        with pytest.raises(ValueError, match="test-only"):
            module.dataset(split)
    with pytest.raises(ValueError, match="test-only"):
        module.setup("fit")
    with pytest.raises(ValueError, match="whole floors"):
        module.dataset("test")


def test_check_is_clean_on_the_fixture(mp3d_like: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert check_dataset(mp3d_like) == []
    assert main(["check", str(mp3d_like)]) == 0
    assert "4 crop files, 3 whole-floor tours" in capsys.readouterr().out


def test_check_reports_mp3d_layout_problems(copy: Path) -> None:
    info = json.loads((copy / "info_training_data_crops.json").read_text())
    info["synth0000_0_0.h5"]["dim"][1] += 1  # 101 rows
    del info["synth8000_0_1.h5"]
    (copy / "info_training_data_crops.json").write_text(json.dumps(info))
    floors = json.loads((copy / "semmap_GT_info.json").read_text())
    floors["synth9000_0"]["dim"][2] += 1
    (copy / "semmap_GT_info.json").write_text(json.dumps(floors))
    with h5py.File(copy / "tours" / "synth9000_0.h5", "r+") as f:
        del f["sensor_rotations"]
    problems = {(p.file, p.message) for p in check_dataset(copy)}
    files = sorted({file for file, _ in problems})
    assert files == [
        "info_training_data_crops.json",
        "observed_masks/synth9000_0.h5",
        "semmap/synth9000_0.h5",
        "smnet_training_data/synth8000_0_1.h5",
        "tours/synth9000_0.h5",
    ]
    messages = "\n".join(message for _, message in problems)
    assert "span other than the maps' (100, 100) cells" in messages
    assert "no map_world_shift and no entry in info_training_data_crops.json" in messages
    assert "no 'sensor_rotations' dataset" in messages
    assert "semmap_GT_info.json gives the scene a" in messages


def _train_config(root: Path, output: Path, *overrides: str):
    from t4m.world.mp3d_like import mp3d_like_is_complete

    cfg = compose_config(
        "train",
        [
            "data=mp3d_fixture",
            f"data.root={root}",
            f"paths.log_dir={output}",
            f"paths.output_dir={output}",
            *overrides,
        ],
    )
    fixture = {key: cfg.data[key] for key in MP3D_LIKE}
    assert mp3d_like_is_complete(root, **fixture)  # prepare_data keeps the session fixture as it is
    return cfg


def test_training_step_with_online_projection(mp3d_like: Path, tmp_path: Path) -> None:
    """One optimiser step of the composed model on a batch of the composed data module (online)."""
    import hydra

    cfg = _train_config(mp3d_like, tmp_path, "data.projection=online")
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    task = hydra.utils.instantiate(cfg.model)
    batch = _batch(datamodule)
    assert "indices" not in batch
    optimizer = task.optimizer_factory(params=task.parameters())
    before = [p.detach().clone() for p in task.net.decoder.parameters()]
    loss, out = task._loss(batch)
    loss.backward()
    optimizer.step()
    assert torch.isfinite(loss) and out.logits.shape == (2, 13, *MAP)
    assert any(not torch.equal(a, b) for a, b in zip(before, task.net.decoder.parameters(), strict=True))


def test_fit_with_precomputed_projection_and_augmentation(mp3d_like: Path, tmp_path: Path) -> None:
    """``t4m-train data=mp3d_fixture`` (precomputed indices, augmentation on): one train and one val step."""
    from t4m.cli.train import train

    cfg = _train_config(
        mp3d_like,
        tmp_path,
        "data.projection=precomputed",
        "data.augment.enabled=true",
        "+trainer.fast_dev_run=true",
        "callbacks.progress_bar=null",
    )
    results = train(cfg)
    assert 0.0 <= float(results["acc"]) <= 1.0
    assert (tmp_path / "metrics.json").is_file()
