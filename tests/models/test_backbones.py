"""The backbone zoo: every config builds and yields its pyramid, any input size, FAN's levels, no network."""

from __future__ import annotations

import math
import socket

import hydra
import pytest
import timm
import torch

from t4m.cli.config import model_option
from t4m.models.backbones.fan import FAN_LEVEL_BLOCKS
from t4m.models.backbones.rednet import RedNetEncoder
from t4m.models.encoder import EgocentricEncoder, build_encoder
from tests.conftest import CONFIG_DIR

ENCODER_DIR = CONFIG_DIR / "model" / "encoder"
CONFIGS = sorted(p.stem for p in ENCODER_DIR.glob("*.yaml") if not p.stem.startswith("_"))

# Small versions of each family (same code paths, a fraction of the size) for forward/backward on the CPU.
TINY: dict[str, dict] = {
    "mit_b0": {},
    "convnext_tiny": dict(depths=(1, 1, 1, 1), dims=(16, 32, 64, 128)),
    "swin_tiny_patch4_window7_224": dict(embed_dim=16, depths=(2, 2, 2, 2), num_heads=(1, 1, 2, 2)),
    "fan_tiny_12_p16_224": dict(embed_dim=32, num_heads=2),
    "resnet18": {},
}

# config -> (feature channels, reductions, head width D) of the real-size models
EXPECTED = {
    "convnext_t": ((96, 192, 384, 768), (4, 8, 16, 32), 768),
    "convnext_s": ((96, 192, 384, 768), (4, 8, 16, 32), 768),
    "swin_t": ((96, 192, 384, 768), (4, 8, 16, 32), 768),
    "swin_s": ((96, 192, 384, 768), (4, 8, 16, 32), 768),
    "fan_t": ((192,) * 4, (16,) * 4, 64),
    "fan_s": ((384,) * 4, (16,) * 4, 64),
    "mit_b0": ((32, 64, 160, 256), (4, 8, 16, 32), 256),
    **{f"mit_b{i}": ((64, 128, 320, 512), (4, 8, 16, 32), 256) for i in range(1, 6)},
    "timm": ((256, 512, 1024, 2048), (4, 8, 16, 32), 256),
}


def build_config(option: str, **overrides) -> torch.nn.Module:
    cfg = model_option("encoder", option, "rgbd" if option == "rednet" else "rgb")
    return hydra.utils.instantiate({**cfg, **overrides})


def test_every_config_has_an_expectation() -> None:
    assert set(CONFIGS) == {*EXPECTED, "rednet"}


@pytest.mark.parametrize("option", sorted(EXPECTED))
def test_config_pyramid_on_meta(option: str) -> None:
    channels, reductions, head_dim = EXPECTED[option]
    with torch.device("meta"):
        encoder = build_config(option)
    assert isinstance(encoder, EgocentricEncoder) and encoder.modality == "rgb"
    assert tuple(encoder.backbone.feature_info.channels()) == channels
    assert encoder.reductions == reductions
    assert encoder.head.embed_dim == head_dim and encoder.out_channels == 64


@pytest.mark.parametrize("name", sorted(TINY))
@pytest.mark.parametrize("size", [(64, 96), (70, 90)])
def test_forward_backward_any_size(name: str, size: tuple[int, int]) -> None:
    torch.manual_seed(0)
    encoder = build_encoder(name, head_dim=32, **TINY[name])
    levels = encoder._to_nchw(encoder._levels(torch.randn(1, 3, 96, 128), None), 96, 128)
    for level, c, r in zip(levels, encoder.backbone.feature_info.channels(), encoder.reductions, strict=True):
        assert level.shape == (1, c, math.ceil(96 / r), math.ceil(128 / r))  # NCHW, any layout inside
    images = torch.randn(2, 3, *size, requires_grad=True)
    out = encoder(images)
    assert out.shape == (2, 64, math.ceil(size[0] / 4), math.ceil(size[1] / 4))
    out.square().mean().backward()
    assert images.grad is not None and images.grad.abs().sum() > 0
    assert all(p.grad is not None for p in encoder.head.parameters())


def test_swin_pads_non_multiple_sizes_and_norms_levels() -> None:
    encoder = build_encoder(
        "swin_tiny_patch4_window7_224", head_dim=16, **TINY["swin_tiny_patch4_window7_224"]
    )
    assert encoder.pad_multiple == 4 and encoder.channels_last and encoder.level_norms is not None
    levels = encoder._to_nchw(encoder._levels(torch.randn(1, 3, 72, 92), None), 70, 90)
    assert [tuple(x.shape[-2:]) for x in levels] == [(18, 23), (9, 12), (5, 6), (3, 3)]
    assert encoder(torch.randn(1, 3, 70, 90)).shape == (1, 64, 18, 23)


