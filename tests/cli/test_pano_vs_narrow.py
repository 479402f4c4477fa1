"""``experiment=pano_vs_narrow`` as a user runs it: both rows (one panorama per waypoint, four narrow frames
per waypoint) built, trained and tested on their procedural worlds with ``debug=smoke``, then ``t4m-tables``
prints the mIoU of each."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from t4m.cli.tables import main as tables
from tests.cli.test_paper_experiments import NO_CHECKPOINT, NUMBER, measured, table_rows


def test_pano_vs_narrow_table(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "pano_vs_narrow"
    cmd = [
        sys.executable,
        "-m",
        "t4m.cli.train",
        "-m",
        "experiment=pano_vs_narrow",
        "debug=smoke",
        "data=synthetic_pano",  # debug=smoke would map its Matterport3D-like fixture; the rows set the world
        "data.num_train=2",
        "data.num_val=2",
        f"paths.data_dir={tmp_path / 'data'}",  # both worlds are built there on first use
        f"paths.log_dir={tmp_path / 'logs'}",
        f"paths.cache_dir={tmp_path / 'cache'}",
        f"hydra.sweep.dir={folder}",
        "callbacks.map_snapshot=null",
        *NO_CHECKPOINT,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    roots = [p for p in (tmp_path / "data").iterdir() if p.is_dir()]
    worlds = {p.name: json.loads((p / "world.json").read_text()) for p in roots}
    assert {name: world["preset"]["name"] for name, world in worlds.items()} == {
        "synthetic_tiny_pano": "tiny_pano",
        "synthetic_tiny_narrow": "tiny_narrow",
    }
    jobs = sorted(p for p in folder.iterdir() if p.is_dir())
    metrics = [json.loads((job / "metrics.json").read_text()) for job in jobs]
    assert [m["test/miou"] >= 0 for m in metrics] == [True, True]

    assert tables([str(folder)]) == 0
    out = capsys.readouterr().out
    body = table_rows(out)
    assert [row[:2] for row in body] == [
        ["equirectangular 64x128, wrapped", "1"],
        ["pinhole 32x64, 90 degrees", "4"],
    ]
    assert all(NUMBER.match(measured(row[3])) for row in body), body  # mIoU
    assert "One panorama or four narrow frames" in out
