"""bf16 precision falls back to float32, with one warning, where the device has no native bf16."""

from __future__ import annotations

import pytest
import torch

from t4m.training import precision


def test_other_precisions_pass_through():
    assert precision.resolve_precision("32-true", "cpu") == "32-true"
    assert precision.resolve_precision("16-mixed", "gpu") == "16-mixed"
    assert precision.resolve_precision(64, "cpu") == 64


@pytest.mark.parametrize("value", ["bf16-mixed", "bf16-true"])
def test_bf16_kept_where_native(monkeypatch, value):
    monkeypatch.setattr(precision, "bf16_supported", lambda device: True)
    assert precision.resolve_precision(value, "cpu") == value


def test_bf16_falls_back_to_float32_with_a_warning(monkeypatch):
    monkeypatch.setattr(precision, "bf16_supported", lambda device: False)
    with pytest.warns(UserWarning, match="no native bfloat16"):
        assert precision.resolve_precision("bf16-mixed", "cpu") == "32-true"
    with pytest.warns(UserWarning, match="16-mixed"):  # on a GPU the warning points at float16
        assert precision.resolve_precision("bf16-mixed", "gpu") == "32-true"


def test_accelerator_devices():
    assert precision.accelerator_device("gpu") == torch.device("cuda")
    assert precision.accelerator_device("cpu") == torch.device("cpu")
    assert precision.accelerator_device("mps") is None
    assert precision.accelerator_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert precision.resolve_precision("bf16-mixed", "mps") == "bf16-mixed"  # left to Lightning
