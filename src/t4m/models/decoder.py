"""The map decoder: allocentric memory (B, 256, Hm, Wm) -> per-cell class logits (B, 13, Hm, Wm)."""

from __future__ import annotations

from torch import Tensor, nn

from t4m.constants import HIDDEN_SIZE, NUM_CLASSES
from t4m.models.fft_conv import Algorithm, FFTConv2d


def conv_bn_relu(
    in_channels: int, out_channels: int, kernel_size: int, algorithm: Algorithm = "auto"
) -> list[nn.Module]:
    """Bias-free 'same'-padded convolution (:class:`~t4m.models.fft_conv.FFTConv2d` with ``algorithm``),
    BatchNorm and ReLU (three modules)."""
    return [
        FFTConv2d(
            in_channels, out_channels, kernel_size, padding=kernel_size // 2, bias=False, algorithm=algorithm
        ),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    ]


class MapDecoder(nn.Module):
    """SMNet/Trans4Map map decoder; keys ``layer.0..8`` and ``obj_layer.0..3`` as in published checkpoints.

    ``layer``: conv7x7 in->128, BN, ReLU; conv3x3 128->64, BN, ReLU; conv3x3 64->48, BN, ReLU.
    ``obj_layer``: conv3x3 48->48, BN, ReLU; conv1x1 48->num_classes with bias. Spatial size is preserved.

    The 7 x 7 convolution, the largest product of a CPU training step (49 x in_channels x 128
    multiply-adds per cell), runs by tiled FFT in float32 on the CPU (``conv_algorithm="auto"``: the same
    convolution to float rounding, about 12 times fewer operations; the direct one under autocast, in bf16,
    and on maps of fewer than ``MIN_FFT_CELLS`` cells, where the transforms cost more than they save);
    ``"direct"`` keeps ``nn.Conv2d``'s, as the published code.

    Args:
        in_channels: channels of the memory.
        num_classes: number of map labels.
        conv_algorithm: the convolutions' :class:`~t4m.models.fft_conv.FFTConv2d` algorithm
            (``auto`` | ``fft`` | ``direct``); ``auto`` uses the FFT only for kernels of 5 x 5 and more, on
            float32 CPU maps of at least ``MIN_FFT_CELLS`` cells.
    """

    def __init__(
        self,
        in_channels: int = HIDDEN_SIZE,
        num_classes: int = NUM_CLASSES,
        conv_algorithm: Algorithm = "auto",
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.num_classes = num_classes
        self.layer = nn.Sequential(
            *conv_bn_relu(in_channels, 128, 7, conv_algorithm),
            *conv_bn_relu(128, 64, 3, conv_algorithm),
            *conv_bn_relu(64, 48, 3, conv_algorithm),
        )
        self.obj_layer = nn.Sequential(
            *conv_bn_relu(48, 48, 3, conv_algorithm), nn.Conv2d(48, num_classes, 1, bias=True)
        )

    @property
    def receptive_radius(self) -> int:
        """Cells on each side of a cell whose memory its class scores read (the convolutions' half-widths
        summed): what a decode of part of the map must include around the cells it wants."""
        return sum(m.kernel_size[0] // 2 * m.dilation[0] for m in self.modules() if isinstance(m, nn.Conv2d))

    def forward(self, memory: Tensor) -> Tensor:
        """Decode the memory.

        Args:
            memory: (B, in_channels, Hm, Wm) allocentric memory.

        Returns:
            (B, num_classes, Hm, Wm) unnormalised class scores per cell.
        """
        if memory.ndim != 4 or memory.shape[1] != self.in_channels:
            raise ValueError(
                f"memory must be (B, {self.in_channels}, Hm, Wm), got shape {tuple(memory.shape)}"
            )
        return self.obj_layer(self.layer(memory))
