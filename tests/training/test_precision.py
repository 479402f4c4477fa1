"""The GPU precision policy: bf16 falls back to float32 where the device has no native bf16 (on CUDA in the
training process, never initialising CUDA when the trainer is built), bf16-true / 16-true are refused."""

from __future__ import annotations

import pickle
import warnings
from types import SimpleNamespace

import pytest
import torch
from omegaconf import OmegaConf

from t4m.cli.config import build_trainer
from t4m.training import precision
from t4m.training.callbacks import CONFIG_KEY, StoreConfig


def test_other_precisions_pass_through():
    assert precision.resolve_precision("32-true", "cpu") == "32-true"
    assert precision.resolve_precision("16-mixed", "gpu") == "16-mixed"
    assert precision.resolve_precision(64, "cpu") == 64


@pytest.mark.parametrize(("value", "instead"), [("bf16-true", "bf16-mixed"), ("16-true", "16-mixed")])
def test_half_true_precisions_are_refused(value, instead):
    for accelerator in ("cpu", "gpu"):
        with pytest.raises(ValueError, match=f"trainer.precision={instead}"):
            precision.resolve_precision(value, accelerator)


def test_bf16_kept_where_native(monkeypatch):
    monkeypatch.setattr(precision, "bf16_supported", lambda device: True)
    assert precision.resolve_precision("bf16-mixed", "cpu") == "bf16-mixed"


def test_bf16_falls_back_to_float32_on_the_cpu_with_a_warning(monkeypatch):
    monkeypatch.setattr(precision, "bf16_supported", lambda device: False)
    with pytest.warns(UserWarning, match="no native bfloat16"):
        assert precision.resolve_precision("bf16-mixed", "cpu") == "32-true"


def _no_cuda_init(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("CUDA was initialised")

    monkeypatch.setattr(torch.cuda, "_lazy_init", refuse)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", refuse)
    monkeypatch.setattr(torch.cuda, "get_device_properties", refuse)


def test_bf16_on_cuda_is_decided_at_the_first_autocast(monkeypatch):
    _no_cuda_init(monkeypatch)
    plugin = precision.resolve_precision("bf16-mixed", "gpu")
    assert isinstance(plugin, precision.DeferredBf16Mixed) and plugin.native is None
    assert precision.resolve_precision("bf16-mixed", "gpu", strategy="fsdp") == "bf16-mixed"  # FSDP's own
    monkeypatch.setattr(precision, "bf16_supported", lambda device: False)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda *args: "old GPU")
    with pytest.warns(UserWarning, match="old GPU has no native bfloat16.*16-mixed"):
        context = plugin.autocast_context_manager()
    assert not context._enabled and plugin.native is False
    assert not plugin.autocast_context_manager()._enabled  # decided once: no second warning
    native = precision.DeferredBf16Mixed()
    monkeypatch.setattr(precision, "bf16_supported", lambda device: True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # without CUDA, torch.autocast("cuda") turns itself off
        assert native.autocast_context_manager().fast_dtype == torch.bfloat16
    assert native.native is True


def _trainer_on(device: str, plugin=None):
    strategy = SimpleNamespace(root_device=torch.device(device), precision_plugin=plugin)
    return SimpleNamespace(strategy=strategy, precision=getattr(plugin, "precision", "32-true"))


def test_float32_matmul_precision_is_set_in_every_cuda_process(monkeypatch):
    calls = []
    monkeypatch.setattr(torch, "set_float32_matmul_precision", calls.append)
    callback = pickle.loads(pickle.dumps(precision.Float32MatmulPrecision("high")))  # as ddp_spawn copies it
    callback.setup(_trainer_on("cpu"), None, "fit")
    assert calls == []
    callback.setup(_trainer_on("cuda"), None, "fit")
    assert calls == ["high"]


def test_build_trainer_sets_matmul_precision_through_a_callback():
    trainer_cfg = {"_target_": "lightning.Trainer", "accelerator": "cpu", "float32_matmul_precision": "high"}
    cfg = OmegaConf.create({"trainer": trainer_cfg})
    trainer = build_trainer(cfg, callbacks=[], loggers=[])
    assert [c.value for c in trainer.callbacks if isinstance(c, precision.Float32MatmulPrecision)] == ["high"]


def test_trained_precision_names_the_float32_fallback(monkeypatch):
    plugin = precision.DeferredBf16Mixed()
    assert precision.trained_precision(_trainer_on("cuda", plugin)) == "bf16-mixed"  # not decided yet
    plugin.native = False
    assert precision.trained_precision(_trainer_on("cuda", plugin)) == "32-true"
    plugin.native = True
    assert precision.trained_precision(_trainer_on("cuda", plugin)) == "bf16-mixed"


def test_stored_config_records_the_trained_precision():
    plugin = precision.DeferredBf16Mixed()
    plugin.native = False
    config = {"trainer": {"precision": "bf16-mixed", "max_epochs": 1}}
    checkpoint = {}
    StoreConfig(config).on_save_checkpoint(_trainer_on("cuda", plugin), None, checkpoint)
    assert checkpoint[CONFIG_KEY]["trainer"] == {"precision": "32-true", "max_epochs": 1}
    assert config["trainer"]["precision"] == "bf16-mixed"  # the run's own config is left as composed


def test_deterministic_warns_instead_of_raising_on_cuda():
    assert precision.deterministic_mode(True, "cpu") is True
    assert precision.deterministic_mode("warn", "gpu") == "warn"
    with pytest.warns(UserWarning, match="no deterministic"):
        assert precision.deterministic_mode(True, "gpu") == "warn"


def test_accelerator_devices():
    assert precision.accelerator_device("gpu") == torch.device("cuda")
    assert precision.accelerator_device("cpu") == torch.device("cpu")
    assert precision.accelerator_device("mps") is None
    assert precision.accelerator_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert precision.resolve_precision("bf16-mixed", "mps") == "bf16-mixed"  # left to Lightning
