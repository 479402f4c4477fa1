"""RGB-D dual-modal encoders: a depth branch fused after every stage, its init, and Trans4Map feeding it."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from t4m.constants import DEPTH_MEAN, DEPTH_STD
from t4m.geometry import MapProjector
from t4m.models.backbones.pyramid import forward_level
from t4m.models.decoder import MapDecoder
from t4m.models.encoder import build_encoder
from t4m.models.memory import build_memory
from t4m.models.trans4map import Trans4Map, build_trans4map
from tests.models.test_backbones import TINY
from tests.models.test_trans4map import IMAGE, MAP, RESOLUTION, make_frames


def count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def stem(module: nn.Module) -> nn.Conv2d:
    return next(m for m in module.modules() if isinstance(m, nn.Conv2d))


@pytest.mark.parametrize(
    "name", ["mit_b0", "convnext_tiny", "swin_tiny_patch4_window7_224", "fan_tiny_12_p16_224"]
)
def test_depth_branch_doubles_backbone(name: str) -> None:
    torch.manual_seed(0)
    encoder = build_encoder(name, head_dim=16, modality="rgbd", **TINY[name])
    assert encoder.modality == "rgbd"
    rgb_stem = stem(encoder.backbone)
    assert stem(encoder.depth_backbone).in_channels == 1
    stem_saving = rgb_stem.weight[:, 1:].numel()  # the depth stem has 1 input channel instead of 3
    assert count(encoder.depth_backbone) == count(encoder.backbone) - stem_saving
    images = torch.randn(2, 3, 70, 90)
    depth = torch.randn(2, 1, 70, 90, requires_grad=True)
    out = encoder(images, depth)
    assert out.shape == (2, 64, 18, 23)
    out.square().mean().backward()
    assert depth.grad.abs().sum() > 0
    assert stem(encoder.depth_backbone).weight.grad.abs().sum() > 0
    encoder.eval()
    with torch.no_grad():
        assert not torch.allclose(encoder(images, depth), encoder(images, torch.zeros_like(depth)))
        # (N, H, W) depth works as well
        torch.testing.assert_close(encoder(images, depth[:, 0]), encoder(images, depth))


def test_fusion_adds_depth_after_every_stage_and_feeds_rgb() -> None:
    torch.manual_seed(0)
    encoder = build_encoder("mit_b0", modality="rgbd").eval()
    images, depth = torch.randn(1, 3, 64, 96), torch.randn(1, 1, 64, 96)
    with torch.no_grad():
        x, d, expected = images, depth, []
        for level in range(4):
            x = encoder.backbone.model.forward_stage(x, level) + encoder.depth_backbone.model.forward_stage(
                d, level
            )
            d = forward_level(encoder.depth_backbone, level, d)
            expected.append(x)
        levels = encoder._levels(images, depth)
    for got, want in zip(levels, expected, strict=True):
        torch.testing.assert_close(got, want)


def test_depth_branch_init_from_rgb(tmp_path) -> None:
    torch.manual_seed(0)
    source = build_encoder("mit_b0").backbone
    path = tmp_path / "mit_b0.pth"
    torch.save(source.model.state_dict(), path)
    encoder = build_encoder("mit_b0", pretrained=path, modality="rgbd")
    rgb = encoder.backbone.state_dict()
    depth = encoder.depth_backbone.state_dict()
    stem_key = "model.patch_embed1.proj.weight"
    torch.testing.assert_close(depth[stem_key], rgb[stem_key].mean(dim=1, keepdim=True))
    for key, value in depth.items():
        if key != stem_key:
            torch.testing.assert_close(value, rgb[key], msg=key)
    torch.testing.assert_close(rgb[stem_key], source.state_dict()[stem_key])
    with pytest.raises(ValueError, match="RGB only"):
        build_encoder("mit_b0").init_depth_from_rgb()


def test_timm_depth_branch_init_from_rgb() -> None:
    encoder = build_encoder("convnext_tiny", head_dim=16, modality="rgbd", **TINY["convnext_tiny"])
    encoder.init_depth_from_rgb()
    torch.testing.assert_close(
        stem(encoder.depth_backbone).weight, stem(encoder.backbone).weight.mean(dim=1, keepdim=True)
    )


def test_modality_input_checks() -> None:
    rgbd = build_encoder("mit_b0", modality="rgbd")
    rgb = build_encoder("mit_b0")
    images = torch.randn(1, 3, 32, 48)
    with pytest.raises(ValueError, match="pass depth"):
        rgbd(images)
    with pytest.raises(ValueError, match=r"depth must have shape \(N, 1, H, W\)"):
        rgbd(images, torch.randn(1, 1, 16, 48))
    with pytest.raises(ValueError, match="RGB only"):
        rgb(images, torch.randn(1, 1, 32, 48))


class RecordingRGBDEncoder(nn.Module):
    """Stride-4 conv encoder declaring modality "rgbd" that keeps the depth it is given."""

    modality = "rgbd"

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(4, 64, 4, stride=4)
        self.depth_seen: list[torch.Tensor] = []

    def forward(self, images: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        self.depth_seen.append(depth)
        return self.conv(torch.cat((images, depth), dim=1))


def test_trans4map_feeds_normalised_depth_to_rgbd_encoders() -> None:
    encoder = RecordingRGBDEncoder()
    memory = build_memory("gru", in_channels=64, hidden_size=256)
    net = Trans4Map(encoder, memory, MapDecoder(256), MapProjector(MAP, RESOLUTION))
    frames = make_frames(2, 3)
    net(**frames)
    (seen,) = encoder.depth_seen
    assert seen.shape == (6, 1, *IMAGE)
    expected = ((frames["depth"].flatten(0, 1) / 10.0).clamp(0, 1) - DEPTH_MEAN) / DEPTH_STD
    torch.testing.assert_close(seen[:, 0], expected)


def test_build_trans4map_rgbd_forward_backward() -> None:
    torch.manual_seed(0)
    net = build_trans4map("mit_b0", "bam", map_size=MAP, resolution=RESOLUTION, modality="rgbd")
    assert net.encoder.modality == "rgbd"
    out = net(**make_frames(1, 2))
    assert out.logits.shape == (1, 13, *MAP)
    out.logits.permute(0, 2, 3, 1)[out.observed].logsumexp(-1).mean().backward()
    assert stem(net.encoder.depth_backbone).weight.grad.abs().sum() > 0


def test_rgbd_weights_with_their_own_depth_branch_load_both(tmp_path) -> None:
    """SUN-RGBD-style weights: an RGB-D encoder's state with separate RGB and depth branches."""
    torch.manual_seed(0)
    source = build_encoder("mit_b0", modality="rgbd")
    path = tmp_path / "sunrgbd_mit_b0.pth"
    torch.save(source.state_dict(), path)
    loaded = build_encoder("mit_b0", pretrained=path, modality="rgbd")
    for branch in ("backbone", "depth_backbone"):
        ours, theirs = getattr(loaded, branch).state_dict(), getattr(source, branch).state_dict()
        assert all(torch.equal(ours[k], theirs[k]) for k in ours), branch
    # a file with an RGB backbone only initialises the depth branch from it
    torch.save({f"backbone.{k}": v for k, v in source.backbone.state_dict().items()}, path)
    shared = build_encoder("mit_b0", pretrained=path, modality="rgbd")
    stem = "model.patch_embed1.proj.weight"
    assert torch.allclose(
        shared.depth_backbone.state_dict()[stem], source.backbone.state_dict()[stem].mean(1, True)
    )
