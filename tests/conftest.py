"""Shared fixtures: a tiny synthetic world generated once per test session."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

# two threads, or under pytest -n N the cores shared out among the N workers (and their child processes)
THREADS = max(1, min(2, (os.cpu_count() or 1) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))
if "PYTEST_XDIST_WORKER" in os.environ:
    os.environ["OMP_NUM_THREADS"] = str(THREADS)
torch.set_num_threads(THREADS)

REPO = Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "conf"

TINY_SIZES = {"train": 6, "val": 4, "test": 2}


def compose_config(name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The project's Hydra config ``name`` (``train``, ``eval``, ...) composed with ``overrides``, as the
    entry points compose it."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


def python_env() -> dict[str, str]:
    """The environment of a test's Python child process: this checkout's t4m and tests, one thread each."""
    return {**os.environ, "PYTHONPATH": f"{REPO / 'src'}{os.pathsep}{REPO}", "OMP_NUM_THREADS": "1"}


def run_python(args: list[str], cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """``python ARGS`` in :func:`python_env`; fails the test with the end of its stderr unless it exits 0."""
    proc = subprocess.run(
        [sys.executable, *args], cwd=cwd, env=python_env(), capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A few crops of the tiny preset (4 frames of 96x128, 100x100 cells of 5 cm) on disk."""
    from t4m.world import build_world_dataset

    root = tmp_path_factory.mktemp("world") / "synthetic_tiny"
    build_world_dataset(root, "tiny", sizes=TINY_SIZES, seed=0, progress=False)
    return root


def tiny_overrides(root: Path, output_dir: Path) -> list[str]:
    """Hydra overrides that train on ``root`` for one fast step on the CPU."""
    return [
        f"data.root={root}",
        f"data.num_train={TINY_SIZES['train']}",
        f"data.num_val={TINY_SIZES['val']}",
        "data.batch_size=2",
        f"paths.log_dir={output_dir}",
        f"paths.output_dir={output_dir}",
        "+trainer.fast_dev_run=true",
        "callbacks.progress_bar=null",
    ]


MP3D_LIKE = {
    "preset": "tiny",
    "envs": {"train": 1, "val": 1, "test": 1},
    "crops_per_env": 2,
    "tour_frames": 12,
    "seed": 0,
    "crop_frames": 8,
}
"""What the ``mp3d_like`` fixture writes: the defaults of ``conf/data/mp3d_fixture.yaml``."""


@pytest.fixture(scope="session")
def mp3d_like(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A Matterport3D-like folder in SMNet's layout (t4m.world.mp3d_like): one train, val and test scene,
    two 8-frame crops per train / val scene, a 12-frame tour per scene (tiny preset). Read-only: copy it
    before changing files."""
    from t4m.world.mp3d_like import write_mp3d_like

    root = tmp_path_factory.mktemp("mp3d") / "mp3d_fixture"
    return write_mp3d_like(root, **MP3D_LIKE)


@pytest.fixture(scope="session")
def mp3d_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    """One two-level train house in Matterport3D's format (t4m.world.export; tours of 6 waypoints):
    ``(root, exported scenes)``. Read-only."""
    from t4m.world.export import export_matterport

    root = tmp_path_factory.mktemp("mp3d_meshes")
    return root, export_matterport(root, {"train": 1}, levels=2, tour_frames=6)


@pytest.fixture(scope="session")
def replica_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    """One scene in Replica's format: ``(root, exported scenes)``. Read-only."""
    from t4m.world.export import export_replica

    root = tmp_path_factory.mktemp("replica_meshes")
    return root, export_replica(root, scenes=1, tour_frames=4)
