"""t4m-eval refuses data whose map cells are not the checkpoint's, naming the data configs that fit."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from t4m.cli.errors import UsageError
from t4m.cli.evaluate import check_geometry, evaluate, fitting_data
from t4m.training.callbacks import CONFIG_KEY
from tests.conftest import compose_config

PAPER = OmegaConf.create({"map_size": [250, 250], "resolution": 0.02})
TINY = OmegaConf.create({"map_size": [100, 100], "resolution": 0.05})


def test_check_geometry_names_the_fitting_data_configs() -> None:
    check_geometry(TINY, TINY, "a.ckpt", whole_floor=False)  # same cells: nothing to say
    with pytest.raises(UsageError) as caught:  # a converted published model on the tiny world's crops
        check_geometry(PAPER, TINY, "converted.ckpt", whole_floor=False)
    message = str(caught.value)
    assert (
        "converted.ckpt" in message
        and "data.map_size (100, 100)" in message
        and "data.resolution 0.05" in message
    )
    assert (
        "data=synthetic_paper" in message and "data=mp3d" in message and "data=synthetic_tiny" not in message
    )
    # whole floors take their size from the floor maps: only the resolution counts
    check_geometry(PAPER, OmegaConf.create({"map_size": [100, 100], "resolution": 0.02}), "a.ckpt", True)
    with pytest.raises(UsageError, match=r"data\.resolution 0\.05 \(the checkpoint's: 0\.02\)"):
        check_geometry(PAPER, TINY, "a.ckpt", whole_floor=True)


def test_eval_refuses_before_building_anything(tmp_path: Path) -> None:
    trained = compose_config("train", [f"paths.output_dir={tmp_path}", f"paths.data_dir={tmp_path}"])
    cfg = compose_config(
        "eval",
        [
            f"ckpt_path={tmp_path / 'tiny.ckpt'}",
            "data=synthetic_paper",
            f"paths.output_dir={tmp_path / 'eval'}",
            f"paths.data_dir={tmp_path}",
        ],
    )
    config = OmegaConf.to_container(trained, resolve=True)
    torch.save({"state_dict": {}, CONFIG_KEY: config}, tmp_path / "tiny.ckpt")
    with pytest.raises(UsageError, match=r"data=mp3d_fixture or data=synthetic_tiny"):
        evaluate(cfg)
    assert not (tmp_path / "synthetic_paper").exists()  # the paper-size world was not built


def test_fitting_data_names_the_configs_of_a_map_geometry() -> None:
    assert fitting_data({"map_size": (250, 250), "resolution": 0.02}) == [
        "mp3d",
        "replica",
        "synthetic_paper",
    ]
    assert fitting_data({"map_size": (100, 100), "resolution": 0.05}) == ["mp3d_fixture", "synthetic_tiny"]
    assert fitting_data({"map_size": (20, 20), "resolution": 0.05}) == []
