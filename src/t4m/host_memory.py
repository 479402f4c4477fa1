"""Keep freed host memory in the process, so that the next training step reuses it (a leaf module).

glibc's ``malloc`` serves every block above its mmap threshold (at most 32 MB) with a fresh ``mmap`` and
returns it to the kernel on ``free``. A training step allocates hundreds of such blocks (full-map states of
62 500 x 256 floats, decoder activations, the encoder's stage-1 tokens) and the next step maps the same
sizes again: every 4 KiB page is faulted in and zeroed by the kernel on first touch. On a virtual machine a
fault also makes the hypervisor back the page, and a MiT-B2 + BAM step at 480 x 640 maps gigabytes this way,
so system time becomes a large part of the step. With ``mmap`` off for the heap and no trimming, freed blocks
stay mapped and are reused: after two warm-up steps few such faults remain.

The trade is the one GPU caching allocators make: the resident memory stays at the run's peak instead of
shrinking between steps. This is a glibc setting (``mallopt``, through ctypes: PyTorch exposes no caching
CPU allocator, and an allocator such as jemalloc would have to be preloaded before Python starts); on other C
libraries (macOS, Windows, musl) :func:`keep_freed_memory` does nothing.
"""

from __future__ import annotations

import ctypes
import platform

M_TRIM_THRESHOLD = -1
"""``mallopt`` parameter: free memory at the top of the heap above this size is returned to the kernel."""
M_MMAP_MAX = -4
"""``mallopt`` parameter: how many blocks may be served by ``mmap`` at a time (0: none, all from the heap)."""
NEVER_TRIM = 2**31 - 1
"""The largest trim threshold ``mallopt`` takes (its argument is a C int): 2 GiB."""


def keep_freed_memory() -> bool:
    """From now on, serve this process's allocations from the heap and keep freed memory for reuse.

    Affects blocks allocated after the call (blocks mapped before it are still unmapped when freed). Applies
    to the whole process, including its forked data-loader workers.

    Returns:
        True if glibc took both settings, False on another C library (nothing changed).
    """
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL("libc.so.6")
    return bool(libc.mallopt(M_MMAP_MAX, 0)) and bool(libc.mallopt(M_TRIM_THRESHOLD, NEVER_TRIM))
