"""Shared by the benchmarks: the JSON line each prints last, a record of one run (which benchmark, when, on
what machine, by which command, from which code, and every figure), optionally appended to a JSON-lines
file that ``benchmarks/report.py`` renders into ``docs/benchmarks.md``."""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results.jsonl"
"""The project's records, which ``docs/benchmarks.md`` is generated from."""

META_KEYS = ("benchmark", "date", "machine", "command", "code", "notes")
"""A record's keys besides its figures."""

ENVIRONMENT = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "CUDA_VISIBLE_DEVICES", "TORCH_COMPILE_DISABLE")
"""Variables that change what a benchmark measures: written before the command when set."""

CPU_FEATURES = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")
"""The CPU flags that decide the float32 and bf16 matrix-product paths."""


def significant(value: float, digits: int = 4) -> float:
    """``value`` rounded to ``digits`` significant digits: a duration keeps its precision however short
    (at test size a phase can take well under a millisecond, which a fixed 3 decimals writes as 0)."""
    return float(f"{value:.{digits}g}")


def add_record_options(parser: argparse.ArgumentParser) -> None:
    """``--record [FILE]`` and ``--note TEXT``, the options every benchmark shares."""
    parser.add_argument(
        "--record",
        nargs="?",
        const=str(RESULTS),
        default=None,
        metavar="FILE",
        help="also append the JSON line to FILE, a JSON-lines file (without FILE: benchmarks/results.jsonl)",
    )
    parser.add_argument("--note", default=None, help="a remark kept with the record, e.g. the machine's load")


def machine() -> dict[str, object]:
    """The CPU's model name, its usable cores and matrix-product flags, the torch version, the GPU if any,
    and the load average over the last minute as the run ends (other processes sharing the cores)."""
    cpu, flags = platform.processor() or platform.machine(), set()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():  # the first processor's block
        block = cpuinfo.read_text().split("\n\n", 1)[0]
        fields = {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in block.splitlines())}
        cpu, flags = fields.get("model name", cpu), set(fields.get("flags", "").split())
    import torch  # here, not at the top: report.py reads the record's keys without torch

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": cpu,
        "cores": cores,
        "cpu_features": [f for f in CPU_FEATURES if f in flags],
        "torch": torch.__version__,
        "gpu": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
        "load_average": round(os.getloadavg()[0], 1) if hasattr(os, "getloadavg") else None,
    }


def command(argv: list[str] | None = None) -> str:
    """This run's command line (``sys.argv``), as it can be pasted again to measure the same: with the
    thread settings it ran under, without ``--record`` and ``--note`` (the record keeps the note)."""
    argv = sys.argv if argv is None else argv
    kept, skip = [], False
    for i, arg in enumerate(argv):
        if skip:
            skip = False
        elif arg == "--note" or (arg == "--record" and i + 1 < len(argv) and not argv[i + 1].startswith("-")):
            skip = True
        elif arg != "--record" and not arg.startswith(("--record=", "--note=")):
            kept.append(arg)
    env = [f"{k}={os.environ[k]}" for k in ENVIRONMENT if k in os.environ]
    return shlex.join([*env, "python", *kept])


def code_version() -> str | None:
    """The checkout's commit (``+ local changes`` when tracked files differ from it); None outside git."""

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True, check=False)
        except OSError:  # no git installed
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "--short", "HEAD")
    if commit is None:
        return None
    return f"{commit} + local changes" if git("status", "--porcelain", "--untracked-files=no") else commit


def emit(benchmark: str, figures: dict[str, object], args: argparse.Namespace) -> dict[str, object]:
    """Print the run's record as one JSON line (the last of the output) and append it to ``--record``'s
    file; the record."""
    clash = set(META_KEYS) & set(figures)
    if clash:
        raise ValueError(f"figures may not be named {sorted(clash)}: those keys describe the run")
    record = {
        "benchmark": benchmark,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine(),
        "command": command(),
        "code": code_version(),
        **({"notes": args.note} if args.note else {}),
        **figures,
    }
    line = json.dumps(record)
    if args.record:
        path = Path(args.record)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a") as f:
            f.write(line + "\n")
    print(line, flush=True)
    return record
