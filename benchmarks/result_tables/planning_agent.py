"""Table ``planning_agent``: the Neural Map with a GPPN head against the plain Neural Map (issue 17, item 6)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    README_EXCERPT_END,
    bootstrap_probability_of_improvement,
    bootstrap_text,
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

TABLE = "planning_agent"
AGENTS = ("Neural Map", "Neural Map + GPPN")
#: A seed "solves" the I-Maze at this success (%): the outcome is bimodal (50%: a corner without the indicator, or ~100%).
SOLVED = 90.0
CSV_HEADER = ["config", "agent", "seeds", "metric", "mean", "ci_low", "ci_high"]

Runs = list[dict[str, Any]]


def _header(runs: Runs) -> list[str]:
    return [
        "# A planner inside an agent: Neural Map + GPPN head vs Neural Map (issue 17, item 6)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- `Neural Map + GPPN`: `PlanningNeuralMapPolicy` (`sb3_memory.planning.agent`): after each write, a GPPN plans over "
        "the Neural Map's memory toward a goal map that the agent embeds from its reads (learned cell keys times an "
        "embedding of the global read and context, plus a 1x1 convolution of the map, softmax over cells); its action "
        "logits at the agent's cell join the memory's output. `Neural Map`: `NeuralMapPolicy` with the same map.",
        "- No ablation here separates planning from the head's added parameters and outputs (a head of the same size "
        "without the GPPN's recurrence was not run); the task is small (6 actions to the goal), so it tests whether "
        "the planner gets in the way more than whether it plans.",
        "- Success: percent of evaluation episodes (sampled actions) that reach the goal; mean over seeds with a 95% "
        f"bootstrap interval of the mean ({bootstrap_text()}); a seed counts as solving the maze at >= {SOLVED:g}%.",
        "- Thesis: no number. The thesis proposes composing a planner with a map memory in its closing chapter but reports "
        "no such agent; the nearest, Table 2.3 (Neural Map on the ViZDoom Indicator, size 4), has 95.8%.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread "
        "each, on a CPU shared with other jobs (fps are not comparable between runs made at different times).",
        f"- Versions: {versions_text(runs)}.",
        "",
    ]


def _setting(config: dict[str, Any], budget: int, by_agent: dict[str, Runs]) -> list[str]:
    lines = [
        f"### `IMaze(size={config['size']}, horizon={config['horizon']}, start_heading={config['start_heading']}, "
        f"position_signals=True)`, {budget:,} env steps per run; {config['n_envs']} envs, `n_steps={config['n_steps']}`, "
        f"`batch_size={config['batch_size']}`, `seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, "
        f"`learning_rate={config['learning_rate']}`, `ent_coef={config['ent_coef']}`; {config['eval_episodes']} evaluation "
        "episodes",
        "",
    ]
    for agent in ordered(by_agent, AGENTS):
        record = by_agent[agent][0]["metrics"]
        lines.append(f"- {agent}: `{record['policy_name']}`, `{record['policy_kwargs']}`")
    return [*lines, ""]


def _rows(label: str, by_agent: dict[str, Runs], csv_rows: list[list[Any]]) -> tuple[list[str], dict[str, list[float]]]:
    rows, per_seed = [], {}
    for agent in ordered(by_agent, AGENTS):
        group = sorted(by_agent[agent], key=lambda r: r["cell"]["seed"])
        success = [100.0 * float(np.mean(r["metrics"]["eval"]["success"])) for r in group]
        per_seed[agent] = success
        (mean, low, high), cells = interval_cells(success)
        csv_rows.append([label, agent, len(group), "success_percent", *cells])
        fps = [r["metrics"]["fps"] for r in group]
        minutes = np.mean([r["wall_seconds"] for r in group]) / 60
        rows.append(
            [
                agent,
                str(len(group)),
                f"{mean:.1f} [{low:.1f}, {high:.1f}]",
                " ".join(f"{value:.0f}" for value in success),
                f"{sum(value >= SOLVED for value in success)} / {len(success)}",
                f"{np.mean(fps):,.0f}",
                f"{minutes:.1f}",
            ]
        )
    header = ["agent", "seeds", "success %", "per seed", f"seeds at >= {SOLVED:g}%", "training fps", "minutes per run"]
    return [*markdown_table(header, rows, "lrrlrrr"), ""], per_seed


def _verdict(per_seed: dict[str, list[float]]) -> list[str]:
    plain, planner = per_seed.get(AGENTS[0]), per_seed.get(AGENTS[1])
    if not plain or not planner:
        return []
    (a, a_low, a_high), (b, b_low, b_high) = interval_cells(planner)[0], interval_cells(plain)[0]
    overlap = a_low <= b_high and b_low <= a_high
    verdict = "higher" if a > b else "lower" if a < b else "equal"
    line = f"- Neural Map + GPPN {a:.1f}% vs Neural Map {b:.1f}%: the planner's mean is {verdict}"
    line += ", the 95% intervals overlap." if overlap else ", the 95% intervals do not overlap."
    lines = [line]
    if len(plain) > 1 and len(planner) > 1:
        p, p_low, p_high = bootstrap_probability_of_improvement(planner, plain)
        lines.append(f"- Probability of improvement (planner over plain, per seed): {p:.2f} [{p_low:.2f}, {p_high:.2f}].")
    return [*lines, ""]


def build_planning_agent(raw: Path, out: Path) -> list[Path]:
    """``planning_agent.md`` and ``.csv`` from ``raw/planning_agent/*.jsonl``, one section per setting."""
    runs = [record for _, record in load_table(raw, TABLE, "agent")]
    by_setting: dict[tuple[str, int], dict[str, Runs]] = defaultdict(lambda: defaultdict(list))
    for record in runs:
        by_setting[(json.dumps(record["config"], sort_keys=True), record["cell"]["budget"])][record["cell"]["policy"]].append(
            record
        )
    lines = [*_header(runs), "## Success by setting", ""]
    csv_rows: list[list[Any]] = []
    settings = sorted(by_setting.items(), key=lambda item: -item[0][1])  # the largest budget first
    for index, ((key, budget), by_agent) in enumerate(settings):
        config = json.loads(key)
        lines += _setting(config, budget, by_agent)
        if index == 0:
            lines += [README_EXCERPT, ""]
        table, per_seed = _rows(f"imaze{config['size']}-{budget}", by_agent, csv_rows)
        lines += table + _verdict(per_seed)
        if index == 0:
            lines += [README_EXCERPT_END, ""]
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
