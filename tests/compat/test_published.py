"""Published Trans4Map / SMNet training checkpoints <-> t4m's Trans4Map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import timm
import torch

from t4m.compat import (
    CheckpointMismatchError,
    infer_published_config,
    load_published_checkpoint,
    load_published_model,
    published_to_t4m,
    t4m_to_published,
)
from t4m.models.backbones import MIT_ARCHS
from t4m.models.encoder import build_encoder
from tests.compat.conftest import MAP, RESOLUTION, run, tiny_inputs, tiny_model


def save_published(model: torch.nn.Module, path: Path) -> dict[str, torch.Tensor]:
    """Write ``model`` as a published training checkpoint (module. keys, linear_pred, numpy best_iou)."""
    state = t4m_to_published(model.state_dict())
    state["module.encoder.linear_pred.weight"].normal_()  # trained values in real files; never used
    torch.save(
        {
            "model_state": state,
            "optimizer_state": {"state": {}, "param_groups": [{"lr": 6e-5, "params": list(range(3))}]},
            "scheduler_state": {"base_lrs": [6e-5], "last_epoch": 10, "lr_lambdas": [None]},
            "epoch": 10,
            "iter": 5000,
            "best_iou": np.float64(0.4),
        },
        path,
    )
    return state


@pytest.mark.parametrize("memory", ["bam", "gru"])
def test_published_layout(memory: str) -> None:
    model = tiny_model(memory)
    state = model.state_dict()
    published = t4m_to_published(state)
    assert all(k.startswith("module.") for k in published)
    for key in (
        "module.encoder.patch_embed1.proj.weight",
        "module.encoder.block4.1.mlp.dwconv.dwconv.weight",
        "module.encoder.norm4.bias",
        "module.encoder.linear_c4.proj.weight",
        "module.encoder.linear_fuse.bias",
        "module.encoder.linear_pred.weight",
        "module.rnn.weight_hh",
        "module.decoder.layer.7.num_batches_tracked",
        "module.decoder.obj_layer.3.bias",
    ):
        assert key in published, key
    assert published["module.encoder.linear_pred.weight"].shape == (13, 64, 1, 1)
    assert ("module.rnn_r.bias_ih" in published) == ("module.fuse.weight" in published) == (memory == "bam")
    assert not any(
        k.startswith(("module.encoder.head.", "module.encoder.backbone.", "module.memory."))
        for k in published
    )
    back = published_to_t4m(published)
    assert list(back) == list(state)
    assert all(torch.equal(back[k], state[k]) for k in state)
    # also without the DDP prefix, and from a t4m checkpoint's net.* keys
    assert list(published_to_t4m({k[7:]: v for k, v in published.items()})) == list(state)
    assert list(t4m_to_published({f"net.{k}": v for k, v in state.items()})) == list(published)


@pytest.mark.parametrize("memory", ["bam", "gru"])
def test_published_checkpoint_reproduces_outputs(memory: str, tmp_path: Path) -> None:
    source = tiny_model(memory, seed=1)
    path = tmp_path / "trans4map.pth"
    save_published(source, path)
    inputs = tiny_inputs(batch=2, steps=3)
    expected = run(source, inputs)
    loaded = load_published_model(path, map_size=MAP, resolution=RESOLUTION)
    assert not loaded.training and loaded.map_size == MAP
    torch.testing.assert_close(run(loaded, inputs), expected, rtol=0, atol=0)
    fresh = tiny_model(memory, seed=2)
    report = load_published_checkpoint(path, fresh)
    assert report.complete
    torch.testing.assert_close(run(fresh.eval(), inputs), expected, rtol=0, atol=0)


def test_architecture_mismatch_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "trans4map_bam.pth"
    save_published(tiny_model("bam"), path)
    with pytest.raises(CheckpointMismatchError) as info:
        load_published_checkpoint(path, tiny_model("gru"))
    message = str(info.value)
    assert str(path) in message and "0 missing, 6 unexpected, 0 with a size mismatch" in message
    assert "memory.rnn_r.weight_ih" in message and "memory.fuse.weight" in message
    assert "infer_published_config" in message and "strict=False" in message
    report = load_published_checkpoint(path, tiny_model("gru"), strict=False)
    assert sorted(report.unexpected) == sorted(
        [f"memory.rnn_r.{n}" for n in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
        + ["memory.fuse.weight", "memory.fuse.bias"]
    )


def published_with_backbone(name: str) -> dict[str, torch.Tensor]:
    """A published state whose encoder is MiT ``name`` (shapes only, on the meta device)."""
    state = t4m_to_published(tiny_model("bam").state_dict())
    state = {k: v for k, v in state.items() if not k.startswith("module.encoder.") or "linear_" in k}
    mit = timm.create_model(name, num_classes=0, device="meta").state_dict()
    return {**state, **{f"module.encoder.{k}": v for k, v in mit.items()}}


@pytest.mark.parametrize("name", list(MIT_ARCHS))
def test_infer_backbone(name: str) -> None:
    config = infer_published_config(published_with_backbone(name))
    assert config == dict(
        backbone=name, memory="bam", head_dim=256, ego_channels=64, hidden_size=256, num_classes=13
    )


def test_infer_memory_and_smnet() -> None:
    assert infer_published_config(t4m_to_published(tiny_model("gru").state_dict()))["memory"] == "gru"
    assert infer_published_config(tiny_model("gru").state_dict())["backbone"] == "mit_b0"  # t4m keys too
    smnet = {k: v for k, v in t4m_to_published(tiny_model("gru").state_dict()).items() if "encoder" not in k}
    assert infer_published_config(smnet) == dict(
        backbone=None, memory="gru", head_dim=None, ego_channels=64, hidden_size=256, num_classes=13
    )


def test_infer_refuses_unknown_states() -> None:
    odd = published_with_backbone("mit_b2")
    odd["module.encoder.patch_embed1.proj.weight"] = torch.zeros(48, 3, 7, 7)
    with pytest.raises(
        ValueError,
        match=r"\(dims \[48, 128, 320, 512\], depths \[3, 4, 6, 3\]\) match no MiT size \(mit_b0: dims",
    ):
        infer_published_config(odd)
    with pytest.raises(ValueError, match="not a Trans4Map/SMNet model state"):
        infer_published_config({"weight": torch.zeros(1)})


def test_export_refuses_other_heads() -> None:
    model = tiny_model("bam")
    model.encoder = build_encoder("mit_b0", fuse="segformer")
    with pytest.raises(ValueError, match=r"fuse='trans4map' head.*linear_fuse\.conv\.weight"):
        t4m_to_published(model.state_dict())
    with pytest.raises(ValueError, match="cannot export 1 keys"):
        t4m_to_published({**tiny_model("gru").state_dict(), "extra.weight": torch.zeros(1)})
