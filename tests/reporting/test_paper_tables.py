"""t4m-tables' paper tables on hand-written run folders: rows in the paper's order with the paper's values,
Table 3's Change row and extrapolation, the md / csv / latex formats."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from t4m.cli.tables import main
from t4m.reporting import full_training_crops, latex_escape

SPEC = {
    "title": "Table 1: test",
    "match": "table_row",
    "columns": [
        {"header": "Method", "field": "method"},
        {"header": "Acc", "metric": "test/acc"},
        {"header": "#Param (M)", "metric": "params_m", "percent": False, "decimals": 1},
    ],
    "rows": [
        {"key": "seg_gt_proj", "method": "Seg. GT → Proj.", "paper": [89.49, 0.0]},
        {"key": "smnet", "method": "SMNet", "paper": [88.14, 83.9]},
        {"key": "smnet", "method": "SMNet †", "paper": [89.14, 83.9]},
        {"key": "trans4map", "method": "Trans4Map", "paper": [89.02, 27.5]},
    ],
}


def write_run(folder: Path, row: str, metrics: dict | None, spec: dict = SPEC, **config) -> Path:
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "overrides.yaml").write_text(f"- row=table1/{row}\n")
    (folder / ".hydra" / "config.yaml").write_text(
        OmegaConf.to_yaml({"table_row": row, "table": spec, **config})
    )
    if metrics is not None:
        (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def body(text: str) -> list[list[str]]:
    lines = [line for line in text.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]


def test_rows_follow_the_paper_with_its_values(tmp_path: Path, capsys) -> None:
    # runs in another order than the paper's; one row without a run, one run of no row
    write_run(tmp_path / "0", "trans4map", {"test/acc": 0.9, "params_m": 27.51})
    write_run(tmp_path / "1", "smnet", {"test/acc": 0.8812, "params_m": 83.93})
    write_run(tmp_path / "2", "extra", {"test/acc": 0.5, "params_m": 1.0})
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("**Table 1: test**")
    assert body(out) == [
        ["Seg. GT → Proj.", "— (89.49)", "— (0.0)"],
        ["SMNet", "88.12 (88.14)", "83.9 (83.9)"],
        ["SMNet †", "88.12 (89.14)", "83.9 (83.9)"],
        ["Trans4Map", "90.00 (89.02)", "27.5 (27.5)"],
        ["extra (run 2, not a paper row)", "50.00", "1.0"],
    ]
    assert "Each value: t4m's measurement (the paper's value)." in out


def test_several_runs_of_a_row_are_named_and_unfinished_runs_listed(tmp_path: Path, capsys) -> None:
    write_run(tmp_path / "0", "trans4map", {"test/acc": 0.9, "params_m": 27.5})
    write_run(tmp_path / "1", "trans4map", None, debug_mode="smoke")
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = body(out)
    assert rows[3][0] == "Trans4Map [run 0]" and rows[4] == ["Trans4Map [run 1]", "— (89.02)", "— (27.5)"]
    assert "Unfinished runs: 1." in out and "debug=smoke runs" in out


def test_csv_and_latex(tmp_path: Path, capsys) -> None:
    write_run(tmp_path / "0", "seg_gt_proj", {"test/acc": 0.97, "params_m": 0.0})
    assert main([str(tmp_path), "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "Method,Acc,Acc (paper),#Param (M),#Param (M) (paper)"
    assert lines[1] == "Seg. GT → Proj.,97.00,89.49,0.0,0.0"
    assert main([str(tmp_path), "--format", "latex"]) == 0
    tex = capsys.readouterr().out
    assert r"Seg. GT $\rightarrow$ Proj. & 97.00 {\small(89.49)}" in tex and r"\end{tabular}" in tex
    assert latex_escape("a_b & 5% ② †") == r"a\_b \& 5\% (2) \dag{}"


RESOURCES = {
    "kind": "resources",
    "title": "Table 3: test",
    "match": "table_row",
    "rows": [
        {"key": "smnet", "method": "Two-stage", "paper": [2.5, 6.0, 2.0, 256, 83.9, 36.77]},
        {"key": "trans4map", "method": "One-stage", "paper": [0, 0.33, 0.01, 18, 27.5, 40.88]},
    ],
    "change": [-100.0, -94.5, -99.5, -93.0, -67.2, 11.2],
}


def _resources(storage: float, frames: float, train: float, load: float, rss: float, params: float) -> dict:
    return {
        "resources/storage_bytes": storage,
        "resources/storage_frames": frames,
        "resources/train_seconds_per_epoch": train,
        "resources/load_seconds_per_epoch": load,
        "resources/train_crops_per_epoch": 10.0,
        "resources/frames_per_crop": 20.0,
        "resources/image_pixels": 480.0 * 640.0,
        "resources/peak_rss_bytes": rss,
        "resources/params": params,
    }


def test_resources_table_extrapolates_and_compares(tmp_path: Path, capsys) -> None:
    crops = full_training_crops()
    assert crops == 102 * 50
    frame_bytes = 64 * 240 * 320 * 4  # RedNet's 64 channels at 1/2 of 480 x 640, float32
    two = _resources(200.0 * frame_bytes, 200.0, 36.0, 7.2, 4e9, 83.9e6) | {"test/miou": 0.36}
    one = _resources(0.0, 0.0, 18.0, 0.72, 2e9, 27.5e6) | {"test/miou": 0.40}
    write_run(tmp_path / "0", "smnet", two, RESOURCES)
    write_run(tmp_path / "1", "trans4map", one, RESOURCES)
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = body(out)
    storage_tb = frame_bytes * crops * 20 / 1e12  # every frame of every crop stored
    assert rows[0][0] == "Two-stage (smnet, run 0)"
    assert rows[0][1] == f"{storage_tb:.3f} (2.500)"
    assert rows[0][2] == f"{36.0 * crops / 10 / 3600:.2f} (6.00)" and rows[0][4] == "4.0 (256.0)"
    assert rows[1][1:] == [
        "0.000 (0.000)",
        f"{18.0 * crops / 10 / 3600:.2f} (0.33)",
        f"{0.72 * crops / 10 / 3600:.2f} (0.01)",
        "2.0 (18.0)",
        "27.5 (27.5)",
        "40.00 (40.88)",
    ]
    assert rows[2][:4] == ["Change", "-100.0% (-100.0%)", "-50.0% (-94.5%)", "-90.0% (-99.5%)"]
    assert rows[2][6] == "+11.1% (+11.2%)"
    assert "C = 102 train scenes x 50 crops = 5100" in out and "**Measured on these runs**" in out


def test_run_folders_make_one_table(tmp_path: Path, capsys) -> None:
    a = write_run(tmp_path / "a" / "runs" / "x", "smnet", {"test/acc": 0.5, "params_m": 80.0})
    b = write_run(tmp_path / "b" / "runs" / "y", "trans4map", {"test/acc": 0.6, "params_m": 27.0})
    assert main([str(a), str(b)]) == 0
    rows = body(capsys.readouterr().out)
    assert [row[1] for row in rows] == ["— (89.49)", "50.00 (88.14)", "50.00 (89.14)", "60.00 (89.02)"]


def test_paper_values_must_match_the_metric_columns(tmp_path: Path) -> None:
    spec = {**SPEC, "rows": [{"key": "smnet", "method": "SMNet", "paper": [1.0]}]}
    write_run(tmp_path / "0", "smnet", {"test/acc": 0.5}, spec)
    with pytest.raises(ValueError, match="2 metric columns"):
        main([str(tmp_path)])
