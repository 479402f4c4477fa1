"""Fixtures of the world tests: a few generated scenes and tiny crops, made once per session."""

from __future__ import annotations

import pytest
import torch

from t4m.world import Crop, Scene, generate_scene, generate_split


@pytest.fixture(scope="session")
def scenes() -> list[Scene]:
    """Four procedurally generated scenes (seeds 0..3)."""
    return [generate_scene(torch.Generator().manual_seed(seed)) for seed in range(4)]


@pytest.fixture(scope="session")
def tiny_crops() -> list[Crop]:
    """Eight crops of the tiny preset (two scenes of the val split, seed 0)."""
    return list(generate_split("tiny", "val", 8, seed=0))


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Generate with one torch thread, as build_world_dataset does (small ops; faster on a busy machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
