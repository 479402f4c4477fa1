"""File-system helpers shared by every room: atomic writes and a lock around building a dataset folder.

Readers never see a half-written file: :func:`atomic_path` writes to a temporary name in the same folder
and renames it over the target only once writing succeeded (a rename within one file system is atomic).
:func:`build_once` lets several processes (two DDP ranks, two runs on one machine or on a shared file
system) ask for the same generated dataset: one builds it, the others wait for the lock and reuse it.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterator
from pathlib import Path

from filelock import FileLock, Timeout

__all__ = ["atomic_path", "atomic_write_text", "build_lock_path", "build_once"]

log = logging.getLogger(__name__)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    Example::

        with atomic_path(out / "semmap" / "env.h5") as tmp:
            with h5py.File(tmp, "w") as f: ...
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`); returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def build_lock_path(root: str | Path) -> Path:
    """The lock file guarding builds of ``root``: ``.{name}.lock`` beside it (builders may replace
    ``root`` as a whole, so the lock cannot live inside it)."""
    root = Path(root)
    return root.parent / f".{root.name}.lock"


def build_once(root: str | Path, is_complete: Callable[[], bool], build: Callable[[], object]) -> bool:
    """Build the dataset folder ``root`` unless it is complete, one process at a time.

    Args:
        root: the folder ``build`` writes.
        is_complete: whether ``root`` already holds a finished build.
        build: writes ``root``; called at most once, holding the lock.

    Returns:
        True when this process built ``root``, False when it was complete (possibly after waiting for
        another process that held the lock and built it).
    """
    if is_complete():
        return False
    lock_path = build_lock_path(root)
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(lock_path)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        log.warning("another process is building %s (lock %s): waiting for it", root, lock_path)
        lock.acquire()
    try:
        if is_complete():
            log.warning("%s was built by another process: reusing it", root)
            return False
        build()
        return True
    finally:
        lock.release()
