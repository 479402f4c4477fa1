"""Backbone weight files of every supported format load into ``model.encoder.pretrained`` exactly."""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Callable
from pathlib import Path

import hydra
import numpy as np
import pytest
import torch
from torch import Tensor

from t4m.compat import (
    CheckpointMismatchError,
    backbone_state_from,
    load_state_dict,
    read_checkpoint,
    read_state_dict,
    read_t4m_checkpoint,
    t4m_to_published,
)
from t4m.compat.formats import T4M_CONFIG_KEY
from t4m.models.encoder import EgocentricEncoder, build_encoder, load_backbone_state_dict
from t4m.training.callbacks import CONFIG_KEY
from tests.compat.conftest import randomize, tiny_model
from tests.conftest import compose_config

X = torch.randn(2, 3, 32, 48, generator=torch.Generator().manual_seed(0))


def mit_keys(encoder: EgocentricEncoder) -> dict[str, Tensor]:
    """The official MiT keys of an encoder's backbone (``patch_embed1.proj.weight``, ...)."""
    return dict(encoder.backbone.model.state_dict())


def classifier(seed: int = 0) -> dict[str, Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return {
        "head.weight": torch.randn(1000, 256, generator=gen),
        "head.bias": torch.randn(1000, generator=gen),
    }


def segformer_ade20k(mit: dict[str, Tensor]) -> dict:
    decode_head = {
        "decode_head.linear_c1.proj.weight": torch.randn(256, 32),
        "decode_head.linear_fuse.conv.weight": torch.randn(256, 1024, 1, 1),
        "decode_head.linear_fuse.bn.running_mean": torch.zeros(256),
        "decode_head.linear_pred.weight": torch.randn(150, 256, 1, 1),
    }
    meta = {"CLASSES": ("wall", "building"), "PALETTE": [[120, 120, 120], [180, 120, 120]], "iter": 160000}
    return {"meta": meta, "state_dict": {**{f"backbone.{k}": v for k, v in mit.items()}, **decode_head}}


def published_checkpoint(encoder: EgocentricEncoder) -> dict:
    model = tiny_model()
    model.encoder.load_state_dict(encoder.state_dict())
    return {
        "model_state": t4m_to_published(model.state_dict()),
        "optimizer_state": {
            "state": {},
            "param_groups": [{"lr": 6e-5, "betas": (0.9, 0.999), "params": [0]}],
        },
        "scheduler_state": {"base_lrs": [6e-5], "last_epoch": 3, "lr_lambdas": [None]},
        "epoch": 3,
        "iter": 1200,
        "best_iou": np.float64(0.31),
    }


FORMATS: dict[str, Callable[[dict[str, Tensor], EgocentricEncoder], object]] = {
    "plain": lambda mit, enc: mit,
    "plain-ddp": lambda mit, enc: {f"module.{k}": v for k, v in mit.items()},
    "timm-state_dict": lambda mit, enc: {"state_dict": mit, "epoch": 7, "arch": "mit_b0"},
    "timm-model": lambda mit, enc: {"model": mit, "optimizer": {"state": {}}},
    "timm-ema": lambda mit, enc: {"state_dict_ema": mit, "epoch": 7},
    "mit-imagenet": lambda mit, enc: {**mit, **classifier()},
    "segformer-ade20k": lambda mit, enc: segformer_ade20k(mit),
    "t4m-encoder": lambda mit, enc: enc.state_dict(),
    "trans4map-published": lambda mit, enc: published_checkpoint(enc),
}


@pytest.fixture(scope="module")
def source() -> EgocentricEncoder:
    torch.manual_seed(3)
    return randomize(build_encoder("mit_b0"), seed=3).eval()


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_format_round_trips(fmt: str, source: EgocentricEncoder, tmp_path: Path) -> None:
    path = tmp_path / f"{fmt}.pth"
    torch.save(FORMATS[fmt](mit_keys(source), source), path)
    torch.manual_seed(1)
    loaded = build_encoder("mit_b0", pretrained=path).eval()
    loaded.head.load_state_dict(source.head.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(loaded(X), source(X), rtol=0, atol=0)
    for got, want in zip(
        loaded.backbone.state_dict().values(), source.backbone.state_dict().values(), strict=True
    ):
        assert torch.equal(got, want)


def test_pretrained_from_the_hydra_config(source: EgocentricEncoder, tmp_path: Path) -> None:
    path = tmp_path / "mit_b0.pth"
    torch.save({**mit_keys(source), **classifier()}, path)
    cfg = compose_config("train", [f"model.encoder.pretrained={path}", f"paths.output_dir={tmp_path}"])
    encoder = hydra.utils.instantiate(cfg.model.encoder)
    assert torch.equal(
        encoder.backbone.model.block4[1].mlp.fc2.weight, source.backbone.model.block4[1].mlp.fc2.weight
    )


def test_backbone_state_from_renames_to_the_target(source: EgocentricEncoder) -> None:
    mit = mit_keys(source)
    state = backbone_state_from(segformer_ade20k(mit)["state_dict"], source.backbone)
    assert set(state) == set(source.backbone.state_dict())
    # a bare MixTransformer as the target takes the official names as they are
    assert set(backbone_state_from({**mit, **classifier()}, source.backbone.model)) == set(mit)


def test_read_state_dict_unwraps_and_reads_numpy_scalars(source: EgocentricEncoder, tmp_path: Path) -> None:
    path = tmp_path / "published.pth"
    torch.save(published_checkpoint(source), path)
    assert float(read_checkpoint(path)["best_iou"]) == pytest.approx(0.31)
    state = read_state_dict(path)
    assert "encoder.patch_embed1.proj.weight" in state and "rnn_r.weight_ih" in state  # module. removed


def mismatch_file(tmp_path: Path, source: EgocentricEncoder) -> Path:
    mit = mit_keys(source)
    del mit["norm4.weight"], mit["norm4.bias"]  # 2 missing
    mit["block1.0.attn.extra.weight"] = torch.zeros(3)  # 1 unexpected
    mit["patch_embed1.proj.weight"] = torch.zeros(64, 3, 7, 7)  # 1 wrong shape
    path = tmp_path / "mismatch.pth"
    torch.save({"state_dict": mit}, path)
    return path


def test_mismatch_raises_one_clear_error(source: EgocentricEncoder, tmp_path: Path) -> None:
    path = mismatch_file(tmp_path, source)
    before = {k: v.clone() for k, v in source.state_dict().items()}
    with pytest.raises(CheckpointMismatchError) as info:
        load_backbone_state_dict(source.backbone, path)
    message = str(info.value)
    assert str(path) in message
    assert "2 missing, 1 unexpected, 1 with a size mismatch" in message
    assert "model.norm4.weight" in message and "model.norm4.bias" in message
    assert "model.block1.0.attn.extra.weight" in message
    assert "model.patch_embed1.proj.weight (64, 3, 7, 7) vs (32, 3, 7, 7)" in message
    assert "strict=False" in message
    assert isinstance(info.value, RuntimeError) and info.value.report.mismatched
    assert all(torch.equal(before[k], v) for k, v in source.state_dict().items())  # nothing loaded
    with pytest.raises(CheckpointMismatchError, match="size mismatch"):
        build_encoder("mit_b0", pretrained=path)


def test_partial_load_reports_what_was_skipped(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    torch.manual_seed(0)
    source = randomize(build_encoder("mit_b0"), seed=5)
    path = mismatch_file(tmp_path, source)
    torch.manual_seed(1)
    target = build_encoder("mit_b0")
    untouched = target.backbone.model.norm4.weight.clone()
    first_conv = target.backbone.model.patch_embed1.proj.weight.clone()
    with caplog.at_level(logging.WARNING, logger="t4m.compat"):
        report = load_backbone_state_dict(target.backbone, path, strict=False)
    assert report.missing == ["model.norm4.weight", "model.norm4.bias"]
    assert report.unexpected == ["model.block1.0.attn.extra.weight"]
    assert report.mismatched == [("model.patch_embed1.proj.weight", (64, 3, 7, 7), (32, 3, 7, 7))]
    assert len(report.loaded) == len(target.backbone.state_dict()) - 3
    assert "2 missing" in caplog.text and "model.norm4.weight" in caplog.text
    assert torch.equal(target.backbone.model.norm4.weight, untouched)
    assert torch.equal(target.backbone.model.patch_embed1.proj.weight, first_conv)
    assert torch.equal(
        target.backbone.model.block2[0].mlp.fc1.weight, source.backbone.model.block2[0].mlp.fc1.weight
    )


def test_wrong_size_lists_every_kind(tmp_path: Path) -> None:
    path = tmp_path / "mit_b2.pth"
    b2 = build_encoder("mit_b2", device="meta").backbone.model.state_dict()
    torch.save({k: torch.zeros(v.shape) for k, v in b2.items()}, path)
    with pytest.raises(CheckpointMismatchError) as info:
        build_encoder("mit_b0", pretrained=path)
    report = info.value.report
    assert report.unexpected and report.mismatched and not report.missing
    assert "more)" in str(info.value)  # long lists are cut


def test_load_state_dict_strict_passes_silently() -> None:
    module = torch.nn.Linear(2, 3)
    report = load_state_dict(module, {"weight": torch.ones(3, 2), "bias": torch.zeros(3)})
    assert report.complete and torch.equal(module.weight, torch.ones(3, 2))


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "nowhere" / "mit_b0.pth"
    with pytest.raises(FileNotFoundError, match=str(path)):
        read_state_dict(path)
    with pytest.raises(FileNotFoundError, match=str(path)):
        load_backbone_state_dict(build_encoder("mit_b0").backbone, path)


@pytest.mark.parametrize("head", [b"", b"PK\x03\x04", b"\x80\x02"])
def test_corrupt_file_names_the_path(head: bytes, tmp_path: Path) -> None:
    path = tmp_path / "corrupt.pth"
    path.write_bytes(head + os.urandom(2000))
    with pytest.raises(ValueError, match=f"cannot read {path}"):
        read_state_dict(path)
    with pytest.raises(ValueError, match=str(path)):
        read_t4m_checkpoint(path)


def test_file_without_state_dict(tmp_path: Path) -> None:
    path = tmp_path / "meta.pth"
    torch.save({"epoch": 3, "config": "x"}, path)
    with pytest.raises(ValueError, match=rf"{path} holds no state dict.*found \['config', 'epoch'\]"):
        read_state_dict(path)


def test_pickled_objects_need_trust(tmp_path: Path) -> None:
    path = tmp_path / "lightning.ckpt"
    weights = {"weight": torch.ones(2)}
    torch.save({"state_dict": weights, "factory": functools.partial(max, 1)}, path)
    with pytest.raises(ValueError, match=r"functools\.partial.*trusted=True"):
        read_state_dict(path)
    assert torch.equal(read_state_dict(path, trusted=True)["weight"], weights["weight"])


def test_t4m_checkpoint_reader(tmp_path: Path, source: EgocentricEncoder) -> None:
    assert T4M_CONFIG_KEY == CONFIG_KEY
    path = tmp_path / "published.pth"
    torch.save(published_checkpoint(source), path)
    with pytest.raises(ValueError, match="t4m-convert"):
        read_t4m_checkpoint(path)
    with pytest.raises(FileNotFoundError, match="Checkpoint not found"):
        read_t4m_checkpoint(tmp_path / "missing.ckpt")
