"""Egocentric encoder (t4m.models.encoder) and SegFormer head (t4m.models.heads)."""

from __future__ import annotations

import math

import pytest
import timm
import torch
import torch.nn.functional as F

from t4m.models.encoder import EgocentricEncoder, build_encoder, load_backbone_state_dict
from t4m.models.heads import SegFormerHead


@pytest.mark.parametrize("size", [(64, 96), (70, 90)])
def test_encoder_output_shape(size: tuple[int, int]) -> None:
    encoder = build_encoder("mit_b0")
    assert isinstance(encoder, EgocentricEncoder)
    assert encoder.backbone.feature_info.reduction() == [4, 8, 16, 32]
    out = encoder(torch.randn(2, 3, *size))
    assert out.shape == (2, 64, math.ceil(size[0] / 4), math.ceil(size[1] / 4))
    assert encoder.out_channels == 64


def test_trans4map_head_keys_and_shapes() -> None:
    head = SegFormerHead((32, 64, 160, 256), embed_dim=256, out_channels=64)
    shapes = {k: tuple(v.shape) for k, v in head.state_dict().items()}
    assert shapes == {
        "linear_c1.proj.weight": (256, 32),
        "linear_c1.proj.bias": (256,),
        "linear_c2.proj.weight": (256, 64),
        "linear_c2.proj.bias": (256,),
        "linear_c3.proj.weight": (256, 160),
        "linear_c3.proj.bias": (256,),
        "linear_c4.proj.weight": (256, 256),
        "linear_c4.proj.bias": (256,),
        "linear_fuse.weight": (64, 1024, 1, 1),  # Trans4Map's published linear_fuse
        "linear_fuse.bias": (64,),
    }


def test_head_concatenates_coarsest_first() -> None:
    torch.manual_seed(0)
    head = SegFormerHead((4, 6), embed_dim=3, out_channels=2).eval()
    c1, c2 = torch.randn(1, 4, 4, 4), torch.randn(1, 6, 2, 2)
    weight = head.linear_fuse.weight[:, :, 0, 0]
    with torch.no_grad():
        head.linear_fuse.weight.zero_()
        head.linear_fuse.weight[:, :3, 0, 0] = weight[:, :3]  # keep only the first concatenated block
    proj = head.linear_c2.proj
    projected = torch.einsum("dc,nchw->ndhw", proj.weight, c2) + proj.bias[:, None, None]
    up = F.interpolate(projected, size=(4, 4), mode="bilinear", align_corners=False)
    expected = torch.einsum("oc,nchw->nohw", weight[:, :3], up) + head.linear_fuse.bias[None, :, None, None]
    torch.testing.assert_close(head([c1, c2]), expected)


def test_segformer_fuse_variant() -> None:
    encoder = build_encoder("mit_b0", fuse="segformer", out_channels=13)
    keys = set(encoder.head.state_dict())
    assert {"linear_fuse.conv.weight", "linear_fuse.bn.running_mean", "linear_pred.weight"} <= keys
    assert "linear_fuse.conv.bias" not in keys
    assert encoder.head.linear_fuse.conv.weight.shape == (256, 1024, 1, 1)
    assert encoder(torch.randn(2, 3, 32, 48)).shape == (2, 13, 8, 12)


def test_head_input_checks() -> None:
    head = SegFormerHead((8, 16))
    with pytest.raises(ValueError, match="2 levels"):
        head([torch.randn(1, 8, 4, 4)])
    with pytest.raises(ValueError, match=r"level 2 must have shape \(N, 16, h, w\)"):
        head([torch.randn(1, 8, 4, 4), torch.randn(1, 15, 2, 2)])
    with pytest.raises(ValueError, match="fuse must be one of"):
        SegFormerHead((8,), fuse="concat")


def test_unknown_backbone_lists_valid_names() -> None:
    with pytest.raises(ValueError) as info:
        build_encoder("mit_b9")
    message = str(info.value)
    assert "mit_b9" in message
    assert all(f"mit_b{i}" in message for i in range(6))
    assert "timm.list_models()" in message and "features_only" in message


def test_missing_pretrained_file(tmp_path) -> None:
    path = tmp_path / "nowhere" / "mit_b0.pth"
    with pytest.raises(FileNotFoundError, match=str(path)):
        build_encoder("mit_b0", pretrained=str(path))


