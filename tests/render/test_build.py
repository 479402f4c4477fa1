"""``t4m-data build-mp3d`` / ``build-replica`` on exported procedural scenes: the published layout, training
and evaluation on it, resuming, and errors of single scenes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from t4m.cli.data import main
from t4m.data.smnet import read_frames
from t4m.data.validate import check_dataset
from t4m.geometry import smnet_intrinsics
from t4m.render import MeshRenderer
from t4m.render.build import BuildOptions, _clear_scene, build_mesh_dataset, render_intrinsics
from t4m.training.callbacks import CONFIG_KEY
from t4m.world.export import export_matterport
from tests.conftest import compose_config

OPTIONS = BuildOptions(samples=2, frames=4, height=96, width=128)
ENVS = ["synth0000_0", "synth8000_0", "synth9000_0"]  # train, val, test


@pytest.fixture(scope="module")
def meshes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("mp3d_download")
    export_matterport(root, {"train": 1, "val": 1, "test": 1}, tour_frames=10)
    return root


def _build(meshes: Path, out: Path, **kwargs) -> object:
    return build_mesh_dataset(
        meshes,
        out,
        meshes / "paths.json",
        kwargs.pop("options", OPTIONS),
        envs_splits=meshes / "envs_splits.json",
        houses_dim=meshes / "houses_dim.json",
        progress=False,
        **kwargs,
    )


@pytest.fixture(scope="module")
def built(meshes: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("build") / "mp3d"
    report = _build(meshes, out)
    assert report.built == ENVS and not report.failed
    assert not report.off_floor  # the tours stand on the rotated meshes' floors
    return out


def test_build_writes_the_published_layout(built: Path) -> None:
    assert check_dataset(built) == []
    splits = json.loads((built / "envs_splits.json").read_text())
    assert (
        splits["train_envs"] == ENVS[:1]
        and splits["val_envs"] == ENVS[1:2]
        and splits["test_envs"] == ENVS[2:]
    )
    index = json.loads((built / "smnet_training_data_semmap.json").read_text())
    assert index == [f"{env}_{k}.h5" for env in ENVS[:2] for k in range(2)]
    with h5py.File(built / "smnet_training_data" / "synth0000_0_0.h5", "r") as f:
        assert f["rgb"].shape == (4, 96, 128, 3) and f["semantic"].dtype == np.uint8
        assert f["semantic"].shape == (4, 96, 128) and "intrinsics" not in f  # SMNet's preset
        assert f.attrs["t4m_intrinsics"] == "smnet"
        frames, semantic = read_frames(f), torch.from_numpy(f["semantic"][()]).long()
    with h5py.File(built / "tours" / "synth9000_0.h5", "r") as f:
        assert f["rgb"].shape[0] == 10 and f["semantic"].shape == (10, 96, 128)
    assert (semantic > 0).any() and (frames["depth"] > 0).float().mean() > 0.9
    with h5py.File(built / "semmap" / "synth0000_0.h5", "r") as f:
        assert set(f) == {"map_semantic", "map_instance", "map_heights", "mask"}
        heights, mask = f["map_heights"][()], f["mask"][()]
    assert mask.any() and (heights[mask] >= 1.0).all() and (heights[~mask] == 0).all()  # y - y_min + 1
    floors = json.loads((built / "semmap_GT_info.json").read_text())
    assert all(isinstance(floors[env]["y_min_value"], float) for env in ENVS)


def test_true_intrinsics_are_recorded(meshes: Path, tmp_path: Path) -> None:
    options = BuildOptions(samples=1, frames=4, height=48, width=64, intrinsics="true")
    report = _build(meshes, tmp_path / "true", options=options, scenes=[ENVS[2]])
    assert report.built == ENVS[2:]
    with h5py.File(tmp_path / "true" / "tours" / f"{ENVS[2]}.h5", "r") as f:
        assert f.attrs["t4m_intrinsics"] == "true"
        np.testing.assert_array_equal(f["intrinsics"][()], render_intrinsics(48, 64).numpy())
    assert not torch.equal(render_intrinsics(48, 64), smnet_intrinsics(48, 64))


def test_train_and_evaluate_on_the_build(built: Path, tmp_path: Path) -> None:
    import hydra

    from t4m.cli.evaluate import evaluate
    from t4m.cli.train import train

    common = ["data=mp3d", f"data.root={built}", "data.num_workers=0", "data.batch_size=1"]
    train_cfg = compose_config(
        "train",
        [
            *common,
            f"paths.log_dir={tmp_path}",
            f"paths.output_dir={tmp_path / 'train'}",
            "+trainer.fast_dev_run=true",
            "callbacks.progress_bar=null",
        ],
    )
    results = train(train_cfg)
    assert 0.0 <= float(results["acc"]) <= 1.0
    task = hydra.utils.instantiate(train_cfg.model)
    checkpoint = tmp_path / "model.ckpt"
    config = OmegaConf.to_container(train_cfg, resolve=True)
    torch.save({"state_dict": task.state_dict(), CONFIG_KEY: config}, checkpoint)
    eval_cfg = compose_config(
        "eval",
        [
            *common,
            f"ckpt_path={checkpoint}",
            "split=test",
            "device=cpu",
            f"paths.output_dir={tmp_path / 'eval'}",
        ],
    )
    scores = evaluate(eval_cfg)
    assert list(scores["scenes"]) == ENVS[2:] and 0.0 <= float(scores["acc"]) <= 1.0
    assert (tmp_path / "eval" / "semmap" / f"{ENVS[2]}.h5").is_file()


def _contents(root: Path) -> dict[str, object]:
    out: dict[str, object] = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        key = str(path.relative_to(root))
        if path.suffix == ".json":
            out[key] = json.loads(path.read_text())
        else:
            with h5py.File(path, "r") as f:
                out[key] = ({k: f[k][()] for k in f}, dict(f.attrs))
    return out


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


def test_interrupted_build_resumes_to_the_same_files(
    meshes: Path, built: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "resumed"
    render, calls = MeshRenderer.render, []

    def killed_in_the_second_scene(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 4:  # the second crop of the second scene: its first crop file is written
            raise KeyboardInterrupt
        return render(self, *args, **kwargs)

    monkeypatch.setattr(MeshRenderer, "render", killed_in_the_second_scene)
    with pytest.raises(KeyboardInterrupt):
        _build(meshes, out)
    assert (out / "smnet_training_data" / "synth8000_0_0.h5").is_file()  # a file of the unfinished scene
    assert not list(out.rglob(".*.tmp"))
    monkeypatch.setattr(MeshRenderer, "render", render)
    report = _build(meshes, out)
    assert report.skipped == ENVS[:1] and report.built == ENVS[1:]
    assert check_dataset(out) == []
    first, second = _contents(built), _contents(out)
    assert first.keys() == second.keys()
    assert all(_same(first[key], second[key]) for key in first), [
        k for k in first if not _same(first[k], second[k])
    ]


def test_bad_mesh_files_fail_their_scene_only(meshes: Path, tmp_path: Path, capsys) -> None:
    broken = tmp_path / "download"
    shutil.copytree(meshes, broken)
    (broken / "synth8000" / "synth8000.glb").unlink()
    (broken / "synth9000" / "synth9000_semantic.ply").write_bytes(b"ply\nformat nonsense\n")
    out = tmp_path / "out"
    argv = [
        "build-mp3d",
        str(broken),
        str(out),
        "--paths",
        str(broken / "paths.json"),
        "--houses-dim",
        str(broken / "houses_dim.json"),
        "--envs-splits",
        str(broken / "envs_splits.json"),
        "--samples",
        "1",
        "--frames",
        "4",
        "--height",
        "32",
        "--width",
        "48",
        "--no-progress",
    ]
    assert main(argv) == 1
    errors = capsys.readouterr().err
    assert "scene synth8000_0 failed" in errors and "synth8000.glb" in errors and "not found" in errors
    assert "scene synth9000_0 failed" in errors and "synth9000_semantic.ply" in errors
    assert (out / "smnet_training_data" / "synth0000_0_0.h5").is_file()
    assert json.loads((out / "envs_splits.json").read_text())["envs"] == ["synth0000_0"]
    assert check_dataset(out) == []


def test_build_replica(replica_export, tmp_path: Path) -> None:
    from t4m.data.mp3d import ReplicaDataModule

    root, exported = replica_export
    out = tmp_path / "replica"
    argv = ["build-replica", str(root), str(out), "--paths", str(root / "paths.json")]
    argv += ["--height", "32", "--width", "48", "--no-progress"]
    assert main(argv) == 0
    assert check_dataset(out) == []
    assert ReplicaDataModule(out, exclude_envs=()).split_envs("test") == [exported[0].env]
    with h5py.File(out / "tours" / f"{exported[0].env}.h5", "r") as f:
        assert f["rgb"].shape == (4, 32, 48, 3) and (f["semantic"][()] > 0).any()
    info = json.loads((out / "semmap_GT_info.json").read_text())  # from the semantic mesh's box
    assert list(info) == [exported[0].env] and info[exported[0].env]["dim"][0] > 0


def test_a_rebuilt_scene_leaves_no_files_of_the_earlier_build(tmp_path: Path) -> None:
    names = ["a_0_0.h5", "a_0_7.h5", "a_0_x.h5", "a_01_0.h5", "b_0_0.h5"]
    for folder in ("smnet_training_data", "smnet_training_data_maxHIndices_val"):
        (tmp_path / folder).mkdir()
        for name in names:
            (tmp_path / folder / name).write_bytes(b"")
    (tmp_path / "t4m_build").mkdir()
    (tmp_path / "t4m_build" / "a_0.json").write_text("{}")
    _clear_scene(tmp_path, "a_0")
    assert not (tmp_path / "t4m_build" / "a_0.json").exists()
    for folder in ("smnet_training_data", "smnet_training_data_maxHIndices_val"):
        assert sorted(p.name for p in (tmp_path / folder).iterdir()) == ["a_01_0.h5", "a_0_x.h5", "b_0_0.h5"]
