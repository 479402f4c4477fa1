"""Tests of t4m.models.decoder.MapDecoder: layout, checkpoint keys, shapes."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from t4m.models.decoder import MapDecoder


def test_state_dict_keys_match_published_layout():
    decoder = MapDecoder(256, 13)
    keys = {k.rsplit(".", 1)[0] for k in decoder.state_dict()}
    expected = {f"layer.{i}" for i in (0, 1, 3, 4, 6, 7)} | {"obj_layer.0", "obj_layer.1", "obj_layer.3"}
    assert keys == expected
    convs = [
        (m.in_channels, m.out_channels, m.kernel_size, m.bias is not None)
        for m in decoder.modules()
        if isinstance(m, nn.Conv2d)
    ]
    assert convs == [
        (256, 128, (7, 7), False),
        (128, 64, (3, 3), False),
        (64, 48, (3, 3), False),
        (48, 48, (3, 3), False),
        (48, 13, (1, 1), True),
    ]
    assert len(decoder.layer) == 9 and len(decoder.obj_layer) == 4
    assert isinstance(decoder.layer[8], nn.ReLU) and isinstance(decoder.obj_layer[1], nn.BatchNorm2d)


def test_parameter_count():
    decoder = MapDecoder(256, 13)
    convs = 256 * 128 * 49 + 128 * 64 * 9 + 64 * 48 * 9 + 48 * 48 * 9 + 48 * 13 + 13
    norms = 2 * (128 + 64 + 48 + 48)
    assert sum(p.numel() for p in decoder.parameters()) == convs + norms


@pytest.mark.parametrize("size", [(20, 20), (7, 11)])
def test_forward_keeps_spatial_size(size):
    decoder = MapDecoder(16, 5)
    out = decoder(torch.randn(2, 16, *size))
    assert out.shape == (2, 5, *size)


def test_rejects_wrong_channels():
    with pytest.raises(ValueError, match=r"\(B, 256, Hm, Wm\)"):
        MapDecoder()(torch.randn(1, 64, 5, 5))


def test_fft_and_direct_convolutions_decode_alike():
    torch.manual_seed(0)
    fft, direct = MapDecoder(32, 5, conv_algorithm="fft"), MapDecoder(32, 5, conv_algorithm="direct")
    direct.load_state_dict(fft.state_dict())
    assert MapDecoder(32, 5).layer[0].uses_fft(torch.zeros(1, 32, 100, 100))  # auto, on the CPU
    assert fft.layer[0].uses_fft(torch.zeros(1)) and not direct.layer[0].uses_fft(torch.zeros(1))
    memory = torch.randn(2, 32, 30, 27, requires_grad=True)
    out, expected = fft(memory), direct(memory)
    torch.testing.assert_close(out, expected, rtol=1e-4, atol=1e-5)
    grad = torch.randn(out.shape)
    got = torch.autograd.grad(out, (memory, fft.layer[0].weight), grad)
    want = torch.autograd.grad(expected, (memory, direct.layer[0].weight), grad)
    for g, w in zip(got, want, strict=True):  # sums over all cells: relative to the largest entry
        assert (g - w).abs().max() < 1e-5 * w.abs().max()
