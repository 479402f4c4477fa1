"""The published Trans4Map memory update, step by step: what t4m's fast path is measured against.

``published_memory(memory, features, proj_indices, masks_inliers, map_size)`` does what the published
``Trans4map.memory_update`` does, with the parameters of any registered memory: zero states of
(B * Hm * Wm, H); at every step t the forward directions read frame t and the backward ones frame T - 1 - t,
each one

1. upsamples the frame's (B, C, h, w) features to the image size (bilinear, ``align_corners=True``),
2. keeps the inlier pixels (``masks_inliers``; the inliers of all batch items, in order),
3. gathers the winners of the observed cells (``proj_indices``: ranks among the frame's inliers, offset by
   the inliers of the previous batch items),
4. calls the cell modules (the rule's step: ``nn.GRUCell``, ``nn.LSTMCell``, ``nn.Linear``, a ``cell``
   memory's cell) on the observed rows only,
5. writes the rows back into the state (boolean-mask assignment);

then the directions' memories are concatenated (forward first) and the memory's head applied (BAM: the 1x1
``fuse`` convolution). Autograd records every step as in the published code (the upsampled maps, the
gathers, the in-place writes). The result equals ``memory(features, pixels, image_size, map_size)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from t4m.models.memory.base import AllocentricMemory, check_indices_shape


def published_memory(
    memory: AllocentricMemory,
    features: Tensor,
    proj_indices: Tensor,
    masks_inliers: Tensor,
    map_size: tuple[int, int],
) -> Tensor:
    """The published memory update with ``memory``'s parameters.

    Args:
        memory: a registered memory.
        features: (B, T, C, h, w) egocentric features.
        proj_indices: (B, T, Hm * Wm) long rank of each cell's winning pixel among the frame's inliers
            (row-major), -1 where the frame does not see the cell (the published maxH layout;
            :func:`t4m.compat.maxh.pixels_to_published_indices` converts flat pixel indices).
        masks_inliers: (B, T, H, W) bool inlier pixels of the images.
        map_size: (Hm, Wm) in cells.

    Returns:
        (B, out_channels, Hm, Wm) memory after the head.
    """
    check_indices_shape(proj_indices, map_size)
    if masks_inliers.dtype != torch.bool or masks_inliers.shape[:2] != proj_indices.shape[:2]:
        raise ValueError(
            f"masks_inliers must be a bool (B, T, H, W) tensor matching proj_indices (B, T) = "
            f"{tuple(proj_indices.shape[:2])}, got {masks_inliers.dtype} {tuple(masks_inliers.shape)}"
        )
    features = features.to(torch.promote_types(features.dtype, torch.float32))  # the published .float()
    batch, steps = features.shape[:2]
    image_size = tuple(masks_inliers.shape[-2:])
    directions = memory.directions()
    states = [
        [
            features.new_zeros(batch * proj_indices.shape[2], d.rule.hidden_size)
            for _ in range(d.rule.num_states)
        ]
        for d in directions
    ]
    for t in range(steps):
        for direction, state in zip(directions, states, strict=True):
            frame = steps - 1 - t if direction.reverse else t
            index = proj_indices[:, frame]
            observed = index >= 0
            if not observed.any():
                continue
            inliers = masks_inliers[:, frame]
            counts = inliers.flatten(1).sum(1)
            offsets = (counts.cumsum(0) - counts)[:, None]  # inliers of the previous batch items
            upsampled = F.interpolate(
                features[:, frame], size=image_size, mode="bilinear", align_corners=True
            )
            feature = upsampled.permute(0, 2, 3, 1)[inliers]  # (inliers of all items, C)
            x = feature[(index + offsets)[observed]]
            mask = observed.view(-1)
            new = direction.rule.step(x, [s[mask] for s in state])
            for s, rows in zip(state, new, strict=True):
                s[mask] = rows
    outputs = [d.rule.output(tuple(s)) for d, s in zip(directions, states, strict=True)]
    both = torch.cat(outputs, dim=1).view(batch, *map_size, -1).permute(0, 3, 1, 2)
    return memory.head(both)
