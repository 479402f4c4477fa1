"""Atomic writes: a failed write leaves the previous file whole, and no temporary file stays behind."""

from __future__ import annotations

from pathlib import Path

import h5py
import pytest
import torch

from t4m.evaluation import write_prediction
from t4m.files import atomic_path, atomic_write_text


def test_failed_write_keeps_the_previous_file(tmp_path: Path) -> None:
    target = atomic_write_text(tmp_path / "metrics.json", '{"miou": 0.4}')
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text('{"mi')
        raise RuntimeError("killed while writing")
    assert target.read_text() == '{"miou": 0.4}'
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_prediction_is_written_whole_or_not_at_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    semmap, observed = torch.randint(0, 13, (5, 6)), torch.rand(5, 6) > 0.5
    path = write_prediction(tmp_path, "env", semmap, observed)
    with h5py.File(path) as f:
        assert (f["semmap"][()] == semmap.numpy()).all() and (f["observed_map"][()] == observed.numpy()).all()

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(h5py.File, "create_dataset", fail, raising=False)
    monkeypatch.setattr(h5py.Group, "create_dataset", fail)
    with pytest.raises(OSError, match="disk full"):
        write_prediction(tmp_path, "env", torch.zeros(5, 6, dtype=torch.long), observed)
    with h5py.File(path) as f:
        assert (f["semmap"][()] == semmap.numpy()).all()
    assert [p.name for p in (tmp_path / "semmap").iterdir()] == ["env.h5"]
