"""Table ``slam_agent``: a Neural Map fed oracle, drifting or visually estimated positions (issue 19, item 4)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    README_EXCERPT_END,
    bootstrap_text,
    distinct,
    generated_line,
    interval_cells,
    load_table,
    machine_text,
    markdown_table,
    number,
    ordered,
    versions_text,
    write_table,
)

TABLE = "slam_agent"
INPUTS = ("oracle", "OdometryNoise sigma = 0.01", "OdometryNoise sigma = 0.1", "estimated")
#: Thesis Table 2.3 (ViZDoom Indicator, maze size 4, accuracy %): another task, the nearest reference there is.
THESIS = {"oracle": 95.8, "OdometryNoise sigma = 0.01": 92.4}
#: A seed "solves" the maze at this success (%): the outcome is bimodal, 50% (a corner without the indicator) or ~100%.
SOLVED = 90.0
CSV_HEADER = ["section", "position_input", "step", "n", "mean", "low", "high"]


def _setting(config: dict[str, Any], budget: str, estimator: dict[str, Any] | None) -> list[str]:
    lines = [
        f"- Task: `IMaze(size={config['size']}, horizon={config['horizon']}, start_heading={config['start_heading']}, "
        "position_signals=True)` (the small I-Maze of `tests/test_learning.py`; a memoryless policy reaches at most 50%). "
        f'Agent: `MemoryPPO("NeuralMapPolicy")`, {budget} env steps per run, {config["n_envs"]} envs, '
        f"`n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, `seq_len={config['seq_len']}`, "
        f"`n_epochs={config['n_epochs']}`, `learning_rate={config['learning_rate']}`, `ent_coef={config['ent_coef']}`; "
        f"success over {config['eval_episodes']} episodes with sampled actions and the same position input as in training.",
        "- Position inputs: the env's own cell (oracle); `OdometryNoise` (a Gaussian random-walk drift, sigma per step in "
        "cells; 0.01 is the thesis's §2.5.4); `EstimatedPosition` (the cell integrated from a Local Pose Estimation "
        "model's frame-to-frame motion of the 241-ray 300-degree sensor, posed at the cell centre plus offsets of "
        f"sigma {config['jitter']} cells and {config['heading_jitter']} rad, no action input).",
    ]
    if estimator is not None:
        errors = estimator["metrics"]["held_out_abs_error"]
        kinds = ", ".join(
            f"{kind} {errors[kind][0]:.3f} / {errors[kind][1]:.3f} / {errors[kind][2]:.3f}"
            for kind in ("forward", "turn", "still")
            if kind in errors
        )
        lines.append(
            f"- Estimator: trained once (seed {config['estimator_seed']}) on {config['estimator_pairs']:,} frame pairs of "
            f"uniform random actions in the same maze (fresh block colours per episode), {config['estimator_epochs']} "
            f"epochs, {estimator['metrics']['seconds']:.0f} s; mean absolute error of (dx, dy, dtheta) on "
            f"{errors['pairs']:,} held-out pairs (cells, cells, rad): {kinds}. A forward step is 1 cell and a turn "
            f"{np.pi / 2:.3f} rad."
        )
    lines += [
        "- Position error: distance (cells) between the observed and the true position, and the share of steps whose "
        "observed and true positions have different floors: on a grid, whose true positions are integers, any error "
        "below zero on either axis. That is where the Neural Map wrote before commit 91f95fa; since then it writes at "
        "the cell whose centre the position names (`floor(p + 1/2)`), so errors under half a cell stay in the right "
        "cell and this share overstates its wrong writes.",
        f"- Means over seeds with 95% bootstrap intervals of the mean ({bootstrap_text()}).",
        "",
    ]
    return lines


def _success_table(by_input: dict[str, list[dict[str, Any]]], csv_rows: list[list[Any]]) -> list[str]:
    rows = []
    for name in ordered(by_input, INPUTS):
        records = sorted(by_input[name], key=lambda r: r["cell"]["seed"])
        success = [100 * float(np.mean(r["metrics"]["eval"]["success"])) for r in records]
        (mean, low, high), cells = interval_cells(success)
        csv_rows.append(["success_percent", name, "", len(success), *cells])
        distance = [r["metrics"]["eval"].get("mean_distance", 0.0) for r in records]
        cell_off = [100 * r["metrics"]["eval"].get("cell_off_rate", 0.0) for r in records]
        (d_mean, _, _), d_cells = interval_cells(distance)
        (c_mean, _, _), c_cells = interval_cells(cell_off)
        csv_rows.append(["eval_distance", name, "", len(distance), *d_cells])
        csv_rows.append(["eval_cell_off_percent", name, "", len(cell_off), *c_cells])
        thesis = THESIS.get(name)
        rows.append(
            [
                name,
                str(len(success)),
                f"{mean:.1f} [{low:.1f}, {high:.1f}]",
                " ".join(f"{value:.0f}" for value in success),
                f"{sum(value >= SOLVED for value in success)} / {len(success)}",
                f"{d_mean:.3f}",
                f"{c_mean:.1f}",
                "" if thesis is None else f"{thesis:g}",
            ]
        )
    header = [
        "position input",
        "seeds",
        "success %",
        "per seed",
        f"seeds at >= {SOLVED:g}%",
        "position error (cells)",
        "steps with another floor %",
        "thesis Table 2.3 (Doom Indicator, size 4)",
    ]
    return markdown_table(header, rows, "lrrlrrrr")


def _verdict(by_input: dict[str, list[dict[str, Any]]]) -> list[str]:
    """How the estimate compares with the oracle and with the drift: intervals side by side, no threshold of ours."""

    def interval(name: str) -> tuple[float, float, float] | None:
        if name not in by_input:
            return None
        return interval_cells([100 * float(np.mean(r["metrics"]["eval"]["success"])) for r in by_input[name]])[0]

    lines = []
    estimated = interval("estimated")
    for other in ("oracle", "OdometryNoise sigma = 0.01", "OdometryNoise sigma = 0.1"):
        reference = interval(other)
        if estimated is None or reference is None:
            continue
        overlap = estimated[1] <= reference[2] and reference[1] <= estimated[2]
        relation = "the 95% intervals overlap" if overlap else ("above" if estimated[0] > reference[0] else "below")
        lines.append(f"- estimated {estimated[0]:.1f}% vs {other} {reference[0]:.1f}%: {relation}.")
    return [*lines, ""] if lines else []


def _drift_table(drift: dict[str, Any], csv_rows: list[list[Any]]) -> list[str]:
    names = ordered(drift, INPUTS)
    steps = len(drift[names[0]]["mean_distance"])
    rows = []
    for step in range(steps):
        row = [str(step)]
        for name in names:
            distance, cell_off = drift[name]["mean_distance"][step], drift[name]["cell_off_rate"][step]
            row += [f"{distance:.3f}", f"{100 * cell_off:.0f}"]
            n = drift[name]["episodes_at_step"][step]
            csv_rows.append(["drift_distance", name, step, n, number(distance), "", ""])
            csv_rows.append(["drift_cell_off_percent", name, step, n, number(100 * cell_off), "", ""])
        rows.append(row)
    header = ["step"] + [column for name in names for column in (f"{name}: cells", "other floor %")]
    return markdown_table(header, rows, "r" * len(header))


def build_slam_agent(raw: Path, out: Path) -> list[Path]:
    """``slam_agent.md`` and ``.csv`` from ``raw/slam_agent/*.jsonl`` (the section of the most evaluated config;
    among equals, the one recorded last)."""
    records = [record for _, record in load_table(raw, TABLE)]
    agents = [r for r in records if r["kind"] == "agent"]
    if not agents:
        raise FileNotFoundError(f"no agent runs in {raw / TABLE}")
    by_config: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    last: dict[str, int] = {}
    for index, record in enumerate(agents):
        key = json.dumps(record["config"], sort_keys=True)
        by_config[key][record["cell"]["policy"]].append(record)
        last[key] = index
    config_key, by_input = max(by_config.items(), key=lambda item: (json.loads(item[0])["eval_episodes"], last[item[0]]))
    config = json.loads(config_key)
    shared = {k: v for k, v in config.items() if k != "estimator_file"}
    estimator = next((r for r in records if r["kind"] == "estimator" and r["config"] == shared), None)
    drift = next((r for r in records if r["kind"] == "drift" and r["config"] == shared), None)
    budget = distinct(f"{r['cell']['budget']:,}" for group in by_input.values() for r in group)
    csv_rows: list[list[Any]] = []
    lines = [
        "# A Neural Map with visual-odometry positions (issue 19, item 4; thesis §2.5.4 and ch. 4)",
        "",
        generated_line(TABLE, f"{len(agents)} agent run(s)"),
        "",
        *_setting(config, budget, estimator),
        f"- Machine: {machine_text(agents)}; {distinct(r['workers'] for r in agents)} worker process(es) with one torch "
        "thread each.",
        f"- Versions: {versions_text(agents)}.",
        f"- Reduced setting: a 5 x 5 I-Maze (the shortest solution is 6 actions) and {budget} env steps per run, not the "
        "thesis's Doom mazes; the thesis did not put its Neural Graph Optimizer into an agent, so no thesis number exists "
        "for the estimated input.",
        "",
        "## Success by position input",
        "",
        README_EXCERPT,
        "",
        *_success_table(by_input, csv_rows),
        "",
        *_verdict(by_input),
        README_EXCERPT_END,
        "",
    ]
    if drift is not None:
        episodes = drift["config"]["drift_episodes"]
        lines += [
            "## Position error by step",
            "",
            f"Over {episodes} episodes of random, mostly forward actions (forward 0.55, left, right, no-op 0.15 each) in the "
            "same maze, with the horizon raised to the steps shown; each step averages the episodes still running. Both "
            "sigmas draw the same normal numbers (one generator seed), so their drifts differ by the factor 10 only.",
            "",
            *_drift_table(drift["metrics"], csv_rows),
            "",
        ]
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
