"""``t4m-convert``: a published checkpoint becomes a t4m checkpoint that t4m-eval reads."""

from __future__ import annotations

from pathlib import Path

import hydra
import pytest
import torch
from omegaconf import OmegaConf

from t4m.cli.convert import SOURCE_KEY, main
from t4m.cli.evaluate import evaluate, load_checkpoint
from t4m.models.encoder import build_encoder
from t4m.models.trans4map import build_trans4map
from t4m.training.callbacks import CONFIG_KEY
from t4m.training.tasks import Trans4MapTask
from tests.compat.conftest import MAP, RESOLUTION, run, tiny_inputs, tiny_model
from tests.compat.test_published import save_published
from tests.conftest import TINY_SIZES, compose_config


@pytest.mark.parametrize("memory", ["bam", "gru"])
def test_convert_then_load_reproduces_outputs(memory: str, tmp_path: Path, capsys) -> None:
    source = tiny_model(memory, seed=4)
    published = tmp_path / "published.pth"
    save_published(source, published)
    out = tmp_path / "converted" / "t4m.ckpt"
    main([str(published), str(out), "--map-size", *map(str, MAP), "--resolution", str(RESOLUTION)])
    # no packaged data config holds 20 x 20 maps: the hint asks for one of the checkpoint's size
    assert f"t4m-eval ckpt_path={out} data=DATA" in capsys.readouterr().out

    checkpoint = load_checkpoint(out)
    assert torch.load(out, weights_only=True).keys() == checkpoint.keys()  # safe to read
    config = checkpoint[CONFIG_KEY]
    assert config["model"]["encoder"]["backbone"] == "mit_b0"
    assert config["model"]["memory"]["name"] == memory
    assert config["model"]["projector"]["map_size"] == list(MAP)
    assert config["data"]["resolution"] == RESOLUTION
    assert config["paths"]["output_dir"] == str(out.parent.resolve())
    assert checkpoint[SOURCE_KEY]["epoch"] == 10 and checkpoint[SOURCE_KEY]["best_iou"] == pytest.approx(0.4)
    assert all(k.startswith("net.") for k in checkpoint["state_dict"])

    task = hydra.utils.instantiate(OmegaConf.create(config).model)  # as t4m-eval does
    assert isinstance(task, Trans4MapTask)
    task.load_state_dict(checkpoint["state_dict"])
    inputs = tiny_inputs(batch=1, steps=2, seed=3)
    torch.testing.assert_close(run(task.net.eval(), inputs), run(source, inputs), rtol=0, atol=0)

    # the converted checkpoint also serves as backbone weights
    encoder = build_encoder("mit_b0", pretrained=out)
    assert torch.equal(encoder.backbone.model.norm2.weight, source.encoder.backbone.model.norm2.weight)


def test_convert_with_flags_that_do_not_fit(tmp_path: Path, capsys) -> None:
    published = tmp_path / "published.pth"
    save_published(tiny_model("bam"), published)
    with pytest.raises(SystemExit) as info:
        main([str(published), str(tmp_path / "x.ckpt"), "--encoder", "mit_b1", "--map-size", "20", "20"])
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert "t4m-convert: error: Cannot load" in err and "size mismatch" in err and str(published) in err
    assert not (tmp_path / "x.ckpt").exists()


def test_convert_missing_and_corrupt_files(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "missing.pth"
    with pytest.raises(SystemExit):
        main([str(missing), str(tmp_path / "x.ckpt")])
    assert str(missing) in capsys.readouterr().err
    corrupt = tmp_path / "corrupt.pth"
    corrupt.write_bytes(b"\x00\x01garbage" * 100)
    with pytest.raises(SystemExit):
        main([str(corrupt), str(tmp_path / "x.ckpt")])
    assert f"cannot read {corrupt}" in capsys.readouterr().err


def test_smnet_checkpoint_is_refused(tmp_path: Path, capsys) -> None:
    state = {k: v for k, v in tiny_model("gru").state_dict().items() if not k.startswith("encoder.")}
    published = tmp_path / "smnet.pth"
    torch.save(
        {"model_state": {f"module.{k.removeprefix('memory.')}": v for k, v in state.items()}}, published
    )
    with pytest.raises(SystemExit):
        main([str(published), str(tmp_path / "x.ckpt")])
    assert "holds no MiT encoder" in capsys.readouterr().err


def test_t4m_eval_runs_a_converted_checkpoint(tiny_world: Path, tmp_path: Path) -> None:
    published = tmp_path / "published.pth"
    torch.manual_seed(0)
    save_published(build_trans4map("mit_b0", "bam", map_size=(100, 100), resolution=0.05), published)
    out = tmp_path / "t4m.ckpt"
    main([str(published), str(out), "--map-size", "100", "100", "--resolution", "0.05"])
    cfg = compose_config(
        "eval",
        [
            f"ckpt_path={out}",
            f"data.root={tiny_world}",
            f"data.num_train={TINY_SIZES['train']}",
            f"data.num_val={TINY_SIZES['val']}",
            f"paths.output_dir={tmp_path / 'eval'}",
        ],
    )
    results = evaluate(cfg)
    assert 0.0 <= float(results["acc"]) <= 1.0
    assert (tmp_path / "eval" / "metrics.json").exists()
