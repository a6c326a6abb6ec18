"""Table ``neural_map_speed``: training fps of the Neural Maps against MemoryPPO-LSTM, and their state sizes, per ``seq_len``."""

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
#: The speed goals (fps over MemoryPPO-LSTM's, at every seq_len), met when the mean ratio reaches them.
TARGETS = {"Neural Map + GRU (8x8)": 0.6, "Neural Map + GRU (15x15)": 0.4}
CSV_HEADER = [
    "seq_len",
    "agent",
    "n",
    "fps_mean",
    "fps_low",
    "fps_high",
    "ratio_mean",
    "ratio_low",
    "ratio_high",
    "target",
    "met",
    "state_bytes",
]
#: Where the time goes, from the profiles (cProfile and torch.profiler, one thread) that the fused
#: recurrence of ``sb3_memory/memory/neural_map_recurrence.py`` was built from.
PROFILE_NOTES = [
    "- Where the time goes (profiled with cProfile and torch.profiler, one thread): a step of the map is a few "
    "thousand multiply-adds per env, so the cost is the fixed cost of every tensor op, paid once per step of a "
    "chunk, forward and backward, and a chunk's steps run one after another. Step by step under autograd, "
    "oneDNN's conv of the global read and its backward were about a third of training, about 60 other small ops "
    "per step, each with its autograd node, the rest. The allocentric map without controller (both Neural Map + GRU "
    "rows) runs a fused loop with a hand-written backward pass: an incremental read (the conv output updated at "
    "the written cell), the context read and the write as a few row operations, weight gradients batched over "
    "the chunk, buffers and per-step views reused across calls. What remains is about 17 ops per step forward "
    "and 17 backward (9 of them the context read, over all cells), and the env and PPO time the LSTM pays too. "
    "The ego map moves every step and still runs the step-by-step loop.",
]


def _agent(record: dict[str, Any]) -> str:
    # Records of the shared timing runner name the agent ``algo``; earlier ones ``agent``.
    return str(record["algo"] if "algo" in record else record["agent"])


def _header(records: list[dict[str, Any]]) -> list[str]:
    config = records[0]["config"]
    seq_lens = sorted({int(r["config"]["seq_len"]) for r in records})
    return [
        "# Neural Map: training throughput and state size vs MemoryPPO-LSTM",
        "",
        generated_line(TABLE, f"{len(records)} records"),
        "",
        f"- fps of `model.learn({distinct(r['timesteps'] for r in records)})` on `sb3_memory/GoalSearch-v0` "
        f"(position signals), {config['n_envs']} envs, `n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, "
        f"`n_epochs={config['n_epochs']}`, shared memories, torch threads {distinct(r['torch_threads'] for r in records)}, "
        f"at `seq_len` {' and '.join(map(str, seq_lens))} (a section each); the agents alternate within a repetition "
        f"and the ratios are paired within it; 95% bootstrap intervals of the mean ({bootstrap_text()}); `met` "
        "compares the mean ratio with the target.",
        "- State: float32 bytes of one env's memory state; per env step: divided by `seq_len` "
        "(MemoryPPO stores states at chunk starts only).",
        *PROFILE_NOTES,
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


def _section(seq_len: int, loaded: list[tuple[str, dict[str, Any]]]) -> tuple[list[str], list[list[Any]]]:
    """The rows of one ``seq_len``: fps, ratio to the LSTM with its target, state bytes."""
    fps: dict[str, list[float]] = defaultdict(list)
    state_bytes: dict[str, int] = {}
    for _, record in loaded:
        fps[_agent(record)].append(record["fps"])
        state_bytes[_agent(record)] = int(record["state_bytes_per_env"])
    ratios = _ratios_to_lstm(loaded)
    rows, csv_rows = [], []
    for agent in ordered(fps, AGENTS):
        (mean, low, high), cells = interval_cells(fps[agent])
        ratio = bootstrap_mean(ratios[agent]) if ratios.get(agent) else None
        ratio_text = "" if ratio is None else f"{ratio[0]:.3f} [{ratio[1]:.3f}, {ratio[2]:.3f}]"
        target = TARGETS.get(agent)
        target_text = "" if target is None else f">= {target:g}"
        met = "" if target is None or ratio is None else ("yes" if ratio[0] >= target else "no")
        n, size = len(fps[agent]), state_bytes[agent]
        fps_text = f"{mean:,.0f} [{low:,.0f}, {high:,.0f}]"
        rows.append([agent, str(n), fps_text, ratio_text, target_text, met, f"{size:,}", f"{size / seq_len:,.0f}"])
        ratio_cells = ["", "", ""] if ratio is None else [number(v) for v in ratio]
        csv_rows.append([seq_len, agent, n, *cells, *ratio_cells, target_text, met, size])
    header = ["agent", "n", "fps", "/ LSTM", "target", "met", "state bytes per env", "per env step"]
    return [f"### `seq_len={seq_len}`", "", *markdown_table(header, rows, "lrrrllrr"), ""], csv_rows


def build_neural_map_speed(raw: Path, out: Path) -> list[Path]:
    """``neural_map_speed.md`` and ``.csv`` from ``raw/neural_map_speed/*.jsonl``."""
    loaded = load_table(raw, TABLE, "training")
    by_seq_len: dict[int, list[tuple[str, dict[str, Any]]]] = defaultdict(list)
    for run, record in loaded:
        by_seq_len[int(record["config"]["seq_len"])].append((run, record))
    lines, csv_rows = _header([record for _, record in loaded]), []
    for seq_len in sorted(by_seq_len):
        section, rows = _section(seq_len, by_seq_len[seq_len])
        lines += section
        csv_rows += rows
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
