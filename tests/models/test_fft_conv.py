"""Tests of t4m.models.fft_conv: the tiled FFT convolution against F.conv2d, forward and backward."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from t4m.models.fft_conv import DFT_TILE, FFTConv2d, choose_tile, dft_conv2d, fft_conv2d


def relative_error(value: torch.Tensor, reference: torch.Tensor) -> float:
    return float(((value - reference).abs().max() / reference.abs().max()).detach())


@pytest.mark.parametrize(
    ("shape", "c_out", "k", "tile"),
    [
        ((2, 5, 37, 29), 3, 7, 32),  # neither side a multiple of the tiles' 26 outputs
        ((1, 4, 26, 26), 2, 7, 32),  # exactly one tile
        ((1, 3, 10, 60), 2, 5, 16),  # a map narrower than a tile
        ((2, 3, 9, 9), 2, 7, 8),  # 2 x 2 outputs a tile
        ((1, 2, 30, 31), 3, 3, 24),  # an odd tile count
        ((2, 6, 19, 23), 4, 7, None),  # the chosen tile
    ],
)
def test_forward_and_gradients_equal_conv2d(shape, c_out, k, tile):
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(*shape, generator=gen, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(c_out, shape[1], k, k, generator=gen, dtype=torch.float64, requires_grad=True)
    bias = torch.randn(c_out, generator=gen, dtype=torch.float64, requires_grad=True)
    out = fft_conv2d(x, weight, bias, tile=tile)
    expected = F.conv2d(x, weight, bias, padding=k // 2)
    assert out.shape == expected.shape
    torch.testing.assert_close(out, expected, rtol=1e-12, atol=1e-12)
    grad = torch.randn(out.shape, generator=gen, dtype=torch.float64)
    got = torch.autograd.grad(out, (x, weight, bias), grad)
    want = torch.autograd.grad(expected, (x, weight, bias), grad)
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("shape", "c_out", "k", "tile"),
    [
        ((2, 5, 37, 29), 3, 7, DFT_TILE),  # neither side a multiple of the tiles' 18 outputs
        ((1, 4, 18, 36), 2, 7, DFT_TILE),  # exactly one and two tiles
        ((1, 3, 1, 1), 2, 7, DFT_TILE),  # one cell
        ((1, 3, 10, 60), 2, 5, 16),  # a map narrower than a tile
        ((2, 3, 9, 9), 2, 7, 12),  # the smallest tile for the kernel: 6 outputs a tile
    ],
)
def test_dft_convolution_equals_conv2d(shape, c_out, k, tile):
    """The exportable form (real DFT matrix products over the same tiles) is the convolution too."""
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(*shape, generator=gen, dtype=torch.float64)
    weight = torch.randn(c_out, shape[1], k, k, generator=gen, dtype=torch.float64)
    bias = torch.randn(c_out, generator=gen, dtype=torch.float64)
    expected = F.conv2d(x, weight, bias, padding=k // 2)
    torch.testing.assert_close(dft_conv2d(x, weight, bias, tile=tile), expected, rtol=1e-12, atol=1e-12)
    conv = FFTConv2d(shape[1], c_out, k, padding=k // 2, algorithm="dft").double()
    with torch.no_grad():
        conv.weight.copy_(weight)
        conv.bias.copy_(bias)
        torch.testing.assert_close(conv(x), expected, rtol=1e-12, atol=1e-12)  # the module's "dft"


def test_dft_convolution_says_when_the_tile_is_too_small():
    with pytest.raises(ValueError, match=r"tile \(11\) must be at least 2 k - 2 = 12 for a 7 x 7 kernel"):
        dft_conv2d(torch.zeros(1, 2, 5, 5), torch.zeros(3, 2, 7, 7), tile=11)


def test_float32_error_at_decoder_width():
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(1, 64, 40, 40, generator=gen, requires_grad=True)
    weight = (0.05 * torch.randn(32, 64, 7, 7, generator=gen)).requires_grad_(True)
    out, expected = fft_conv2d(x, weight), F.conv2d(x, weight, padding=3)
    assert relative_error(out, expected) < 1e-5
    grad = torch.randn(out.shape, generator=gen)
    for g, w in zip(
        torch.autograd.grad(out, (x, weight), grad),
        torch.autograd.grad(expected, (x, weight), grad),
        strict=True,
    ):
        assert relative_error(g, w) < 1e-5


def test_tile_choice_follows_the_work():
    assert choose_tile(2, 100, 100, 7) == 16  # the CPU default's maps: many small tiles
    assert choose_tile(1, 250, 250, 7) == 24  # the paper's maps
    assert choose_tile(1, 250, 250, 23) > 23


def test_bad_inputs_say_what_is_wrong():
    with pytest.raises(ValueError, match=r"x \(B, C_in, H, W\) and weight"):
        fft_conv2d(torch.randn(1, 3, 8, 8), torch.randn(2, 4, 3, 3))
    with pytest.raises(ValueError, match="odd size"):
        fft_conv2d(torch.randn(1, 3, 8, 8), torch.randn(2, 3, 4, 4))
    with pytest.raises(TypeError, match="float32 or float64"):
        fft_conv2d(torch.randn(1, 3, 8, 8).bfloat16(), torch.randn(2, 3, 3, 3).bfloat16())
    with pytest.raises(ValueError, match="larger than the kernel"):
        fft_conv2d(torch.randn(1, 3, 8, 8), torch.randn(2, 3, 7, 7), tile=7)
    with pytest.raises(ValueError, match="unknown convolution algorithm 'winograd'"):
        FFTConv2d(3, 2, 7, padding=3, algorithm="winograd")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs stride 1"):
        FFTConv2d(3, 2, 7, padding=3, stride=2, algorithm="fft")


def test_module_keeps_conv2d_parameters_and_picks_the_fft_where_it_pays():
    conv = FFTConv2d(4, 3, 7, padding=3, bias=False)
    assert isinstance(conv, nn.Conv2d) and list(conv.state_dict()) == ["weight"]
    x = torch.randn(1, 4, 100, 100)  # MIN_FFT_CELLS
    assert conv.uses_fft(x)
    assert not conv.uses_fft(x[..., :99])  # fewer cells: the direct convolution costs less
    assert not conv.uses_fft(x.double())
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert not conv.uses_fft(x)  # bf16 products: the direct convolution
    assert not FFTConv2d(4, 3, 3, padding=1).uses_fft(x)  # 3 x 3: the transforms cost more than they save
    assert not FFTConv2d(4, 3, 7, padding=0).uses_fft(x)  # not 'same': nn.Conv2d's
    assert not FFTConv2d(4, 3, 7, padding=3, algorithm="direct").uses_fft(x)
    direct = nn.Conv2d(4, 3, 7, padding=3, bias=False)
    direct.load_state_dict(conv.state_dict())
    assert relative_error(conv(x), direct(x)) < 1e-5


def test_forced_fft_under_autocast_runs_in_float32():
    conv = FFTConv2d(4, 3, 5, padding=2, algorithm="fft")
    x = torch.randn(2, 4, 9, 10)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = conv(x.bfloat16())
    assert out.dtype == torch.float32
    assert relative_error(out, F.conv2d(x.bfloat16().float(), conv.weight, conv.bias, padding=2)) < 1e-5
