"""Shared by the benchmarks: run one measurement in a fresh worker subprocess (so that each mode's peak
memory is its own) and read back the JSON dict it prints last."""

from __future__ import annotations

import json
import subprocess


def run_worker(cmd: list[str], name: str) -> dict | None:
    """Run ``cmd``; its last stdout line parsed as JSON, or None (with the error's last line printed) if it
    failed, e.g. out of memory."""
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        print(f"  [{name}] failed: {done.stderr.strip().splitlines()[-1:]}", flush=True)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])
