"""Every notebook under notebooks/ is saved with its outputs, and re-executes top to bottom at tiny settings.

A notebook's settings live in its cell tagged ``parameters``; the test appends its tiny values to that
cell (in memory: the committed notebook is not rewritten), runs it, and checks the figures and metrics.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from tests.conftest import REPO, tiny_overrides

NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))

TINY = {
    "quickstart.ipynb": {"NUM_TRAIN": 4, "NUM_VAL": 2, "MAX_EPOCHS": 1},
    "compare_parts.ipynb": {"NUM_TRAIN": 4, "NUM_VAL": 2, "MAX_EPOCHS": 1},
    "whole_floor.ipynb": {"TEST_SCENES": 1, "TOUR_FRAMES": 4, "CHUNK_FRAMES": 4},
    "differentiable.ipynb": {"NUM_TRAIN": 4, "NUM_VAL": 2, "MAX_EPOCHS": 1},
}
"""Per notebook, the values the test gives its parameters (whole_floor also gets CKPT_PATH)."""
FIGURES = {"quickstart.ipynb": 2, "compare_parts.ipynb": 2, "whole_floor.ipynb": 2, "differentiable.ipynb": 6}
"""Per notebook, the PNG figures it draws at least (frames, curves, maps)."""
MAX_BYTES = 1_500_000
DIFFERENTIABLE = (
    "print(json.dumps({'hard': hard_equals_max_height, 'pose': refinement, 'depth': depth_error}))"
)
"""A cell appended to differentiable.ipynb: its hard-limit check, pose errors and depth error, as JSON."""


def _outputs(notebook: nbformat.NotebookNode) -> list[dict]:
    return [
        output for cell in notebook.cells if cell.cell_type == "code" for output in cell.get("outputs", [])
    ]


def _images(notebook: nbformat.NotebookNode) -> list[dict]:
    return [o for o in _outputs(notebook) if "image/png" in o.get("data", {})]


def _parameters_cell(notebook: nbformat.NotebookNode) -> nbformat.NotebookNode:
    cells = [c for c in notebook.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(cells) == 1, "a notebook has one code cell tagged 'parameters'"
    return cells[0]


def _metric_tables(metrics: dict) -> list[dict]:
    """A notebook's ``metrics``: ``{name: fraction}``, or ``{part: {name: fraction}}`` for compared parts."""
    return list(metrics.values()) if all(isinstance(v, dict) for v in metrics.values()) else [metrics]


def _check_differentiable(found: dict) -> None:
    """differentiable.ipynb: the hard soft projection is the max-height map, the refinement recovers the
    10 cm / 5 degree perturbation (on the boxes and on a procedural-world crop), and the depth predicted
    from RGB has a finite error in metres."""
    assert found["hard"] is True
    pose = found["pose"]
    assert (pose["before_cm"], pose["before_deg"]) == pytest.approx((10, 5), rel=1e-3)
    assert pose["after_cm"] < 2 and pose["after_deg"] < 1, pose
    assert pose["crop_after_cm"] < 2 and pose["crop_after_deg"] < 1, pose
    assert 0 < found["depth"]["depth_mae"] < 10 and math.isfinite(found["depth"]["depth_absrel"])


@pytest.fixture(scope="module")
def trained_checkpoint(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``checkpoints/last.ckpt`` of a t4m-train run of one training and one validation batch."""
    from hydra import compose, initialize_config_dir

    from t4m.cli.config import config_dir
    from t4m.cli.train import train

    out = tmp_path_factory.mktemp("run")
    overrides = [o for o in tiny_overrides(tiny_world, out) if "fast_dev_run" not in o]
    overrides += ["trainer.max_epochs=1", "+trainer.limit_train_batches=1", "+trainer.limit_val_batches=1"]
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        train(compose("train", overrides=[*overrides, "logger=none"]))
    return out / "checkpoints" / "last.ckpt"


def test_there_are_notebooks() -> None:
    assert {p.name for p in NOTEBOOKS} == set(TINY)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_saved_with_small_clean_outputs(path: Path) -> None:
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    assert path.stat().st_size < MAX_BYTES
    assert len(_images(notebook)) >= FIGURES[path.name]
    assert not [o for o in _outputs(notebook) if o.get("output_type") == "error"]
    text = json.dumps(_outputs(notebook))
    for folder in ("/tmp/", "/work/", "/home/"):
        assert folder not in text, f"an output names a path of the machine that saved it ({folder})"
    counts = [c.execution_count for c in notebook.cells if c.cell_type == "code"]
    assert counts == list(range(1, len(counts) + 1)), "saved from one run, top to bottom"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path: Path, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    notebook = nbformat.read(path, as_version=4)
    values = dict(TINY[path.name])
    if path.name == "whole_floor.ipynb":
        values["CKPT_PATH"] = str(request.getfixturevalue("trained_checkpoint"))
    cell = _parameters_cell(notebook)
    cell.source += "".join(f"\n{name} = {value!r}" for name, value in values.items())
    if path.name == "differentiable.ipynb":
        notebook.cells.append(nbformat.v4.new_code_cell(f"import json\n{DIFFERENTIABLE}"))
    notebook.cells.append(nbformat.v4.new_code_cell("import json\nprint(json.dumps(metrics))"))
    NotebookClient(
        notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": tmp_path}}
    ).execute()
    assert not [o for o in _outputs(notebook) if o.get("output_type") == "error"]
    assert len(_images(notebook)) >= FIGURES[path.name], "the notebook should draw frames and maps"
    for table in _metric_tables(json.loads(notebook.cells[-1].outputs[0]["text"])):
        assert 0.0 <= table["acc"] <= 1.0 and 0.0 <= table["miou"] <= 1.0
        assert all(math.isnan(v) or 0.0 <= v <= 1.0 for v in table.values())  # NaN: a class-less mean
    if path.name == "differentiable.ipynb":
        _check_differentiable(json.loads(notebook.cells[-2].outputs[0]["text"]))
