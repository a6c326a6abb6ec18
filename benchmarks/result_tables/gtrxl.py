"""Table ``gtrxl``: GTrXL acting latency, state size, training fps and the identity-map claims."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from result_tables import (
    bootstrap_mean,
    bootstrap_text,
    distinct,
    fps_rows,
    generated_line,
    interval_cells,
    load_table,
    machine_text,
    markdown_table,
    number,
    ordered,
    paired_ratios,
    versions_text,
    write_table,
)
from result_tables.training_profile import bound_against, where_the_time_goes

TABLE = "gtrxl"
# (n_envs, mem_len) of the acting-latency target and the bound on GTrXL / LSTM seconds per step.
GTRXL_LATENCY_TARGET = (8, 64, 5.0)
# (numerator, denominator, target or None) of the training-throughput ratios.
GTRXL_TRAINING_RATIOS: tuple[tuple[str, str, float | None], ...] = (
    ("MemoryPPO-GTrXL", "MemoryPPO-LSTM", 0.3),
    ("MemoryPPO-GTrXL", "MemoryPPO-GRU", None),
    ("MemoryPPO-GRU", "MemoryPPO-LSTM", None),
)
GTRXL_IDENTITY_LAYERS = (1, 6, 12, 24)
#: Why the training ratio stays where it is (read with the profile lines above it).
GTRXL_WHY = (
    "What remains, and why: the GTrXL's own forward and backward (two layers of attention over memory "
    "plus chunk, position-wise MLPs and GRU gates, for the actor and the critic) is several times the "
    "LSTM's fused kernel per minibatch, and it is already most of the GTrXL's `learn`; the bound above is "
    "what a free update would give, so the target needs a cheaper GTrXL computation (for instance the actor "
    "and critic memories run as one batched computation), not less PPO overhead."
)
CSV_HEADER = ["quantity", "key", "name", "n", "mean", "ci_low", "ci_high", "target", "met"]

Runs = list[tuple[str, dict[str, Any]]]


def _header(records: Runs) -> list[str]:
    all_records = [record for _, record in records]
    counts = f"{len({run for run, _ in records})} run(s), {len(records)} records"
    return [
        "# Gated Transformer-XL: acting latency, training throughput, state size, identity map",
        "",
        generated_line(TABLE, counts, ["gtrxl_latency.py", "gtrxl_training.py"]),
        "",
        f"- Intervals: 95% bootstrap of the mean ({bootstrap_text()}).",
        f"- Machine: {machine_text(all_records)}; torch threads "
        f"{distinct(r['torch_threads'] for r in all_records)}. Other processes may have shared the CPU: read the ratios.",
        f"- Versions: {versions_text(all_records)}.",
        "",
    ]


def _policy_name(record: dict[str, Any]) -> str:
    return "LSTM" if record["algo"] == "LSTM" else f"GTrXL mem {record['mem_len']}"


def _latency_ratio(paired: dict[tuple[str, int, int], dict[str, float]], n_envs: int, name: str) -> list[float]:
    """GTrXL / LSTM seconds per step, paired within a run, repetition and ``n_envs``."""
    return [v[name] / v["LSTM"] for (_, _, e), v in sorted(paired.items()) if e == n_envs and name in v and "LSTM" in v]


def _latency(runs: Runs, csv_rows: list[list[Any]]) -> list[str]:
    """Acting latency per step and its ratio to the LSTM's, against the target."""
    latency = [record for _, record in runs]
    config = latency[0]["config"]
    lines = [
        "## Acting latency",
        "",
        "`policy.forward(obs, states, episode_starts)` of MemoryPPO under `no_grad` (features, actor and critic "
        f"memories, heads, sampling), `{config['env_id']}` observations; `MlpGTrXLPolicy` with "
        f"`memory_kwargs={json.dumps(config['gtrxl'], sort_keys=True)}` and `mem_len` as listed, `MlpLstmPolicy` "
        f"with `lstm_hidden_size={config['lstm_hidden_size']}`, both with a critic memory of their own. Memories "
        "full (warm-up of `mem_len` steps); per repetition the policies of one `n_envs` take turns block by block, "
        f"each time the median of 7 blocks of {distinct(r['config']['steps'] for r in latency)} steps.",
        "",
    ]
    seconds: dict[tuple[int, str], list[float]] = defaultdict(list)
    paired: dict[tuple[str, int, int], dict[str, float]] = defaultdict(dict)
    for run, record in runs:
        seconds[record["n_envs"], _policy_name(record)].append(float(record["seconds_per_step"]))
        paired[run, int(record["rep"]), int(record["n_envs"])][_policy_name(record)] = float(record["seconds_per_step"])
    target_envs, target_mem, bound = GTRXL_LATENCY_TARGET
    rows = []
    for n_envs, name in sorted(seconds, key=lambda key: (key[0], key[1] != "LSTM", len(key[1]), key[1])):
        (mean, low, high), cells = interval_cells([1e3 * s for s in seconds[n_envs, name]])
        ratio_text, target_text, met = "", "", ""
        ratios = _latency_ratio(paired, n_envs, name) if name != "LSTM" else []
        if ratios:
            (r_mean, r_low, r_high), ratio_cells = interval_cells(ratios)
            ratio_text = f"{r_mean:.2f} [{r_low:.2f}, {r_high:.2f}]"
            if (n_envs, name) == (target_envs, f"GTrXL mem {target_mem}"):
                target_text, met = f"<= {bound:g}", "yes" if r_mean <= bound else "no"
            csv_rows.append(["latency_ratio", n_envs, name, len(ratios), *ratio_cells, target_text, met])
        n = len(seconds[n_envs, name])
        rows.append([str(n_envs), name, str(n), f"{mean:.3f} [{low:.3f}, {high:.3f}]", ratio_text, target_text, met])
        csv_rows.append(["latency_ms", n_envs, name, n, *cells, "", ""])
    return lines + markdown_table(["n_envs", "policy", "n", "ms / step", "/ LSTM", "target", "met"], rows, "llrrrll")


