"""Two-process CPU DDP fits (tests/training/ddp_run.py): an unreadable crop on one process, Table 3's
resources over the processes, validation without repeated crops, the val loss of a process whose val crops
were all unreadable, each process's random states resumed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
import torch

from tests.conftest import REPO, run_python

VAL_CROPS = 3  # odd: a padding sampler would evaluate one crop twice


def _fit(root: Path, out: Path, bad: str, ckpt: Path | None = None) -> list[dict[str, Any]]:
    out.mkdir(parents=True)
    args = [str(root), str(out), bad, *([str(ckpt)] if ckpt else [])]
    run_python(["-m", "tests.training.ddp_run", *args], cwd=REPO, timeout=300)
    return [torch.load(out / f"rank{r}.pt", weights_only=False) for r in (0, 1)]


@pytest.fixture(scope="module")
def runs(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A one-epoch fit with an unreadable training crop and three val crops, then its resume, in which the
    one val crop of process 1 (crops go to processes in turn) is unreadable too."""
    tmp = tmp_path_factory.mktemp("ddp_fit")
    root = tmp / "world"
    shutil.copytree(tiny_world, root)
    splits = json.loads((root / "splits.json").read_text())
    splits["val"] = splits["val"][:VAL_CROPS]
    (root / "splits.json").write_text(json.dumps(splits))
    bad = splits["train"][2]
    first = _fit(root, tmp / "first", bad)
    ckpt = tmp / "first" / "checkpoints" / "last.ckpt"
    resumed = _fit(root, tmp / "resumed", f"{bad},{splits['val'][1]}", ckpt)
    return {"first": first, "resumed": resumed, "ckpt": ckpt, "train_crops": len(splits["train"])}


def test_an_unreadable_crop_on_one_process_is_stepped_over_and_counted_once(runs: dict[str, Any]) -> None:
    first = runs["first"]
    assert sorted(r["empty_batches"] for r in first) == [0, 1]  # one process had a batch of no crop...
    assert first[0]["global_step"] == first[1]["global_step"] == runs["train_crops"] // 2  # ...and stepped
    for a, b in zip(first[0]["weights"], first[1]["weights"], strict=True):
        assert torch.equal(a, b)  # the processes stayed in step
    assert [r["skipped"] for r in first] == [1.0, 1.0]  # summed over the processes


def test_resources_are_combined_over_the_processes(runs: dict[str, Any]) -> None:
    first = runs["first"]
    summaries = [r["resources"] for r in first]
    assert summaries[0] == summaries[1]
    res = summaries[0]
    assert res["resources/world_size"] == 2.0
    assert res["resources/train_crops_per_epoch"] == runs["train_crops"] - 1  # both shards, not the bad one
    # one process's peak: process 1, a child of process 0, is not added to process 0's (which would double it)
    own = [r["own_peak_rss"] for r in first]
    assert 0.5 * max(own) < res["resources/peak_rss_bytes"] < 1.5 * max(own)
    assert "resources/peak_accelerator_bytes" not in res  # on the CPU


def test_validation_sees_every_crop_once(runs: dict[str, Any]) -> None:
    first = runs["first"]
    alone = first[0]["single_process_confusion"]
    assert int(alone.sum()) > 0
    for r in first:
        assert torch.equal(r["val_confusion"], alone)


def test_each_process_resumes_its_own_random_states(runs: dict[str, Any]) -> None:
    state = torch.load(runs["ckpt"], weights_only=True)["callbacks"]["ResumeState"]
    saved = [ranks["torch"] for ranks in state["rng_ranks"]]
    assert not torch.equal(saved[0], saved[1])  # the processes drew differently
    assert torch.equal(state["rng"]["torch"], saved[0])  # what earlier t4m versions read
    for rank, record in enumerate(runs["resumed"]):
        assert torch.equal(record["rng_at_start"], saved[rank])


def test_a_process_without_readable_val_crops_logs_the_val_loss_of_the_others(runs: dict[str, Any]) -> None:
    for run in ("first", "resumed"):
        records = runs[run]
        assert records[0]["val_loss"] == records[1]["val_loss"]  # every process logs the same mean...
        # ...over the crops read (a crop's loss weighed by its crops, a process without any adding nothing)
        assert records[0]["val_loss"] == pytest.approx(records[0]["single_process_val_loss"], rel=1e-5)
        for r in records:
            assert torch.equal(r["val_confusion"], records[0]["single_process_confusion"])
