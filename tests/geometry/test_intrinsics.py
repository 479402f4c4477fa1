"""Pinhole intrinsics from a field of view (SMNet preset)."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.geometry import intrinsics_from_fov, smnet_intrinsics


def test_smnet_preset_480x640() -> None:
    k = smnet_intrinsics()
    assert k.shape == (3, 3)
    assert k[0, 0].item() == pytest.approx(320.0)
    assert k[1, 1].item() == pytest.approx(240.0 / math.tan(math.radians(33.75)))
    assert k[1, 1].item() == pytest.approx(359.185, abs=1e-3)
    assert k[0, 2].item() == 320.0 and k[1, 2].item() == 240.0
    assert k[2].tolist() == [0.0, 0.0, 1.0]
    assert k[0, 1].item() == 0.0 and k[1, 0].item() == 0.0


def test_fov_scales_with_image_size_and_honours_dtype() -> None:
    k = smnet_intrinsics(96, 128, dtype=torch.float64)
    assert k.dtype == torch.float64
    torch.testing.assert_close(k[:2], smnet_intrinsics(dtype=torch.float64)[:2] / 5.0)
    square = intrinsics_from_fov(10, 10, math.pi / 2)
    torch.testing.assert_close(square, torch.tensor([[5.0, 0, 5], [0, 5, 5], [0, 0, 1]]))


@pytest.mark.parametrize(
    ("args", "match"),
    [((480, 640, 67.5), "radians"), ((0, 640, 1.0), "height"), ((480, 64.0, 1.0), "width")],
)
def test_bad_arguments(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        intrinsics_from_fov(*args)
