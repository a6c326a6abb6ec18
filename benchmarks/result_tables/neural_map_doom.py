"""Table ``neural_map_doom``: the Doom-task analogues, LSTM vs controller Neural Maps (thesis Tables 2.2-2.4)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    bootstrap_text,
    budgets_line,
    distinct,
    generated_line,
    interval_cells,
    load_table,
    machine_text,
    markdown_table,
    ordered,
    versions_text,
    write_table,
)

TABLE = "neural_map_doom"
DOOM_AGENTS = ("LSTM", "Controller NMap", "Controller Ego-NMap", "Controller NMap, sigma = 0.01")
#: Thesis Tables 2.2 and 2.3 at maze sizes 4, 5, 6: per task the metric it reports, per agent.
#: Table 2.3's sigma = 0 row is the same model as Table 2.2's Controller NMap in another run.
THESIS_DOOM: dict[str, dict[str, dict[str, tuple[float, float, float]]]] = {
    "IndicatorMaze": {
        "accuracy": {
            "LSTM": (95.7, 87.5, 81.1),
            "Controller NMap": (95.8, 90.3, 81.8),
            "Controller Ego-NMap": (94.6, 91.0, 87.6),
            "Controller NMap, sigma = 0.01": (92.4, 91.9, 84.3),
        }
    },
    "RepeatingMaze": {
        "reward": {
            "LSTM": (7.26, 7.58, 6.06),
            "Controller NMap": (17.4, 17.1, 12.0),
            "Controller Ego-NMap": (12.8, 14.1, 11.0),
            "Controller NMap, sigma = 0.01": (12.4, 12.9, 10.9),
        }
    },
    "MinotaurMaze": {
        "accuracy": {
            "LSTM": (90.0, 71.5, 48.0),
            "Controller NMap": (99.7, 92.2, 67.5),
            "Controller Ego-NMap": (98.6, 90.0, 65.2),
            "Controller NMap, sigma = 0.01": (96.7, 86.2, 66.1),
        },
        "reward": {
            "LSTM": (1.35, 1.07, 0.72),
            "Controller NMap": (1.50, 1.38, 1.01),
            "Controller Ego-NMap": (1.48, 1.35, 0.98),
            "Controller NMap, sigma = 0.01": (1.45, 1.29, 0.99),
        },
    },
}


def _per_seed(records: list[dict[str, Any]], metric: str, size: int) -> list[float]:
    """Per run, the mean accuracy (in %) or return of its test episodes in mazes of ``size``."""
    key, scale = ("success", 100.0) if metric == "accuracy" else ("return", 1.0)
    values = []
    for record in records:
        test = record["metrics"]["test"]
        chosen = [scale * v for v, s in zip(test[key], test["maze_size"], strict=True) if int(s) == size]
        if chosen:
            values.append(float(np.mean(chosen)))
    return values


#: Thesis Table 2.4: visitation score (% of the maze explored, Indicator without goals, test mazes).
THESIS_VISITATION = {"Controller NMap": 71.6, "Controller Ego-NMap": 77.6, "LSTM": 68.5}


CSV_HEADER = ["budget", "task", "metric", "agent", "maze_size", "seeds", "mean", "low", "high"]

ByAgent = dict[str, list[dict[str, Any]]]


#: When the Neural Map began to map a position to its cell's centre (commit 91f95fa, UTC). Runs with odometry
#: noise recorded before it floored the noisy position, which put every negative drift, however small, in the
#: neighbouring cell.
POSITION_FIX_TIME = "2026-12-22T02:00:00Z"
NOISY_AGENT = "Controller NMap, sigma = 0.01"


def _position_note(runs: list[dict[str, Any]]) -> list[str]:
    """A warning on the sigma rows while they hold runs from before :data:`POSITION_FIX_TIME`."""
    old = [r for r in runs if r["cell"]["policy"] == NOISY_AGENT and r.get("time", "") < POSITION_FIX_TIME]
    if not old:
        return []
    return [
        f"- **The `{NOISY_AGENT}` rows hold {len(old)} run(s) from before the Neural Map mapped a position to its "
        "cell's centre** (commit 91f95fa): the noisy positions were floored, so about half of their writes went to a "
        "neighbouring cell, and those rows understate a Neural Map under odometry noise; rerun them to replace them."
    ]


def _header(runs: list[dict[str, Any]]) -> list[str]:
    return [
        "# Doom-task analogues: controller Neural Maps vs LSTM (thesis Tables 2.2 and 2.3)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- Test mazes only, sampled actions. Accuracy: % of episodes with `info['success']` (Indicator: the matching "
        "tower; Minotaur: red tower, then back to green); reward: the mean episode return (Repeating: correct minus "
        "wrong tower visits; Minotaur: 0.5 + 1.0). Mean over seeds with 95% bootstrap intervals of the mean "
        f"({bootstrap_text()}). Thesis: ViZDoom, 100x60 RGB-D frames, far more "
        "env steps; ours: the ray-cast grid mazes of `sb3_memory.envs.doom_mazes`.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread each.",
        f"- Versions: {versions_text(runs)}.",
        *_position_note(runs),
        budgets_line(TABLE),
        "",
    ]


def _config_heading(config: dict[str, Any], budget: str) -> list[str]:
    return [
        f"## {budget} env steps per run; maze sizes {[int(size) for size in config['maze_sizes']]}; {config['n_envs']} envs, "
        f"`n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, `seq_len={config['seq_len']}`, "
        f"`n_epochs={config['n_epochs']}`, `learning_rate={config['learning_rate']}`; {config['eval_episodes']} test "
        "episodes per run",
        "",
    ]


def _per_seed(records: list[dict[str, Any]], metric: str, size: int) -> list[float]:
    """Per run, the mean accuracy (in %) or return of its test episodes in mazes of ``size``."""
    key, scale = ("success", 100.0) if metric == "accuracy" else ("return", 1.0)
    values = []
    for record in records:
        test = record["metrics"]["test"]
        chosen = [scale * v for v, s in zip(test[key], test["maze_size"], strict=True) if int(s) == size]
        if chosen:
            values.append(float(np.mean(chosen)))
    return values


def _metric_table(
    task: str, metric: str, by_agent: ByAgent, sizes: list[int], budget: str, csv_rows: list[list[Any]]
) -> list[str]:
    """One task's metric per agent and maze size, each beside the thesis's number."""
    thesis = THESIS_DOOM.get(task, {}).get(metric, {})
    rows = []
    for agent in ordered(by_agent, DOOM_AGENTS):
        row = [agent, str(len(by_agent[agent]))]
        for size_index, size in enumerate(sizes):
            values = _per_seed(by_agent[agent], metric, size)
            if values:
                (mean, low, high), cells = interval_cells(values)
                row.append(f"{mean:.2f} [{low:.2f}, {high:.2f}]")
                csv_rows.append([budget, task, metric, agent, size, len(values), *cells])
            else:
                row.append("")
            reference = thesis.get(agent)
            row.append("" if reference is None or size_index >= len(reference) else f"{reference[size_index]:g}")
        rows.append(row)
    header = ["agent", "seeds"] + [column for size in sizes for column in (f"size {size}", "thesis")]
    return [f"### {task}: {metric}", "", *markdown_table(header, rows, "l" + "r" * (1 + 2 * len(sizes))), ""]


#: Thesis Table 2.4: visitation score (% of the maze explored, Indicator without goals, test mazes).
THESIS_VISITATION = {"Controller NMap": 71.6, "Controller Ego-NMap": 77.6, "LSTM": 68.5}


def _visitation_table(by_agent: ByAgent, budget: str, csv_rows: list[list[Any]]) -> list[str]:
    """Table 2.4's rows: the mean visited share of the maze by the horizon, without towers."""
    rows = []
    for agent in ordered(by_agent, DOOM_AGENTS):
        values = [
            100 * float(np.mean(r["metrics"]["no_towers"]["visited_fraction"]))
            for r in by_agent[agent]
            if "no_towers" in r["metrics"]
        ]
        if not values:
            continue
        (mean, low, high), cells = interval_cells(values)
        thesis = THESIS_VISITATION.get(agent)
        rows.append([agent, str(len(values)), f"{mean:.1f} [{low:.1f}, {high:.1f}]", "" if thesis is None else f"{thesis:g}"])
        csv_rows.append([budget, "IndicatorMaze (no towers)", "visitation", agent, "all", len(values), *cells])
    if not rows:
        return []
    header = ["agent", "seeds", "visited % of the maze by the horizon", "thesis Table 2.4"]
    return ["### IndicatorMaze without towers: backtracking visitation score", "", *markdown_table(header, rows, "lrrr"), ""]


