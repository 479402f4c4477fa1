"""Two processes ask for the same fresh world: one builds it, the other waits for the lock and reuses it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from filelock import FileLock

from t4m.data.validate import check_dataset
from t4m.files import build_lock_path
from t4m.world import dataset_is_complete
from tests.conftest import python_env

PREPARE = """
import sys
from t4m.data.datamodule import SyntheticWorldDataModule
SyntheticWorldDataModule(sys.argv[1], num_train=2, num_val=1, map_size=(100, 100)).prepare_data()
print("done", flush=True)
"""


def test_concurrent_world_builds_end_with_one_complete_world(tmp_path: Path) -> None:
    root = tmp_path / "data" / "synthetic_tiny"
    env = python_env()
    lock = FileLock(build_lock_path(root))
    with lock:  # hold the lock until both processes are waiting for it
        procs = [
            subprocess.Popen(
                [sys.executable, "-c", PREPARE, str(root)], env=env, stderr=subprocess.PIPE, text=True
            )
            for _ in range(2)
        ]
        for proc in procs:
            assert proc.stderr is not None
            while "another process is building" not in (line := proc.stderr.readline()):
                assert line, "the process ended without waiting for the lock"
    errors = [proc.communicate(timeout=600)[1] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0], errors
    assert sum("reusing it" in err for err in errors) == 1  # the other one built it
    assert dataset_is_complete(root, "tiny", {"train": 2, "val": 1})
    assert check_dataset(root) == []
    assert not list(root.glob(".staging-*"))


def test_data_synth_command_takes_the_build_lock(tmp_path: Path) -> None:
    root = tmp_path / "world"
    env = python_env()
    command = [
        sys.executable,
        "-m",
        "t4m.cli.data",
        "synth",
        "--root",
        str(root),
        "--train",
        "1",
        "--val",
        "1",
    ]
    with FileLock(build_lock_path(root)):  # another builder holds the folder
        proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        while "another process is building" not in (line := proc.stderr.readline()):
            assert line, "t4m-data synth did not wait for the build lock"
        assert not root.exists()
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert "wrote 2 crops" in out
    assert dataset_is_complete(root, "tiny", {"train": 1, "val": 1})