def test_fan_levels_are_blocks_5_8_12_and_class_attention() -> None:
    torch.manual_seed(0)
    model = timm.create_model("fan_tiny_12_p16_224", embed_dim=32, num_heads=2, num_classes=0).eval()
    x = torch.randn(1, 3, 40, 56)
    with torch.no_grad():
        levels = model.forward_intermediates(x, intermediates_only=True)
        tokens, h, w = model._embed(x)
        expected = []
        for b, blk in enumerate(model.blocks):
            tokens = blk(tokens, h, w)
            if b in FAN_LEVEL_BLOCKS:
                expected.append(tokens)
        expected.append(model._class_attention(tokens)[:, 1:])
    assert (h, w) == (3, 4)
    for got, want in zip(levels, expected, strict=True):
        torch.testing.assert_close(got, want.transpose(1, 2).reshape(1, 32, h, w))
    features = timm.create_model("fan_tiny_12_p16_224", features_only=True, embed_dim=32, num_heads=2)
    assert features.feature_info.reduction() == [16] * 4
    assert features.feature_info.module_name() == ["blocks.4", "blocks.7", "blocks.11", "cls_attn_blocks"]


def test_fan_head_upsamples_to_quarter_resolution() -> None:
    encoder = build_encoder("fan_tiny_12_p16_224", head_dim=64, **TINY["fan_tiny_12_p16_224"])
    assert encoder(torch.randn(1, 3, 70, 90)).shape == (1, 64, 18, 23)


def test_rednet_features_at_half_resolution() -> None:
    torch.manual_seed(0)
    encoder = build_config("rednet")
    assert isinstance(encoder, RedNetEncoder) and encoder.modality == "rgbd"
    assert not hasattr(encoder.rednet, "final_deconv")  # features only unless num_classes > 0
    images, depth = torch.randn(1, 3, 64, 96), torch.randn(1, 1, 64, 96)
    out = encoder(images, depth)
    assert out.shape == (1, 64, 32, 48)
    out.mean().backward()
    assert encoder.rednet.conv1_d.weight.grad.abs().sum() > 0
    assert encoder.rednet.conv1.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="needs modality='rgbd'"):
        build_encoder("rednet", modality="rgb")
    with pytest.raises(ValueError, match="pass depth"):
        encoder(images)


def test_rednet_published_parameter_count() -> None:
    with torch.device("meta"):
        encoder = build_config("rednet", num_classes=13)
    assert sum(p.numel() for p in encoder.parameters()) == 81_951_681  # SMNet's RedNet, 13-class convs in
    assert {"final_deconv.weight", "out5_conv.weight", "agant4.0.weight", "layer4_d.2.conv3.weight"} <= set(
        encoder.rednet.state_dict()
    )


def test_generic_timm_config_takes_any_timm_backbone() -> None:
    encoder = build_config("timm", backbone="resnet18", head_dim=16)
    assert encoder.backbone.feature_info.reduction() == [4, 8, 16, 32]
    with pytest.raises(ValueError, match="modality must be one of"):
        build_encoder("mit_b0", modality="depth")


def test_no_network_connection(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError(f"a backbone opened a network connection: {args}")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    for option in CONFIGS:
        with torch.device("meta"):
            build_config(option)


def test_configs_name_no_weight_file() -> None:
    for option in CONFIGS:
        assert model_option("encoder", option, "rgbd").get("pretrained") is None, option


def test_base_builds_the_default_encoder() -> None:
    """The group's shared base, selected alone (model/encoder=_base), is MiT-B0 as model/encoder=mit_b0."""
    assert model_option("encoder", "_base") == model_option("encoder", "mit_b0")


@pytest.mark.parametrize(
    ("name", "channels", "strides"),
    [
        ("mit_b2", [64, 128, 320, 512], [4, 8, 16, 32]),
        ("fan_s", [384] * 4, [16] * 4),
        ("fan_t", [192] * 4, [16] * 4),
    ],
)
def test_short_names_in_timm_registry(name: str, channels: list[int], strides: list[int]) -> None:
    model = timm.create_model(name, features_only=True)
    assert model.feature_info.channels() == channels and model.feature_info.reduction() == strides
