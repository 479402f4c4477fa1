"""The benchmarks run on the base install alone (no pytest, no test suite) and report against published."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO
from tests.test_host_memory import GLIBC

TINY_STEP = ["--backbone", "mit_b0", "--frames", "2", "--height", "32", "--width", "48", "--map", "12"]
TINY_STEP += ["--resolution", "0.1", "--repeats", "1"]  # bench_train_step.py at test size


def run_script(
    script: str, args: list[str], tmp_path: Path, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Run ``benchmarks/<script>`` where ``import pytest`` fails (as after ``pip install -e .``), with ``env``
    added to the environment, in ``tmp_path``; the finished process."""
    blocker = tmp_path / "no_pytest"
    blocker.mkdir(exist_ok=True)
    (blocker / "pytest.py").write_text("raise ImportError('pytest is not installed')\n")
    path = os.pathsep.join(p for p in (str(blocker), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1", **(env or {})}
    cmd = [sys.executable, str(REPO / "benchmarks" / script), *args]
    return subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)


def run_benchmark(script: str, args: list[str], tmp_path: Path, env: dict[str, str] | None = None) -> dict:
    """Run a benchmark as :func:`run_script` does; its JSON line."""
    proc = run_script(script, args, tmp_path, env)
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


def test_bench_projection_times_soft_against_max_height(tmp_path: Path) -> None:
    args = ["--quick", "--repeats", "1", "--modes", "maxh_projection", "soft_projection"]
    grid = run_benchmark("bench_projection.py", args, tmp_path)
    image = run_benchmark("bench_projection.py", [*args, "--pixels", "image"], tmp_path)
    assert grid["pixels"] == "features" and image["pixels"] == "image"
    assert grid["soft_projection_vs_maxh_projection"] > 0
    assert grid["entries"]["maxh_projection"] == image["entries"]["maxh_projection"]
    assert grid["entries"]["soft_projection"] < image["entries"]["soft_projection"]  # 16 x fewer pixels
    assert 0 < grid["saved_mib"]["soft_projection"] < image["saved_mib"]["soft_projection"]


def test_bench_online_times_step_and_map_in_torch_and_onnx_runtime(tmp_path: Path) -> None:
    args = ["--backbones", "mit_b0", "--memories", "gru", "--image", "32", "48", "--map", "20"]
    args += ["--latency-map", "20", "--frames", "1", "--warmup", "0", "--precisions", "fp32", "bf16"]
    result = run_benchmark("bench_online.py", args, tmp_path)
    assert set(result["results"]) == {
        "mit_b0/gru/fp32/torch",
        "mit_b0/gru/fp32/onnx",
        "mit_b0/gru/bf16/torch",
    }
    for figures in result["results"].values():
        assert (
            figures["step_fps"] > 0 and figures["map_seconds"] > 0 and figures["map_after_step_seconds"] > 0
        )
    torch_figures, onnx_figures = (
        result["results"]["mit_b0/gru/fp32/torch"],
        result["results"]["mit_b0/gru/fp32/onnx"],
    )
    assert torch_figures["memory_seconds"] >= 0 and torch_figures["map_after_grow_seconds"] > 0  # ms: 0 here
    assert not {"memory_seconds", "map_after_grow_seconds"} & set(onnx_figures)  # no memory() nor grow()
    assert result["image"] == [32, 48] and result["map"] == 20 and result["map_latency_cells"] == 20


def test_bench_online_times_a_bidirectional_map_per_window(tmp_path: Path) -> None:
    args = ["--backbones", "mit_b0", "--memories", "bam", "gru", "--image", "32", "48", "--map", "20"]
    args += ["--latency-map", "20", "--frames", "1", "--warmup", "0", "--precisions", "fp32"]
    args += ["--runtimes", "torch", "--windows", "3", "1"]
    result = run_benchmark("bench_online.py", args, tmp_path)
    assert set(result["results"]) == {
        "mit_b0/bam/fp32/torch",
        "mit_b0/bam/fp32/torch/window=1",
        "mit_b0/gru/fp32/torch",  # a causal memory reads no window
    }
    assert [result["results"][k]["window"] for k in sorted(result["results"])] == [3, 1, 20]
    assert result["windows"] == [3, 1]


def test_bench_refine_reports_both_terms(tmp_path: Path) -> None:
    args = ["--crops", "1", "--frames", "1", "--steps", "2", "--plane-weights", "10", "0"]
    result = run_benchmark("bench_refine.py", args, tmp_path)
    assert result["cases"] == 1 and set(result["results"]) == {"plane_weight=10", "plane_weight=0"}
    for figures in result["results"].values():
        assert figures["translation_cm_worst"] >= figures["translation_cm_median"] > 0
        assert 0 <= figures["within_2cm_1deg"] <= 1 and figures["seconds_each"] > 0


def test_bench_decoder_against_the_direct_convolution(tmp_path: Path) -> None:
    args = ["--map", "100", "--channels", "16", "--repeats", "1", "--warmup", "1", "--bf16"]  # MIN_FFT_CELLS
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


def test_the_json_line_records_machine_date_command_and_appends_to_the_record_file(tmp_path: Path) -> None:
    args = ["--map", "12", "--channels", "16", "--repeats", "1", "--warmup", "1", "--no-bf16"]
    records = tmp_path / "records.jsonl"
    records.write_text('{"earlier": "record"}\n')
    result = run_benchmark(
        "bench_decoder.py", [*args, "--record", str(records), "--note", "a busy hour"], tmp_path
    )
    assert result["benchmark"] == "bench_decoder"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", result["date"])
    assert set(result["machine"]) == {"cpu", "cores", "cpu_features", "torch", "gpu", "load_average"}
    assert result["machine"]["cpu"] and result["machine"]["cores"] >= 1
    # the command as it reruns the measurement: the thread setting it ran under, no recording options
    script = str(REPO / "benchmarks" / "bench_decoder.py")
    assert result["command"] == shlex.join(["OMP_NUM_THREADS=1", "python", script, *args])
    assert result["notes"] == "a busy hour"
    assert result["seconds"]["direct"] > 0  # the figures beside them
    lines = records.read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[1]) == result  # appended, the earlier record kept


