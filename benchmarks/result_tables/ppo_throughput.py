"""Table ``ppo_throughput``: training fps of PPO, RecurrentPPO and MemoryPPO, their ratios, and predict's cost."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from result_tables import (
    README_EXCERPT,
    README_EXCERPT_END,
    bootstrap_text,
    distinct,
    fps_rows,
    generated_line,
    interval_cells,
    load_table,
    machine_text,
    markdown_table,
    ordered,
    paired_ratios,
    versions_text,
    write_table,
)
from result_tables.training_profile import where_the_time_goes

TABLE = "ppo_throughput"
#: What the profile below says about the targets that the ratios miss (read with its numbers).
WHY_TARGETS_MISSED = [
    "What remains, and why (read with the profile above): the ceiling times start-free chunks, and "
    "MemoryPPO's chunks hold the rollout's episode starts, which the fused LSTM kernel (it cannot reset "
    "mid-sequence) meets by running padded sub-sequences, `starts cost` times the start-free chunks' time; "
    "the rollout (one acting step of both memories per env step, and the envs) is work every PPO does and "
    "the ceiling leaves out. `free update` is therefore the most MemoryPPO / ceiling can reach without a "
    "faster memory kernel, and the rest of the update is what PPO's own overhead still costs. RecurrentPPO "
    "runs its LSTM one step at a time in Python whenever a minibatch holds an episode start "
    "(sb3-contrib's `_process_sequence`), which is the gap MemoryPPO's ratio to it measures; with a free "
    "update that ratio could grow by `headroom` at most, so the 8x target needs the measured ratio times "
    "`headroom` to reach 8, and beyond that a faster memory kernel.",
    "",
]
THROUGHPUT_ENVS = ("CartPole-v1", "sb3_memory/CueRecall-v0")
THROUGHPUT_ALGOS = ("PPO-MlpPolicy", "RecurrentPPO-LSTM", "MemoryPPO-LSTM", "MemoryPPO-GRU", "ceiling-LSTM", "ceiling-GRU")
PREDICT_ALGOS = ("predict-LSTM", "predict-GRU", "predict-GTrXL")
# (numerator, denominator, target or None): MemoryPPO's speed goals.
THROUGHPUT_RATIOS: tuple[tuple[str, str, float | None], ...] = (
    ("MemoryPPO-LSTM", "RecurrentPPO-LSTM", 8.0),
    ("MemoryPPO-LSTM", "ceiling-LSTM", 0.6),
    ("MemoryPPO-GRU", "MemoryPPO-LSTM", 1.0),
    ("MemoryPPO-GRU", "ceiling-GRU", None),
    ("RecurrentPPO-LSTM", "PPO-MlpPolicy", None),
    ("MemoryPPO-LSTM", "PPO-MlpPolicy", None),
    ("MemoryPPO-GRU", "PPO-MlpPolicy", None),
)
#: predict's seconds per call over the policy's share of a rollout step: at most this.
PREDICT_TARGET = 1.1
CSV_HEADER = ["quantity", "env_id", "name", "n", "mean", "ci_low", "ci_high", "target", "met"]


def _header(records: list[tuple[str, dict[str, Any]]], setting: list[tuple[str, dict[str, Any]]]) -> list[str]:
    """Title, source (all ``records``) and the setting of the training measurements (``setting``)."""
    runs = sorted({run for run, _ in records})
    counts = f"{len(runs)} run(s): {', '.join(f'`{run}.jsonl`' for run in runs)}; {len(records)} measurements"
    all_records = [record for _, record in setting]
    runs = sorted({run for run, _ in setting})
    reps_per_run = distinct(str(1 + max(int(r["rep"]) for run_, r in setting if run_ == run)) for run in runs)
    envs = ordered((r["env_id"] for r in all_records), THROUGHPUT_ENVS)

    def config_values(key: str) -> str:
        return distinct(r["config"].get(key) for r in all_records)

    return [
        "# PPO training throughput on CPU",
        "",
        generated_line(TABLE, counts),
        "",
        "## Setting",
        "",
        f"- Envs: {', '.join(f'`{env}`' for env in envs)} (default kwargs), "
        f"{config_values('n_envs')} envs in a `DummyVecEnv` (`make_vec_env`).",
        f"- Identical hyperparameters for every algorithm: `n_steps={config_values('n_steps')}`, "
        f"`batch_size={config_values('batch_size')}`, `n_epochs={config_values('n_epochs')}`, other arguments "
        "at their defaults; recurrent size "
        f"{config_values('hidden_size')}, `enable_critic_lstm={config_values('enable_critic_lstm')}` "
        f"(a critic memory of its own); MemoryPPO `seq_len={config_values('seq_len')}`.",
        f"- Device `{config_values('device')}`, torch threads {distinct(r['torch_threads'] for r in all_records)}.",
        f"- Budget: {distinct(r['timesteps'] for r in all_records)} timesteps per measurement; fps = timesteps / "
        "seconds of `model.learn` (model construction not timed). "
        f"{reps_per_run} repetition(s) per run; in each repetition all algorithms run one after the other "
        "in one process (seed = first seed + repetition).",
        "- Ceiling: the bare memory modules alone (an actor and a critic `LSTMMemory` / `GRUMemory`, input = "
        "the flattened observation), forward and backward (no optimizer) over the minibatches of the "
        "training of each rollout: `n_epochs * n_steps * n_envs / batch_size` chunks of "
        "`[seq_len, batch_size / seq_len]` without episode starts. Roughly the fastest MemoryPPO could train "
        "(it also collects rollouts and steps an optimizer, and its chunks hold episode starts, which change the memory's cost).",
        f"- Machine: {machine_text(all_records)}; {distinct(r['machine'].get('platform', '') for r in all_records)}.",
        f"- Versions: {versions_text(all_records)}.",
        "- Other processes may have shared the CPU during a run: compare the ratios (paired within a "
        "repetition), not the absolute fps.",
        "",
    ]


def _throughput(records: list[tuple[str, dict[str, Any]]]) -> tuple[list[str], list[list[Any]]]:
    """The fps table and the ratio table (the README's excerpt starts before the ratios)."""
    fps: dict[tuple[str, str], list[float]] = defaultdict(list)
    # (run, env, rep) -> algo -> fps: the pairs of a ratio.
    paired: dict[tuple[str, str, int], dict[str, float]] = defaultdict(dict)
    for run, record in records:
        fps[record["env_id"], record["algo"]].append(float(record["fps"]))
        paired[run, record["env_id"], int(record["rep"])][record["algo"]] = float(record["fps"])
    envs = ordered((r["env_id"] for _, r in records), THROUGHPUT_ENVS)
    rows, csv_rows = fps_rows(fps, envs, ordered((r["algo"] for _, r in records), THROUGHPUT_ALGOS))
    ratio_rows, ratio_csv = paired_ratios(paired, envs, THROUGHPUT_RATIOS, "ratio")
    lines = [
        "## Throughput (env steps per second)",
        "",
        f"Mean over all measurements, with a 95% bootstrap interval of the mean ({bootstrap_text()}).",
        "",
        *markdown_table(["env", "algorithm", "n", "fps", "95% CI"], rows, "llrrr"),
        "",
        "## Ratios",
        "",
        README_EXCERPT,
        "Each ratio is formed within one repetition of one run (same process, back to back), then averaged "
        "with a 95% bootstrap interval; `met` compares the mean with the target.",
        "",
        *markdown_table(["env", "ratio", "n", "mean", "95% CI", "target", "met"], ratio_rows, "llrrrll"),
        "",
    ]
    return lines, csv_rows + ratio_csv


def _predict(records: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """predict's seconds per call over the policy's share of a rollout step, per env and memory."""
    by_key: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        by_key[record["env_id"], record["algo"]].append(record)
    rows: list[list[str]] = []
    csv_rows: list[list[Any]] = []
    for env_id in ordered((r["env_id"] for r in records), THROUGHPUT_ENVS):
        for algo in ordered((r["algo"] for r in records), PREDICT_ALGOS):
            group = by_key.get((env_id, algo))
            if not group:
                continue
            (predict_ms, _, _), _ = interval_cells([1e3 * r["seconds_predict"] for r in group])
            (policy_ms, _, _), _ = interval_cells([1e3 * r["seconds_rollout_policy"] for r in group])
            (mean, low, high), cells = interval_cells([r["ratio"] for r in group])
            met = "yes" if mean <= PREDICT_TARGET else "no"
            memory = algo.removeprefix("predict-")
            rows.append([f"`{env_id}`", memory, str(len(group)), f"{predict_ms:.3f}", f"{policy_ms:.3f}"])
            rows[-1] += [f"{mean:.3f}", f"[{low:.3f}, {high:.3f}]", f"<= {PREDICT_TARGET:g}", met]
            csv_rows.append(["predict_ratio", env_id, memory, len(group), *cells, f"<= {PREDICT_TARGET:g}", met])
    config = records[0]["config"]
    gtrxl = distinct(json.dumps(r["config"]["gtrxl"], sort_keys=True) for r in records if "gtrxl" in r["config"])
    lines = [
        "### predict against a rollout step",
        "",
        f"Seconds per call of `model.predict(obs, state, episode_start)` on {config['n_envs']} envs over the policy's "
        "share of a rollout step (`policy(obs, states, episode_starts)` as `collect_rollouts` calls it, with the "
        "conversions around it; actor and critic), both replaying one trajectory of the envs in blocks that take "
        f"turns, in one process ({distinct(r['steps'] for r in records)} steps each; medians over the blocks). "
        f"Recurrent size {config['hidden_size']}; GTrXL `memory_kwargs={gtrxl}` "
        "(`gtrxl_training.py`'s). Untrained policies: acting costs the same.",
        "",
        *markdown_table(
            ["env", "memory", "n", "predict ms", "rollout policy ms", "ratio", "95% CI", "target", "met"], rows, "llrrrrrll"
        ),
        "",
    ]
    return lines, csv_rows


def build_ppo_throughput(raw: Path, out: Path) -> list[Path]:
    """``ppo_throughput.md`` and ``.csv`` from ``raw/ppo_throughput/*.jsonl``.

    Per env and algorithm: mean fps and its bootstrap interval over all measurements. Ratios are
    formed per repetition (both algorithms measured in the same run, env and repetition, so a change
    of machine load between runs cancels), then averaged with a bootstrap interval. The ``predict-*``
    records (``predict_latency.py``) get a section of their own.

    :return: the files written.
    """
    records = load_table(raw, TABLE)
    training = [(run, r) for run, r in records if r["algo"] not in PREDICT_ALGOS]
    predict = [r for _, r in records if r["algo"] in PREDICT_ALGOS]
    lines, csv_rows = _header(records, training or records), []
    if training:
        throughput_lines, csv_rows = _throughput(training)
        lines += throughput_lines
    if predict:
        predict_lines, predict_csv = _predict(predict)
        lines += predict_lines
        csv_rows += predict_csv
    profile = where_the_time_goes(raw, ("MemoryPPO-LSTM", "MemoryPPO-GRU"))
    if training and profile:
        # The README's excerpt is the ratios and predict; the profile stays in the table.
        lines += [README_EXCERPT_END, "", *profile, *WHY_TARGETS_MISSED]
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
