"""A semantic segmentation network from any t4m backbone: the encoder and a per-pixel head at input size.

The same module serves the two 2D segmentation stages of the paper's two-stage baselines: the egocentric
segmenter of Seg. -> Proj. (frames in, per-pixel labels out) and the top-down network of Proj. -> Seg.
(projected RGB and height in, per-cell labels out). The backbone comes from the timm registry like every
other (``model/encoder``), so any backbone, RGB or RGB-D, pre-trained or not, segments.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from t4m.constants import NUM_CLASSES
from t4m.geometry import check_shape
from t4m.models.grad_strides import match_gradient_strides
from t4m.models.trans4map import FrameEncoder

__all__ = ["Segmenter"]


class Segmenter(FrameEncoder):
    """Encoder + per-pixel classifier: (B, T, 3, H, W) images -> (B, T, num_classes, H, W) logits.

    The encoder's features (64 channels at 1/4 of the image for the SegFormer-head encoders, 1/2 for
    RedNet) go through dropout and a 1x1 convolution to ``num_classes`` scores, bilinearly upsampled to the
    input size (the SegFormer recipe).

    Args:
        encoder: an egocentric encoder (:func:`t4m.models.encoder.build_encoder`); RGB-D encoders also take
            a depth-like map (see :meth:`forward`).
        num_classes: labels predicted per pixel.
        dropout: dropout probability before the classifier.
    """

    def __init__(self, encoder: nn.Module, num_classes: int = NUM_CLASSES, dropout: float = 0.1) -> None:
        super().__init__(encoder)
        self.num_classes = num_classes
        self.dropout = nn.Dropout2d(dropout)
        classifier = nn.Conv2d(int(encoder.out_channels), num_classes, kernel_size=1)
        self.classifier = match_gradient_strides(classifier)

    def forward(self, rgb: Tensor, depth: Tensor | None = None) -> Tensor:
        """Per-pixel class scores of a batch of image sequences.

        Args:
            rgb: (B, T, 3, H, W) uint8, or float in [0, 255].
            depth: (B, T, H, W) metres, for RGB-D encoders (frames: z-depth; top-down images: height above
                the floor), normalised as depth (:meth:`FrameEncoder.normalize_depth`).

        Returns:
            (B, T, num_classes, H, W) unnormalised scores.
        """
        sizes = check_shape(rgb, ("B", "T", 3, "H", "W"), "rgb", hint="a sequence of T RGB images per sample")
        features = self.encode(rgb, depth).flatten(0, 1)
        logits = self.classifier(self.dropout(features))
        logits = F.interpolate(logits, size=(sizes["H"], sizes["W"]), mode="bilinear", align_corners=False)
        return logits.view(sizes["B"], sizes["T"], self.num_classes, sizes["H"], sizes["W"])
