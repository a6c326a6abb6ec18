"""The planning sweep benchmark (thesis Tables 3.1-3.3, 3.5-3.7, Fig. 3.2): its plan, a tiny run, its table and verdicts."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

planning_sweep = load_benchmark("planning_sweep")
regenerate = load_benchmark("regenerate")
from result_tables.planning_sweep import (  # noqa: E402  (on sys.path once the scripts load)
    better_verdict,
    curve_area_verdict,
    first_epochs,
    robustness_verdicts,
    speed_verdict,
    top_n_averages,
    variance_verdict,
)


def test_the_plan_runs_seed_0_of_every_setting_first_and_each_config_holds_its_k_and_f() -> None:
    groups = planning_sweep.plan(planning_sweep.DEFAULT, ["VIN", "GPPN"], ["sweep", "size"])
    seeds = [cells[0].seed for _, cells, _ in groups]
    assert seeds == sorted(seeds) and seeds.count(0) == 9 + 2 and seeds.count(1) == 9
    sweep = [config for kind, _, config in groups if kind == "sweep" and config["grid"]["seeds"] == [0, 1]]
    assert {(c["iterations"], c["kernel_size"]) for c in sweep} == {(k, f) for k in (5, 10, 15) for f in (3, 5, 7)}
    assert all(c["size"] == 15 and c["kernel"] == "news" for c in sweep)
    sizes = [(c["size"], c["iterations"]) for kind, _, c in groups if kind == "size"]
    assert sizes == [(15, 15), (28, 28)]
    # The config a cell trains with is planning.Config's, without the grid.
    assert set(sweep[0]) - {"grid"} == set(planning_sweep.Config.__annotations__)


TINY = ["--kinds", "sweep", "--iterations", "2", "--kernel-sizes", "3", "--seeds", "0", "--n-train", "8"]
TINY += ["--epochs", "2", "--n-validation", "4", "--n-test", "4"]


def test_a_tiny_sweep_records_every_cell_once(tmp_path: Path) -> None:
    raw = tmp_path / "raw" / "planning_sweep"
    planning_sweep.main([*TINY, "--out", str(raw)])
    planning_sweep.main([*TINY, "--out", str(raw)])  # a rerun finds both cells done
    records = [json.loads(line) for path in raw.glob("*.jsonl") for line in path.read_text().splitlines() if line]
    assert sorted(r["cell"]["policy"] for r in records) == ["GPPN", "VIN"]
    assert all(r["config"]["iterations"] == 2 and len(r["metrics"]["validation"]) == 2 for r in records)
    table = regenerate.regenerate(tmp_path / "raw", tmp_path / "out", ["planning_sweep"])
    assert "**Cells done: 2 of 2**" in table[0].read_text()


# --- a synthetic raw set: no training, every number chosen ------------------------------------------

STAMP = {"versions": {"torch": "x"}, "machine": {"processor": "cpu", "cpu_count": 2}, "workers": 1, "table": "planning_sweep"}


def _record(kind: str, model: str, seed: int, setting: tuple[int, int, int], test: float, curve: list[float]) -> dict[str, Any]:
    size, k, f = setting
    grid = (
        {"iterations": [5, 10], "kernel_sizes": [3, 5], "seeds": [0, 1], "models": ["VIN", "GPPN"]}
        if kind == "sweep"
        else {"settings": [[15, 5, 3], [28, 10, 3]], "seeds": [0], "models": ["VIN", "GPPN"]}
    )
    config = {"size": size, "kernel": "news", "generator": "dfs", "n_validation": 4, "n_test": 4, "data_seed": 0}
    config |= {"iterations": k, "kernel_size": f, "epochs": len(curve), "batch_size": 32, "lr": 0.001, "clip_grad": 40.0}
    validation = [{"epoch": i + 1, "train_loss": 1.0, "validation_percent_optimal": v} for i, v in enumerate(curve)]
    for epoch in validation:
        epoch["validation_percent_success"] = epoch["validation_percent_optimal"]
    metrics = {
        "test": {"percent_optimal": test, "percent_success": test, "loss": 0.5},  # equal: half the bootstrap intervals
        "best_epoch": max(range(len(curve)), key=curve.__getitem__) + 1,
        "validation": validation,
        "epoch_seconds": 1.0,
    }
    cell = {"env_id": f"mazes{size}-news-dfs", "policy": model, "seed": seed, "budget": 100}
    return {**STAMP, "kind": kind, "cell": cell, "config": {**config, "grid": grid}, "metrics": metrics, "wall_seconds": 1.0}


def _synthetic_raw(folder: Path) -> None:
    """GPPN better, steadier and faster than VIN; VIN's (10, 5) seed 1 and GPPN's (10, 5) not run."""
    lines = []
    for seed in (0, 1):
        for k in (5, 10):
            for f in (3, 5):
                vin, gppn = 40.0 + k + f + 3 * seed, 75.0 + (k + f) / 2 + seed / 2
                lines.append(_record("sweep", "VIN", seed, (15, k, f), vin, [20.0, 55.0, vin, vin - 1]))
                lines.append(_record("sweep", "GPPN", seed, (15, k, f), gppn, [60.0, 80.0, gppn, gppn - 1]))
    lines = [r for r in lines if not (r["config"]["iterations"] == 10 and r["config"]["kernel_size"] == 5) or
             (r["cell"]["policy"], r["cell"]["seed"]) == ("VIN", 0)]  # fmt: skip
    lines += [_record("size", m, 0, (s, k, 3), 50.0 + k + (5 if m == "GPPN" else 0), [30.0, 60.0]) for m in ("VIN", "GPPN")
              for s, k in ((15, 5), (28, 10))]  # fmt: skip
    folder.mkdir(parents=True)
    (folder / "20260101T000000Z.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))


def test_the_synthetic_raw_set_regenerates_byte_identically_with_every_table(tmp_path: Path) -> None:
    _synthetic_raw(tmp_path / "raw" / "planning_sweep")
    first = regenerate.regenerate(tmp_path / "raw", tmp_path / "first", ["planning_sweep"])
    second = regenerate.regenerate(tmp_path / "raw", tmp_path / "second", ["planning_sweep"])
    assert [p.name for p in first] == ["planning_sweep.md", "planning_sweep.csv", "planning_sweep.png"]
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
    table = first[0].read_text()
    assert "**Cells done: 13 of 16**" in table and "**Cells done: 4 of 4**" in table
    for title in ("Table 3.2", "Table 3.1", "Table 3.3", "Table 3.5", "Table 3.6", "Fig. 3.2", "Table 3.7", "Table 3.8"):
        assert title in table
    # Table 3.2: VIN (10, 5) has seed 0 only, GPPN's is not run; the thesis beside at the same (K, F).
    assert "| VIN | 10 | 54.5 | 55.0 * | 79.0 | 83.3 |" in table and "| GPPN | 10 | 81.8 | … | 91.2 | 96.1 |" in table
    # Table 3.6 at each best setting (by mean validation %Opt): per-seed first epochs, the thesis beside.
    assert "| VIN | K = 10, F = 3 | 2 | 2 / 2 | never / never | never / never | never / never | 1 / 6 / 17 / never |" in table
    assert "| GPPN | K = 10, F = 3 | 2 | 1 / 1 | 2 / 2 | never / never | never / never | 1 / 1 / 3 / 5 |" in table
    assert "| 28x28 | GPPN | 10 | 3 | 1 | 65.0 [65.0, 65.0] | 65.0 [65.0, 65.0] | 98.3 / 98.9 |" in table
    verdicts = table.split("## Verdicts at this budget", 1)[1]
    assert verdicts.count("**held**") == 10 and "not held" not in verdicts


def test_the_table_verdicts_turn_when_vin_is_the_better_model(tmp_path: Path) -> None:
    folder = tmp_path / "raw" / "planning_sweep"
    _synthetic_raw(folder)
    path = next(folder.glob("*.jsonl"))
    records = [json.loads(line) for line in path.read_text().splitlines()]
    for record in records:  # swap the models' names: VIN now the better, steadier, faster one
        record["cell"]["policy"] = {"VIN": "GPPN", "GPPN": "VIN"}[record["cell"]["policy"]]
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    (table, *_) = regenerate.regenerate(tmp_path / "raw", tmp_path / "out", ["planning_sweep"])
    verdicts = table.read_text().split("## Verdicts at this budget", 1)[1]
    assert "GPPN >= VIN test %Opt, each at its best (K, F): GPPN 54.5 vs VIN 81.8, **not held**." in verdicts
    assert "GPPN lower seed variance" in verdicts and "GPPN learns faster" in verdicts
    assert verdicts.count("**not held**") == 10 and "**held**" not in verdicts


def test_top_n_averages_and_first_epochs() -> None:
    assert top_n_averages({"a": 70.0, "b": 90.0, "c": 80.0}) == [90.0, 85.0, 80.0]
    assert first_epochs([40.0, 76.0, 92.0, 95.0]) == [2, 2, 3, 4]
    assert first_epochs([10.0, 50.0]) == [2, None, None, None]


@pytest.mark.parametrize(("gppn", "verdict"), [(90.0, "**held**"), (80.0, "**held**"), (79.9, "**not held**")])
def test_better_verdict_holds_when_gppn_reaches_vin(gppn: float, verdict: str) -> None:
    assert better_verdict("claim", gppn, 80.0).endswith(f", {verdict}.")


def test_robustness_verdicts_need_gppn_above_at_every_n_and_a_smaller_fall() -> None:
    above, flatter = robustness_verdicts({"GPPN": [95.0, 94.0, 93.0], "VIN": [90.0, 85.0, 80.0]})
    assert above.endswith("at every n, **held**.") and flatter.endswith("**held**.")
    above, flatter = robustness_verdicts({"GPPN": [95.0, 84.0, 70.0], "VIN": [90.0, 85.0, 80.0]})
    assert "GPPN below VIN at n = 2, 3, **not held**." in above and flatter.endswith("**not held**.")


def test_variance_and_speed_verdicts() -> None:
    assert variance_verdict({"GPPN": [0.1, 0.3], "VIN": [1.0, 2.0]}).endswith("GPPN 0.20 vs VIN 1.50, **held**.")
    assert variance_verdict({"GPPN": [1.5], "VIN": [1.5]}).endswith("**not held**.")
    assert speed_verdict({"GPPN": [1, 1, 3, 5], "VIN": [1, 6, 11, 11]}, 11).endswith("VIN 1, 6, never, never, **held**.")
    assert "**not held** (no difference" in speed_verdict({"GPPN": [1, 11, 11, 11], "VIN": [1, 11, 11, 11]}, 11)
    assert speed_verdict({"GPPN": [1, 2, 4, 11], "VIN": [1, 3, 3, 11]}, 11).endswith("**not held**.")
    assert curve_area_verdict({"GPPN": 40.0, "VIN": 30.0}, 10).endswith("GPPN 40.0 vs VIN 30.0, **held**.")
    assert curve_area_verdict({"GPPN": 30.0, "VIN": 30.0}, 10).endswith("**not held**.")
