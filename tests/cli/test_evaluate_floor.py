"""Whole-floor evaluation (t4m.evaluation and ``t4m-eval split=test``) on tiny tours written here."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf, open_dict

from t4m.cli.evaluate import evaluate, use_whole_floor
from t4m.constants import CLASS_NAMES
from t4m.data.tours import WholeFloorTours
from t4m.evaluation import evaluate_tours, predict_tour, resolve_device
from t4m.metrics import BoundaryF1, MapMetrics
from t4m.models.trans4map import build_trans4map
from t4m.training.callbacks import CONFIG_KEY
from tests.conftest import compose_config
from tests.data.test_tours import FLOOR, RESOLUTION, write_floor_fixture

ENVS = ("scene0_0", "scene1_0")
FRAMES = 3


class FloorStandIn:
    """The duck type of the data modules with whole-floor tours (Matterport3D, Replica)."""

    def __init__(
        self, root: str, resolution: float, exclude_labels: list[int] | None = None, envs: int = len(ENVS)
    ) -> None:
        self.root = Path(root)
        self.resolution = resolution
        self.exclude_labels = list(exclude_labels or [])
        self.envs = list(ENVS[:envs])

    def prepare_data(self) -> None:
        pass

    def split_envs(self, split: str) -> list[str]:
        return self.envs if split == "test" else []


@pytest.fixture(scope="module")
def floor_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_floor_fixture(tmp_path_factory.mktemp("floor"), envs=ENVS, frames=FRAMES)


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A t4m checkpoint of an untrained MiT-B0 + BAM at 5 cm per cell (the train config's defaults)."""
    folder = tmp_path_factory.mktemp("ckpt")
    cfg = compose_config("train", [f"paths.output_dir={folder}", f"paths.data_dir={folder}"])
    import hydra

    torch.manual_seed(0)
    task = hydra.utils.instantiate(cfg.model)
    path = folder / "tiny.ckpt"
    torch.save({"state_dict": task.state_dict(), CONFIG_KEY: OmegaConf.to_container(cfg, resolve=True)}, path)
    return path


def _eval_cfg(
    ckpt: Path, root: Path, out: Path, extra: list[str] = (), exclude: list[int] | None = None, envs: int = 2
):
    cfg = compose_config(
        "eval",
        [
            f"ckpt_path={ckpt}",
            "split=test",
            f"paths.output_dir={out}",
            "device=cpu",
            "chunk_frames=2",
            *extra,
        ],
    )
    stand_in = {
        "_target_": f"{__name__}.FloorStandIn",
        "root": str(root),
        "resolution": RESOLUTION,
        "exclude_labels": exclude,
        "envs": envs,
    }
    with open_dict(cfg):
        cfg.data = OmegaConf.create(stand_in)
    return cfg


