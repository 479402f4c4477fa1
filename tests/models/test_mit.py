"""MiT-B0..B5 backbones registered in timm (t4m.models.backbones.mit)."""

from __future__ import annotations

import math
import re

import pytest
import timm
import torch
import torch.nn.functional as F

import t4m  # noqa: F401  (registers mit_b0..mit_b5)
from t4m.models.backbones import T4M_BACKBONES
from t4m.models.backbones.mit import MIT_ARCHS, SpatialReductionAttention

SR_RATIOS = (8, 4, 2, 1)
OFFICIAL_KEY = re.compile(
    r"^(patch_embed[1-4]\.(proj|norm)"
    r"|block[1-4]\.\d+\.(norm1|norm2|attn\.(q|kv|sr|norm|proj)|mlp\.(fc1|dwconv\.dwconv|fc2))"
    r"|norm[1-4]|head)\.(weight|bias)$"
)


def analytic_mit_params(embed_dims: tuple[int, ...], depths: tuple[int, ...]) -> int:
    """Parameter count of the official MiT architecture without classifier, from its layer list."""
    total, prev = 0, 3
    for s, (d, depth) in enumerate(zip(embed_dims, depths, strict=True)):
        k = 7 if s == 0 else 3
        total += prev * d * k * k + d + 2 * d  # patch_embed proj + norm
        r = SR_RATIOS[s]
        block = 2 * d  # norm1
        block += d * d + d + 2 * d * d + 2 * d + d * d + d  # q, kv, proj
        if r > 1:
            block += d * d * r * r + d + 2 * d  # sr conv + norm
        block += 2 * d  # norm2
        block += d * 4 * d + 4 * d + 4 * d * 9 + 4 * d + 4 * d * d + d  # fc1, dwconv, fc2
        total += depth * block + 2 * d  # blocks + stage norm
        prev = d
    return total


def test_registered_names() -> None:
    assert set(T4M_BACKBONES) == {f"mit_b{i}" for i in range(6)}
    assert all(timm.is_model(name) for name in T4M_BACKBONES)


@pytest.mark.parametrize("name", sorted(MIT_ARCHS))
def test_builds_with_feature_info(name: str) -> None:
    model = timm.create_model(name, features_only=True, device="meta")
    arch = MIT_ARCHS[name]
    assert model.feature_info.channels() == list(arch["embed_dims"])
    assert model.feature_info.reduction() == [4, 8, 16, 32]
    assert [len(getattr(model.model, f"block{s}")) for s in range(1, 5)] == list(arch["depths"])
    n_params = sum(p.numel() for p in model.parameters())
    assert n_params == analytic_mit_params(arch["embed_dims"], arch["depths"])
    assert not any(k.startswith("model.head") for k in model.state_dict())


def test_b2_parameter_count() -> None:
    model = timm.create_model("mit_b2", num_classes=0, device="meta")
    n_params = sum(p.numel() for p in model.parameters())
    expected = analytic_mit_params((64, 128, 320, 512), (3, 4, 6, 3))
    assert n_params == expected == 24_196_288
    assert abs(n_params - 24.2e6) / 24.2e6 < 0.02  # SegFormer paper: MiT-B2 encoder 24.2 M


@pytest.mark.parametrize("size", [(64, 96), (70, 90), (16, 20)])
def test_b0_forward_backward_strides(size: tuple[int, int]) -> None:
    torch.manual_seed(0)
    model = timm.create_model("mit_b0", features_only=True)
    x = torch.randn(2, 3, *size, requires_grad=True)
    feats = model(x)
    h, w = size
    assert [tuple(f.shape) for f in feats] == [
        (2, c, math.ceil(h / r), math.ceil(w / r))
        for c, r in zip((32, 64, 160, 256), (4, 8, 16, 32), strict=True)
    ]
    sum(f.square().mean() for f in feats).backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
    assert all(p.grad is not None for p in model.parameters())


