"""Table ``rl2_metaworld``: RL² per-trial success on Meta-World ML1 and on MultiReacher, beside the published RL² numbers."""

from __future__ import annotations

import json
import math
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


#: The target of the results issue, judged on each section's test tasks.
TARGET = "Target: success in the last trial above the first trial's on the test tasks with separated intervals"


def _bptt_line(config: dict[str, Any]) -> str:
    """Whether truncated BPTT reaches across the trial boundaries of a configuration (fixed-length trials)."""
    if config.get("env", "metaworld") != "metaworld":
        return (
            f"- BPTT chunks of `seq_len={config['seq_len']}` steps; trials end at the first target reached, so trial "
            "boundaries fall inside the chunks."
        )
    meta_episode = config["n_trials"] * config["max_episode_steps"]
    period = math.lcm(config["n_steps"], meta_episode)
    starts = {r + s for r in range(0, period, config["n_steps"]) for s in range(0, config["n_steps"], config["seq_len"])}
    boundaries = [b for b in range(config["max_episode_steps"], period, config["max_episode_steps"]) if b % meta_episode]
    cut = sum(b in starts for b in boundaries)
    if not cut:
        return f"- BPTT chunks of `seq_len={config['seq_len']}` steps: every trial boundary lies inside a chunk."
    return (
        f"- BPTT chunks of `seq_len={config['seq_len']}` steps start at {cut} of the {len(boundaries)} trial boundaries "
        "(every chunk is one trial): no gradient crosses a trial boundary, so what a trial writes to memory is never "
        "trained for the next one. These runs cannot show RL² adaptation; the current budgets use whole meta-episodes."
    )


#: Seeds a section needs for its verdict: fewer give no interval worth the name (one seed's is a point).
VERDICT_SEEDS = 3


def _verdict(first: tuple[float, float, float], last: tuple[float, float, float], n_seeds: int) -> str:
    """Met when the last trial's test interval lies wholly above the first trial's (over at least 3 seeds)."""
    numbers = f"trial 1 {first[0]:.3f} [{first[1]:.3f}, {first[2]:.3f}], last trial {last[0]:.3f} [{last[1]:.3f}, {last[2]:.3f}]"
    if n_seeds < VERDICT_SEEDS:
        return f"- {TARGET}: **not judged** ({n_seeds} seed(s), {VERDICT_SEEDS} needed for an interval; {numbers})."
    return f"- {TARGET}: **{'met' if last[1] > first[2] else 'NOT MET'}** ({numbers})."


def _task_text(config: dict[str, Any]) -> str:
    if config.get("env", "metaworld") == "multireacher":
        kwargs = ", ".join(f"{k}={v}" for k, v in sorted(config.get("env_kwargs", {}).items()))
        return f"MultiReacher ({kwargs}), {config['n_trials']} trials of at most {config['max_episode_steps']} steps"
    return f"{config['env_name']}, {config['n_trials']} trials of {config['max_episode_steps']} steps"


