"""What the hardware at hand runs natively (a leaf module: the models, training and benchmarks ask it)."""

from __future__ import annotations

import torch


def bf16_supported(device: torch.device | str) -> bool:
    """Whether ``device`` runs bfloat16 matrix products natively.

    CUDA: GPUs from Ampere on (compute capability 8.0). CPU: AVX512-BF16 or AMX with oneDNN, which then runs
    bf16 GEMMs and convolutions several times faster than float32. Elsewhere the CPU and older GPUs emulate
    bf16, slower than float32. Other device types (MPS, XPU, ...) are left to their autocast: True.
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported(including_emulation=False)
    if device.type == "cpu":
        native = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
        return torch.backends.mkldnn.is_available() and native
    return True
