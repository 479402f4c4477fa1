"""Encoder ``wrap=true`` for 360-degree panoramas: MiT-B0's features of a panorama rolled along the width by
a multiple of the deepest stride are the rolled features; without it the seam shows."""

from __future__ import annotations

import pickle

import pytest
import torch

from t4m.models.encoder import build_encoder

HEIGHT, WIDTH = 64, 128


def _encoders() -> tuple[torch.nn.Module, torch.nn.Module]:
    torch.manual_seed(0)
    plain = build_encoder("mit_b0", drop_path_rate=0.0).eval()
    wrapped = build_encoder("mit_b0", drop_path_rate=0.0, wrap=True).eval()
    wrapped.load_state_dict(plain.state_dict())  # the same parameters, keys unchanged by the wrap
    return plain, wrapped


@torch.no_grad()
def test_rolled_panorama_gives_rolled_features() -> None:
    plain, wrapped = _encoders()
    image = torch.randn(1, 3, HEIGHT, WIDTH, generator=torch.Generator().manual_seed(1))
    features = wrapped(image)
    assert features.shape == (1, 64, HEIGHT // 4, WIDTH // 4)
    for shift in (32, 64, 96):  # multiples of MiT's deepest stride (32 pixels): 8, 16, 24 feature columns
        rolled = wrapped(torch.roll(image, shift, dims=-1))
        torch.testing.assert_close(rolled, torch.roll(features, shift // 4, dims=-1), rtol=0, atol=1e-4)
    # zero padding sees the seam: the same roll moves the edge columns' features
    plain_features = plain(image)
    plain_rolled = plain(torch.roll(image, 64, dims=-1))
    seam = (plain_rolled - torch.roll(plain_features, 16, dims=-1)).abs().amax()
    assert float(seam) > 1e-2


def test_wrap_needs_a_width_multiple_of_the_deepest_stride_and_survives_pickling() -> None:
    _, wrapped = _encoders()
    with pytest.raises(ValueError, match="multiple of 32"):
        wrapped(torch.zeros(1, 3, 64, 100))
    copy = pickle.loads(pickle.dumps(wrapped))
    image = torch.randn(1, 3, 32, 64)
    with torch.no_grad():
        torch.testing.assert_close(copy(image), wrapped(image))
    with pytest.raises(ValueError, match="rednet cannot wrap"):
        build_encoder("rednet", modality="rgbd", wrap=True)
