"""Shared by the benchmarks: measurements in fresh worker subprocesses (so that each mode's peak memory is its
own), the modes taking turns, and the figures of their results."""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
from collections.abc import Callable, Sequence

import torch

from t4m.host_memory import keep_freed_memory

KEEP_FREED_MEMORY = ("t4m", "all", "none")
"""Which modes run with freed host memory kept for reuse (:mod:`t4m.host_memory`, as ``t4m-train`` runs)."""


def label(mode: str, bf16: bool) -> str:
    """A mode's name in the tables and JSON lines: ``<mode>`` or, under bf16 autocast, ``<mode>_bf16``."""
    return f"{mode}_bf16" if bf16 else mode


def _steps(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"needs at least 1 step, got {value}")
    return value


def add_run_options(parser: argparse.ArgumentParser, modes: Sequence[str], default_mode: str) -> None:
    """The options every benchmark shares: rounds, warm-up steps, the host allocator of the modes; and the
    hidden ones of its worker subprocesses (``--worker``, its timed ``--steps``, its ``--mode``)."""
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="rounds: every mode times one step in a fresh process per round",
    )
    parser.add_argument(
        "--warmup",
        type=_steps,
        default=2,
        help="untimed steps before the timed one in every mode (default 2)",
    )
    parser.add_argument(
        "--keep-freed-memory",
        choices=KEEP_FREED_MEMORY,
        default="t4m",
        help="which modes keep freed host memory for reuse (t4m.host_memory: t4m-train does, the published "
        "code does not): t4m's modes (default), all (the published modes too: like for like), none",
    )
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=1, help=argparse.SUPPRESS)  # timed steps of a worker
    parser.add_argument("--mode", default=default_mode, choices=modes, help=argparse.SUPPRESS)


def serve_worker(args: argparse.Namespace, worker: Callable[[argparse.Namespace], dict]) -> bool:
    """In a worker subprocess (``--worker``): print ``worker(args)`` as the JSON line :func:`run_worker`
    reads. Whether this process is a worker (then the benchmark has nothing else to do)."""
    if args.worker:
        print(json.dumps(worker(args)))
    return args.worker


def worker_options(args: argparse.Namespace) -> list[str]:
    """The shared options, passed on to a worker subprocess."""
    return ["--warmup", str(args.warmup), "--keep-freed-memory", args.keep_freed_memory]


def set_up_allocator(args: argparse.Namespace, published: bool) -> bool:
    """In a worker: keep freed host memory if ``--keep-freed-memory`` says so for its mode (published or
    t4m's); whether it is kept."""
    if args.keep_freed_memory == "all" or (args.keep_freed_memory == "t4m" and not published):
        return keep_freed_memory()
    return False


def peak_bytes(device: torch.device) -> int:
    """The peak memory so far, bytes: CUDA's peak allocation on ``device``, else the process's peak resident
    memory (``ru_maxrss``)."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def reset_peak(device: torch.device) -> int:
    """Start a measurement of peak memory (on CUDA: synchronise, reset the peak); the bytes it starts from,
    which :func:`peak_bytes` minus them makes the extra memory of what runs next."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
        return torch.cuda.memory_allocated(device)
    return peak_bytes(device)


def allocator_summary(args: argparse.Namespace, results: dict[str, dict | None]) -> dict[str, object]:
    """The JSON line's record of the allocator: the policy, and the modes whose workers kept freed memory."""
    return {
        "keep_freed_memory": args.keep_freed_memory,
        "modes_keeping_freed_memory": [k for k, r in results.items() if r and r["keeps_freed_memory"]],
    }


def run_worker(cmd: list[str], name: str) -> dict | None:
    """Run ``cmd``; its last stdout line parsed as JSON, or None (with the error's last line printed) if it
    failed, e.g. out of memory."""
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        print(f"  [{name}] failed: {done.stderr.strip().splitlines()[-1:]}", flush=True)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def interleaved(
    modes: Sequence[str], measure: Callable[[str], dict | None], rounds: int
) -> dict[str, dict | None]:
    """``rounds`` rounds in which every mode is measured once, in turn (so that a change of load on a shared
    machine hits all modes alike); per mode, the result of its median-time round (None if a round failed)."""
    found: dict[str, list[dict] | None] = {mode: [] for mode in modes}
    for _ in range(rounds):
        for mode in modes:
            if found[mode] is None:
                continue
            result = measure(mode)
            found[mode] = None if result is None else [*found[mode], result]
    out: dict[str, dict | None] = {}
    for mode, results in found.items():
        if not results:
            out[mode] = None
            continue
        times = [r["seconds"] for r in results]
        out[mode] = results[times.index(statistics.median_high(times))]
    return out


def figure(
    results: dict[str, dict | None], mode: str, key: str, scale: float = 1.0, digits: int = 3
) -> float | None:
    """``key`` of ``mode``'s result divided by ``scale`` and rounded to ``digits``; None where it failed or
    did not run."""
    r = results.get(mode)
    return None if r is None else round(r[key] / scale, digits)


def ratio(results: dict[str, dict | None], a: str, b: str, key: str) -> float | None:
    """``key`` of mode ``a``'s result over mode ``b``'s, to 4 decimals; None where either failed or did not
    run."""
    ra, rb = results.get(a), results.get(b)
    return None if ra is None or rb is None else round(ra[key] / rb[key], 4)
