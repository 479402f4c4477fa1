"""Mixed precision where the device has it: Lightning's ``trainer.precision`` checked against the hardware.

``bf16-mixed`` pays off only where bf16 matrix products are native (:func:`t4m.devices.bf16_supported`:
NVIDIA GPUs from Ampere on, CPUs with AVX512-BF16 or AMX). Elsewhere autocast still runs, emulated and slower
than float32, so :func:`resolve_precision` falls back to ``32-true`` and says so once.
"""

from __future__ import annotations

import torch
from lightning.pytorch.utilities import rank_zero_warn

from t4m.devices import bf16_supported

BF16_PRECISIONS: tuple[str, ...] = ("bf16-mixed", "bf16-true", "bf16")
"""Lightning precision values that compute in bfloat16."""


def accelerator_device(accelerator: str) -> torch.device | None:
    """The device Lightning's ``accelerator`` trains on: CUDA for "gpu" / "cuda" ("auto" with a GPU), the
    CPU for "cpu" ("auto" without); None for the others (MPS, TPU, ...)."""
    if accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu") if accelerator in ("cpu", "auto") else None


def resolve_precision(precision: str | int, accelerator: str) -> str | int:
    """``precision`` for training on ``accelerator``; bf16 falls back to ``32-true`` (one warning) where a
    CPU or CUDA device lacks native bf16 (:func:`bf16_supported`). Other values are returned unchanged."""
    device = accelerator_device(str(accelerator))
    if str(precision) not in BF16_PRECISIONS or device is None or bf16_supported(device):
        return precision
    name = (
        torch.cuda.get_device_name(device) if device.type == "cuda" and torch.cuda.is_available() else "CPU"
    )
    hint = " (set trainer.precision=16-mixed for float16 mixed precision)" if device.type == "cuda" else ""
    rank_zero_warn(
        f"trainer.precision={precision}: this {name} has no native bfloat16 matrix products, so bf16 would "
        f"run emulated and slower; training in float32 (32-true) instead{hint}."
    )
    return "32-true"
