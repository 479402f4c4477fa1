"""RedNet (Jiang et al., 2018): the RGB-D encoder-decoder of SMNet's features (Cartillier et al., 2021).

- Encoder: two ResNet-50s (timm ``resnet50`` layers, torchvision-compatible names), RGB (``conv1``, ``bn1``,
  ``layer1`` .. ``layer4``) and depth (``conv1_d`` with one input channel, ``bn1_d``, ``layer1_d`` ..
  ``layer4_d``). After the stem and after every stage the depth features are added to the RGB ones
  (``fuse_s = rgb_s + depth_s``); the sum feeds the next RGB stage, the depth branch continues on its own.
- Decoder: transposed-convolution residual blocks ``deconv1`` .. ``deconv4`` (6, 4, 3, 3 blocks, each
  doubling the resolution) from the 1/32 fused map, with skip "agant" layers (1x1 conv, BN, ReLU) ``agant0``
  .. ``agant4`` adding the fused encoder maps, then ``final_conv`` (3 blocks at 64 channels): its output, the
  64-channel map at 1/2 resolution, is the feature SMNet stores on disk and projects to the map.
- Classifier (``num_classes`` > 0 only): ``final_deconv`` (to full resolution) and the deep-supervision
  convs ``out5_conv`` .. ``out2_conv``. They do not touch the features; SMNet's published RedNet has them
  with 13 classes (81.95 M parameters in all), t4m builds them only when asked (``num_classes=13``).

Input sizes: the decoder adds maps of the encoder at every scale, so inputs are padded (zeros, bottom and
right) to a multiple of 32 and the features cropped back to (ceil(H / 2), ceil(W / 2)).
"""

from __future__ import annotations

import math

import timm
import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["RedNet", "RedNetEncoder"]

_DECODER = ((256, 6), (128, 4), (64, 3), (64, 3))
"""(output channels, blocks) of deconv1 .. deconv4."""


def _conv3x3(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_planes, out_planes, kernel_size=3, stride=stride, padding=1, bias=False)


class TransBasicBlock(nn.Module):
    """Residual block of the decoder: (N, C_in, h, w) -> (N, C_out, s * h, s * w) for stride s in {1, 2}.

    conv3x3 + BN + ReLU, then a 3x3 conv (transposed with stride 2 when upsampling) + BN, plus the shortcut
    ``upsample`` (2x2 transposed conv or 1x1 conv + BN) where the shape changes, then ReLU.
    """

    def __init__(
        self, inplanes: int, planes: int, stride: int = 1, upsample: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.conv1 = _conv3x3(inplanes, inplanes)
        self.bn1 = nn.BatchNorm2d(inplanes)
        self.relu = nn.ReLU(inplace=True)
        if upsample is not None and stride != 1:
            self.conv2: nn.Module = nn.ConvTranspose2d(
                inplanes, planes, kernel_size=3, stride=stride, padding=1, output_padding=1, bias=False
            )
        else:
            self.conv2 = _conv3x3(inplanes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.upsample = upsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        residual = x if self.upsample is None else self.upsample(x)
        return self.relu(out + residual)


def _make_transpose(inplanes: int, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
    upsample = None
    if stride != 1:
        upsample = nn.Sequential(
            nn.ConvTranspose2d(inplanes, planes, kernel_size=2, stride=stride, bias=False),
            nn.BatchNorm2d(planes),
        )
    elif inplanes != planes:
        upsample = nn.Sequential(
            nn.Conv2d(inplanes, planes, kernel_size=1, bias=False), nn.BatchNorm2d(planes)
        )
    layers = [TransBasicBlock(inplanes, inplanes) for _ in range(1, blocks)]
    layers.append(TransBasicBlock(inplanes, planes, stride, upsample))
    return nn.Sequential(*layers)


def _agant(inplanes: int, planes: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(inplanes, planes, kernel_size=1, bias=False), nn.BatchNorm2d(planes), nn.ReLU(inplace=True)
    )


class RedNet(nn.Module):
    """RedNet with SMNet's interface: (rgb (N, 3, H, W), depth (N, 1, H, W)) -> features (N, 64, H/2, W/2).

    Args:
        num_classes: classes of the optional classifier convs (0: none, the features only).
        drop_path_rate: stochastic depth of both ResNet-50s (0 in the published model).

    ``forward`` expects H and W multiples of 32 (:class:`RedNetEncoder` pads); ``classify`` turns the features
    into (N, num_classes, H, W) scores.
    """

    def __init__(self, num_classes: int = 0, drop_path_rate: float = 0.0) -> None:
        super().__init__()
        for suffix, in_chans in (("", 3), ("_d", 1)):
            resnet = timm.create_model(
                "resnet50", pretrained=False, num_classes=0, in_chans=in_chans, drop_path_rate=drop_path_rate
            )
            self.add_module(f"conv1{suffix}", resnet.conv1)
            self.add_module(f"bn1{suffix}", resnet.bn1)
            for s in range(1, 5):
                self.add_module(f"layer{s}{suffix}", getattr(resnet, f"layer{s}"))
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        inplanes = 512  # agant4 maps the 2048-channel fuse4 to 512 before deconv1
        for i, (planes, blocks) in enumerate(_DECODER):
            self.add_module(f"deconv{i + 1}", _make_transpose(inplanes, planes, blocks, stride=2))
            inplanes = planes
        for i, (inp, out) in enumerate(((64, 64), (256, 64), (512, 128), (1024, 256), (2048, 512))):
            self.add_module(f"agant{i}", _agant(inp, out))
        self.final_conv = _make_transpose(64, 64, 3)
        self.num_classes = num_classes
        if num_classes > 0:
            self.final_deconv = nn.ConvTranspose2d(64, num_classes, kernel_size=2, stride=2, bias=True)
            for name, chs in (("out5_conv", 256), ("out4_conv", 128), ("out3_conv", 64), ("out2_conv", 64)):
                self.add_module(name, nn.Conv2d(chs, num_classes, kernel_size=1, bias=True))
        self._init_decoder()

    def _init_decoder(self) -> None:
        for name, m in self.named_modules():
            if name.startswith(("deconv", "agant", "final", "out")) and isinstance(
                m, nn.Conv2d | nn.ConvTranspose2d
            ):
                n = m.kernel_size[0] * m.kernel_size[1] * m.out_channels
                nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / n))

    def encode(self, rgb: torch.Tensor, depth: torch.Tensor) -> list[torch.Tensor]:
        """Fused maps fuse0 (N, 64, H/2, W/2), fuse1..fuse4 (N, 256 * 2^(s-1), H / 2^(s+1), W / 2^(s+1))."""
        x = self.relu(self.bn1(self.conv1(rgb)))
        d = self.relu(self.bn1_d(self.conv1_d(depth)))
        fused = [x + d]
        x, d = self.maxpool(fused[0]), self.maxpool(d)
        for s in range(1, 5):
            x = getattr(self, f"layer{s}")(x)
            d = getattr(self, f"layer{s}_d")(d)
            fused.append(x + d)
            x = fused[-1]
        return fused

    def decode(self, fused: list[torch.Tensor]) -> torch.Tensor:
        """Fused maps of :meth:`encode` -> last-layer features (N, 64, H/2, W/2)."""
        x = self.agant4(fused[4])
        for i in range(4):
            x = getattr(self, f"deconv{i + 1}")(x) + getattr(self, f"agant{3 - i}")(fused[3 - i])
        return self.final_conv(x)

    def classify(self, features: torch.Tensor) -> torch.Tensor:
        """Features (N, 64, H/2, W/2) -> scores (N, num_classes, H, W) (needs ``num_classes`` > 0)."""
        if self.num_classes == 0:
            raise ValueError("this RedNet has no classifier: build it with num_classes > 0")
        return self.final_deconv(features)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(rgb, depth))


