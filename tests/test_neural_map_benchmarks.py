"""The Goal-Search benchmark of the Neural Maps: its maze sizes reach training and evaluation, its table reads them."""

from __future__ import annotations

import dataclasses
import importlib
import json
from pathlib import Path
from typing import Any

import pytest
from benchmark_scripts import load_benchmark

goal_search = load_benchmark("neural_map_goal_search")
neural_map_tables = importlib.import_module("result_tables.neural_map_goal_search")
TABLE = "neural_map_goal_search"


def _record(policy: str, seed: int, budget: int, config: dict[str, Any], test_success: list[int]) -> dict[str, Any]:
    """A record as ``harness.run_grid`` writes it, with made-up evaluations on size-7 mazes."""
    split = {"success": test_success, "maze_size": [7] * len(test_success)}
    metrics: dict[str, Any] = {"policy_name": "" if policy == "Random" else "MultiInputLstmPolicy", "policy_kwargs": {}}
    metrics["train"] = metrics["test"] = split
    return {
        "kind": "goal_search",
        "table": TABLE,
        "cell": {"env_id": goal_search.ENV_ID, "policy": policy, "seed": seed, "budget": budget},
        "config": config,
        "metrics": metrics,
        "machine": {"processor": "cpu", "cpu_count": 2},
        "versions": {"torch": "x"},
        "workers": 2,
    }


def _write(folder: Path, records: list[dict[str, Any]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")


def test_a_bad_maze_size_is_refused_before_any_run(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        goal_search.main(["--maze-sizes", "8", "--out", str(tmp_path)])
    assert "--maze-sizes: maze_sizes must be odd" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_cell_trains_and_evaluates_on_the_configured_maze_sizes_only() -> None:
    config = dataclasses.asdict(
        goal_search.Config(maze_sizes=(7,), n_envs=2, n_steps=16, batch_size=32, seq_len=16, eval_episodes=4, eval_horizon=20)
    )
    config["maze_sizes"] = [7]  # as the script passes it (JSON)
    for policy, budget in (("Random", 0), ("LSTM", 32)):
        metrics = goal_search.train_cell(goal_search.Cell(goal_search.ENV_ID, policy, 0, budget), config)
        for split in ("train", "test"):
            episodes = metrics[split]
            assert set(episodes["maze_size"]) == {7} and len(episodes["success"]) == len(episodes["return"]) == 4
            # A success is the +1 of the correct goal; an episode without one ends at -1 (wrong goal) or 0 (time).
            for success, episode_return in zip(episodes["success"], episodes["return"], strict=True):
                assert episode_return == 1.0 if success else episode_return in (-1.0, 0.0)


def test_table_has_a_section_per_config_largest_budget_first_with_its_maze_sizes(tmp_path: Path) -> None:
    base = dataclasses.asdict(goal_search.Config())
    legacy = {key: value for key, value in base.items() if key != "maze_sizes"} | {"seq_len": 32}  # before --maze-sizes
    small = base | {"maze_sizes": [7]}
    records = [_record(name, seed, 400_000 * (name == "LSTM"), legacy, [0, 1]) for name in ("Random", "LSTM") for seed in (0, 1)]
    # On the small mazes the map wins clearly: all its episodes succeed, a quarter of the LSTM's do.
    records += [_record("Random", seed, 0, small, [0, 1, 0, 0]) for seed in (0, 1)]
    records += [_record("LSTM", seed, 1_500_000, small, [1, 0, 0, 0]) for seed in (0, 1)]
    records += [_record("Neural Map + GRU (8x8)", seed, 1_500_000, small, [1, 1, 1, 1]) for seed in (0, 1)]
    _write(tmp_path / "raw" / TABLE, records)
    md_path, csv_path = neural_map_tables.build_neural_map_goal_search(tmp_path / "raw", tmp_path)
    text = md_path.read_text(encoding="utf-8")
    # Third-level headings: the README shows the sections after the first inside a section of its own.
    first = text.index("\n### 1500000 env steps per run on maze sizes 7;")
    second = text.index("\n### 400000 env steps per run on maze sizes 7 9 11 13 15;")
    assert "\n## " not in text[text.index("<!-- readme excerpt -->") :]
    assert first < text.index("<!-- readme excerpt -->") < second
    assert "`seq_len=128`" in text[first:second] and "`seq_len=32`" in text[second:]
    note = "Trained and evaluated on maze sizes 7 only; the thesis column is its total over sizes 7-15."
    assert note in text[first:second] and "Trained and evaluated on" not in text[second:]
    assert "beats the LSTM on test mazes at equal env steps: 100.0% vs 25.0%, **met**" in text[first:second]
    csv = csv_path.read_text(encoding="utf-8").splitlines()
    assert csv[0].startswith("budget,train_sizes,agent,split,maze_sizes,")
    assert "1500000,7,Neural Map + GRU (8x8),test,total,2,1,1,1" in csv
    assert any(row.startswith("400000,7 9 11 13 15,LSTM,test,total,2,") for row in csv)
