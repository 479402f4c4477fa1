"""What a CUDA machine has to show before t4m trains on it: the memory scan against the CPU, DDP, speed.

On one CUDA device:

- ``scan``: the memory (``bam``) forward + backward on CUDA against the same on the CPU in float32: in
  float32 (IEEE products, TF32 off) to a relative error of :data:`FP32_TOLERANCE`, and under bf16 autocast
  (Lightning's ``bf16-mixed``, where the GPU has native bf16) to :data:`BF16_TOLERANCE`; output and
  gradients (features and every parameter), each as ``|cuda - cpu| / |cpu|`` (norms);
- ``ddp``: a 2-GPU DDP step (NCCL, ``find_unused_parameters=False``) of a MiT-B0 + BAM Trans4Map under bf16
  autocast where process 1's crop has no depth, so no observed cell: both processes must finish both steps
  with equal weights (skipped, with a note, on fewer than 2 GPUs);
- ``benchmarks``: ``bench_memory.py`` and ``bench_train_step.py`` (t4m against the published formulation):
  float32 with PyTorch's defaults (IEEE matrix products, TF32 cuDNN convolutions) and bf16-mixed in one run,
  TF32 matrix products (``TORCH_ALLOW_TF32_CUBLAS_OVERRIDE=1``, what ``trainer.float32_matmul_precision=high``
  gives) in another; ``--paper`` at the paper's size (T = 20), else T = 4 and fewer rounds.

Prints one JSON line (``ok``: every check passed). Without CUDA it says so in that line and exits 0.
Base install only (no test extras).

    python benchmarks/gpu_check.py              # about 10 minutes on one GPU
    python benchmarks/gpu_check.py --paper      # the benchmarks at paper size
    python benchmarks/gpu_check.py --no-benchmarks
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from _record import add_record_options, emit  # benchmarks/_record.py, beside this script
from torch.nn.parallel import DistributedDataParallel

from t4m.devices import bf16_supported
from t4m.models.memory import build_memory
from t4m.models.trans4map import build_trans4map
from t4m.training.tasks.losses import observed_cross_entropy

HERE = Path(__file__).resolve().parent
FP32_TOLERANCE = 1e-4
"""Largest relative error of the CUDA float32 scan against the CPU's (summation order only)."""
BF16_TOLERANCE = 5e-2
"""Largest relative error of the CUDA bf16-autocast scan against the CPU's float32 (8-bit mantissas)."""
SCAN = {"batch": 2, "frames": 4, "channels": 64, "features": (30, 40), "image": (120, 160), "map": (60, 60)}
"""The scan check's size: features (B, T, C, h, w) of (H, W) images into an (Hm, Wm) map."""
KEPT_FIGURES = ("seconds", "speedup", "ratio", "peak_mib")
"""The benchmark figures the JSON line keeps (names containing one of these)."""


