"""The planning benchmark (thesis Table 3.4 at a CPU budget): a tiny grid, its table, its verdicts."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

planning = load_benchmark("planning")
regenerate = load_benchmark("regenerate")
from result_tables.planning import THESIS_TABLE_3_4, _kernel_verdicts, _verdicts  # noqa: E402  (on sys.path once the scripts load)

TINY = [
    "--sizes",
    "8",
    "--seeds",
    "0",
    "--epochs",
    "1",
    "--iterations",
    "2",
    "--kernel-size",
    "3",
    "--n-validation",
    "4",
    "--n-test",
    "4",
]


def test_a_tiny_grid_records_every_cell_once_and_regenerates_byte_identically(tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "planning"
    planning.main([*TINY, "--workers", "1", "--out", str(raw)])
    planning.main([*TINY, "--workers", "1", "--out", str(raw)])  # a rerun finds both cells done
    assert sum(1 for path in raw.glob("*.jsonl") for line in path.read_text().splitlines() if line) == 2
    first = regenerate.regenerate(tmp_path / "raw", tmp_path / "first", ["planning"])
    second = regenerate.regenerate(tmp_path / "raw", tmp_path / "second", ["planning"])
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
    table = (tmp_path / "first" / "planning.md").read_text()
    assert "| 8 | VIN | 1 |" in table and "| 8 | GPPN | 1 |" in table
    assert "90.3 / 90.6 (N = 10,000)" in table and "97.8 / 98.6 (N = 10,000)" in table
    assert "Target: GPPN >= VIN test %Opt at N = 8" in table


@pytest.mark.parametrize(("gppn", "verdict"), [(96.0, "met"), (94.0, "NOT MET")])
def test_the_thesis_target_is_judged_at_n_10k_on_15x15_news_only(gppn: float, verdict: str) -> None:
    means = {
        (10_000, "GPPN", "percent_optimal"): (gppn, gppn - 1, gppn + 1),
        (10_000, "VIN", "percent_optimal"): (90.0, 89.0, 91.0),
    }
    lines = _verdicts({"kernel": "news", "size": 15}, means)
    thesis = THESIS_TABLE_3_4[10_000]["GPPN"]["news"][0]
    assert f"within 3 points of the thesis's {thesis:g} %Opt at N = 10,000: {gppn:.1f}, **{verdict}**." in "\n".join(lines)
    assert "GPPN >= VIN test %Opt at N = 10,000" in lines[0] and "**met**" in lines[0]
    assert not any("thesis's" in line for line in _verdicts({"kernel": "moore", "size": 15}, means))


def test_quick_and_full_exclude_each_other_and_full_is_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as help_exit:
        planning.main(["--help"])
    assert help_exit.value.code == 0 and "--full" in capsys.readouterr().out
    with pytest.raises(SystemExit) as both:
        planning.main(["--quick", "--full"])
    assert both.value.code == 2


def test_every_kernel_gets_a_section_and_one_verdict_over_the_kernels(tmp_path: Path) -> None:
    from sb3_memory.planning.kernels import KERNELS

    assert sorted(planning.KERNEL_NAMES) == sorted(KERNELS)
    raw = tmp_path / "raw" / "planning"
    planning.main([*TINY, "--kernels", "news", "diffdrive", "--workers", "1", "--out", str(raw)])
    regenerate.regenerate(tmp_path / "raw", tmp_path / "table", ["planning"])
    table = (tmp_path / "table" / "planning.md").read_text()
    sections = ("### 15x15 news mazes", "### 15x15 diffdrive mazes", "## Every kernel at one budget")
    assert [table.index(section) for section in sections] == sorted(table.index(section) for section in sections)
    assert "Target: GPPN >= VIN test %Opt on every kernel (15x15, K = 2, F = 3, 1 epochs, N = 8): news " in table
    assert "; diffdrive " in table and " of 2, **" in table


def test_the_kernel_verdict_needs_gppn_ahead_on_every_kernel() -> None:
    config = {"size": 15, "iterations": 5, "kernel_size": 3, "epochs": 10}

    def means(gppn: float, vin: float) -> dict[tuple[int, str, str], tuple[float, float, float]]:
        return {(500, "GPPN", "percent_optimal"): (gppn, gppn, gppn), (500, "VIN", "percent_optimal"): (vin, vin, vin)}

    ahead = [({**config, "kernel": "news"}, means(60, 50)), ({**config, "kernel": "moore"}, means(70, 65))]
    assert _kernel_verdicts(ahead)[0].endswith("news 60.0 vs 50.0; moore 70.0 vs 65.0; 2 of 2, **met**.")
    behind = [*ahead, ({**config, "kernel": "diffdrive"}, means(40, 45))]
    assert _kernel_verdicts(behind)[0].endswith("diffdrive 40.0 vs 45.0; 2 of 3, **NOT MET**.")
    assert _kernel_verdicts(ahead[:1]) == []  # one kernel: nothing to judge across kernels
    other_budget = [ahead[0], ({**config, "epochs": 20, "kernel": "moore"}, means(70, 65))]
    assert _kernel_verdicts(other_budget) == []  # different budgets are not compared
