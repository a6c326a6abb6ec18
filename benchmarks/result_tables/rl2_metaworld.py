"""Table ``rl2_metaworld``: RL² per-trial success on Meta-World ML1, beside the published RL² numbers."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    bootstrap_text,
    budgets_line,
    distinct,
    generated_line,
    interval_cells,
    load_table,
    markdown_table,
    write_table,
)

TABLE = "rl2_metaworld"
CSV_HEADER = ["quantity", "env", "timesteps", "split", "trial", "n", "mean", "ci_low", "ci_high"]


def _config_section(config: dict[str, Any], group: list[dict[str, Any]], csv_rows: list[list[Any]]) -> list[str]:
    """One configuration's runs: its setting, then success per trial on the train and the test goals."""
    seeds = sorted({int(r["seed"]) for r in group})
    lines = [
        f"## {config['env_name']}, {config['n_trials']} trials of {config['max_episode_steps']} steps, "
        f"{config['timesteps']:,} steps per seed ({distinct(r['budget'] for r in group)} budget)",
        "",
        f"- Seeds {', '.join(map(str, seeds))}; {config['n_envs']} envs, `n_steps={config['n_steps']}`, "
        f"`batch_size={config['batch_size']}`, `seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, "
        f"`learning_rate={config['learning_rate']}`, GRU {config['hidden_size']}; evaluation: "
        f"{config['eval_tasks']} goals per split, deterministic actions, success = `info['success']` at any step of a trial.",
        f"- Training fps (mean over seeds): {np.mean([r['metrics']['fps'] for r in group]):,.0f}; machine: "
        f"{distinct(r['machine'].get('processor', '') for r in group)}, "
        f"{distinct(r['machine'].get('cpu_count') for r in group)} CPU(s); "
        f"torch threads {distinct(r['torch_threads'] for r in group)}.",
        f"- Mean success over seeds with a 95% bootstrap interval of the mean ({bootstrap_text()}).",
        f"- Trials of {config['max_episode_steps']} steps (Meta-World's horizon is 500) to fit a CPU budget; "
        "adaptation shows as success rising from trial 1 to the last trial.",
        "",
    ]
    rows = []
    for trial in range(config["n_trials"]):
        row = [str(trial + 1)]
        for split in ("train", "test"):
            values = [r["metrics"][f"{split}_success_per_trial"][trial] for r in group]
            (mean, low, high), cells = interval_cells(values)
            row += [f"{mean:.3f}", f"[{low:.3f}, {high:.3f}]"]
            csv_rows.append(["success", config["env_name"], config["timesteps"], split, trial + 1, len(values), *cells])
        rows.append(row)
    return [*lines, *markdown_table(["trial", "train success", "95% CI", "test success", "95% CI"], rows, "rrrrr"), ""]


def _published(published: dict[str, dict[str, float]]) -> list[str]:
    """The Meta-World paper's RL² numbers, for context."""
    rows = [[name, f"{v['train']:.3f}", f"{v['test']:.3f}"] for name, v in published.items()]
    return [
        "## Published RL² (Meta-World paper, context only)",
        "",
        "ML10 and ML45 are different benchmarks from ML1-reach (10 / 45 training task classes, held-out classes at test), "
        "with 500-step trials and far larger budgets: these numbers are context, not a comparison.",
        "",
        *markdown_table(["benchmark", "meta-train success", "meta-test success"], rows, "lrr"),
        "",
    ]


def _speeds(speeds: list[dict[str, Any]], csv_rows: list[list[Any]]) -> list[str]:
    """Raw env steps per second of each env measured."""
    by_env: dict[str, list[float]] = defaultdict(list)
    for record in speeds:
        by_env[record["env_id"]].append(float(record["steps_per_second"]))
    rows = []
    for env_id, values in by_env.items():
        (mean, low, high), cells = interval_cells(values)
        rows.append([f"`{env_id}`", str(len(values)), f"{mean:,.0f}", f"[{low:,.0f}, {high:,.0f}]"])
        csv_rows.append(["steps_per_second", env_id, "", "", "", len(values), *cells])
    return [
        "## Raw env speed",
        "",
        f"Single process, random actions, resets included, {distinct(r['n_steps'] for r in speeds)} steps per measurement.",
        "",
        *markdown_table(["env", "n", "steps/s", "95% CI"], rows, "lrrr"),
        "",
    ]


def build_rl2_metaworld(raw: Path, out: Path) -> list[Path]:
    """``rl2_metaworld.md`` and ``.csv`` from ``raw/rl2_metaworld/*.jsonl``: RL² per-trial success on ML1, env speeds.

    :return: the files written.
    """
    records = [record for _, record in load_table(raw, TABLE)]
    runs = [r for r in records if r.get("kind") == "rl2"]
    speeds = [r for r in records if r.get("kind") == "env_speed"]
    counts = f"{len(runs)} training run(s), {len(speeds)} env-speed measurement(s)"
    lines = ["# RL² on Meta-World ML1 (MemoryPPO + GRU + MetaEpisode)", ""]
    lines += [generated_line(TABLE, counts), "", budgets_line(TABLE), ""]
    csv_rows: list[list[Any]] = []
    # One section per configuration (a quick and a default budget are never mixed).
    by_config: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for record in runs:
        by_config[json.dumps(record["config"], sort_keys=True)].append(record)
    for config_key, group in by_config.items():
        lines += _config_section(json.loads(config_key), group, csv_rows)
    published = next((r["published_rl2"] for r in runs), None)
    if published:
        lines += _published(published)
    if speeds:
        lines += _speeds(speeds, csv_rows)
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