def test_whole_floor_eval_end_to_end(tiny_ckpt: Path, floor_root: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "eval"
    results = evaluate(_eval_cfg(tiny_ckpt, floor_root, out, exclude=[5]))
    printed = capsys.readouterr().out
    assert "Boundary F1" in printed and "scene1_0" in printed
    tours = WholeFloorTours(floor_root, ENVS, RESOLUTION)
    metrics, boundary = MapMetrics(exclude_labels=[5]), BoundaryF1(exclude_labels=[5])
    for tour in tours:
        with h5py.File(out / "semmap" / f"{tour.env}.h5", "r") as f:
            assert set(f) == {"semmap", "observed_map"}
            assert f["semmap"].shape == FLOOR and f["semmap"].dtype == np.uint8
            assert f["observed_map"].shape == FLOOR and f["observed_map"].dtype == bool
            pred = torch.from_numpy(np.asarray(f["semmap"], dtype=np.int64))
            model_observed = torch.from_numpy(np.asarray(f["observed_map"]))
        # the tour's own projection observes what the fixture's ground-truth mask says
        assert torch.equal(model_observed, tour.observed)
        metrics.update(pred[None], tour.semmap[None], tour.observed[None])
        boundary.update(pred[None], tour.semmap[None], tour.observed[None])
    # the stored metrics are the protocol's over the written predictions and the ground-truth mask
    expected = {**metrics.compute(), "mbf1": boundary.compute()["mbf1"]}
    stored = json.loads((out / "metrics.json").read_text())
    for key in ("acc", "miou", "mrecall", "mprecision", "mbf1"):
        assert stored[key] == pytest.approx(float(expected[key]), nan_ok=True), key
        assert float(results[key]) == pytest.approx(stored[key], nan_ok=True)
    assert {f"scenes/{env}/miou" for env in ENVS} <= set(stored) and "bf1/chair" in stored
    assert results["exclude_labels"] == (5,) and math.isnan(float(results["bf1"][5]))
    iou = results["iou"].numpy()
    assert float(results["miou"]) == pytest.approx(np.nanmean(np.delete(iou, 5)))
    markdown = (out / "metrics.md").read_text()
    assert "fireplace *" in markdown and "## Boundary F1" in markdown and "| scene1_0" in markdown
    with (out / "metrics.csv").open() as f:
        rows = {row["class"]: row for row in csv.DictReader(f)}
    assert list(rows) == [*CLASS_NAMES, "mean"]
    assert rows["fireplace"]["excluded"] == "1" and rows["chair"]["excluded"] == "0"
    assert rows["fireplace"]["iou"] == "" and rows["fireplace"]["bf1"] == ""  # excluded: NaN
    for column, key in (("iou", "miou"), ("recall", "mrecall"), ("precision", "mprecision"), ("bf1", "mbf1")):
        mean = float(rows["mean"][column] or "nan")  # an empty cell is NaN
        assert mean == pytest.approx(stored[key], abs=1e-6, nan_ok=True), column
    chair = float(rows["chair"]["bf1"] or "nan")
    assert chair == pytest.approx(stored["bf1/chair"], abs=1e-6, nan_ok=True)
    for env in ENVS:  # one picture per floor beside its predictions: prediction | ground truth | observed
        picture = out / "semmap" / f"{env}.png"
        assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and picture.stat().st_size > 1000


def test_cfg_exclude_labels_override_the_data_module(
    tiny_ckpt: Path, floor_root: Path, tmp_path: Path
) -> None:
    cfg = _eval_cfg(tiny_ckpt, floor_root, tmp_path, extra=["exclude_labels=[3]"], exclude=[5], envs=1)
    results = evaluate(cfg)
    assert results["exclude_labels"] == (3,)
    assert math.isnan(float(results["bf1"][3])) and float(results["miou"]) == pytest.approx(
        np.nanmean(np.delete(results["iou"].numpy(), 3))
    )


def test_mode_selection(floor_root: Path) -> None:
    stand_in = FloorStandIn(str(floor_root), RESOLUTION)
    cfg = OmegaConf.create({"split": "test", "whole_floor": "auto"})
    assert use_whole_floor(cfg, stand_in)
    assert not use_whole_floor(OmegaConf.create({"split": "val", "whole_floor": "auto"}), stand_in)
    assert not use_whole_floor(cfg, object())  # crop data modules stay crop-level
    with pytest.raises(ValueError, match="no whole-floor tours"):
        use_whole_floor(OmegaConf.create({"split": "test", "whole_floor": True}), object())


def test_api_resolution_device_and_output_checks(floor_root: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = build_trans4map("mit_b0", "gru", map_size=(20, 20), resolution=RESOLUTION)
    tours = WholeFloorTours(floor_root, ENVS[:1], RESOLUTION)
    pred = predict_tour(model.eval(), tours[0], chunk_frames=FRAMES)
    assert pred.semmap.shape == FLOOR and pred.semmap.dtype == torch.int64 and pred.observed.any()
    model.train()
    results = evaluate_tours(model, tours, exclude_labels=[5])  # no output_dir: nothing written
    assert model.training  # mode restored
    assert set(results["scenes"]) == {ENVS[0]} and results["scenes"][ENVS[0]]["frames"] == FRAMES
    with pytest.raises(ValueError, match=r"0\.02 m"):
        evaluate_tours(model, WholeFloorTours(floor_root, ENVS[:1], 0.02))
    with pytest.raises(ValueError, match="overwrite the ground truth"):
        evaluate_tours(model, tours, output_dir=floor_root)
    assert resolve_device("cpu").type == "cpu"
    if not torch.cuda.is_available():
        assert resolve_device("auto").type == "cpu"
        with pytest.raises(ValueError, match="GPU"):
            resolve_device("cuda")


def test_whole_floor_eval_on_the_mp3d_fixture(tiny_ckpt: Path, tmp_path: Path) -> None:
    """``t4m-eval data=mp3d_fixture split=test``: the fixture is written on first use, then evaluated."""
    root, out = tmp_path / "mp3d", tmp_path / "eval"
    cfg = compose_config(
        "eval",
        [
            "data=mp3d_fixture",
            f"data.root={root}",
            "~data.envs",
            "+data.envs={test: 1}",  # only the test scene (the default writes train and val ones too)
            "data.tour_frames=4",
            f"ckpt_path={tiny_ckpt}",
            "split=test",
            f"paths.output_dir={out}",
            "device=cpu",
            "chunk_frames=3",
        ],
    )
    results = evaluate(cfg)
    (env,) = results["scenes"]
    tour = WholeFloorTours(root, [env], RESOLUTION)[0]
    with h5py.File(out / "semmap" / f"{env}.h5", "r") as f:
        assert f["semmap"].shape == tour.map_size and f["semmap"].dtype == np.uint8
        # the model's projection of the tour observes exactly the fixture's ground-truth mask
        assert np.array_equal(np.asarray(f["observed_map"]), tour.observed.numpy())
    stored = json.loads((out / "metrics.json").read_text())
    assert 0.0 <= stored["acc"] <= 1.0 and "miou" in stored and "mbf1" in stored
