"""Stride-1 'same' convolution by tiled FFT (overlap-save), with its backward.

The map decoder's first layer is a 7 x 7 convolution from 256 to 128 channels over the whole map:
49 x 256 x 128 multiply-adds per cell, about 200 GFLOP forward on a 250 x 250 map and twice that backward,
the largest product of a training step on the CPU. In the frequency domain a 24 x 24 tile costs about
4 x 24 x 13 / 18^2 = 3.9 real multiply-adds per output cell and channel pair instead of 49 (12 times fewer),
for the forward pass, the input gradient and the weight gradient alike; the transforms themselves are
O(n log n) per channel. The result is the same convolution up to float rounding (about 1e-6 relative in
float32).

Why hand-written: PyTorch has no FFT convolution, oneDNN (PyTorch's CPU convolutions) has none on x86, and
cuDNN's FFT-tiling algorithm is GPU-only (and chosen by cuDNN itself there). A whole-map FFT convolution (as
the small libraries that offer one compute it) would hold one spectrum per (output, input) channel pair at
map size (128 x 256 x 256 x 129 complex values: 8.6 GB); tiles keep it at most 32 x 17 bins (140 MB).

Layout: a map (B, C, H, W) is cut into ty x tx overlapping tiles of ``tile`` cells a side whose valid outputs
(``tile - k + 1`` a side) cover the output map without overlap. Each of the tile x (tile // 2 + 1) frequency
bins is one real matrix product over the tiles: the complex product as
[Xr | Xi] @ [[Wr, -Wi], [Wi, Wr]] (real and imaginary parts side by side: one ``torch.bmm`` for all four
real products).
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import FunctionCtx, once_differentiable

Algorithm = Literal["auto", "fft", "direct"]
ALGORITHMS: tuple[str, ...] = ("auto", "fft", "direct")

TILES = (16, 24, 32)
"""Tile sides (cells) :func:`choose_tile` picks from: 16 x 9 to 32 x 17 frequency bins; a 7 x 7 kernel leaves
10 x 10 to 26 x 26 outputs a tile."""

WEIGHT_WORK_ROWS = 100
"""Per frequency bin, the kernel's transforms, their inverse and the product block cost about as much as this
many tiles' rows of the products (measured on 2 CPU cores: 100 x 100 maps, batch 2, run fastest on 16-cell
tiles, 250 x 250 maps on 24-cell ones)."""

MIN_FFT_KERNEL = 5
"""``auto`` uses the FFT for kernels at least this wide (for 3 x 3 kernels the transforms cost more than
they save)."""


def _check(x: Tensor, weight: Tensor) -> None:
    if x.ndim != 4 or weight.ndim != 4 or x.shape[1] != weight.shape[1]:
        raise ValueError(
            f"fft_conv2d expects x (B, C_in, H, W) and weight (C_out, C_in, k, k) with the same C_in, got "
            f"{tuple(x.shape)} and {tuple(weight.shape)}"
        )
    k = weight.shape[-1]
    if weight.shape[-2] != k or k % 2 == 0:
        raise ValueError(f"fft_conv2d needs a square kernel of odd size, got {tuple(weight.shape[-2:])}")
    if x.dtype not in (torch.float32, torch.float64) or weight.dtype != x.dtype:
        raise TypeError(
            f"fft_conv2d runs in float32 or float64 with x and weight of one dtype, got {x.dtype} and "
            f"{weight.dtype}; cast them (under autocast, FFTConv2d casts to float32 itself)"
        )


def _grid(size: int, valid: int) -> int:
    """Tiles needed along a side of ``size`` cells when each gives ``valid`` outputs."""
    return -(-size // valid)


def _to_bins(spectrum: Tensor) -> Tensor:
    """(B, C, ty, tx, f, fh) complex -> (f * fh, B * ty * tx, 2C) real: per bin, [real | imaginary] rows."""
    b, c, ty, tx, f, fh = spectrum.shape
    parts = torch.view_as_real(spectrum).permute(4, 5, 0, 2, 3, 6, 1)  # f, fh, B, ty, tx, 2, C
    return parts.reshape(f * fh, b * ty * tx, 2 * c)


def _from_bins(rows: Tensor, b: int, ty: int, tx: int, f: int, fh: int, order: tuple[int, ...]) -> Tensor:
    """(f * fh, B * ty * tx, 2C) [real | imaginary] -> complex (f, fh, B, ty, tx, C) permuted by ``order``."""
    parts = rows.reshape(f, fh, b, ty, tx, 2, rows.shape[-1] // 2).movedim(5, -1).permute(*order, 6)
    return torch.view_as_complex(parts.contiguous())


def choose_tile(batch: int, height: int, width: int, k: int) -> int:
    """The tile side of :data:`TILES` with the least work: bins x (tiles + :data:`WEIGHT_WORK_ROWS`). Larger
    tiles waste fewer overlapping cells but have more bins, each with its own kernel spectrum."""

    def work(tile: int) -> int:
        valid = tile - k + 1
        tiles = batch * _grid(height, valid) * _grid(width, valid)
        return tile * (tile // 2 + 1) * (tiles + WEIGHT_WORK_ROWS)

    return min((tile for tile in TILES if tile > k), key=work, default=2 * k)


def _input_bins(x: Tensor, k: int, tile: int, ty: int, tx: int) -> Tensor:
    """Spectra of the overlapping input tiles of x (B, C, H, W): (bins, B * ty * tx, 2C)."""
    valid, pad = tile - k + 1, k // 2
    h, w = x.shape[-2:]
    padded = F.pad(x, (pad, tx * valid + k - 1 - w - pad, pad, ty * valid + k - 1 - h - pad))
    tiles = padded.unfold(2, tile, valid).unfold(3, tile, valid)  # B, C, ty, tx, tile, tile
    return _to_bins(torch.fft.rfft2(tiles.contiguous()))


def _dft_basis(k: int, tile: int, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
    """cos and sin of the 2-D DFT phase between the k x k kernel lags and the tile's half-spectrum bins:
    two (tile * (tile // 2 + 1), k * k) matrices, computed in float64."""
    lags = torch.arange(k, dtype=torch.float64)
    rows = torch.arange(tile, dtype=torch.float64)
    cols = torch.arange(tile // 2 + 1, dtype=torch.float64)
    phase = torch.outer(rows, lags)[:, None, :, None] + torch.outer(cols, lags)[None, :, None, :]
    phase = (2 * torch.pi / tile) * phase.reshape(-1, k * k)  # bins, k * k
    return phase.cos().to(device, dtype), phase.sin().to(device, dtype)


def _weight_block(weight: Tensor, tile: int) -> Tensor:
    """weight (C_out, C_in, k, k) -> (bins, 2 C_in, 2 C_out): [[Wr, -Wi], [Wi, Wr]] per bin, so that
    [Xr | Xi] @ block = [real | imaginary] of X * conj(W) (the cross-correlation's product).

    The spectrum of the k x k kernel at the tile's bins is a matrix product with the DFT basis (k * k terms
    per bin), straight into the bins-first layout the products need.
    """
    c_out, c_in, k, _ = weight.shape
    cos, sin = _dft_basis(k, tile, weight.dtype, weight.device)
    lags = weight.permute(2, 3, 1, 0).reshape(k * k, c_in * c_out)
    real = (cos @ lags).view(-1, c_in, c_out)
    imag = (sin @ lags).view(-1, c_in, c_out)  # -Im(W): the DFT's phase is negative
    return torch.cat([torch.cat([real, imag], -1), torch.cat([imag.neg(), real], -1)], -2)


def _kernel_from_bins(real: Tensor, imag: Tensor, k: int, tile: int) -> Tensor:
    """The first k x k lags of the real signals whose half spectra are real + i imag (bins, C_out, C_in):
    (C_out, C_in, k, k); the inverse DFT at only those lags, as a matrix product."""
    cos, sin = _dft_basis(k, tile, real.dtype, real.device)
    fh = tile // 2 + 1
    # bins of the half spectrum stand for themselves and their mirror, except the columns 0 and tile / 2
    twice = torch.full((tile, fh), 2.0, dtype=real.dtype, device=real.device)
    twice[:, 0] = 1.0
    if tile % 2 == 0:
        twice[:, -1] = 1.0
    weights = twice.reshape(-1, 1) / tile**2
    bins, c_out, c_in = real.shape
    lags = (cos * weights).mT @ real.reshape(bins, -1) - (sin * weights).mT @ imag.reshape(bins, -1)
    return lags.view(k, k, c_out, c_in).permute(2, 3, 0, 1).contiguous()


class _TiledFFTConv(torch.autograd.Function):
    @staticmethod
    def forward(ctx: FunctionCtx, x: Tensor, weight: Tensor, tile: int) -> Tensor:  # type: ignore[override]
        b, _, h, w = x.shape
        c_out, k = weight.shape[0], weight.shape[-1]
        valid = tile - k + 1
        ty, tx = _grid(h, valid), _grid(w, valid)
        rows = torch.bmm(_input_bins(x, k, tile, ty, tx), _weight_block(weight, tile))  # bins, M, 2 C_out
        spectrum = _from_bins(rows, b, ty, tx, tile, tile // 2 + 1, (2, 5, 3, 4, 0, 1))
        tiles = torch.fft.irfft2(spectrum, s=(tile, tile))[..., :valid, :valid]  # B, C_out, ty, tx, v, v
        out = tiles.permute(0, 1, 2, 4, 3, 5).reshape(b, c_out, ty * valid, tx * valid)
        ctx.save_for_backward(x, weight)
        ctx.tile = tile  # type: ignore[attr-defined]
        return out[:, :, :h, :w].contiguous()

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad: Tensor) -> tuple[Tensor, Tensor, None]:  # type: ignore[override]
        x, weight = ctx.saved_tensors  # type: ignore[attr-defined]
        tile: int = ctx.tile  # type: ignore[attr-defined]
        b, c_in, h, w = x.shape
        c_out, k = weight.shape[0], weight.shape[-1]
        valid, pad, fh = tile - k + 1, k // 2, tile // 2 + 1
        ty, tx = _grid(h, valid), _grid(w, valid)
        # the output gradient cut into the tiles' valid regions, zero-padded to tile x tile
        grad = F.pad(grad, (0, tx * valid - w, 0, ty * valid - h))
        grad = grad.reshape(b, c_out, ty, valid, tx, valid).permute(0, 1, 2, 4, 3, 5)
        grad_rows = _to_bins(torch.fft.rfft2(grad, s=(tile, tile)))  # bins, M, 2 C_out
        # input gradient: G * W per bin (the adjoint of X * conj(W)), i.e. [Gr | Gi] @ block^T; the
        # tiles' tile x tile results overlap by k - 1 cells and are summed (overlap-add)
        block = _weight_block(weight, tile)
        spectrum = _from_bins(torch.bmm(grad_rows, block.mT), b, ty, tx, tile, fh, (2, 5, 0, 1, 3, 4))
        tiles = torch.fft.irfft2(spectrum, s=(tile, tile), dim=(2, 3))  # B, C_in, tile, tile, ty, tx
        size = (ty * valid + k - 1, tx * valid + k - 1)
        grad_x = F.fold(tiles.reshape(b, c_in * tile * tile, ty * tx), size, tile, stride=valid)
        grad_x = grad_x[:, :, pad : pad + h, pad : pad + w]
        # weight gradient: sum over tiles of X * conj(G), whose first k x k lags are the kernel's
        products = torch.bmm(grad_rows.mT, _input_bins(x, k, tile, ty, tx))  # bins, 2 C_out, 2 C_in
        gr_xr, gr_xi = products[:, :c_out, :c_in], products[:, :c_out, c_in:]
        gi_xr, gi_xi = products[:, c_out:, :c_in], products[:, c_out:, c_in:]
        grad_w = _kernel_from_bins(gr_xr + gi_xi, gr_xi - gi_xr, k, tile)
        return grad_x, grad_w, None


def fft_conv2d(x: Tensor, weight: Tensor, bias: Tensor | None = None, tile: int | None = None) -> Tensor:
    """``F.conv2d(x, weight, bias, padding=k // 2)`` (stride 1, zero padding) computed by tiled FFT.

    Args:
        x: (B, C_in, H, W) float32 or float64.
        weight: (C_out, C_in, k, k), k odd, same dtype.
        bias: optional (C_out,).
        tile: side of the transformed tiles (cells), larger than k; None: :func:`choose_tile`'s.

    Returns:
        (B, C_out, H, W).
    """
    _check(x, weight)
    k = weight.shape[-1]
    tile = choose_tile(x.shape[0], x.shape[2], x.shape[3], k) if tile is None else tile
    if tile <= k:
        raise ValueError(f"tile ({tile}) must be larger than the kernel ({k})")
    out = _TiledFFTConv.apply(x, weight, tile)
    return out if bias is None else out + bias.view(1, -1, 1, 1)


class FFTConv2d(nn.Conv2d):
    """``nn.Conv2d`` (same parameters and state-dict keys) that runs 'same'-padded stride-1 convolutions
    with large kernels by tiled FFT (:func:`fft_conv2d`) where that is faster.

    Args:
        algorithm: ``auto`` (default): the FFT for float32 inputs on the CPU when the kernel is at least
            :data:`MIN_FFT_KERNEL` wide, the direct convolution otherwise: under autocast (bf16 products
            are fast on the CPUs that support them) and on GPUs, whose libraries pick their own algorithm
            (cuDNN's include FFT tiling). ``fft``: always the FFT (inputs cast to float32 under autocast).
            ``direct``: always ``nn.Conv2d``'s convolution (the published code's).
        The other arguments are ``nn.Conv2d``'s; the FFT needs stride 1, dilation 1, groups 1, an odd square
        kernel, padding k // 2 and zero padding.
    """

    def __init__(self, *args: object, algorithm: Algorithm = "auto", **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        if algorithm not in ALGORITHMS:
            raise ValueError(f"unknown convolution algorithm {algorithm!r}; choose one of {ALGORITHMS}")
        k = self.kernel_size[0]
        fits = (
            self.kernel_size == (k, k)
            and k % 2 == 1
            and self.stride == (1, 1)
            and self.dilation == (1, 1)
            and self.groups == 1
            and self.padding == (k // 2, k // 2)
            and self.padding_mode == "zeros"
        )
        if algorithm == "fft" and not fits:
            raise ValueError(
                "algorithm='fft' needs stride 1, dilation 1, groups 1, an odd square kernel, padding k // 2 "
                f"and zero padding; got kernel {self.kernel_size}, stride {self.stride}, dilation "
                f"{self.dilation}, groups {self.groups}, padding {self.padding}, mode {self.padding_mode!r}"
            )
        self.algorithm = algorithm
        self.fft_capable = fits

    def uses_fft(self, x: Tensor) -> bool:
        """Whether :meth:`forward` on ``x`` runs the FFT."""
        if self.algorithm != "auto":
            return self.algorithm == "fft"
        return (
            self.fft_capable
            and self.kernel_size[0] >= MIN_FFT_KERNEL
            and x.device.type == "cpu"
            and x.dtype == torch.float32
            and not torch.is_autocast_enabled("cpu")
        )

    def forward(self, x: Tensor) -> Tensor:
        """(B, C_in, H, W) -> (B, C_out, H, W)."""
        if not self.uses_fft(x):
            return super().forward(x)
        weight, bias = self.weight, self.bias
        if torch.is_autocast_enabled(x.device.type):
            x, weight = x.float(), weight.float()
            bias = None if bias is None else bias.float()
            with torch.autocast(x.device.type, enabled=False):
                return fft_conv2d(x, weight, bias)
        return fft_conv2d(x, weight, bias)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, algorithm={self.algorithm}"