def _config_section(config: dict[str, Any], group: list[dict[str, Any]], csv_rows: list[list[Any]]) -> list[str]:
    """One configuration's runs: its setting, then success per trial on the train and the test goals."""
    seeds = sorted({int(r["seed"]) for r in group})
    multireacher = config.get("env", "metaworld") == "multireacher"
    what = "tasks" if multireacher else "goals"
    success_rule = (
        "success = the good target reached in the trial" if multireacher else "success = `info['success']` at any step of a trial"
    )
    horizon_line = (
        "- The good target is hidden and kept for the meta-episode; the first trial can only guess (1/3 at best), "
        "the best meta-policy then scores 2/3 and 1. Reached: the share of trials that reached any target."
        if multireacher
        else f"- Trials of {config['max_episode_steps']} steps (Meta-World's horizon is 500) to fit a CPU budget; "
        "adaptation shows as success rising from trial 1 to the last trial."
    )
    lines = [
        f"## {_task_text(config)}, {config['timesteps']:,} steps per seed, chunks of {config['seq_len']} steps "
        f"({distinct(r['budget'] for r in group)} budget)",
        "",
        f"- Seeds {', '.join(map(str, seeds))}; {config['n_envs']} envs, `n_steps={config['n_steps']}`, "
        f"`batch_size={config['batch_size']}`, `seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, "
        f"`learning_rate={config['learning_rate']}`, `ent_coef={config['ent_coef']}`, GRU {config['hidden_size']}; "
        f"evaluation: {config['eval_tasks']} {what} per split, deterministic actions, {success_rule}.",
        _bptt_line(config),
        f"- Training fps (mean over seeds): {np.mean([r['metrics']['fps'] for r in group]):,.0f}; machine: "
        f"{distinct(r['machine'].get('processor', '') for r in group)}, "
        f"{distinct(r['machine'].get('cpu_count') for r in group)} CPU(s); "
        f"torch threads {distinct(r['torch_threads'] for r in group)}.",
        f"- Mean success over seeds with a 95% bootstrap interval of the mean ({bootstrap_text()}).",
        horizon_line,
        "",
    ]
    reached = multireacher and all("test_reached_per_trial" in r["metrics"] for r in group)
    rows = []
    test_intervals = []
    for trial in range(config["n_trials"]):
        row = [str(trial + 1)]
        for split in ("train", "test"):
            values = [r["metrics"][f"{split}_success_per_trial"][trial] for r in group]
            (mean, low, high), cells = interval_cells(values)
            row += [f"{mean:.3f}", f"[{low:.3f}, {high:.3f}]"]
            csv_rows.append(["success", config["env_name"], config["timesteps"], split, trial + 1, len(values), *cells])
            if split == "test":
                test_intervals.append((mean, low, high))
        if reached:
            values = [r["metrics"]["test_reached_per_trial"][trial] for r in group]
            (mean, low, high), cells = interval_cells(values)
            row += [f"{mean:.3f}", f"[{low:.3f}, {high:.3f}]"]
            csv_rows.append(["reached", config["env_name"], config["timesteps"], "test", trial + 1, len(values), *cells])
        rows.append(row)
    header = ["trial", "train success", "95% CI", "test success", "95% CI"]
    if reached:
        header += ["test reached", "95% CI"]
    table = markdown_table(header, rows, "r" * len(header))
    return [
        *lines,
        *table,
        "",
        *_adaptation_lines(config, group, csv_rows),
        _verdict(test_intervals[0], test_intervals[-1], len(seeds)),
        "",
    ]


def _adaptation_lines(config: dict[str, Any], group: list[dict[str, Any]], csv_rows: list[list[Any]]) -> list[str]:
    """The per-task measures of adaptation the runs recorded (older runs recorded none)."""
    lines = []
    quantities = [("identical_trials", "tasks whose every trial has the first trial's success")]
    if config.get("env", "metaworld") == "multireacher":
        quantities += [
            ("success_after_success", "trials that succeed after a successful one (staying: 1 at best)"),
            ("success_after_miss", "trials that succeed after one that reached a wrong target (switching: 1/2 or more at best)"),
        ]
    for key, text in quantities:
        values = [r["metrics"].get(f"test_{key}") for r in group]
        if any(v is None for v in values):
            continue
        (mean, low, high), cells = interval_cells(values)
        csv_rows.append([key, config["env_name"], config["timesteps"], "test", "", len(values), *cells])
        lines.append(f"- Test share of {text}: {mean:.3f} [{low:.3f}, {high:.3f}].")
    return lines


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
    lines = ["# RL² on Meta-World ML1 and MultiReacher (MemoryPPO + GRU + MetaEpisode)", ""]
    lines += [generated_line(TABLE, counts), "", budgets_line(TABLE), ""]
    csv_rows: list[list[Any]] = []
    # One section per configuration (a quick and a default budget are never mixed).
    by_config: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for record in runs:
        by_config[json.dumps(record["config"], sort_keys=True)].append(record)
    # Meta-World's sections first, then MultiReacher's, each in the order they were run.
    order = sorted(by_config.items(), key=lambda item: json.loads(item[0]).get("env", "metaworld") != "metaworld")
    for config_key, group in order:
        lines += _config_section(json.loads(config_key), group, csv_rows)
    published = next((r["published_rl2"] for r in runs), None)
    if published:
        lines += _published(published)
    if speeds:
        lines += _speeds(speeds, csv_rows)
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
