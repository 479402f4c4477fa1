"""``t4m-data check``: planted faults in a copy of the tiny world are each reported with their file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from t4m.cli.data import main
from t4m.data import validate
from t4m.data.validate import Problem, check_dataset
from t4m.layout import CROP, CROPS_DIR, SEMMAP_FILE, SEMMAP_INDEX_FILE, Field, Record


@pytest.fixture
def world(tiny_world: Path, tmp_path: Path) -> Path:
    root = tmp_path / "world"
    shutil.copytree(tiny_world, root)
    return root


def _crops(root: Path) -> list[str]:
    return [f"{CROPS_DIR}/{Path(n).stem}.h5" for n in json.loads((root / SEMMAP_INDEX_FILE).read_text())]


def _messages(problems: list[Problem], file: str) -> str:
    return "\n".join(p.message for p in problems if p.file == file)


def _rewrite(path: Path, key: str, data: np.ndarray) -> None:
    with h5py.File(path, "r+") as f:
        del f[key]
        f.create_dataset(key, data=data)


def test_clean_fixture_has_no_problems(tiny_world: Path) -> None:
    assert check_dataset(tiny_world) == []


def test_missing_crop_file(world: Path) -> None:
    name = json.loads((world / "splits.json").read_text())["train"][1]
    crop = f"smnet_training_data/{name}.h5"
    (world / crop).unlink()
    problems = check_dataset(world)
    assert [p.file for p in problems] == [crop]
    assert "missing" in problems[0].message
    assert SEMMAP_INDEX_FILE in problems[0].message and "splits.json (train)" in problems[0].message


def test_missing_semmap_files(world: Path) -> None:
    (world / SEMMAP_FILE).unlink()
    (world / SEMMAP_INDEX_FILE).unlink()
    problems = check_dataset(world)
    assert Problem(SEMMAP_FILE, "missing") in problems
    assert Problem(SEMMAP_INDEX_FILE, "missing") in problems


def test_nan_and_negative_depth(world: Path) -> None:
    nan_crop, negative_crop = _crops(world)[:2]
    with h5py.File(world / nan_crop, "r+") as f:
        f["depth"][1, 3, 4] = np.nan
    with h5py.File(world / negative_crop, "r+") as f:
        f["depth"][2, 0, 0] = -0.1
        f["depth"][3, 0, 0] = -0.2
    problems = check_dataset(world)
    assert {p.file for p in problems} == {nan_crop, negative_crop}
    assert _messages(problems, nan_crop) == "'depth' holds NaN values in frames 1"
    assert _messages(problems, negative_crop) == "'depth' holds negative values in frames 2, 3"


def test_label_out_of_range_in_semantic_maps(world: Path) -> None:
    with h5py.File(world / SEMMAP_FILE, "r+") as f:
        f["semantic_maps"][2, 10, 10] = 13
    problems = check_dataset(world)
    assert problems == [Problem(SEMMAP_FILE, "'semantic_maps' holds labels outside [0, 13) in rows 2")]


def test_truncated_file_is_unreadable(world: Path) -> None:
    crop = world / _crops(world)[0]
    data = crop.read_bytes()
    crop.write_bytes(data[: len(data) // 2])
    problems = check_dataset(world)
    assert [p.file for p in problems] == [_crops(world)[0]]
    assert "unreadable" in problems[0].message


def test_garbage_semmap_index_is_unreadable(world: Path) -> None:
    (world / SEMMAP_INDEX_FILE).write_text('["a.h5", ')
    problems = check_dataset(world)
    assert problems[0].file == SEMMAP_INDEX_FILE and "unreadable JSON" in problems[0].message


def test_wrong_rgb_dtype(world: Path) -> None:
    crop = _crops(world)[0]
    with h5py.File(world / crop, "r") as f:
        rgb = f["rgb"][()]
    _rewrite(world / crop, "rgb", rgb.astype(np.float32))
    problems = check_dataset(world)
    assert problems == [Problem(crop, "'rgb' has dtype float32, expected uint8")]


def test_frame_counts_disagree(world: Path) -> None:
    crop = _crops(world)[3]
    with h5py.File(world / crop, "r") as f:
        depth = f["depth"][:3]
    _rewrite(world / crop, "depth", depth)
    problems = check_dataset(world)
    assert [p.file for p in problems] == [crop]
    assert "frame counts disagree" in problems[0].message
    assert "rgb 4" in problems[0].message and "depth 3" in problems[0].message


def test_non_unit_quaternion(world: Path) -> None:
    crop = _crops(world)[0]
    with h5py.File(world / crop, "r+") as f:
        q = f["sensor_rotations"][()]
        q[2] *= 1.5
        f["sensor_rotations"][...] = q
    problems = check_dataset(world)
    assert [p.file for p in problems] == [crop]
    assert "not unit quaternions" in problems[0].message and "frames 2" in problems[0].message


def test_wrong_shapes(world: Path) -> None:
    crop = _crops(world)[0]
    _rewrite(world / crop, "sensor_positions", np.zeros((4, 2), np.float32))
    with h5py.File(world / SEMMAP_FILE, "r") as f:
        masks = f["observed_masks"][()]
    _rewrite(world / SEMMAP_FILE, "observed_masks", masks[:, :50])
    problems = check_dataset(world)
    assert "'sensor_positions' has shape (4, 2), expected (T, 3)" in _messages(problems, crop)
    assert "map sizes disagree: semantic_maps 100x100, observed_masks 50x100" in _messages(
        problems, SEMMAP_FILE
    )


def test_every_fault_is_reported_at_once(world: Path) -> None:
    crops = _crops(world)
    (world / crops[0]).unlink()
    with h5py.File(world / crops[1], "r+") as f:
        f["depth"][0, 0, 0] = np.nan
        f["sensor_rotations"][1] = [0.0, 0.0, 0.0, 2.0]
    (world / crops[2]).write_bytes(b"not an hdf5 file")
    with h5py.File(world / SEMMAP_FILE, "r+") as f:
        f["semantic_maps"][0, 0, 0] = -1
    problems = check_dataset(world)
    files = [p.file for p in problems]
    assert set(files) == {crops[0], crops[1], crops[2], SEMMAP_FILE}
    assert files.count(crops[1]) == 2  # NaN depth and the quaternion


def test_cli_reports_problems_and_exits_1(world: Path, capsys: pytest.CaptureFixture[str]) -> None:
    crops = _crops(world)
    (world / crops[0]).unlink()
    with h5py.File(world / crops[1], "r+") as f:
        f["depth"][0, 0, 0] = -1.0
    assert main(["check", str(world)]) == 1
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"{crops[0]}: missing")
    assert lines[1] == f"{crops[1]}: 'depth' holds negative values in frames 0"
    assert "2 problems in 2 files" in captured.err


def test_cli_clean_dataset_exits_0(tiny_world: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(tiny_world)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "OK" in out[0] and "12 crop files" in out[0] and "no problems" in out[0]


def test_cli_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(tmp_path / "nowhere")]) == 1
    assert "dataset folder not found" in capsys.readouterr().out


def test_a_field_added_to_a_record_is_checked(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    extra = Field("confidence", ("T", "H", "W"), "float32", "", "per-pixel confidence", accepts="f")
    monkeypatch.setattr(validate, "CROP", Record(CROP.name, CROP.path, (*CROP.fields, extra)))
    crops = _crops(world)
    with h5py.File(world / crops[0], "r+") as f:
        frames, height, width = f["depth"].shape
        f.create_dataset("confidence", data=np.zeros((frames, height, width - 1), np.int64))
    problems = check_dataset(world)
    size = f"{height}x{width}"
    assert _messages(problems, crops[0]) == (
        "'confidence' has dtype int64, expected a float type\n"
        f"image sizes disagree: rgb {size}, depth {size}, semantic {size}, confidence {height}x{width - 1}"
    )
    assert _messages(problems, crops[1]) == "no 'confidence' dataset"