def build_neural_map_doom(raw: Path, out: Path) -> list[Path]:
    """``neural_map_doom.md`` and ``.csv`` from ``raw/neural_map_doom/*.jsonl``; a section per config, most evaluated first."""
    runs = [record for _, record in load_table(raw, TABLE, "doom")]
    by_config: dict[str, dict[str, ByAgent]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for record in runs:
        task = record["cell"]["env_id"].split("/")[-1].removesuffix("-v0")
        by_config[json.dumps(record["config"], sort_keys=True)][task][record["cell"]["policy"]].append(record)
    lines, csv_rows = _header(runs), []
    configs = sorted(by_config.items(), key=lambda item: -json.loads(item[0])["eval_episodes"])
    for index, (config_key, by_task) in enumerate(configs):
        config = json.loads(config_key)
        sizes = [int(size) for size in config["maze_sizes"]]
        budget = distinct(r["cell"]["budget"] for by_agent in by_task.values() for group in by_agent.values() for r in group)
        lines += _config_heading(config, budget)
        if index == 0:
            lines += [README_EXCERPT, ""]
        for task in ordered(by_task, list(THESIS_DOOM)):
            for metric in THESIS_DOOM.get(task, {"accuracy": {}}):
                lines += _metric_table(task, metric, by_task[task], sizes, budget, csv_rows)
        lines += _visitation_table(by_task.get("IndicatorMaze", {}), budget, csv_rows)
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