class RedNetEncoder(nn.Module):
    """SMNet's egocentric encoder: RGB-D frames -> RedNet's 64-channel last-layer features at 1/2 resolution.

    Attributes:
        rednet: the :class:`RedNet`.
        modality: ``"rgbd"`` (RedNet always needs depth).

    Forward:
        images: (N, 3, H, W) ImageNet-normalised RGB.
        depth: (N, 1, H, W) or (N, H, W) normalised depth (depth / 10 m, then mean 0.213, std 0.285).
        returns: (N, 64, ceil(H / 2), ceil(W / 2)).
    """

    modality = "rgbd"
    out_channels = 64
    pad_multiple = 32

    def __init__(self, num_classes: int = 0, drop_path_rate: float = 0.0) -> None:
        super().__init__()
        self.rednet = RedNet(num_classes=num_classes, drop_path_rate=drop_path_rate)

    @property
    def head(self) -> nn.ModuleList:
        """RedNet's decoder (``deconv1..4``, ``agant0..4``, ``final_conv``), in the SegFormer head's role."""
        names = (*(f"deconv{i}" for i in range(1, 5)), *(f"agant{i}" for i in range(5)), "final_conv")
        return nn.ModuleList(getattr(self.rednet, name) for name in names)

    def forward(self, images: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (N, 3, H, W), got {tuple(images.shape)}")
        if depth is None:
            raise ValueError("RedNet is an RGB-D encoder: pass depth (N, 1, H, W) beside the images")
        if depth.ndim == 3:
            depth = depth[:, None]
        if depth.shape != (images.shape[0], 1, *images.shape[2:]):
            raise ValueError(
                f"depth must have shape (N, 1, H, W) = {(images.shape[0], 1, *images.shape[2:])}, "
                f"got {tuple(depth.shape)}"
            )
        h, w = images.shape[-2:]
        pad = (0, -w % self.pad_multiple, 0, -h % self.pad_multiple)
        features = self.rednet(F.pad(images, pad), F.pad(depth, pad))
        return features[..., : math.ceil(h / 2), : math.ceil(w / 2)]