def _state_sizes(runs: Runs, csv_rows: list[list[Any]]) -> list[str]:
    """Bytes of one env's state, and per env step of a rollout."""
    latency = [record for _, record in runs]
    lines = [
        "",
        "## State stored per env step",
        "",
        "Bytes of one env's state (actor and critic memories, float32) and those bytes per env step of a rollout, "
        f"which keeps states only at chunk starts (`seq_len={distinct(r['seq_len'] for r in latency)}`).",
        "",
    ]
    sizes = {_policy_name(r): (int(r["state_bytes_per_env"]), float(r["state_bytes_per_env_step"])) for r in latency}
    rows = [[name, f"{b:,}", f"{per_step:,.0f}"] for name, (b, per_step) in sorted(sizes.items(), key=lambda item: item[1][0])]
    csv_rows += [
        ["state_bytes_per_env_step", "", name, 1, number(per_step), "", "", "", ""] for name, (_, per_step) in sizes.items()
    ]
    return [*lines, *markdown_table(["policy", "bytes per env", "bytes per env step"], rows, "lrr"), ""]


def _training(runs: Runs, csv_rows: list[list[Any]]) -> list[str]:
    """Training fps per env and algorithm, and the ratios paired within a repetition."""
    config = runs[0][1]["config"]
    lines = [
        "## Training throughput",
        "",
        f"fps of `model.learn({distinct(r['timesteps'] for _, r in runs)})` (construction not timed), identical "
        f"hyperparameters: {config['n_envs']} envs, `n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, "
        f"`n_epochs={config['n_epochs']}`, `seq_len={config['seq_len']}`, recurrent size {config['hidden_size']}, "
        f"GTrXL `memory_kwargs={json.dumps(config['gtrxl'], sort_keys=True)}`, critic memories of their own. "
        "The algorithms alternate within a repetition; ratios are paired within a repetition.",
        "",
    ]
    fps: dict[tuple[str, str], list[float]] = defaultdict(list)
    paired: dict[tuple[str, str, int], dict[str, float]] = defaultdict(dict)
    for run, record in runs:
        fps[record["env_id"], record["algo"]].append(float(record["fps"]))
        paired[run, record["env_id"], int(record["rep"])][record["algo"]] = float(record["fps"])
    envs = ordered((r["env_id"] for _, r in runs), ("CartPole-v1", "sb3_memory/CueRecall-v0"))
    algos = ordered((r["algo"] for _, r in runs), ("MemoryPPO-LSTM", "MemoryPPO-GRU", "MemoryPPO-GTrXL"))
    rows, fps_csv = fps_rows(fps, envs, algos)
    ratio_rows, ratio_csv = paired_ratios(paired, envs, GTRXL_TRAINING_RATIOS, "fps_ratio")
    csv_rows += fps_csv + ratio_csv
    return [
        *lines,
        *markdown_table(["env", "algorithm", "n", "fps", "95% CI"], rows, "llrrr"),
        "",
        *markdown_table(["env", "ratio", "n", "mean", "95% CI", "target", "met"], ratio_rows, "llrrrll"),
        "",
    ]