def scan_inputs(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """CPU features (B, T, C, h, w) and indices (B, T, Hm * Wm), a quarter of the cells observed per frame."""
    g = torch.Generator().manual_seed(seed)
    b, t, c, (h, w), (H, W), (mh, mw) = (
        SCAN[k] for k in ("batch", "frames", "channels", "features", "image", "map")
    )
    features = torch.randn(b, t, c, h, w, generator=g)
    pixels = torch.randint(0, H * W, (b, t, mh * mw), generator=g)
    seen = torch.rand(b, t, mh * mw, generator=g) < 0.25
    return features, torch.where(seen, pixels, -1)


def run_scan(device: torch.device, bf16: bool) -> list[torch.Tensor]:
    """Output and gradients (features, parameters) of the memory's forward + backward, float32 on the CPU."""
    features, indices = scan_inputs()
    torch.manual_seed(0)
    memory = build_memory("bam", in_channels=SCAN["channels"]).to(device)
    features = features.to(device).requires_grad_(True)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
        out = memory(features, indices.to(device), SCAN["image"], SCAN["map"])
    grads = torch.autograd.grad(out.float().square().mean(), [features, *memory.parameters()])
    return [x.detach().float().cpu() for x in (out, *grads)]


def relative_error(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    """The largest ``|a - b| / |b|`` (norms) over matching tensors."""
    return max(float((x - y).norm() / y.norm().clamp_min(1e-30)) for x, y in zip(a, b, strict=True))


def check_scan(device: torch.device) -> dict[str, object]:
    """The memory on ``device`` in float32 and bf16 autocast against the CPU's float32."""
    reference = run_scan(torch.device("cpu"), bf16=False)
    torch.backends.cudnn.allow_tf32 = False  # IEEE float32 convolutions too (matrix products are by default)
    try:
        fp32 = relative_error(run_scan(device, bf16=False), reference)
    finally:
        torch.backends.cudnn.allow_tf32 = True  # PyTorch's default
    result: dict[str, object] = {"fp32_error": fp32, "fp32_ok": fp32 <= FP32_TOLERANCE}
    if bf16_supported(device):
        bf16 = relative_error(run_scan(device, bf16=True), reference)
        result.update(bf16_error=bf16, bf16_ok=bf16 <= BF16_TOLERANCE)
    else:
        result["bf16_skipped"] = "this GPU has no native bf16"
    return result


def _ddp_worker(rank: int, port: int, out: str) -> None:
    """Two steps of one DDP process; process 1 sees no depth (no observed cell). Saves its weights."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("nccl", rank=rank, world_size=2)
    device = torch.device("cuda", rank)
    torch.cuda.set_device(device)
    torch.manual_seed(0)
    net = build_trans4map("mit_b0", "bam", map_size=(50, 50), resolution=0.05).to(device)
    model = DistributedDataParallel(net, device_ids=[rank], find_unused_parameters=False)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    g = torch.Generator().manual_seed(rank)
    batch, steps, height, width = 1, 2, 96, 128
    pose = torch.eye(4).repeat(batch, steps, 1, 1)
    pose[..., 1, 3] = 1.25
    inputs = {
        "rgb": torch.randint(0, 256, (batch, steps, 3, height, width), generator=g, dtype=torch.uint8),
        "depth": (1 + torch.rand(batch, steps, height, width, generator=g)) * (rank == 0),
        "pose": pose,
        "intrinsics": torch.tensor([[64.0, 0, 64], [0, 64.0, 48], [0, 0, 1]]),
        "world_shift": torch.tensor([[-1.25, 0.0, 0.0]]),  # cell (0, 0); the frames look down +Z
    }
    inputs = {k: v.to(device) for k, v in inputs.items()}
    target = torch.randint(0, 13, (batch, 50, 50), generator=g).to(device)
    for _ in range(2):
        optimizer.zero_grad()
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=bf16_supported(device)):
            out = model(**inputs)
        observed_cross_entropy(out.logits.float(), target, out.observed).backward()
        optimizer.step()
    torch.save([p.detach().cpu() for p in model.parameters()], Path(out) / f"rank{rank}.pt")
    dist.destroy_process_group()


def check_ddp(folder: Path) -> dict[str, object]:
    """The 2-GPU DDP step with an all-unobserved crop on process 1 (needs 2 GPUs)."""
    count = torch.cuda.device_count()
    if count < 2:
        return {"skipped": f"needs 2 GPUs, this machine has {count}"}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(port, str(folder)), nprocs=2, join=True)
    weights = [torch.load(folder / f"rank{r}.pt") for r in (0, 1)]
    in_step = all(torch.equal(a, b) for a, b in zip(*weights, strict=True))
    return {"in_step": in_step, "ok": in_step}


def run_benchmark(script: str, options: list[str], env: dict[str, str] | None = None) -> dict[str, object]:
    """``benchmarks/<script> options``'s figures (its JSON line's kept keys), or the error it ended with."""
    cmd = [sys.executable, str(HERE / script), *options]
    proc = subprocess.run(
        cmd, env={**os.environ, **(env or {})}, capture_output=True, text=True, timeout=3600
    )
    if proc.returncode != 0:
        return {
            "error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"rc {proc.returncode}"
        }
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    return {
        k: v for k, v in line.items() if any(key in k for key in KEPT_FIGURES) and not isinstance(v, dict)
    }


def run_benchmarks(paper: bool) -> dict[str, object]:
    """Both benchmarks in float32 + bf16-mixed, then with TF32 matrix products."""
    sizes = {
        "bench_memory.py": [] if paper else ["--quick", "--repeats", "2"],
        "bench_train_step.py": [] if paper else ["--frames", "4", "--repeats", "2"],
    }
    tf32 = {"TORCH_ALLOW_TF32_CUBLAS_OVERRIDE": "1"}
    out: dict[str, object] = {}
    for script, options in sizes.items():
        name = script.removesuffix(".py")
        out[f"{name}_fp32_bf16"] = run_benchmark(script, options)
        out[f"{name}_tf32"] = run_benchmark(script, [*options, "--no-bf16"], tf32)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--paper", action="store_true", help="the benchmarks at paper size (T = 20)")
    parser.add_argument(
        "--benchmarks", action=argparse.BooleanOptionalAction, default=True, help="run the two benchmarks"
    )
    add_record_options(parser)
    args = parser.parse_args()
    if not torch.cuda.is_available():
        emit(
            "gpu_check", {"cuda": False, "ok": None, "note_no_cuda": "no CUDA device: nothing to check"}, args
        )
        return
    device = torch.device("cuda")
    figures: dict[str, object] = {
        "cuda": True,
        "device_name": torch.cuda.get_device_name(device),
        "gpus": torch.cuda.device_count(),
        "bf16_native": bf16_supported(device),
        "scan": check_scan(device),
    }
    with tempfile.TemporaryDirectory() as folder:
        figures["ddp"] = check_ddp(Path(folder))
    if args.benchmarks:
        figures["benchmarks"] = run_benchmarks(args.paper)
    passed = [v for part in (figures["scan"], figures["ddp"]) for k, v in part.items() if k.endswith("ok")]
    errors = [k for k, v in figures.get("benchmarks", {}).items() if "error" in v]
    figures["ok"] = all(passed) and not errors
    emit("gpu_check", figures, args)


if __name__ == "__main__":
    main()
