"""The declared records: docs/data.md lists them, writers store them, loaders build the declared batch."""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from torch.utils.data import default_collate

from t4m.data.smnet import SMNetCrops
from t4m.layout import CROP, RECORDS, TOUR, Batch, Record, Sample, fields
from t4m.layout.schema import Field

DOCS = Path(__file__).parents[2] / "docs" / "data.md"
_ROW = re.compile(r"^\| `([a-z_]+)` \| `(\([^`]*\))` \| ([a-z0-9]+)")


def _section(heading: str) -> str:
    """The text of the docs/data.md section whose ``###`` heading contains ``heading``."""
    sections = DOCS.read_text().split("\n### ")
    found = [s for s in sections if heading in s.splitlines()[0]]
    assert len(found) == 1, f"docs/data.md has {len(found)} sections headed with {heading!r}"
    return found[0]


def _table(section: str) -> set[tuple[str, str, str]]:
    """``(key, shape, dtype)`` of every dataset row of the section's tables (attribute rows left out)."""
    return {m.groups() for line in section.splitlines() if (m := _ROW.match(line))}


def _declared(items: tuple[Field, ...] | Record) -> set[tuple[str, str, str]]:
    return {(f.key, f.shape_text, f.dtype) for f in items}


@pytest.mark.parametrize("record", [r for r in RECORDS if r is not TOUR], ids=lambda r: r.name)
def test_docs_tables_list_each_record(record: Record) -> None:
    assert _table(_section(f"`{record.path}`")) == _declared(record)


def test_docs_tours_name_the_tour_record() -> None:
    section = _section(f"`{TOUR.path}`")
    assert all(f"`{key}`" in section for key in TOUR.keys)
    assert set(TOUR.keys) <= set(CROP.keys)


def test_docs_batch_table_is_the_declared_batch() -> None:
    assert _table(_section("`t4m.layout.Batch`")) == _declared(fields(Batch))


def _check_files(root: Path) -> set[str]:
    """Assert every HDF5 file of the records under ``root`` holds declared datasets only, with their dtype and
    shape; return the names of the records found."""
    found = set()
    for record in RECORDS:
        for path in sorted(
            root.glob(record.path.replace("{env}_{k}", "*").replace("{env}", "*").replace("{split}", "*"))
        ):
            with h5py.File(path, "r") as f:
                assert set(record.required) <= set(f) <= set(record.keys), path
                for key in f:
                    field = record[key]
                    assert f[key].dtype == np.dtype(field.dtype), (path, key)
                    assert field.fits_shape(f[key].shape), (path, key, f[key].shape)
            found.add(record.name)
    return found


def test_written_files_hold_the_declared_dtypes_and_shapes(tiny_world: Path, mp3d_like: Path) -> None:
    assert _check_files(tiny_world) | _check_files(mp3d_like) == {r.name for r in RECORDS}


def test_samples_and_batches_are_the_declared_dicts(tiny_world: Path) -> None:
    names = [p.stem for p in sorted((tiny_world / "smnet_training_data").glob("*.h5"))][:2]
    crops = SMNetCrops(tiny_world, names)
    samples = [crops[0], crops[1]]
    for declared, value in ((fields(Sample), samples[0]), (fields(Batch), default_collate(samples))):
        assert {f.key for f in declared if f.required} <= set(value) <= {f.key for f in declared}
        for field in declared:
            if field.key not in value or field.dtype == "str":
                continue
            tensor = value[field.key]
            assert str(tensor.dtype) == f"torch.{field.dtype}", field.key
            assert field.fits_shape(tuple(tensor.shape)), (field.key, tuple(tensor.shape))
