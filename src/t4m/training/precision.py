"""The GPU precision policy: Lightning's ``trainer.precision`` checked against the hardware, and TF32.

``bf16-mixed`` pays off only where bf16 matrix products are native (:func:`t4m.devices.bf16_supported`:
NVIDIA GPUs from Ampere on, CPUs with AVX512-BF16 or AMX). Elsewhere autocast still runs, emulated and slower
than float32, so training falls back to float32 and says so once: on the CPU when the trainer is built, on
CUDA in the training process at its first autocast (:class:`DeferredBf16Mixed`), so that the launching
process never initialises CUDA (Lightning's fork-based strategies, ``ddp_fork`` / ``ddp_notebook``, refuse
to start after that). ``bf16-true`` and ``16-true`` are refused: the memory keeps its map states in float32.
"""

from __future__ import annotations

import lightning as L
import torch
from lightning.fabric.connector import _convert_precision_to_unified_args
from lightning.pytorch.plugins.precision import MixedPrecision
from lightning.pytorch.utilities import rank_zero_warn

from t4m.devices import bf16_supported

MIXED_INSTEAD: dict[str, str] = {"bf16-true": "bf16-mixed", "16-true": "16-mixed"}
"""Refused half-precision values -> the mixed precision to use instead."""

OWN_PRECISION_STRATEGIES: tuple[str, ...] = ("fsdp", "deepspeed", "xla")
"""Strategies (by name prefix) that bring their own precision plugin; bf16 is left to them."""


def accelerator_device(accelerator: str) -> torch.device | None:
    """The device Lightning's ``accelerator`` trains on: CUDA for "gpu" / "cuda" ("auto" with a GPU), the
    CPU for "cpu" ("auto" without); None for the others (MPS, TPU, ...). Fork-safe: Lightning makes
    ``torch.cuda.is_available`` ask NVML, without initialising CUDA."""
    if accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available()):
        return torch.device("cuda")
    return torch.device("cpu") if accelerator in ("cpu", "auto") else None


def _fallback_warning(precision: str, device: str, name: str) -> None:
    hint = " (set trainer.precision=16-mixed for float16 mixed precision)" if device == "cuda" else ""
    rank_zero_warn(
        f"trainer.precision={precision}: this {name} has no native bfloat16 matrix products, so bf16 would "
        f"run emulated and slower; training in float32 (32-true) instead{hint}."
    )


class DeferredBf16Mixed(MixedPrecision):
    """``bf16-mixed`` on CUDA whose bf16 check runs at the first autocast, in the process that trains.

    Querying the GPU's compute capability initialises CUDA; done when the trainer is built, it would stop
    Lightning's fork-based strategies from starting. Here the launching process only builds the plugin; a
    GPU without native bf16 (before Ampere) gets one warning and trains with autocast off (float32).
    """

    def __init__(self) -> None:
        super().__init__("bf16-mixed", "cuda")
        self.native: bool | None = None

    def autocast_context_manager(self) -> torch.autocast:
        """bf16 autocast on CUDA, disabled where the GPU lacks native bf16 (decided once, on first use)."""
        if self.native is None:
            self.native = bf16_supported("cuda")
            if not self.native:
                _fallback_warning(self.precision, "cuda", torch.cuda.get_device_name())
        return torch.autocast("cuda", dtype=torch.bfloat16, cache_enabled=False, enabled=self.native)


def resolve_precision(
    precision: str | int, accelerator: str, strategy: str = "auto"
) -> str | int | DeferredBf16Mixed:
    """What the trainer gets for ``precision`` on ``accelerator``: the value itself, ``32-true`` where a
    CPU lacks native bf16 (one warning), or a :class:`DeferredBf16Mixed` plugin for bf16 on CUDA.

    Raises:
        ValueError: for ``bf16-true`` / ``16-true``, naming the mixed precision to use instead.
    """
    value = _convert_precision_to_unified_args(precision)
    if value in MIXED_INSTEAD:
        raise ValueError(
            f"trainer.precision={precision} is not supported (the memory keeps its map states in float32); "
            f"use trainer.precision={MIXED_INSTEAD[value]}"
        )
    device = accelerator_device(str(accelerator))
    if value != "bf16-mixed" or device is None or str(strategy).startswith(OWN_PRECISION_STRATEGIES):
        return precision
    if device.type == "cuda":
        return DeferredBf16Mixed()
    if bf16_supported(device):
        return precision
    _fallback_warning(str(precision), "cpu", "CPU")
    return "32-true"


class Float32MatmulPrecision(L.Callback):
    """``torch.set_float32_matmul_precision(value)`` in every training process whose device is CUDA ("high":
    TF32 for float32 matrix products; cuDNN convolutions take TF32 by default).

    Set at ``setup``, which runs in each process after the strategy has started it, so that processes
    ``ddp_spawn`` starts afresh get it too; CPU runs keep IEEE float32 products.
    """

    def __init__(self, value: str) -> None:
        self.value = value

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if trainer.strategy.root_device.type == "cuda":
            torch.set_float32_matmul_precision(self.value)


def trained_precision(trainer: L.Trainer) -> str:
    """The precision ``trainer`` really trains in: ``32-true`` where bf16 fell back to float32 (on CUDA
    decided at the first autocast, :class:`DeferredBf16Mixed`), else Lightning's ``trainer.precision``."""
    plugin = trainer.strategy.precision_plugin
    if isinstance(plugin, DeferredBf16Mixed) and plugin.native is False:
        return "32-true"
    return str(trainer.precision)


def deterministic_mode(value: bool | str | None, accelerator: str) -> bool | str | None:
    """Lightning's ``deterministic`` for ``accelerator``: ``True`` becomes ``"warn"`` on CUDA (one warning),
    where some kernels the model needs (bilinear upsampling's backward) have no deterministic version and
    would raise; ``"warn"`` keeps every other operation deterministic. Other values pass unchanged."""
    device = accelerator_device(str(accelerator))
    if value is True and device is not None and device.type == "cuda":
        rank_zero_warn(
            "trainer.deterministic=true on CUDA: the bilinear upsampling's backward has no deterministic "
            "CUDA kernel, so t4m-train uses deterministic='warn' (deterministic algorithms wherever they "
            "exist, a warning for the others)."
        )
        return "warn"
    return value
