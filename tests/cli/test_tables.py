"""t4m-tables on a fake Hydra multirun folder."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from t4m.cli.tables import main
from t4m.reporting import load_multirun, parse_overrides, sort_runs

RUNS = {
    "0": (
        ["model/encoder=mit_b1", "data=mp3d"],
        {"acc": 0.9012, "mrecall": 0.4, "mprecision": 0.5, "miou": 0.3},
    ),
    "1": (
        ["model/encoder=mit_b2", "data=mp3d"],
        {"acc": 0.9134, "mrecall": 0.45, "mprecision": 0.55, "miou": 0.35, "iou/chair": 0.123456},
    ),
    "2": (["model/encoder=mit_b3", "data=mp3d"], None),
    "10": (
        ["model/encoder=mit_b4", "+seed=3"],
        {"acc": 0.8, "mrecall": 0.2, "mprecision": None, "miou": 0.25},
    ),
}


def write_multirun(root):
    root.mkdir(parents=True, exist_ok=True)
    (root / "multirun.yaml").write_text("hydra:\n  mode: MULTIRUN\n")
    for job, (overrides, metrics) in RUNS.items():
        hydra = root / job / ".hydra"
        hydra.mkdir(parents=True)
        (hydra / "overrides.yaml").write_text("".join(f"- {line}\n" for line in overrides))
        if metrics is not None:
            (root / job / "metrics.json").write_text(json.dumps(metrics))
    return root


def table_lines(text):
    return [
        [cell.strip() for cell in line.strip().strip("|").split("|")] for line in text.strip().splitlines()
    ]


def test_parse_overrides():
    assert parse_overrides(["a.b=1", "+c=x=y", "~d"]) == {"a.b": "1", "+c": "x=y", "~d": ""}


def test_load_multirun_orders_jobs_numerically(tmp_path):
    runs = load_multirun(write_multirun(tmp_path))
    assert [run.name for run in runs] == ["0", "1", "2", "10"]
    assert runs[1].overrides == {"model/encoder": "mit_b2", "data": "mp3d"}
    assert runs[2].metrics == {} and runs[2].note == "(unfinished)"
    assert runs[3].metrics["mprecision"] != runs[3].metrics["mprecision"]  # null -> NaN


def test_default_table(tmp_path, capsys):
    write_multirun(tmp_path)
    assert main([str(tmp_path)]) == 0
    lines = table_lines(capsys.readouterr().out)
    assert lines[0] == ["run", "model/encoder", "data", "+seed", "Acc", "mRecall", "mPrecision", "mIoU"]
    assert all(rule.endswith(":") for rule in lines[1][-4:])  # metric columns are right-aligned
    assert lines[2] == ["0", "mit_b1", "mp3d", "—", "90.12", "40.00", "50.00", "30.00"]
    assert lines[3] == ["1", "mit_b2", "mp3d", "—", "91.34", "45.00", "55.00", "35.00"]
    assert lines[4] == ["2 (unfinished)", "mit_b3", "mp3d", "—", "—", "—", "—", "—"]
    assert lines[5] == ["10", "mit_b4", "—", "3", "80.00", "20.00", "—", "25.00"]


def test_metrics_sort_and_output(tmp_path, capsys):
    write_multirun(tmp_path / "sweep")
    output = tmp_path / "out" / "table.md"
    code = main(
        [str(tmp_path / "sweep"), "--metrics", "miou,iou/chair", "--sort", "miou", "--output", str(output)]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert output.read_text() == printed
    lines = table_lines(printed)
    assert lines[0][-2:] == ["mIoU", "IoU chair"]
    assert [line[0] for line in lines[2:]] == [
        "1",
        "0",
        "10",
        "2 (unfinished)",
    ]  # best first, unfinished last
    assert lines[2][-2:] == ["35.00", "12.35"]


def test_sort_by_override_and_reverse(tmp_path, capsys):
    write_multirun(tmp_path)
    assert main([str(tmp_path), "--sort", "model/encoder", "--reverse"]) == 0
    lines = table_lines(capsys.readouterr().out)
    assert [line[1] for line in lines[2:]] == ["mit_b4", "mit_b3", "mit_b2", "mit_b1"]
    runs = load_multirun(tmp_path)
    assert [run.name for run in sort_runs(runs, "miou", reverse=True)] == ["10", "0", "1", "2"]


def test_unknown_sort_key_is_an_error(tmp_path, capsys):
    write_multirun(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path), "--sort", "nope"])
    assert exit_info.value.code == 2
    assert "--sort 'nope'" in capsys.readouterr().err


def test_missing_directory_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "absent")])
    assert exit_info.value.code == 2
    assert "does not exist" in capsys.readouterr().err


def test_directory_without_runs_exits_1(tmp_path, capsys):
    (tmp_path / "multirun.yaml").write_text("{}\n")
    (tmp_path / "notes").mkdir()
    assert main([str(tmp_path)]) == 1
    assert "no runs in" in capsys.readouterr().err


def test_unreadable_metrics_json(tmp_path, capsys):
    job = tmp_path / "0"
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("[]\n")
    (job / "metrics.json").write_text("{not json")
    assert main([str(tmp_path), "--metrics", "acc"]) == 0
    lines = table_lines(capsys.readouterr().out)
    assert lines[0] == ["run", "Acc"]
    assert lines[2] == ["0 (unreadable metrics.json)", "—"]


def test_paper_table_from_experiment_spec(tmp_path: Path, capsys) -> None:
    spec = {
        "title": "Table 5: BAM ablation",
        "columns": [
            {"header": "Method", "config": "model.memory.name", "labels": {"gru": "GRU (SMNet)"}},
            {"header": "mIoU", "metric": "miou"},
        ],
    }
    for job, (memory, miou) in enumerate([("gru", 0.3677), ("bam", 0.4044)]):
        hydra_dir = tmp_path / str(job) / ".hydra"
        hydra_dir.mkdir(parents=True)
        (hydra_dir / "overrides.yaml").write_text(f"- model/memory={memory}\n")
        (hydra_dir / "config.yaml").write_text(
            OmegaConf.to_yaml({"model": {"memory": {"name": memory}}, "table": spec})
        )
        (tmp_path / str(job) / "metrics.json").write_text(json.dumps({"miou": miou}))
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "**Table 5: BAM ablation**" in out
    lines = [line for line in out.splitlines() if line.startswith("|")]
    assert "Method" in lines[0] and "mIoU" in lines[0]
    assert "GRU (SMNet)" in lines[2] and "36.77" in lines[2]
    assert "bam" in lines[3] and "40.44" in lines[3]
    # --metrics bypasses the paper table
    assert main([str(tmp_path), "--metrics", "miou"]) == 0
    assert "Table 5" not in capsys.readouterr().out


def test_mean_over_a_seed_sweep(tmp_path, capsys):
    # two precisions over seeds 1-3: per precision the mean and sample sd; a seed left unfinished
    runs = {
        "0": (["trainer.precision=32-true", "seed=1"], {"acc": 0.50, "miou": 0.10}),
        "1": (["trainer.precision=32-true", "seed=2"], {"acc": 0.60, "miou": 0.14}),
        "2": (["trainer.precision=32-true", "seed=3"], {"acc": 0.70, "miou": 0.18}),
        "3": (["trainer.precision=bf16-mixed", "seed=1"], {"acc": 0.55, "miou": 0.12}),
        "4": (["trainer.precision=bf16-mixed", "seed=2"], {"acc": 0.65, "miou": None}),
        "5": (["trainer.precision=bf16-mixed", "seed=3"], None),
    }
    for job, (overrides, metrics) in runs.items():
        (tmp_path / job / ".hydra").mkdir(parents=True)
        (tmp_path / job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
        if metrics is not None:
            (tmp_path / job / "metrics.json").write_text(json.dumps(metrics))
    assert main([str(tmp_path), "--mean-over", "seed", "--metrics", "acc,miou"]) == 0
    lines = table_lines(capsys.readouterr().out)
    assert lines[0] == ["trainer.precision", "seed", "runs", "Acc", "Acc sd", "mIoU", "mIoU sd"]
    assert lines[2] == ["32-true", "1, 2, 3", "3", "60.00", "10.00", "14.00", "4.00"]
    assert lines[3] == ["bf16-mixed", "1, 2, 3", "2 of 3", "60.00", "7.07", "12.00", "—"]  # one mIoU: no sd
    assert main([str(tmp_path), "--mean-over", "seed", "--format", "csv"]) == 0
    header, first, _ = csv.reader(capsys.readouterr().out.strip().splitlines())
    assert len(header) == len(first) and first[1] == "1, 2, 3"  # CSV columns line up
    assert not any(name.endswith("(paper)") for name in header)  # no paper values: no paper columns


def test_mean_over_an_unswept_key_is_an_error(tmp_path, capsys):
    write_multirun(tmp_path)
    assert main([str(tmp_path), "--mean-over", "+seed"]) == 0  # either spelling of a swept key
    with pytest.raises(SystemExit) as raised:
        main([str(tmp_path), "--mean-over", "trainer.precision"])
    assert raised.value.code == 2
    assert "not an override key" in capsys.readouterr().err
