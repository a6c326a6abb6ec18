"""The ``cemrl`` benchmark's goal tasks (3-Color-Choice, 3-Reacher) and their table sections, on hand-made records."""

from __future__ import annotations

import dataclasses
import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from benchmark_scripts import load_benchmark

bench = load_benchmark("cemrl")
table = importlib.import_module("result_tables.cemrl")

#: The config keys of the 10-Monty-Hall records already in results/raw/cemrl/ (a rerun must find them done).
MONTY_HALL_KEYS = {
    "baseline_hidden_size", "divergence", "divergence_coef", "ent_coef", "exploit_ent_end", "exploit_ent_start",
    "exploit_pi_gain", "gamma", "hidden_size", "learning_rate", "max_grad_norm", "meta_hidden_size", "n_doors",
    "n_envs", "n_explore", "normalize", "vf_coef",
}  # fmt: skip


def _record(task: str, policy: str, seed: int, success: list[float], steps_per_update: float, **extra: Any) -> dict[str, Any]:
    config = dataclasses.asdict(bench.GoalTaskConfig(task=task))
    metrics = {
        "success": success,
        "exploit_return": success,
        "goals": [1.0] * len(success),
        "env_steps": list(np.cumsum([steps_per_update] * len(success)).astype(float)),
        "updates": len(success),
        **extra,
    }
    return {
        "table": "cemrl",
        "kind": "learning",
        "cell": {"env_id": "3-X", "policy": policy, "seed": seed, "budget": 10_000},
        "config": config,
        "metrics": metrics,
        "versions": {"torch": "x"},
        "machine": {"cpu_count": 2, "processor": "test"},
        "workers": 1,
    }


