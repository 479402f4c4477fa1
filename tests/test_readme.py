"""The README's Python examples run as written, on a checkpoint and world of test size."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.conftest import REPO, TINY_SIZES
from tests.test_load_model import save_run

README = (REPO / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def _block(marker: str) -> str:
    found = [block for block in BLOCKS if marker in block]
    assert len(found) == 1, f"one README python block with {marker!r}"
    return found[0]


def _replace(code: str, substitutions: dict[str, str]) -> str:
    """``code`` with each key replaced by its value; a key the README no longer has fails the test."""
    for old, new in substitutions.items():
        assert old in code, f"the README example changed: {old!r} is gone"
        code = code.replace(old, new)
    return code


def _tiny_world(root: Path) -> dict[str, str]:
    """Substitutions that point a README example at the test's tiny world and its split sizes."""
    sizes = f"num_train={TINY_SIZES['train']}, num_val={TINY_SIZES['val']}"
    return {'"data/synthetic_tiny"': repr(str(root)), "resolution=0.05)": f"resolution=0.05, {sizes})"}


def _run_on_a_checkpoint(
    marker: str, tiny_world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> dict:
    """Run the README block with ``marker`` in ``tmp_path`` on a t4m-train checkpoint and the tiny world;
    the block's variables."""
    ckpt, _ = save_run(tmp_path / "run", map_size=(100, 100))
    substitutions = {"logs/train/runs/RUN/checkpoints/last.ckpt": str(ckpt), **_tiny_world(tiny_world)}
    code = _replace(_block(marker), substitutions)
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    return scope


def test_readme_maps_a_crop_with_a_trained_checkpoint(
    tiny_world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    scope = _run_on_a_checkpoint("map_figure(", tiny_world, tmp_path, monkeypatch)
    assert scope["labels"].shape == (100, 100)
    assert scope["out"].observed.shape == (1, 100, 100) and scope["out"].observed.any()
    assert (tmp_path / "map.png").stat().st_size > 0


def test_readme_builds_a_model_and_a_timm_backbone() -> None:
    scope: dict = {}
    exec(compile(_block("build_trans4map("), "README.md", "exec"), scope)
    assert scope["model"].map_size == (250, 250)
    assert [info["reduction"] for info in scope["features"].feature_info] == [4, 8, 16, 32]


def test_readme_refines_a_drifting_pose(tiny_world: Path) -> None:
    code = _replace(_block("refine_poses("), _tiny_world(tiny_world))
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    before = 100 * float((scope["poses"][1, :3, 3] - scope["truth"][1, :3, 3]).norm())
    assert before == pytest.approx(10.0, rel=1e-3) and scope["error_cm"] < before / 2


def test_readme_maps_one_frame_at_a_time(
    tiny_world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    scope = _run_on_a_checkpoint("OnlineMapper(model", tiny_world, tmp_path, monkeypatch)
    assert scope["now"].logits.shape == (1, 13, 100, 100) and scope["now"].observed.any()
    assert len(scope["crop"]["rgb"]) <= scope["mapper"].window and scope["same"] >= 0.999  # ties aside
    assert scope["mapper"].map_size == (140, 120) and (tmp_path / "mapper.pt").stat().st_size > 0
