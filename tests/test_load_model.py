"""t4m.load_model: a t4m checkpoint back to an eval-mode model; the errors on other files."""

from __future__ import annotations

from pathlib import Path

import hydra
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import t4m
from t4m.models.trans4map import Trans4Map
from t4m.training.callbacks import CONFIG_KEY
from tests.conftest import compose_config

MAP = (20, 20)


def save_run(
    folder: Path, overrides: list[str] = (), map_size: tuple[int, int] = MAP
) -> tuple[Path, torch.nn.Module]:
    """A checkpoint as t4m-train writes one (weights + resolved config) of an untrained MiT-B0 + BAM."""
    cfg = compose_config(
        "train",
        [
            f"paths.output_dir={folder}",
            f"paths.data_dir={folder}",
            f"data.map_size=[{map_size[0]},{map_size[1]}]",
            *overrides,
        ],
    )
    torch.manual_seed(0)
    task = hydra.utils.instantiate(cfg.model)
    config = OmegaConf.to_container(cfg, resolve=True)
    # a backbone weight file of the machine that trained it: the checkpoint holds every weight anyway
    if config["model"].get("encoder"):
        config["model"]["encoder"]["pretrained"] = str(folder / "absent" / "mit_b0.pth")
    path = folder / "checkpoints" / "last.ckpt"
    path.parent.mkdir(parents=True)
    torch.save({"state_dict": task.state_dict(), CONFIG_KEY: config, "epoch": 1}, path)
    return path, task


def _frames(batch: int = 1, steps: int = 2, size: tuple[int, int] = (32, 32)) -> tuple[torch.Tensor, ...]:
    """Random frames of a camera 1.5 m above the floor (world y up) looking along world -z, depth 1..3 m;
    the map's 1 m x 1 m lies 1..2 m ahead."""
    gen = torch.Generator().manual_seed(1)
    rgb = torch.randint(0, 256, (batch, steps, 3, *size), dtype=torch.uint8, generator=gen)
    depth = 1.0 + 2.0 * torch.rand(batch, steps, *size, generator=gen)
    pose = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0])).repeat(batch, steps, 1, 1)  # OpenCV camera axes
    pose[..., 1, 3] = 1.5
    intrinsics = torch.tensor([[16.0, 0.0, 16.0], [0.0, 16.0, 16.0], [0.0, 0.0, 1.0]])
    world_shift = torch.tensor([[-0.5, 0.0, -2.0]]).repeat(batch, 1)
    return rgb, depth, pose, intrinsics, world_shift


def test_load_model_gives_the_trained_model(tmp_path: Path) -> None:
    path, task = save_run(tmp_path)
    model = t4m.load_model(path, map_location="cpu")
    assert isinstance(model, Trans4Map) and not model.training
    assert {p.device.type for p in model.parameters()} == {"cpu"}
    assert model.map_size == MAP and model.projector.resolution == pytest.approx(0.05)
    inputs = _frames()
    with torch.no_grad():
        out = model(*inputs)
        expected = task.net.eval()(*inputs)
    assert out.logits.shape == (1, 13, *MAP) and out.observed.shape == (1, *MAP)
    assert out.observed.any()
    torch.testing.assert_close(out.logits, expected.logits)
    assert torch.equal(out.observed, expected.observed)


def test_load_model_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.ckpt"):
        t4m.load_model(tmp_path / "nope.ckpt")
    other = tmp_path / "weights.pth"
    torch.save({"weight": torch.zeros(2)}, other)
    with pytest.raises(ValueError, match="not a t4m-train checkpoint"):
        t4m.load_model(other)
    published = tmp_path / "published.pth"
    torch.save(
        {"model_state": {"module.decoder.weight": torch.zeros(2)}, "best_iou": np.float64(0.3)}, published
    )
    with pytest.raises(ValueError, match=r"t4m\.compat\.load_published_model.*t4m-convert"):
        t4m.load_model(published)


def test_load_model_of_a_two_stage_pipeline(tmp_path: Path) -> None:
    """``model=seg_gt_proj`` (nothing learned): its net maps a dict of frames, as the docstring says."""
    from t4m.models.baselines import SegGtProj

    path, _ = save_run(tmp_path, ["model=seg_gt_proj"])
    model = t4m.load_model(path)
    assert isinstance(model, SegGtProj) and not model.training
    rgb, depth, pose, intrinsics, world_shift = _frames()
    semantic = torch.full(depth.shape, 3, dtype=torch.long)
    frames = {"rgb": rgb, "depth": depth, "pose": pose, "semantic": semantic}
    with torch.no_grad():
        out = model(frames, intrinsics, world_shift)
    assert out.logits.shape == (1, 13, *MAP) and out.observed.any()
    assert (out.logits.argmax(1)[out.observed] == 3).all()
