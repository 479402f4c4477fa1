"""Freed host memory kept for reuse: a second step's tensors are not faulted in again."""

from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

from t4m.host_memory import keep_freed_memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

# Allocate and fill a 64 MiB tensor (above glibc's largest mmap threshold) and free it, a few times (the heap
# settles in the first two), then count the minor page faults of doing it once more.
REALLOCATE = """
import json, resource, sys
import torch
from t4m.host_memory import keep_freed_memory
kept = keep_freed_memory() if sys.argv[1] == "keep" else False
for _ in range(3):
    torch.ones(2**24).sum()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
torch.ones(2**24).sum()
print(json.dumps({"kept": kept, "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before}))
"""


def reallocation_faults(policy: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", REALLOCATE, policy], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not GLIBC, reason="a glibc setting; elsewhere keep_freed_memory changes nothing")
def test_freed_memory_is_reused_without_page_faults():
    pages = 2**26 // 4096  # of one 64 MiB tensor
    default = reallocation_faults("default")
    kept = reallocation_faults("keep")
    assert not default["kept"] and default["faults"] > pages // 2  # mapped again, page by page
    assert kept["kept"] and kept["faults"] < pages // 20


def test_keep_freed_memory_says_whether_it_applied():
    assert keep_freed_memory() is GLIBC