def test_pretrained_official_file_loads(tmp_path) -> None:
    """An official-style file (backbone keys + classifier head.*) loads strictly into the backbone."""
    torch.manual_seed(0)
    source = timm.create_model("mit_b0", num_classes=1000)
    path = tmp_path / "mit_b0.pth"
    torch.save(source.state_dict(), path)
    encoder = build_encoder("mit_b0", pretrained=path).eval()
    source.eval()
    x = torch.randn(1, 3, 64, 96)
    expected = source.forward_intermediates(x, intermediates_only=True)
    for got, want in zip(encoder.backbone(x), expected, strict=True):
        torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_pretrained_mismatch_raises(tmp_path) -> None:
    path = tmp_path / "mit_b1.pth"
    torch.save(
        timm.create_model("mit_b1", num_classes=0, device="meta").to_empty(device="cpu").state_dict(), path
    )
    with pytest.raises(RuntimeError, match="size mismatch"):
        build_encoder("mit_b0", pretrained=path)
    with pytest.raises(FileNotFoundError):
        load_backbone_state_dict(build_encoder("mit_b0").backbone, tmp_path / "missing.pth")


def test_state_dict_round_trip(tmp_path) -> None:
    torch.manual_seed(0)
    encoder = build_encoder("mit_b0").eval()
    path = tmp_path / "encoder.pth"
    torch.save(encoder.state_dict(), path)
    torch.manual_seed(1)
    restored = build_encoder("mit_b0").eval()
    restored.load_state_dict(torch.load(path, weights_only=True))
    x = torch.randn(2, 3, 70, 90)
    torch.testing.assert_close(restored(x), encoder(x), rtol=0, atol=0)


def test_other_timm_backbone_uses_stride_4_to_32(tmp_path) -> None:
    encoder = build_encoder("resnet18").eval()
    assert encoder.backbone.feature_info.reduction() == [4, 8, 16, 32]
    assert encoder(torch.randn(1, 3, 64, 96)).shape == (1, 64, 16, 24)
    source = timm.create_model("resnet18")
    path = tmp_path / "resnet18.pth"
    torch.save(source.state_dict(), path)
    loaded = build_encoder("resnet18", pretrained=path)
    torch.testing.assert_close(loaded.backbone.layer4[1].conv2.weight, source.layer4[1].conv2.weight)


def test_mit_b2_encoder_parameter_count() -> None:
    encoder = build_encoder("mit_b2", device="meta")
    n_params = sum(p.numel() for p in encoder.parameters())
    head = (64 + 128 + 320 + 512) * 256 + 4 * 256 + 1024 * 64 + 64
    assert n_params == 24_196_288 + head == 24_525_056


def test_torch_compile_option_compiles_in_place_and_keeps_parameter_names():
    plain = build_encoder("mit_b0")
    compiled = build_encoder("mit_b0", torch_compile=True)
    assert getattr(compiled, "_compiled_call_impl", None) is not None  # compiled lazily, on the first call
    assert getattr(plain, "_compiled_call_impl", None) is None
    assert list(compiled.state_dict()) == list(plain.state_dict())


@pytest.mark.parametrize("fuse", ["trans4map", "segformer"])
def test_head_equals_the_published_project_resize_concatenate_fuse(fuse: str) -> None:
    torch.manual_seed(0)
    head = SegFormerHead((4, 6, 8), embed_dim=5, out_channels=3, fuse=fuse).double().train()
    levels = [torch.randn(2, c, s, s + 2, dtype=torch.float64) for c, s in ((4, 12), (6, 6), (8, 3))]
    levels[1] = levels[1].contiguous(memory_format=torch.channels_last)  # any layout
    projected = []
    for i, x in enumerate(levels):
        proj = getattr(head, f"linear_c{i + 1}").proj
        y = torch.einsum("dc,nchw->ndhw", proj.weight, x) + proj.bias[:, None, None]
        projected.append(F.interpolate(y, size=(12, 14), mode="bilinear", align_corners=False))
    expected = head.linear_fuse(torch.cat(projected[::-1], dim=1))
    if fuse == "segformer":
        expected = head.linear_pred(expected)
    torch.testing.assert_close(head(levels), expected, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(head.forward_published(levels, (12, 14)), expected, rtol=1e-10, atol=1e-12)
