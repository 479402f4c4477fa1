"""The benchmarks run on the base install alone (no pytest, no test suite) and report against published."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO
from tests.test_host_memory import GLIBC

TINY_STEP = ["--backbone", "mit_b0", "--frames", "2", "--height", "32", "--width", "48", "--map", "12"]
TINY_STEP += ["--resolution", "0.1", "--repeats", "1"]  # bench_train_step.py at test size


def run_benchmark(script: str, args: list[str], tmp_path: Path, env: dict[str, str] | None = None) -> dict:
    """Run a benchmark where ``import pytest`` fails (as after ``pip install -e .``), with ``env`` added to
    the environment; its JSON line."""
    blocker = tmp_path / "no_pytest"
    blocker.mkdir()
    (blocker / "pytest.py").write_text("raise ImportError('pytest is not installed')\n")
    path = os.pathsep.join(p for p in (str(blocker), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1", **(env or {})}
    cmd = [sys.executable, str(REPO / "benchmarks" / script), *args]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "failed" not in proc.stdout, proc.stdout[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_bench_memory_against_published(tmp_path: Path) -> None:
    args = ["--frames", "4", "--map", "12", "--repeats", "1", "--quick", "--bf16", "--warmup", "1"]  # T = 4
    result = run_benchmark("bench_memory.py", args, tmp_path)
    for key in (
        "published_seconds",
        "speedup_vs_published",
        "bf16_speedup_vs_published",
        "peak_memory_ratio",
    ):
        assert result[key] is not None and result[key] > 0, key
    assert result["logits_dtype"] == {
        "published": "float32",
        "fast": "float32",
        "checkpoint": "float32",
        "published_bf16": "bfloat16",
        "fast_bf16": "bfloat16",
    }
    kept = ["fast", "checkpoint", "fast_bf16"] if GLIBC else []  # as t4m-train runs
    assert result["modes_keeping_freed_memory"] == kept


def test_bench_memory_saved_gates_skip_the_recomputed_products(tmp_path: Path) -> None:
    args = ["--worker", "--mode", "fast", "--frames", "4", "--map", "12", "--warmup", "1", "--no-bf16"]
    (tmp_path / "none").mkdir()
    (tmp_path / "all").mkdir()
    recomputed = run_benchmark("bench_memory.py", args, tmp_path / "none")
    saved = run_benchmark("bench_memory.py", [*args, "--saved-gates-mib", "64"], tmp_path / "all")
    assert saved["flops"] < recomputed["flops"]  # the GEMMs of every step's gates run once, not twice


def test_bench_decoder_against_the_direct_convolution(tmp_path: Path) -> None:
    args = ["--map", "12", "--channels", "16", "--repeats", "1", "--warmup", "1", "--bf16"]
    result = run_benchmark("bench_decoder.py", args, tmp_path)
    assert set(result["seconds"]) == {"direct", "auto", "direct_bf16", "auto_bf16"}
    assert result["uses_fft"]["auto"] and not result["uses_fft"]["direct"]
    assert not result["uses_fft"]["auto_bf16"]  # bf16 products under autocast
    assert result["speedup"] > 0 and result["bf16_speedup"] > 0 and result["speedup_vs_bf16_direct"] > 0


def test_bench_train_step_against_published(tmp_path: Path) -> None:
    args = [*TINY_STEP, "--bf16", "--keep-freed-memory", "all"]
    result = run_benchmark("bench_train_step.py", args, tmp_path)
    kept = ["published", "t4m", "published_bf16", "t4m_bf16"] if GLIBC else []
    assert result["modes_keeping_freed_memory"] == kept
    assert result["speedup_vs_published"] > 0 and result["bf16_speedup_vs_published"] > 0
    assert result["logits_dtype"] == {
        "published": "float32",
        "t4m": "float32",
        "published_bf16": "bfloat16",
        "t4m_bf16": "bfloat16",
    }
    for phases in result["phases"].values():
        assert phases["encoder"] > 0 and phases["memory"] > 0 and phases["optimizer"] > 0


def test_bench_train_step_times_the_compiled_encoder_beside_t4m(tmp_path: Path) -> None:
    # TORCH_COMPILE_DISABLE: the mode and its report without minutes of compiling (the compiled encoder
    # itself: tests/models/test_encoder.py)
    args = [*TINY_STEP, "--no-bf16", "--compile"]
    result = run_benchmark("bench_train_step.py", args, tmp_path, env={"TORCH_COMPILE_DISABLE": "1"})
    assert set(result["first_step_seconds"]) == {"published", "t4m", "t4m_compiled"}
    assert result["compiled_seconds"] > 0 and result["compile_speedup"] > 0
    assert result["compiled_bf16_seconds"] is None and result["compile_bf16_speedup"] is None
