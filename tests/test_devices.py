"""Native bf16: a yes or no for the devices t4m trains on."""

from __future__ import annotations

import torch

from t4m.devices import bf16_supported


def test_bf16_supported_answers_for_every_device():
    assert isinstance(bf16_supported("cpu"), bool)
    assert bf16_supported("cuda") == (torch.cuda.is_available() and torch.cuda.is_bf16_supported(False))
    assert bf16_supported("meta")  # other device types are left to their autocast