def test_report_renders_each_benchmarks_records_newest_first(tmp_path: Path) -> None:
    machine = {"cpu": "Test CPU", "cores": 2, "cpu_features": ["avx2"], "torch": "2.0", "gpu": None}
    machine["load_average"] = 3.5
    records = [
        {"benchmark": "bench_decoder", "date": "2026-01-01", "machine": "an old VM", "command": "python a.py",
         "seconds": {"direct": 4.04, "auto": 1.44}, "speedup": 2.81, "bf16_speedup": None},
        {"benchmark": "bench_decoder", "date": "2026-02-01T10:00:00Z", "machine": machine,
         "command": "python a.py | tee log", "code": "abc1234", "notes": "shared machine", "speedup": 1.5},
        {"benchmark": "my_probe", "date": "2026-01-05", "machine": "a laptop", "command": "python p.py",
         "x": 1},
    ]  # fmt: skip
    results = tmp_path / "results.jsonl"
    results.write_text("".join(json.dumps(r) + "\n" for r in records))
    proc = run_script("report.py", ["--results", str(results), "--out", str(tmp_path / "out.md")], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = (tmp_path / "out.md").read_text()
    assert "## The map decoder: `bench_decoder.py`" in text
    assert "python benchmarks/bench_decoder.py --batch 2 --map 100" in text  # how to rerun it
    rows = [line for line in text.splitlines() if line.startswith("| 2026-")]
    assert rows == [
        "| 2026-02-01T10:00:00Z | Test CPU, 2 cores (avx2), torch 2.0; load average 3.5 as it ended "
        "| abc1234 | `python a.py \\| tee log` | speedup: 1.5 | shared machine |",
        "| 2026-01-01 | an old VM |  | `python a.py` | seconds.direct: 4.04<br>seconds.auto: 1.44<br>"
        "speedup: 2.81 |  |",
        "| 2026-01-05 | a laptop |  | `python p.py` | x: 1 |  |",
    ]  # newest first within a benchmark; a benchmark report.py does not describe comes last, under its name
    assert text.index("## my_probe") > text.index("## The map decoder")


def test_report_renders_a_table_figure_as_its_own_table(tmp_path: Path) -> None:
    rows = {"mit_b0/bam": {"step_fps": 3.1, "ran_in": "fp32"}, "mit_b0/gru": {"step_fps": 3.8, "cpu": True}}
    record = {"benchmark": "bench_online", "date": "2026-03-01T00:00:00Z", "machine": "a VM",
              "command": "python b.py", "code": "abc1234", "image": [480, 640], "results": rows}  # fmt: skip
    results = tmp_path / "results.jsonl"
    results.write_text(json.dumps(record) + "\n")
    proc = run_script("report.py", ["--results", str(results), "--out", "-"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    summary = (
        "| 2026-03-01T00:00:00Z | a VM | abc1234 | `python b.py` | image: 480, 640<br>results: 2 rows, below"
    )
    assert f"{summary} |  |" in lines  # the list of records names the table
    start = lines.index("2026-03-01T00:00:00Z (abc1234): `python b.py`")
    assert lines[start + 2 : start + 6] == [
        "| results | step_fps | ran_in | cpu |",
        "|---|---|---|---|",
        "| mit_b0/bam | 3.1 | fp32 |  |",
        "| mit_b0/gru | 3.8 |  | true |",
    ]  # a row per entry, a column per figure any row has; what a row lacks stays empty


def test_report_names_the_line_of_a_bad_record(tmp_path: Path) -> None:
    results = tmp_path / "results.jsonl"
    results.write_text('{"benchmark": "bench_bf1", "date": "2026-01-01", "command": "python b.py"}\n')
    proc = run_script("report.py", ["--results", str(results), "--out", "-"], tmp_path)
    assert proc.returncode != 0
    assert f"{results}:1: the record lacks ['machine']" in proc.stderr


def test_docs_benchmarks_is_generated_from_the_committed_records(tmp_path: Path) -> None:
    proc = run_script("report.py", ["--out", str(tmp_path / "benchmarks.md")], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    expected = (tmp_path / "benchmarks.md").read_text()
    assert (REPO / "docs" / "benchmarks.md").read_text() == expected, "rerun: python benchmarks/report.py"


def test_gpu_check_says_there_is_no_cuda_and_exits_0(tmp_path: Path) -> None:
    line = run_benchmark("gpu_check.py", [], tmp_path, env={"CUDA_VISIBLE_DEVICES": ""})
    assert line["benchmark"] == "gpu_check" and line["cuda"] is False and "no CUDA" in line["note_no_cuda"]
