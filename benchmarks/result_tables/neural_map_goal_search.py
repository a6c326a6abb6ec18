"""Table ``neural_map_goal_search``: Goal-Search success of Neural Maps, LSTM and GRU (thesis Table 2.1)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    bootstrap_mean,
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

TABLE = "neural_map_goal_search"
AGENTS = (
    "Random",
    "LSTM",
    "GRU",
    "Neural Map (15x15)",
    "Neural Map + GRU (15x15)",
    "Neural Map + GRU (8x8)",
    "Ego Neural Map + GRU (15x15)",
)
#: Thesis Table 2.1 (success in %): train 7-11, 13-15, total; test 7-11, 13-15, total.
THESIS_TABLE_2_1 = {
    "Random": (41.9, 25.7, 38.1, 46.0, 29.6, 38.8),
    "LSTM": (84.7, 74.1, 87.4, 96.3, 83.4, 91.4),
    "Neural Map (15x15)": (92.4, 80.5, 89.2, 93.5, 87.9, 91.7),
    "Neural Map + GRU (15x15)": (97.0, 89.2, 94.9, 97.7, 94.0, 96.4),
    "Neural Map + GRU (8x8)": (94.9, 90.7, 95.6, 98.0, 95.8, 97.3),
    "Ego Neural Map + GRU (15x15)": (94.6, 91.1, 95.4, 97.7, 92.1, 95.5),
}
SIZE_GROUPS = (("7-11", (7, 9, 11)), ("13-15", (13, 15)), ("total", None))
#: The maze sizes of a Goal-Search config; runs recorded before the script had ``--maze-sizes`` used these.
GOAL_SEARCH_SIZES = (7, 9, 11, 13, 15)
#: The maps whose test success is compared with the LSTM's.
TARGET_AGENTS = ("Neural Map + GRU (8x8)", "Neural Map + GRU (15x15)")
CSV_HEADER = ["budget", "train_sizes", "agent", "split", "maze_sizes", "seeds", "success_mean", "success_low", "success_high"]

ByAgent = dict[str, list[dict[str, Any]]]
Interval = tuple[float, float, float]


def _budget(by_agent: ByAgent) -> int:
    """The training budget of a config's runs (Random's 0 left out)."""
    return max(r["cell"]["budget"] for group in by_agent.values() for r in group)


def _success(split: dict[str, list[int]], sizes: tuple[int, ...] | None) -> float | None:
    values = [s for s, size in zip(split["success"], split["maze_size"], strict=True) if sizes is None or size in sizes]
    return float(np.mean(values)) if values else None


def _interval(values: list[float]) -> str:
    mean, low, high = bootstrap_mean(values)
    return f"{100 * mean:.1f} [{100 * low:.1f}, {100 * high:.1f}]"


def _header(runs: list[dict[str, Any]]) -> list[str]:
    return [
        "# Goal-Search: Neural Maps vs LSTM and GRU (thesis Table 2.1)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- Success in % of evaluation episodes (sampled actions) on the train split and on the held-out test mazes "
        "(1000 layouts over sizes 7-15, 12 of them of size 7), by maze size; mean over seeds with a 95% bootstrap "
        f"interval of the mean ({bootstrap_text()}). Thesis: Table 2.1 (A2C, far "
        "more env steps; both ego maps are 15x15 over twice the maze, in cells of 2 x 2 squares).",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread each.",
        f"- Versions: {versions_text(runs)}.",
        budgets_line(TABLE),
        "",
    ]


def _config_lines(config: dict[str, Any], by_agent: ByAgent, budget: str, train_sizes: str) -> list[str]:
    """The heading of a config's section and the policies of its agents.

    The heading is of the third level, below the table's sections: the README shows the sections after
    the first one inside one of its own sections.
    """
    lines = [
        f"### {budget} env steps per run on maze sizes {train_sizes}; {config['n_envs']} envs, `n_steps={config['n_steps']}`, "
        f"`batch_size={config['batch_size']}`, `seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, "
        f"`learning_rate={config['learning_rate']}`; {config['eval_episodes']} evaluation episodes per split of at "
        f"most {config['eval_horizon']} steps",
        "",
    ]
    for name in ordered(by_agent, AGENTS):
        metrics = by_agent[name][0]["metrics"]
        if metrics["policy_name"]:
            lines.append(f"- {name}: `{metrics['policy_name']}`, `{metrics['policy_kwargs']}`")
    if tuple(config.get("maze_sizes", GOAL_SEARCH_SIZES)) != GOAL_SEARCH_SIZES:
        lines.append(
            f"- Trained and evaluated on maze sizes {train_sizes} only; the thesis column is its total over sizes 7-15. "
            "A map with at least as many cells as the maze has squares per side does not downsample."
        )
    return [*lines, ""]


def _success_table(
    by_agent: ByAgent, budget: str, train_sizes: str, csv_rows: list[list[Any]]
) -> tuple[list[str], dict[str, Interval]]:
    """Per agent, success by split and size group beside the thesis's totals; and each agent's test total."""
    rows = []
    test_totals: dict[str, Interval] = {}
    for name in ordered(by_agent, AGENTS):
        group = by_agent[name]
        row = [name, str(len(group))]
        for split in ("train", "test"):
            for label, sizes in SIZE_GROUPS:
                values = [v for v in (_success(r["metrics"][split], sizes) for r in group) if v is not None]
                row.append(_interval(values) if values else "")
                if values:
                    interval, cells = interval_cells(values)
                    csv_rows.append([budget, train_sizes, name, split, label, len(values), *cells])
                    if split == "test" and sizes is None:
                        test_totals[name] = interval
        thesis = THESIS_TABLE_2_1.get(name)
        row.append("" if thesis is None else f"{thesis[2]:g} / {thesis[5]:g}")
        rows.append(row)
    header = ["agent", "seeds"] + [f"{split} {label}" for split in ("train", "test") for label, _ in SIZE_GROUPS]
    return [*markdown_table([*header, "thesis train / test total"], rows, "lrrrrrrrr"), ""], test_totals


def _verdicts(test_totals: dict[str, Interval]) -> list[str]:
    """Whether each map beats the LSTM on the test mazes: met only when the 95% intervals separate."""
    if "LSTM" not in test_totals:
        return []
    lstm = test_totals["LSTM"]
    lines = []
    for name in TARGET_AGENTS:
        if name not in test_totals:
            continue
        nmap = test_totals[name]
        # A higher mean inside overlapping intervals is not a win.
        if nmap[1] > lstm[2]:
            verdict = "met"
        elif nmap[0] > lstm[0]:
            verdict = "NOT MET (a higher mean, but the 95% intervals overlap)"
        else:
            verdict = "NOT MET"
        lines.append(
            f"Target: {name} beats the LSTM on test mazes at equal env steps: {100 * nmap[0]:.1f}% vs "
            f"{100 * lstm[0]:.1f}%, **{verdict}**."
        )
    if "Random" in test_totals and all(v[0] <= test_totals["Random"][0] for k, v in test_totals.items() if k != "Random"):
        lines.append("No trained agent beats uniform random actions at this budget.")
    return [*lines, ""]


def build_neural_map_goal_search(raw: Path, out: Path) -> list[Path]:
    """``neural_map_goal_search.md`` and ``.csv`` from ``raw/neural_map_goal_search/*.jsonl``.

    One section per config, full evaluations (more episodes) first, then the largest budget first;
    the README's excerpt starts in the first.
    """
    runs = [record for _, record in load_table(raw, TABLE, "goal_search")]
    by_config: dict[str, ByAgent] = defaultdict(lambda: defaultdict(list))
    for record in runs:
        by_config[json.dumps(record["config"], sort_keys=True)][record["cell"]["policy"]].append(record)
    lines, csv_rows = [*_header(runs), "## Success by setting", ""], []
    configs = sorted(by_config.items(), key=lambda item: (-json.loads(item[0])["eval_episodes"], -_budget(item[1])))
    for index, (config_key, by_agent) in enumerate(configs):
        config = json.loads(config_key)
        budget = distinct(r["cell"]["budget"] for group in by_agent.values() for r in group if r["cell"]["budget"])
        train_sizes = " ".join(str(size) for size in config.get("maze_sizes", GOAL_SEARCH_SIZES))
        lines += _config_lines(config, by_agent, budget, train_sizes)
        if index == 0:
            lines += [README_EXCERPT, ""]
        table, test_totals = _success_table(by_agent, budget, train_sizes, csv_rows)
        lines += table + _verdicts(test_totals)
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
