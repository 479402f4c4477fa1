"""Classifier weight files of timm's own models (Swin, ConvNeXt, ResNet) and of t4m's FAN load into the
encoders built for them, strictly, and give the same features as timm's own file loader."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import timm
import torch
from torch import nn

from t4m.compat import CheckpointMismatchError
from t4m.compat.timm_features import feature_key
from t4m.models.backbones.pyramid import backbone_adapter
from t4m.models.encoder import build_encoder, load_backbone_state_dict

X = torch.randn(1, 3, 64, 96, generator=torch.Generator().manual_seed(0))
MODELS = ["convnext_atto", "swin_tiny_patch4_window7_224", "resnet18"]


def classifier_model(name: str, seed: int) -> nn.Module:
    torch.manual_seed(seed)
    kwargs = dict(backbone_adapter(name).kwargs)
    model = timm.create_model(name, **kwargs)
    with torch.no_grad():  # away from the default init, so that a missed key shows
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return model.eval()


@pytest.fixture(scope="module", params=MODELS)
def timm_file(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    name = request.param
    path = tmp_path_factory.mktemp("timm") / f"{name}.pth"
    torch.save({"state_dict": classifier_model(name, seed=4).state_dict(), "epoch": 300}, path)
    return name, path


def test_timm_classifier_file_loads_like_timms_own_loader(timm_file: tuple[str, Path]) -> None:
    name, path = timm_file
    encoder = build_encoder(name, pretrained=path, head_dim=32).eval()
    kwargs = dict(backbone_adapter(name).kwargs)
    reference = timm.create_model(
        name,
        pretrained=True,
        pretrained_cfg_overlay=dict(file=str(path)),
        features_only=True,
        out_indices=encoder.backbone.feature_info.out_indices,
        **kwargs,
    ).eval()
    with torch.no_grad():
        for got, want in zip(encoder.backbone(X), reference(X), strict=True):
            torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_timm_mismatch_is_one_clear_error(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    state = classifier_model("convnext_atto", seed=1).state_dict()
    del state["stages.3.blocks.1.conv_dw.bias"]
    state["stem.0.weight"] = torch.zeros(8, 3, 4, 4)
    state["stages.0.extra.weight"] = torch.zeros(2)
    path = tmp_path / "convnext_atto.pth"
    torch.save(state, path)
    with pytest.raises(CheckpointMismatchError) as info:
        build_encoder("convnext_atto", pretrained=path, head_dim=32)
    message = str(info.value)
    assert str(path) in message and "1 missing, 1 unexpected, 1 with a size mismatch" in message
    assert "stages_3.blocks.1.conv_dw.bias" in message and "stages.0.extra.weight" in message
    assert "stem_0.weight (8, 3, 4, 4) vs (40, 3, 4, 4)" in message and "strict=False" in message
    with caplog.at_level(logging.WARNING, logger="t4m.compat"):
        encoder = build_encoder("convnext_atto", pretrained=path, head_dim=32, pretrained_strict=False)
    assert "1 missing" in caplog.text
    assert torch.equal(
        encoder.backbone.stages_1.blocks[0].conv_dw.weight, state["stages.1.blocks.0.conv_dw.weight"]
    )


def test_feature_key_renames_flattened_modules_only() -> None:
    keys = {"stem_0.weight", "stages_1.blocks.0.norm.weight", "patch_embed.proj.weight"}
    assert feature_key("stem.0.weight", keys) == "stem_0.weight"
    assert feature_key("stages.1.blocks.0.norm.weight", keys) == "stages_1.blocks.0.norm.weight"
    assert feature_key("patch_embed.proj.weight", keys) == "patch_embed.proj.weight"
    assert feature_key("head.fc.weight", keys) == "head.fc.weight"


def test_rgbd_depth_branch_starts_from_the_timm_file(tmp_path: Path) -> None:
    path = tmp_path / "resnet18.pth"
    torch.save(classifier_model("resnet18", seed=3).state_dict(), path)
    encoder = build_encoder("resnet18", pretrained=path, head_dim=32, modality="rgbd")
    rgb, depth = encoder.backbone.state_dict(), encoder.depth_backbone.state_dict()
    torch.testing.assert_close(depth["conv1.weight"], rgb["conv1.weight"].mean(1, keepdim=True))
    assert torch.equal(depth["layer4.1.conv2.weight"], rgb["layer4.1.conv2.weight"])


def test_fan_classifier_file_round_trips(tmp_path: Path) -> None:
    torch.manual_seed(2)
    source = timm.create_model("fan_t", num_classes=10).eval()
    path = tmp_path / "fan_t.pth"
    torch.save({"model": source.state_dict()}, path)
    encoder = build_encoder("fan_t", pretrained=path, head_dim=16)
    expected = {k: v for k, v in source.state_dict().items() if not k.startswith("head.")}
    loaded = encoder.backbone.model.state_dict()
    assert set(expected) <= set(loaded)
    assert all(torch.equal(loaded[k], v) for k, v in expected.items())
    with pytest.raises(CheckpointMismatchError, match="size mismatch"):
        load_backbone_state_dict(build_encoder("fan_s", head_dim=16).backbone, path)
