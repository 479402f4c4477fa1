"""Shared by the benchmarks: measurements in fresh worker subprocesses (so that each mode's peak memory is its
own), the modes taking turns."""

from __future__ import annotations

import json
import statistics
import subprocess
from collections.abc import Callable, Sequence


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
