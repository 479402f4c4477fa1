"""t4m-params: Table 4 parameter counts within 4% of the paper."""

from __future__ import annotations

import json

from t4m.cli.params import TABLE4_ROWS, TOLERANCE, main


def test_params_json_rows_match_paper(capsys) -> None:
    assert main(["--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    counts = json.loads(lines[-1])
    assert list(counts) == [row.name for row in TABLE4_ROWS]
    for row in TABLE4_ROWS:
        assert abs(counts[row.name] / row.paper_m - 1) <= TOLERANCE, (row.name, counts[row.name], row.paper_m)
        assert any(line.startswith(f"| {row.name}") for line in lines)
    assert abs(counts["SMNet (RedNet)"] - 83.93) < 0.01  # RedNet 81.95 M + GRU + map decoder