def _profile(raw: Path) -> list[str]:
    """Where the GTrXL's training time goes, against the LSTM of this table (hidden 128), from the training profile."""
    bound = bound_against(raw, "MemoryPPO-GTrXL", "MemoryPPO-LSTM-128")
    if not bound:
        return []
    return [
        *where_the_time_goes(raw, ("MemoryPPO-LSTM-128", "MemoryPPO-GTrXL")),
        *bound,
        GTRXL_WHY,
        "",
    ]


def _identity(runs: Runs, csv_rows: list[list[Any]]) -> list[str]:
    """The identity-map alignments per layer-norm placement (thesis Fig. 6.13)."""
    identity = [record for _, record in runs]
    config = identity[0]["config"]
    lines = [
        "## Identity map (thesis §6.4.5, Fig. 6.13)",
        "",
        f"Mean cosine alignment of {config['n_samples']} standard Gaussian {config['dim']}-dimensional embeddings with "
        f"the features after block l of a random {config['depth']}-block linear residual net (`nn.Linear` default "
        "initialisation, no activation), per layer-norm placement (± standard error). The thesis shows only a figure: "
        "prenorm stays highly aligned, the others decay fast.",
        "",
    ]
    rows = []
    for record in identity:
        cells = [f"{record['mean'][layer - 1]:.3f} ± {record['stderr'][layer - 1]:.3f}" for layer in GTRXL_IDENTITY_LAYERS]
        rows.append([record["placement"], *cells])
        csv_rows += [
            ["identity_map", layer, record["placement"], config["n_samples"], number(record["mean"][layer - 1]), "", "", "", ""]
            for layer in GTRXL_IDENTITY_LAYERS
        ]
    header = ["placement", *(f"l = {layer}" for layer in GTRXL_IDENTITY_LAYERS)]
    return [*lines, *markdown_table(header, rows, "l" + "r" * len(GTRXL_IDENTITY_LAYERS)), ""]


def _markovian(runs: Runs, csv_rows: list[list[Any]]) -> list[str]:
    """How close a fresh memory's outputs are to its inputs (thesis §6.2)."""
    markovian = [record for _, record in runs]
    config = markovian[0]["config"]
    lines = [
        "## Markovian at init",
        "",
        "Mean cosine between a freshly initialised memory's outputs and its input embeddings (random Gaussian inputs, "
        f"{config['n_steps']} steps x {config['batch']} sequences, "
        f"{config['seeds']} seeds); near 1: the policy starts close to a Markovian one (thesis §6.2).",
        "",
    ]
    rows = []
    for record in markovian:
        mean, low, high = bootstrap_mean(record["values"])
        variant = record["variant"]
        name = variant if variant != "gtrxl" else f"GTrXL ({record['gating']}, b_g = {record['gate_bias']:g})"
        rows.append([name, f"{mean:.3f}", f"[{low:.3f}, {high:.3f}]"])
        csv_rows.append(["markovian", "", name, len(record["values"]), number(mean), number(low), number(high), "", ""])
    return [*lines, *markdown_table(["memory", "cosine", "95% CI"], rows, "lrr"), ""]


def build_gtrxl(raw: Path, out: Path) -> list[Path]:
    """``gtrxl.md`` and ``.csv`` from ``raw/gtrxl/*.jsonl`` (``benchmarks/gtrxl_latency.py``, ``gtrxl_training.py``).

    Acting latency per step and its ratio to the LSTM's (paired within one run, repetition and
    ``n_envs``), bytes of state per env step, training fps and ratios (paired within one run,
    repetition and env), the identity-map alignments (thesis Fig. 6.13) and the alignment of a
    fresh GTrXL's outputs with its inputs. A section appears when its kind of record is there.

    :return: the files written.
    """
    records = load_table(raw, TABLE)
    by_kind: dict[str, Runs] = defaultdict(list)
    for run, record in records:
        by_kind[record["kind"]].append((run, record))
    lines, csv_rows = _header(records), []
    if by_kind["latency"]:
        lines += _latency(by_kind["latency"], csv_rows)
        lines += _state_sizes(by_kind["latency"], csv_rows)
    for kind, section in (("training", _training), ("identity_map", _identity), ("markovian", _markovian)):
        if by_kind[kind]:
            lines += section(by_kind[kind], csv_rows)
        if kind == "training" and by_kind[kind]:
            lines += _profile(raw)
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
