"""Table ``neural_map_speed``: training fps of the Neural Maps against MemoryPPO-LSTM, and their state sizes."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from result_tables import (
    README_EXCERPT,
    bootstrap_mean,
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
from result_tables.neural_map_goal_search import AGENTS

TABLE = "neural_map_speed"
CSV_HEADER = ["agent", "n", "fps_mean", "fps_low", "fps_high", "ratio_mean", "ratio_low", "ratio_high", "state_bytes"]


def _agent(record: dict[str, Any]) -> str:
    # Records of the shared timing runner name the agent ``algo``; earlier ones ``agent``.
    return str(record["algo"] if "algo" in record else record["agent"])


def _header(records: list[dict[str, Any]]) -> list[str]:
    config = records[0]["config"]
    return [
        "# Neural Map: training throughput and state size vs MemoryPPO-LSTM",
        "",
        generated_line(TABLE, f"{len(records)} records"),
        "",
        f"- fps of `model.learn({distinct(r['timesteps'] for r in records)})` on `sb3_memory/GoalSearch-v0` "
        f"(position signals), {config['n_envs']} envs, `n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, "
        f"`seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, shared memories, torch threads "
        f"{distinct(r['torch_threads'] for r in records)}; the agents alternate within a repetition and the ratios "
        f"are paired within it; 95% bootstrap intervals of the mean ({bootstrap_text()}).",
        f"- State: float32 bytes of one env's memory state; per env step: divided by `seq_len` = {config['seq_len']} "
        "(MemoryPPO stores states at chunk starts only).",
        f"- Machine: {machine_text(records)}. Versions: {versions_text(records)}.",
        "",
        README_EXCERPT,
        "",
    ]


def _ratios_to_lstm(loaded: list[tuple[str, dict[str, Any]]]) -> dict[str, list[float]]:
    """Per agent, its fps over the LSTM's, paired within a run and repetition."""
    paired: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
    for run, record in loaded:
        paired[(run, record["rep"])][_agent(record)] = record["fps"]
    ratios: dict[str, list[float]] = defaultdict(list)
    for by_agent in paired.values():
        for agent, value in by_agent.items():
            if "LSTM" in by_agent:
                ratios[agent].append(value / by_agent["LSTM"])
    return ratios


def build_neural_map_speed(raw: Path, out: Path) -> list[Path]:
    """``neural_map_speed.md`` and ``.csv`` from ``raw/neural_map_speed/*.jsonl``."""
    loaded = load_table(raw, TABLE, "training")
    records = [record for _, record in loaded]
    seq_len = records[0]["config"]["seq_len"]
    fps: dict[str, list[float]] = defaultdict(list)
    state_bytes: dict[str, int] = {}
    for record in records:
        fps[_agent(record)].append(record["fps"])
        state_bytes[_agent(record)] = int(record["state_bytes_per_env"])
    ratios = _ratios_to_lstm(loaded)
    rows, csv_rows = [], []
    for agent in ordered(fps, AGENTS):
        (mean, low, high), cells = interval_cells(fps[agent])
        ratio = bootstrap_mean(ratios[agent]) if ratios.get(agent) else None
        ratio_text = "" if ratio is None else f"{ratio[0]:.3f} [{ratio[1]:.3f}, {ratio[2]:.3f}]"
        n, size = len(fps[agent]), state_bytes[agent]
        rows.append([agent, str(n), f"{mean:,.0f} [{low:,.0f}, {high:,.0f}]", ratio_text, f"{size:,}", f"{size / seq_len:,.0f}"])
        ratio_cells = ["", "", ""] if ratio is None else [number(v) for v in ratio]
        csv_rows.append([agent, n, *cells, *ratio_cells, size])
    header = ["agent", "n", "fps", "/ LSTM", "state bytes per env", "per env step"]
    lines = [*_header(records), *markdown_table(header, rows, "lrrrrr"), ""]
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
