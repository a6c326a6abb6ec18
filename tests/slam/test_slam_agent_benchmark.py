"""The slam_agent benchmark: a tiny grid records each cell once, and its table regenerates byte-identically."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

slam_agent = load_benchmark("slam_agent")
regenerate = load_benchmark("regenerate")

TINY = ["--timesteps", "512", "--seeds", "0", "--inputs", "oracle", "estimated", "--eval-episodes", "4"]
TINY += ["--estimator-pairs", "64", "--estimator-epochs", "1", "--drift-episodes", "2", "--drift-steps", "4"]


def test_a_tiny_grid_records_every_cell_once_and_regenerates_byte_identically(tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "slam_agent"
    slam_agent.main([*TINY, "--out", str(raw)])
    slam_agent.main([*TINY, "--out", str(raw)])  # a rerun finds the estimator, the drift and every cell done
    kinds = [line.split('"kind": "')[1].split('"')[0] for path in raw.glob("*.jsonl") for line in path.read_text().splitlines()]
    assert sorted(kinds) == ["agent", "agent", "drift", "estimator"]
    assert len(list(raw.glob("estimator_*.pt"))) == 1
    first = regenerate.regenerate(tmp_path / "raw", tmp_path / "first", ["slam_agent"])
    second = regenerate.regenerate(tmp_path / "raw", tmp_path / "second", ["slam_agent"])
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
    table = (tmp_path / "first" / "slam_agent.md").read_text()
    assert "| oracle | 1 |" in table and "| estimated | 1 |" in table and "| 95.8 |" in table
    assert "## Position error by step" in table and "estimated: cells" in table
