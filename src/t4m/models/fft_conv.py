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
(``tile - k + 1`` a side) cover the output map without overlap. The tiles are transformed bins-first and
channels-last, so that each of the tile x (tile // 2 + 1) frequency bins is one contiguous (tiles, C) complex
matrix, and each bin's product is one real matrix product over the tiles on the interleaved real view of
the spectra (per channel [real, imaginary]; the complex weights as 2 x 2 real blocks [[Wr, Wi], [-Wi, Wr]]):
one ``torch.bmm`` for all bins and all four real products, without copies between the transforms and the
products (PyTorch's complex ``bmm`` on the CPU copies every matrix it multiplies).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import FunctionCtx, once_differentiable

Algorithm = Literal["auto", "fft", "dft", "direct"]
ALGORITHMS: tuple[str, ...] = ("auto", "fft", "dft", "direct")

DFT_TILE = 24
"""Tile side of :func:`dft_conv2d` (18 x 18 outputs a tile for a 7 x 7 kernel)."""

TILES = (16, 24, 32)
"""Tile sides (cells) :func:`choose_tile` picks from: 16 x 9 to 32 x 17 frequency bins; a 7 x 7 kernel leaves
10 x 10 to 26 x 26 outputs a tile."""

WEIGHT_WORK_ROWS = 100
"""Per frequency bin, the kernel's transforms, their inverse and the product block cost about as much as this
many tiles' rows of the products (a tuning constant of :func:`choose_tile`: small maps get small tiles,
the paper's 250 x 250 maps larger ones)."""

CHUNK_CHANNELS = 32
"""Input channels transformed and multiplied at a time: bounds the working memory (a chunk's weight
blocks: 20 MB at the paper's maps)."""

MIN_FFT_KERNEL = 5
"""``auto`` uses the FFT for kernels at least this wide (for 3 x 3 kernels the transforms cost more than
they save)."""

MIN_FFT_CELLS = 10_000
"""``auto`` uses the FFT for inputs of at least this many cells (batch x height x width, e.g. one 100 x 100
map): on fewer, the weight's transform (redone at each call) and the tiles' padding cost more than the
direct convolution's products (``benchmarks/bench_decoder.py --map N`` measures both)."""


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


def choose_tile(batch: int, height: int, width: int, k: int) -> int:
    """The tile side of :data:`TILES` with the least work: bins x (tiles + :data:`WEIGHT_WORK_ROWS`). Larger
    tiles waste fewer overlapping cells but have more bins, each with its own kernel spectrum."""

    def work(tile: int) -> int:
        valid = tile - k + 1
        tiles = batch * _grid(height, valid) * _grid(width, valid)
        return tile * (tile // 2 + 1) * (tiles + WEIGHT_WORK_ROWS)

    return min((tile for tile in TILES if tile > k), key=work, default=2 * k)


def _chunks(channels: int) -> list[slice]:
    return [slice(i, min(i + CHUNK_CHANNELS, channels)) for i in range(0, channels, CHUNK_CHANNELS)]


def _block(real: Tensor, imag: Tensor) -> Tensor:
    """The real (bins, 2p, 2q) matrices of the complex (bins, p, q) A = real + i imag that multiply
    interleaved spectra: ``view_as_real(X) @ block = view_as_real(X @ A)`` for X (bins, n, p) complex, i.e.
    rows (2a, 2a + 1) and columns (2b, 2b + 1) hold [[Ar, Ai], [-Ai, Ar]]."""
    bins, p, q = real.shape
    out = real.new_empty(bins, p, 2, q, 2)
    out[:, :, 0, :, 0] = real
    out[:, :, 1, :, 1] = real
    out[:, :, 0, :, 1] = imag
    torch.neg(imag, out=out[:, :, 1, :, 0])
    return out.view(bins, 2 * p, 2 * q)


@dataclass(frozen=True)
class _Tiling:
    """How a (B, C, H, W) map is cut into tiles for a k x k kernel; ``cos`` / ``sin``: the DFT basis between
    the kernel's lags and the bins ((bins, k * k) each).

    Tiles are laid out bins-first and channels-last, (tile, tile, B, ty, tx, C), and their spectra
    (tile, half, B, ty, tx, C) complex, contiguous: per bin one (B * ty * tx, C) matrix, so that the
    transforms write straight into the layout the products read, with no permuting copies between them."""

    batch: int
    height: int
    width: int
    k: int
    tile: int
    cos: Tensor
    sin: Tensor

    @classmethod
    def of(cls, x: Tensor, k: int, tile: int) -> _Tiling:
        """The tiling of (B, C, H, W) maps shaped like ``x``, its DFT basis on ``x``'s device and dtype."""
        lags = torch.arange(k, dtype=torch.float64)
        rows = torch.arange(tile, dtype=torch.float64)
        cols = torch.arange(tile // 2 + 1, dtype=torch.float64)
        phase = torch.outer(rows, lags)[:, None, :, None] + torch.outer(cols, lags)[None, :, None, :]
        phase = (2 * torch.pi / tile) * phase.reshape(-1, k * k)  # bins, k * k
        cos, sin = phase.cos().to(x.device, x.dtype), phase.sin().to(x.device, x.dtype)
        return cls(x.shape[0], x.shape[2], x.shape[3], k, tile, cos, sin)

    @property
    def valid(self) -> int:
        """Output cells a tile side."""
        return self.tile - self.k + 1

    @property
    def grid(self) -> tuple[int, int]:
        """(ty, tx) tiles."""
        return _grid(self.height, self.valid), _grid(self.width, self.valid)

    @property
    def half(self) -> int:
        """Columns of a tile's half spectrum."""
        return self.tile // 2 + 1

    @property
    def rows(self) -> int:
        """Tiles of the batch, B * ty * tx: the rows of each bin's product."""
        return self.batch * self.grid[0] * self.grid[1]

    def input_tiles(self, x: Tensor) -> Tensor:
        """(B, C, H, W) -> the overlapping zero-padded input tiles (tile, tile, B, ty, tx, C) (a view of the
        padded map, channels last)."""
        (ty, tx), valid, pad = self.grid, self.valid, self.k // 2
        right, bottom = (
            tx * valid + self.k - 1 - self.width - pad,
            ty * valid + self.k - 1 - self.height - pad,
        )
        padded = F.pad(x.permute(0, 2, 3, 1), (0, 0, pad, right, pad, bottom))  # B, H', W', C
        tiles = padded.unfold(1, self.tile, valid).unfold(2, self.tile, valid)  # B, ty, tx, C, tile, tile
        return tiles.permute(4, 5, 0, 1, 2, 3)

    def output_tiles(self, y: Tensor) -> Tensor:
        """(B, C, H, W) -> the tiles' valid output regions (valid, valid, B, ty, tx, C) (a view of the
        zero-padded map, channels last)."""
        (ty, tx), valid = self.grid, self.valid
        padded = F.pad(y.permute(0, 2, 3, 1), (0, 0, 0, tx * valid - self.width, 0, ty * valid - self.height))
        return padded.reshape(self.batch, ty, valid, tx, valid, y.shape[1]).permute(2, 4, 0, 1, 3, 5)

    def spectra(self, tiles: Tensor) -> Tensor:
        """Half spectra of ``tiles`` (t, t', B, ty, tx, c), zero-padded to tile x tile, as interleaved real
        matrices: (bins, B * ty * tx, 2c), [real, imaginary] per channel."""
        shape = (self.tile, self.half, *tiles.shape[2:])
        out = tiles.new_empty(shape, dtype=tiles.dtype.to_complex())
        torch.fft.rfft2(tiles, s=(self.tile, self.tile), dim=(0, 1), out=out)
        return torch.view_as_real(out).view(self.tile * self.half, self.rows, 2 * tiles.shape[-1])

    def signals(self, rows: Tensor) -> Tensor:
        """Interleaved spectra (bins, B * ty * tx, 2c) -> their tile x tile signals (tile, tile, B, ty, tx,
        c)."""
        (ty, tx), c = self.grid, rows.shape[-1] // 2
        spectrum = torch.view_as_complex(rows.view(self.tile, self.half, self.batch, ty, tx, c, 2))
        return torch.fft.irfft2(spectrum, s=(self.tile, self.tile), dim=(0, 1))

    def weight_spectrum(self, weight: Tensor) -> tuple[Tensor, Tensor]:
        """weight (C_out, C_in, k, k) -> real and imaginary parts (bins, C_in, C_out) of conj(W), the kernel's
        conjugate spectrum at the bins (X * conj(W) is the cross-correlation's product): a matrix product
        with the DFT basis (k * k terms a bin), straight into the bins-first layout."""
        c_out, c_in = weight.shape[:2]
        lags = weight.permute(2, 3, 1, 0).reshape(self.k**2, c_in * c_out)
        return (self.cos @ lags).view(-1, c_in, c_out), (self.sin @ lags).view(-1, c_in, c_out)

    @functools.cached_property
    def inverse_basis(self) -> tuple[Tensor, Tensor]:
        """(k * k, bins) cosines and sines of the inverse DFT at the kernel's lags, with the half spectrum's
        weights: a bin stands for itself and its mirror, except in the columns 0 and tile / 2."""
        twice = torch.full((self.tile, self.half), 2.0, dtype=self.cos.dtype, device=self.cos.device)
        twice[:, 0] = 1.0
        if self.tile % 2 == 0:
            twice[:, -1] = 1.0
        scale = twice.reshape(-1, 1) / self.tile**2
        return (self.cos * scale).mT, (self.sin * scale).mT

    def kernel(self, real: Tensor, imag: Tensor) -> Tensor:
        """The first k x k lags of the real signals whose half spectra are real + i imag (bins, c_out, c_in):
        (c_out, c_in, k, k); the inverse DFT at only those lags, as a matrix product."""
        cos, sin = self.inverse_basis
        bins, c_out, c_in = real.shape
        lags = cos @ real.reshape(bins, -1) - sin @ imag.reshape(bins, -1)
        return lags.view(self.k, self.k, c_out, c_in).permute(2, 3, 0, 1)

    def outputs(self, rows: Tensor) -> Tensor:
        """The output spectra (bins, B * ty * tx, 2 C_out) -> the map (B, C_out, H, W), channels last."""
        (ty, tx), valid = self.grid, self.valid
        tiles = self.signals(rows)[:valid, :valid]  # valid, valid, B, ty, tx, C
        out = tiles.permute(2, 5, 3, 0, 4, 1).reshape(self.batch, tiles.shape[-1], ty * valid, tx * valid)
        return out[..., : self.height, : self.width].contiguous()

    def overlap_add(self, tiles: Tensor, out: Tensor) -> None:
        """Add the tile x tile signals (tile, tile, B, ty, tx, c) at their places in ``out`` (B, rows, cols,
        c) (at least ty * valid + tile rows, tx * valid + tile columns): neighbouring tiles overlap by
        k - 1 cells, so the tiles go in as blocks of valid x valid lags, each block one strided add."""
        (ty, tx), valid, tile = self.grid, self.valid, self.tile
        for u in range(0, tile, valid):
            for v in range(0, tile, valid):
                rows, cols = min(valid, tile - u), min(valid, tile - v)
                place = out[:, u : u + ty * valid, v : v + tx * valid].unflatten(1, (ty, valid))
                place = place.unflatten(3, (tx, valid))[:, :, :rows, :, :cols]  # B, ty, rows, tx, cols, c
                place.add_(tiles[u : u + rows, v : v + cols].permute(2, 3, 0, 4, 1, 5))


class _TiledFFTConv(torch.autograd.Function):
    """Forward and backward by tiles, :data:`CHUNK_CHANNELS` input channels at a time: only the output side's
    spectra (bins, tiles, 2 C_out) are held whole (the input's are transformed again for the weight
    gradient: keeping them would double the working memory to save one transform)."""

    @staticmethod
    def forward(ctx: FunctionCtx, x: Tensor, weight: Tensor, tile: int) -> Tensor:  # type: ignore[override]
        tiling = _Tiling.of(x, weight.shape[-1], tile)
        rows = x.new_zeros(tile * tiling.half, tiling.rows, 2 * weight.shape[0])
        for chunk in _chunks(x.shape[1]):  # sum over the input channels of X * conj(W)
            inputs = tiling.spectra(tiling.input_tiles(x[:, chunk]))  # bins, M, 2c
            rows.baddbmm_(inputs, _block(*tiling.weight_spectrum(weight[:, chunk])))
        del inputs
        ctx.save_for_backward(x, weight)
        ctx.tile = tile  # type: ignore[attr-defined]
        return tiling.outputs(rows)

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad: Tensor) -> tuple[Tensor, Tensor, None]:  # type: ignore[override]
        x, weight = ctx.saved_tensors  # type: ignore[attr-defined]
        b, c_in, h, w = x.shape
        tiling = _Tiling.of(x, weight.shape[-1], ctx.tile)  # type: ignore[attr-defined]
        (ty, tx), valid, k, c_out = tiling.grid, tiling.valid, tiling.k, weight.shape[0]
        grads = tiling.spectra(tiling.output_tiles(grad))  # bins, M, 2 C_out
        grad_w = weight.new_empty(weight.shape)
        grad_x = x.new_empty(b, h, w, c_in)  # channels last
        for chunk in _chunks(c_in):
            # weight gradient: the tiles' sum of conj(G) X, whose first k x k lags are the kernel's
            inputs = tiling.spectra(tiling.input_tiles(x[:, chunk]))  # bins, M, 2c
            c = inputs.shape[-1] // 2
            products = torch.bmm(grads.mT, inputs).view(-1, c_out, 2, c, 2)  # [[GrXr, GrXi], [GiXr, GiXi]]
            real = products[:, :, 0, :, 0] + products[:, :, 1, :, 1]
            imag = products[:, :, 0, :, 1] - products[:, :, 1, :, 0]
            grad_w[:, chunk] = tiling.kernel(real, imag)
            # input gradient: G * W per bin (the adjoint of X * conj(W)); the tiles' tile x tile results
            # overlap by k - 1 cells and are summed (overlap-add)
            real, imag = tiling.weight_spectrum(weight[:, chunk])
            rows = torch.bmm(grads, _block(real.mT, imag.mT.neg()))  # bins, M, 2c
            summed = x.new_zeros(b, ty * valid + tiling.tile, tx * valid + tiling.tile, c)
            tiling.overlap_add(tiling.signals(rows), summed)
            grad_x[..., chunk] = summed[:, k // 2 : k // 2 + h, k // 2 : k // 2 + w]
        return grad_x.permute(0, 3, 1, 2), grad_w, None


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


class _DFTBases(NamedTuple):
    """The real matrices of :func:`dft_conv2d`'s transforms for ``tile`` x ``tile`` tiles (``half`` = tile //
    2 + 1 columns of a half spectrum, ``valid`` outputs a side): angles 2 pi a b / tile."""

    columns_cos: Tensor
    """(half, tile): the forward DFT of a tile's columns (real input), cosines."""
    columns_sin: Tensor
    """(half, tile): its sines."""
    rows_cos: Tensor
    """(tile, tile): the forward DFT of the rows, cosines."""
    rows_sin: Tensor
    """(tile, tile): its sines."""
    back_cos: Tensor
    """(valid, tile): the inverse DFT of the rows at the valid outputs, cosines."""
    back_sin: Tensor
    """(valid, tile): its sines."""
    out_cos: Tensor
    """(valid, half): the inverse DFT of the half spectrum's columns at the valid outputs (real output),
    cosines, weighted as the bins stand for their mirrors and scaled by 1 / tile^2."""
    out_sin: Tensor
    """(valid, half): its sines, weighted alike."""

    @classmethod
    def of(cls, tile: int, valid: int, like: Tensor) -> _DFTBases:
        """The bases in ``like``'s dtype and device (computed in float64)."""
        step = 2 * torch.pi / tile
        n = torch.arange(tile, dtype=torch.float64)
        q = torch.arange(tile // 2 + 1, dtype=torch.float64)
        i = torch.arange(valid, dtype=torch.float64)
        weights = torch.full_like(q, 2.0)
        weights[0] = 1.0
        if tile % 2 == 0:
            weights[-1] = 1.0
        columns, rows, back = step * torch.outer(q, n), step * torch.outer(n, n), step * torch.outer(i, n)
        out = step * torch.outer(i, q)
        scale = weights / tile**2
        bases = (columns.cos(), columns.sin(), rows.cos(), rows.sin(), back.cos(), back.sin())
        bases += (scale * out.cos(), scale * out.sin())
        return cls(*(basis.to(like.device, like.dtype) for basis in bases))


def _tiles(x: Tensor, tile: int, valid: int, dim: int) -> Tensor:
    """Cut dimension ``dim`` of ``x`` (size (n + 1) * valid) into n overlapping tiles of ``tile`` cells
    starting every ``valid``: (..., (n + 1) * valid, ...) -> (..., n, tile, ...), by reshapes and one
    concatenation (no ``unfold``, which the exporters do not all take with dynamic sizes)."""
    n = x.shape[dim] // valid - 1
    blocks = x.narrow(dim, 0, n * valid).unflatten(dim, (n, valid))
    halo = x.narrow(dim, valid, n * valid).unflatten(dim, (n, valid)).narrow(dim + 1, 0, tile - valid)
    return torch.cat([blocks, halo], dim=dim + 1)


def dft_conv2d(x: Tensor, weight: Tensor, bias: Tensor | None = None, tile: int = DFT_TILE) -> Tensor:
    """:func:`fft_conv2d`'s convolution (overlap-save tiles, one product per frequency bin) with the
    transforms as real matrix products and no complex tensors: what ``torch.export`` and ONNX take, with
    dynamic map sizes. For inference graphs (the exported decoder); training uses :func:`fft_conv2d`.

    Args:
        x: (B, C_in, H, W) float.
        weight: (C_out, C_in, k, k), k odd, ``tile`` >= 2 k - 2.
        bias: optional (C_out,).
        tile: side of the transformed tiles (cells).

    Returns:
        (B, C_out, H, W), ``F.conv2d(x, weight, bias, padding=k // 2)`` up to float rounding.
    """
    c_out, c_in, k = weight.shape[0], weight.shape[1], weight.shape[-1]
    valid, half, pad = tile - k + 1, tile // 2 + 1, k // 2
    if valid < k - 1:
        raise ValueError(f"tile ({tile}) must be at least 2 k - 2 = {2 * k - 2} for a {k} x {k} kernel")
    batch, height, width = x.shape[0], x.shape[2], x.shape[3]
    ty, tx = (height + valid - 1) // valid, (width + valid - 1) // valid
    basis = _DFTBases.of(tile, valid, x)
    # the zero-padded map's tiles, bins-first and channels-last: (tile, tile, R, C), R = ty * tx * B rows
    # (the map goes channels-last first: the tiles' permutation then moves whole channel vectors)
    padded = F.pad(
        x.permute(0, 2, 3, 1),
        (0, 0, pad, (tx + 1) * valid - width - pad, pad, (ty + 1) * valid - height - pad),
    )
    tiles = _tiles(_tiles(padded, tile, valid, 1), tile, valid, 3)  # B, ty, tile, tx, tile, C
    tiles = tiles.permute(2, 4, 1, 3, 0, 5).reshape(tile, tile, -1)  # m, n, R * C
    # forward DFT of the columns n (real input), then of the rows m: half spectra (tile * half, R, C)
    a_cos, a_sin = basis.columns_cos @ tiles, basis.columns_sin @ tiles  # m, half, R * C
    a_cos, a_sin = a_cos.reshape(tile, -1), a_sin.reshape(tile, -1)
    real = (basis.rows_cos @ a_cos - basis.rows_sin @ a_sin).view(tile * half, -1, c_in)
    imag = -(basis.rows_cos @ a_sin + basis.rows_sin @ a_cos).view(tile * half, -1, c_in)
    # per bin X * conj(W), the cross-correlation's product: conj(W)'s real and imaginary parts (bins, C_in,
    # C_out), as the FFT convolution computes them
    w_cos, w_sin = _Tiling.of(x, k, tile).weight_spectrum(weight)
    out_real = (torch.bmm(real, w_cos) - torch.bmm(imag, w_sin)).view(tile, -1)  # p, half * R * C_out
    out_imag = (torch.bmm(real, w_sin) + torch.bmm(imag, w_cos)).view(tile, -1)
    # inverse DFT at the valid outputs: rows p (complex), then the half spectrum's columns q (real output)
    back_real = (basis.back_cos @ out_real - basis.back_sin @ out_imag).view(valid, half, -1)
    back_imag = (basis.back_cos @ out_imag + basis.back_sin @ out_real).view(valid, half, -1)
    signal = basis.out_cos @ back_real - basis.out_sin @ back_imag  # i, j, R * C_out
    out = signal.view(valid, valid, ty, tx, batch, c_out).permute(4, 2, 0, 3, 1, 5)  # channels last
    out = out.reshape(batch, ty * valid, tx * valid, c_out)[:, :height, :width].permute(0, 3, 1, 2)
    return out if bias is None else out + bias.view(1, -1, 1, 1)


class FFTConv2d(nn.Conv2d):
    """``nn.Conv2d`` (same parameters and state-dict keys) that runs 'same'-padded stride-1 convolutions
    with large kernels by tiled FFT (:func:`fft_conv2d`) where that is faster.

    Args:
        algorithm: ``auto`` (default): the FFT for float32 inputs on the CPU when the kernel is at least
            :data:`MIN_FFT_KERNEL` wide and the input has at least :data:`MIN_FFT_CELLS` cells; the direct
            convolution on smaller inputs, under autocast (its bf16 products are about as fast as the
            float32 FFT, and faster with native bf16 GEMMs) and on GPUs, whose libraries pick their own
            algorithm (cuDNN's include FFT tiling). ``fft``: always the FFT (in float32 under autocast).
            ``dft``: the same tiles with the transforms as real matrix products (:func:`dft_conv2d`, what
            ``torch.export`` and ONNX take: the exported decoder's). ``direct``: always ``nn.Conv2d``'s
            convolution (the published code's).
        The other arguments are ``nn.Conv2d``'s; ``fft`` and ``dft`` need stride 1, dilation 1, groups 1, an
        odd square kernel, padding k // 2 and zero padding.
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
        if algorithm in ("fft", "dft") and not fits:
            raise ValueError(
                f"algorithm={algorithm!r} needs stride 1, dilation 1, groups 1, an odd square kernel, "
                f"padding k // 2 and zero padding; got kernel {self.kernel_size}, stride {self.stride}, "
                f"dilation {self.dilation}, groups {self.groups}, padding {self.padding}, "
                f"mode {self.padding_mode!r}"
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
            and x.ndim == 4
            and x.shape[0] * x.shape[2] * x.shape[3] >= MIN_FFT_CELLS
        )

    def forward(self, x: Tensor) -> Tensor:
        """(B, C_in, H, W) -> (B, C_out, H, W)."""
        if self.algorithm == "dft":
            return dft_conv2d(x, self.weight, self.bias)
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