def _build(tmp_path: Path, records: list[dict[str, Any]]) -> str:
    raw = tmp_path / "raw" / "cemrl"
    raw.mkdir(parents=True)
    (raw / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    table.build_cemrl(tmp_path / "raw", tmp_path / "out")
    return (tmp_path / "out" / "cemrl.md").read_text(encoding="utf-8")


def _coverage(sampled: list[int], reached: list[int]) -> dict[str, Any]:
    return {"shape": [1, len(sampled)], "sampled": sampled, "reached": reached, "meta_episodes": 1}


@pytest.mark.parametrize(
    ("cemrl_success", "seeds", "verdict"),
    [(0.5, 3, "**met**"), (0.1, 3, "**NOT MET**"), (0.5, 2, "**not judged: fewer than 3 seeds**")],
)
def test_color_choice_verdict_compares_the_aucs_from_three_seeds(
    tmp_path: Path, cemrl_success: float, seeds: int, verdict: str
) -> None:
    records = [_record("color-choice", "ERL2", s, [0.2] * 20, 2400) for s in range(seeds)]
    records += [_record("color-choice", "CEMRL-max", s, [cemrl_success] * 20, 1800) for s in range(seeds)]
    text = _build(tmp_path, records)
    line = next(line for line in text.splitlines() if line.startswith("- Target: on 3-Color-Choice"))
    assert line.endswith(f"{verdict}."), line
    assert "10374.25" in text  # the thesis column of Table 5.1's 3-Color-Choice block


def test_goal_task_auc_weights_each_update_by_its_env_steps() -> None:
    """Two updates, the second three times as long: AuC (0 x 1 + 1 x 3) / 4, not the plain mean 1/2."""
    record = _record("reacher", "CEMRL-max", 0, [0.0, 1.0], 1)
    record["metrics"]["env_steps"] = [100.0, 400.0]
    assert table._step_weighted_mean(record) == pytest.approx(0.75)


def test_coverage_is_pooled_over_seeds_into_one_heatmap_per_task(tmp_path: Path) -> None:
    records = [
        _record("color-choice", "CEMRL-max", 0, [0.1] * 5, 10, coverage=_coverage([2, 0, 1], [1, 0, 1])),
        _record("color-choice", "CEMRL-max", 1, [0.1] * 5, 10, coverage=_coverage([2, 0, 1], [2, 0, 0])),
        _record("color-choice", "ERL2", 0, [0.1] * 5, 10, coverage=_coverage([1, 1, 1], [0, 0, 0])),
        _record("reacher", "ERL2", 0, [0.1] * 5, 10, coverage=_coverage([1, 1, 1], [1, 1, 1])),
    ]
    text = _build(tmp_path, records)
    assert "![goal coverage](cemrl_coverage.png)" in text and (tmp_path / "out" / "cemrl_coverage.png").is_file()
    rows = {tuple(cell.strip() for cell in line.split("|")[1:4]): line for line in text.splitlines() if "| 3-" in line}
    # CEMRL: 3 of 4 placed at cell 0, 1 of 2 at cell 2 -> 4 of 6 entered; cells entered >= 50%: both placed ones.
    assert "| 66.7 | 2 / 2 |" in rows[("3-Color-Choice", "10,000", "CEMRL-max")]
    assert "| 0.0 | 0 / 3 |" in rows[("3-Color-Choice", "10,000", "ERL2")]
    assert "| 100.0 | 3 / 3 |" in rows[("3-Reacher", "10,000", "ERL2")]


def test_monty_hall_config_keeps_the_keys_of_its_first_records() -> None:
    """The goal tasks' settings were split off Monty-Hall's Config: its records must still count as done."""
    assert set(dataclasses.asdict(bench.Config())) == MONTY_HALL_KEYS
    assert bench.cell_label(bench.settings_of(dataclasses.asdict(bench.Config()))) == "10-MontyHall"
    with pytest.raises(ValueError, match="task must be one of"):
        bench.GoalTaskConfig(task="doom")


def test_reacher_coverage_cells_put_plus_y_at_the_top() -> None:
    from sb3_memory.envs.multi_reacher import MultiReacherTask

    settings = bench.GoalTaskConfig(task="reacher", coverage_bins=4)
    coverage = bench.Coverage(settings, type("Env", (), {"target_scale": 0.2})())
    task = MultiReacherTask.from_array(np.array([[0.19, 0.19], [-0.19, -0.19], [0.01, -0.01]]), 0)
    assert coverage.cells(task) == [(0, 3), (3, 0), (2, 2)]


@pytest.mark.parametrize(("task", "policy"), [("color-choice", "ERL2"), ("reacher", "CEMRL-max")])
def test_one_update_of_a_goal_task_records_curves_and_coverage(task: str, policy: str) -> None:
    """Real envs, one update: every placed goal of every counted meta-episode lands in the coverage."""
    import torch as th

    th.set_num_threads(1)
    config = dataclasses.asdict(bench.GoalTaskConfig(task=task, n_envs=2, coverage_share=1.0))
    cell = bench.Cell(env_id="3-X", policy=policy, seed=0, budget=1)
    metrics = bench.train_cell(cell, config)
    assert metrics["updates"] == 1 and metrics["env_steps"][0] > 0
    coverage = metrics["coverage"]
    assert sum(coverage["sampled"]) == 3 * coverage["meta_episodes"] > 0
    assert 0 <= sum(coverage["reached"]) <= sum(coverage["sampled"])


def _means(**finals: tuple[float, ...]) -> dict[str, tuple[tuple[float, float, float], list[float]]]:
    """Per model, (mean, low, high) and the per-seed finals, the interval being the seeds' range."""
    return {name: ((float(np.mean(seeds)), min(seeds), max(seeds)), list(seeds)) for name, seeds in finals.items()}


def test_table_5_2_verdicts_judge_each_ablation_against_cemrl_max() -> None:
    means = _means(
        **{
            "CEMRL-max": (50.0, 55.0, 60.0),
            "CEMRL-max-nodiv": (0.0, 0.0, 1.0),
            "CEMRL-max+stdev": (45.0, 52.0, 58.0),
            "CEMRL-zero": (70.0, 75.0, 80.0),
        }
    )
    lines = table._ablation_verdicts(means)
    assert len(lines) == 3
    assert "without the divergence loss CEMRL-max fails" in lines[0] and lines[0].endswith("**held**.")
    assert "CEMRL-max+stdev at or below" in lines[1] and "**held in the mean, the 95% intervals overlap**" in lines[1]
    assert "CEMRL-zero at or below" in lines[2] and "**not held (above in the mean, separated intervals)**" in lines[2]
    # A divergence-free run that learns as well is the thesis's direction refuted, and two seeds judge nothing.
    assert table._ablation_verdicts(_means(**{"CEMRL-max": (50.0, 55.0, 60.0), "CEMRL-max-nodiv": (52.0, 56.0, 61.0)}))[
        0
    ].endswith("**not held**.")
    two_seeds = table._ablation_verdicts(_means(**{"CEMRL-max": (50.0, 55.0), "CEMRL-zero": (0.0, 1.0)}))
    assert two_seeds[0].endswith("**not judged: fewer than 3 seeds**.")
    assert table._ablation_verdicts(_means(**{"CEMRL-zero": (1.0, 2.0, 3.0)})) == []  # nothing to compare with
