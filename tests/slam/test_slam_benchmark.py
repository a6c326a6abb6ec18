"""The slam benchmark (thesis Tables 4.1-4.2 at a CPU budget): a tiny grid, its table, its verdicts."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

slam = load_benchmark("slam")
regenerate = load_benchmark("regenerate")

TINY = ["--steps", "32", "--fp-steps", "32", "--n-test", "2", "--fp-n-test", "2", "--seeds", "0"]
TINY += ["--local-batches", "1", "--global-batches", "1", "--deepvo-batches", "1", "--data-workers", "0"]


def test_a_tiny_grid_records_every_cell_once_and_regenerates_byte_identically(tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "slam"
    arguments = [*TINY, "--out", str(raw), "--work", str(tmp_path / "work")]
    slam.main(arguments)
    slam.main(arguments)  # a rerun finds every cell done
    assert sum(1 for path in raw.glob("*.jsonl") for line in path.read_text().splitlines() if line) == 2
    first = regenerate.regenerate(tmp_path / "raw", tmp_path / "first", ["slam"])
    second = regenerate.regenerate(tmp_path / "raw", tmp_path / "second", ["slam"])
    assert [p.name for p in first] == ["slam.md", "slam.csv", "slam.png", "slam_trajectories.png"]
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
    table = (tmp_path / "first" / "slam.md").read_text()
    assert "| Only Local Estimation | 1 |" in table and "| 17.80 |" in table and "| 3.16 | 82 |" in table
    assert "1.25 / 0.057 / 1.04 / 0.056" in table and "1.78 / 0.079 / 2.39 / 0.091" in table
    assert "Target: 5 iterations reduce the RMSE by >= 80% over local-only" in table
    assert "Target: the 5-iteration global model below DeepVO on unseen mazes (rotation)" in table
