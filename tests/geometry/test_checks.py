"""Input validation helpers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from t4m.geometry import (
    check_depth,
    check_dim_match,
    check_intrinsics,
    check_map_size,
    check_number,
    check_positive,
    check_shape,
)


def test_check_shape_returns_named_sizes() -> None:
    assert check_shape(torch.zeros(2, 3, 4, 4), ("B", "T", 4, 4), "pose") == {"B": 2, "T": 3}
    assert check_shape(torch.zeros(5, 6, 3), ("...", 3), "points") == {}
    with pytest.raises(ValueError, match=r"pose must have shape \(B, T, 4, 4\), got \(2, 4, 4\); fix it"):
        check_shape(torch.zeros(2, 4, 4), ("B", "T", 4, 4), "pose", hint="fix it")
    with pytest.raises(ValueError, match=r"got \(2, 3\)"):
        check_shape(torch.zeros(2, 3), ("N", "N"), "square")
    with pytest.raises(TypeError, match=r"x must be a torch\.Tensor, got list"):
        check_shape([1, 2], ("N",), "x")


def test_check_dim_match() -> None:
    check_dim_match("T", "pose", 3, "depth", 3)
    with pytest.raises(ValueError, match="T mismatch: pose has T=2 but depth has T=3"):
        check_dim_match("T", "pose", 2, "depth", 3)


def test_check_depth_counts_each_problem() -> None:
    check_depth(torch.tensor([0.0, 1.0, 9.5]))
    bad = torch.tensor([float("nan"), -1.0, -2.0, float("inf"), 1.0])
    with pytest.raises(ValueError, match="1 NaN, 1 infinite and 2 negative values") as info:
        check_depth(bad)
    assert "nan_to_num" in str(info.value) and "metres" in str(info.value)
    with pytest.raises(TypeError, match="floating-point"):
        check_depth(torch.ones(3, dtype=torch.long))


def test_check_intrinsics() -> None:
    assert check_intrinsics(torch.eye(3)).shape == (1, 3, 3)
    assert check_intrinsics(torch.eye(3).expand(2, 3, 3), batch_size=2).shape == (2, 3, 3)
    assert check_intrinsics(torch.eye(3)[None], batch_size=4).shape == (1, 3, 3)
    with pytest.raises(ValueError, match=r"intrinsics must have shape \(3, 3\), got \(4, 4\)"):
        check_intrinsics(torch.eye(4))
    with pytest.raises(ValueError, match=r"got \(1, 2, 3, 3\)"):
        check_intrinsics(torch.eye(3).expand(1, 2, 3, 3))
    with pytest.raises(ValueError, match="B mismatch: intrinsics has B=2 but depth has B=3"):
        check_intrinsics(torch.eye(3).expand(2, 3, 3), batch_size=3)
    with pytest.raises(ValueError, match="finite"):
        check_intrinsics(torch.full((3, 3), float("nan")))


def test_scalar_checks() -> None:
    assert check_map_size((4, 5)) == (4, 5)
    assert check_map_size(torch.Size([2, 3])) == (2, 3)
    assert check_map_size(np.array([2, 3]).tolist()) == (2, 3)
    for bad in ((0, 4), (4,), (4.0, 4), 4, (True, 2), (2, 3, 4)):
        with pytest.raises(ValueError, match="map_size must be two positive ints"):
            check_map_size(bad)
    assert check_positive(0.02, "resolution") == 0.02
    for bad in (0, -1.0, float("inf"), float("nan"), "0.02", True):
        with pytest.raises(ValueError, match="resolution must be a finite number > 0"):
            check_positive(bad, "resolution")
    assert check_number(float("inf"), "ceiling_margin") == float("inf")
    with pytest.raises(ValueError, match="ceiling_margin must be a real number"):
        check_number(float("nan"), "ceiling_margin")