def test_out_indices_prunes() -> None:
    model = timm.create_model("mit_b0", features_only=True, out_indices=(0, 2))
    assert model.feature_info.channels() == [32, 160]
    assert model.feature_info.reduction() == [4, 16]
    assert not hasattr(model.model, "patch_embed4")
    feats = model(torch.randn(1, 3, 64, 64))
    assert [tuple(f.shape) for f in feats] == [(1, 32, 16, 16), (1, 160, 4, 4)]


def test_official_state_dict_keys() -> None:
    keys = set(timm.create_model("mit_b0", device="meta").state_dict())
    assert all(OFFICIAL_KEY.match(k) for k in keys), sorted(k for k in keys if not OFFICIAL_KEY.match(k))
    for key in (
        "patch_embed1.proj.weight",
        "patch_embed4.norm.bias",
        "block1.0.attn.q.weight",
        "block1.0.attn.kv.bias",
        "block1.0.attn.sr.weight",
        "block1.0.attn.norm.weight",
        "block3.1.mlp.dwconv.dwconv.weight",
        "block4.1.mlp.fc2.bias",
        "norm4.weight",
        "head.weight",
    ):
        assert key in keys
    assert "block4.0.attn.sr.weight" not in keys
    assert "block4.0.attn.norm.weight" not in keys


def test_layer_norm_eps() -> None:
    model = timm.create_model("mit_b0", device="meta")
    assert model.patch_embed1.norm.eps == 1e-5
    assert model.block1[0].attn.norm.eps == 1e-5
    assert model.block1[0].norm1.eps == model.block2[1].norm2.eps == 1e-6
    assert model.norm3.eps == 1e-6


def test_drop_path_rate() -> None:
    model = timm.create_model("mit_b0", device="meta", drop_path_rate=0.2)
    assert model.block4[1].drop_path.drop_prob == pytest.approx(0.2)
    assert isinstance(model.block1[0].drop_path, torch.nn.Identity)  # rate 0 for the first block
    default = timm.create_model("mit_b0", device="meta")
    assert default.block4[1].drop_path.drop_prob == pytest.approx(0.1)


def test_classifier_head() -> None:
    x = torch.randn(2, 3, 64, 64)
    model = timm.create_model("mit_b0", num_classes=10).eval()
    assert model(x).shape == (2, 10)
    headless = timm.create_model("mit_b0", num_classes=0).eval()
    assert headless(x).shape == (2, 256)
    assert not any(k.startswith("head") for k in headless.state_dict())


def test_attention_matches_explicit_formula() -> None:
    """kv holds (key, value) for all heads in that order; keys/values come from the sr-reduced map."""
    torch.manual_seed(0)
    dim, heads, r, h, w = 16, 2, 2, 4, 6
    attn = SpatialReductionAttention(dim, heads, r).eval()
    x = torch.randn(1, h * w, dim)
    grid = x.transpose(1, 2).reshape(1, dim, h, w)
    reduced = attn.norm(attn.sr(grid).flatten(2).transpose(1, 2))
    k_all, v_all = attn.kv(reduced).split(dim, dim=-1)
    q_all = attn.q(x)
    hd = dim // heads
    outs = []
    for i in range(heads):
        q, k, v = (t[0, :, i * hd : (i + 1) * hd] for t in (q_all, k_all, v_all))
        outs.append(F.softmax(q @ k.T / math.sqrt(hd), dim=-1) @ v)
    expected = attn.proj(torch.cat(outs, dim=-1))[None]
    torch.testing.assert_close(attn(x, h, w), expected)


def test_pretrained_never_downloads(tmp_path) -> None:
    with pytest.raises(RuntimeError, match="No pretrained weights"):
        timm.create_model("mit_b0", pretrained=True)
    source = timm.create_model("mit_b0").eval()
    path = tmp_path / "mit_b0.pth"
    torch.save(source.state_dict(), path)
    loaded = timm.create_model("mit_b0", pretrained=True, pretrained_cfg_overlay=dict(file=str(path))).eval()
    x = torch.randn(1, 3, 64, 64)
    torch.testing.assert_close(loaded(x), source(x), rtol=0, atol=0)


def test_rejects_bad_input() -> None:
    model = timm.create_model("mit_b0")
    with pytest.raises(ValueError, match=r"\(N, 3, H, W\)"):
        model(torch.randn(3, 64, 64))
