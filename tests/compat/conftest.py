"""Fixtures of the compat tests: no network, a tiny MiT-B0 Trans4Map and inputs for it."""

from __future__ import annotations

import socket

import pytest
import torch
from torch import nn

from t4m.models.trans4map import Trans4Map, build_trans4map

IMAGE = (32, 48)
MAP = (20, 20)
RESOLUTION = 0.05


@pytest.fixture(autouse=True)
def no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail any test that opens a network connection."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"network access attempted: {args[1:]}")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket.socket, "connect_ex", refuse)


def randomize(module: nn.Module, seed: int) -> nn.Module:
    """Random parameters and BatchNorm statistics, so that every tensor matters in comparisons."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for tensor in module.state_dict().values():
            if tensor.is_floating_point():
                tensor.copy_(0.2 * torch.randn(tensor.shape, generator=gen))
        for m in module.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_var.copy_(0.5 + torch.rand(m.running_var.shape, generator=gen))
    return module


def tiny_model(memory: str = "bam", seed: int = 0) -> Trans4Map:
    """A MiT-B0 Trans4Map for a 20 x 20 map, with random weights and statistics, in eval mode."""
    torch.manual_seed(seed)
    return randomize(build_trans4map("mit_b0", memory, map_size=MAP, resolution=RESOLUTION), seed).eval()


def tiny_inputs(batch: int = 1, steps: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    """rgb (B, T, 3, H, W) uint8 and precomputed winners (B, T, Hm * Wm); depth and pose are placeholders."""
    gen = torch.Generator().manual_seed(seed)
    height, width = IMAGE
    cells = MAP[0] * MAP[1]
    indices = torch.randint(0, height * width, (batch, steps, cells), generator=gen)
    indices[torch.rand(batch, steps, cells, generator=gen) < 0.4] = -1
    return {
        "rgb": torch.randint(0, 256, (batch, steps, 3, height, width), generator=gen, dtype=torch.uint8),
        "depth": torch.zeros(batch, steps, height, width),
        "pose": torch.eye(4).expand(batch, steps, 4, 4),
        "intrinsics": torch.eye(3),
        "world_shift": torch.zeros(batch, 3),
        "indices": indices,
    }


def run(model: nn.Module, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
    with torch.no_grad():
        return model(**inputs).logits
