"""Table ``gtrxl_sample_efficiency``: success vs env steps of LSTM, GRU and the GTrXL variants."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    bootstrap_iqm,
    bootstrap_mean,
    bootstrap_probability_of_improvement,
    bootstrap_text,
    budgets_line,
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

TABLE = "gtrxl_sample_efficiency"
MEMORIES = ("LSTM", "GRU", "GTrXL (GRU)", "GTrXL (Output)", "TrXL-I", "TrXL")
THRESHOLD = 0.95
#: The target of the table: GTrXL (GRU) reaches the threshold in at most this share of the LSTM's steps.
TARGET_RATIO = 0.5
#: Thesis Table 6.10: final human-normalised return on DMLab-30 (10B steps, V-MPO). A different
#: benchmark: it is the ranking to compare with, not the value.
THESIS_DMLAB_HNR = {"LSTM": 99.3, "TrXL": 5.0, "TrXL-I": 107.0, "GTrXL (GRU)": 117.6, "GTrXL (Output)": 112.8}
#: The share of the last windows whose mean success is a run's final success.
FINAL_SHARE = 0.1


def steps_to_threshold(window_end: list[int], success: list[float | None], threshold: float = THRESHOLD) -> int | None:
    """The env steps at the end of the first window whose success rate is at least ``threshold`` (None: never)."""
    for steps, rate in zip(window_end, success, strict=True):
        if rate is not None and rate >= threshold:
            return int(steps)
    return None


def final_success(success: list[float | None]) -> float:
    """Mean success of the last :data:`FINAL_SHARE` of the windows (at least one; windows without episodes count 0)."""
    count = max(1, round(len(success) * FINAL_SHARE))
    return float(np.mean([rate or 0.0 for rate in success[-count:]]))


def _plot(path: Path, curves: dict[str, dict[str, list[dict[str, Any]]]]) -> None:
    """One panel per env: mean success over seeds per memory (thick) and each seed (thin)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    envs = list(curves)
    figure, axes = plt.subplots(1, len(envs), figsize=(6 * len(envs), 4), squeeze=False)
    for axis, env_id in zip(axes[0], envs, strict=True):
        for name in ordered(curves[env_id], MEMORIES):
            runs = curves[env_id][name]
            length = min(len(r["metrics"]["window_end"]) for r in runs)
            steps = np.asarray(runs[0]["metrics"]["window_end"][:length])
            rates = np.asarray([[rate or 0.0 for rate in r["metrics"]["success"][:length]] for r in runs])
            (line,) = axis.plot(steps, rates.mean(axis=0), label=f"{name} ({len(runs)} seeds)", linewidth=2)
            # Each seed thin: the curves are bimodal (a seed solves the task or never finds the goal).
            for seed_rates in rates:
                axis.plot(steps, seed_rates, color=line.get_color(), alpha=0.3, linewidth=0.8)
        axis.axhline(THRESHOLD, color="grey", linestyle=":", linewidth=1)
        axis.set_title(env_id)
        axis.set_xlabel("env steps")
        axis.set_ylabel("success rate of training episodes")
        axis.set_ylim(-0.02, 1.02)
        axis.legend(fontsize=8, loc="upper left")
    figure.tight_layout()
    # No software version in the metadata: the same raw runs give the same bytes.
    figure.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(figure)


ByMemory = dict[str, list[dict[str, Any]]]


def _header(runs: list[dict[str, Any]]) -> list[str]:
    return [
        "# GTrXL variants vs LSTM and GRU: sample efficiency (thesis Fig. 7.1, Table 6.10)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        f"- Success: the success rate of the training episodes (stochastic actions) that ended in each window of "
        f"env steps; steps to {THRESHOLD:.0%}: the end of the first window at or above it; final: the mean of the last "
        f"{FINAL_SHARE:.0%} of the windows. Means over seeds with 95% bootstrap intervals of the mean "
        f"({bootstrap_text()}); a seed that never reaches the threshold counts "
        "its budget, so such a mean is a lower bound (marked >=).",
        "- Thesis: on 9x9 I-Maze a 4-layer GTrXL reaches ~100% success well before a 32-unit LSTM (Fig. 7.1, a "
        "figure without numbers); on DMLab-30 (Table 6.10, human-normalised return at 10B steps) TrXL fails (5.0) and "
        "GTrXL (GRU) 117.6 > GTrXL (Output) 112.8 > TrXL-I 107.0 > LSTM 99.3. Those numbers stand beside ours "
        "for the ranking only.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread each.",
        f"- Versions: {versions_text(runs)}.",
        budgets_line(TABLE),
        "",
    ]


def _config_lines(config: dict[str, Any], by_env: dict[str, ByMemory]) -> list[str]:
    """The heading of a config's section and the policies of its memories.

    The heading is of the third level, below the table's sections, and each env's of the fourth: the
    README shows the sections after the first one inside one of its own sections.
    """
    lines = [
        f"### {config['n_envs']} envs, `n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, "
        f"`seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, `learning_rate={config['learning_rate']}`, "
        f"`ent_coef={config['ent_coef']}`, windows of {config['window']:,} steps"
        + (", VecNormalize of the observations" if config.get("norm_obs") else ""),
        "",
    ]
    options = {name: group[0]["metrics"] for by_memory in by_env.values() for name, group in by_memory.items()}
    for name in ordered(options, MEMORIES):
        lines.append(f"- {name}: `{options[name]['policy_name']}`, `{options[name]['policy_kwargs']}`")
    return [*lines, ""]


def _memory_row(
    env_id: str, name: str, group: list[dict[str, Any]], csv_rows: list[list[Any]]
) -> tuple[list[str], tuple[float, float, float], bool]:
    """One memory's row (its ``/ LSTM`` cell left empty), its mean steps to the threshold with their interval
    ``(mean, low, high)`` and whether every seed reached it."""
    reached = [steps_to_threshold(r["metrics"]["window_end"], r["metrics"]["success"]) for r in group]
    censored = [s if s is not None else int(r["cell"]["budget"]) for s, r in zip(reached, group, strict=True)]
    n_reached = sum(s is not None for s in reached)
    all_reached = n_reached == len(reached)
    steps_mean, steps_low, steps_high = bootstrap_mean(censored)
    (final_mean, final_low, final_high), final = interval_cells([final_success(r["metrics"]["success"]) for r in group])
    fps = float(np.mean([r["metrics"]["fps"] for r in group]))
    bound = "" if all_reached else ">= "
    thesis = THESIS_DMLAB_HNR.get(name)
    row = [
        name,
        str(len(group)),
        f"{final_mean:.3f} [{final_low:.3f}, {final_high:.3f}]",
        f"{n_reached} / {len(group)}",
        f"{bound}{steps_mean:,.0f} [{steps_low:,.0f}, {steps_high:,.0f}]",
        "",
        f"{fps:,.0f}",
        "" if thesis is None else f"{thesis:g}",
    ]
    csv_rows.append([env_id, name, len(group), *final, n_reached, number(steps_mean), int(all_reached), number(fps)])
    return row, (steps_mean, steps_low, steps_high), all_reached


def _verdict(mean_steps: dict[str, tuple[float, bool]], intervals: dict[str, tuple[float, float]]) -> list[str]:
    """The I-Maze target: GTrXL (GRU) reaches the threshold in at most :data:`TARGET_RATIO` x the LSTM's steps.

    :param intervals: per memory, the 95% interval of its mean steps to the threshold.
    """
    lstm = mean_steps["LSTM"]
    gtrxl_steps, gtrxl_reached = mean_steps["GTrXL (GRU)"]
    ratio = gtrxl_steps / lstm[0]
    if not gtrxl_reached:
        verdict = f"NOT MET (GTrXL (GRU) did not reach {THRESHOLD:.0%} in every seed)"
    elif ratio <= TARGET_RATIO:
        verdict = "met" + ("" if lstm[1] else f" (the LSTM did not reach {THRESHOLD:.0%} in every seed)")
    else:
        verdict = "NOT MET" if lstm[1] else "undetermined (the LSTM did not reach the threshold in every seed)"
    (gtrxl_low, gtrxl_high), (lstm_low, lstm_high) = intervals["GTrXL (GRU)"], intervals["LSTM"]
    target_low, target_high = TARGET_RATIO * lstm_low, TARGET_RATIO * lstm_high
    if gtrxl_low > target_high:
        relation = "above, the target refuted with separated intervals"
    elif gtrxl_high < target_low:
        relation = "below, separated intervals"
    else:
        relation = "overlapping, the intervals do not decide"
    return [
        f"Target: GTrXL (GRU) reaches {THRESHOLD:.0%} success in at most {TARGET_RATIO:g} x the LSTM's env steps: "
        f"ratio {ratio:.2f}, **{verdict}**.",
        "",
        f"Intervals: GTrXL (GRU)'s steps to {THRESHOLD:.0%} [{gtrxl_low:,.0f}, {gtrxl_high:,.0f}] (a seed that never reached "
        f"it counts its budget) against {TARGET_RATIO:g} x the LSTM's [{target_low:,.0f}, {target_high:,.0f}]: {relation}.",
        "",
    ]


def _env_section(env_id: str, by_memory: ByMemory, csv_rows: list[list[Any]], min_seeds: int) -> list[str]:
    """One env of a config: per memory its final success and steps to the threshold, against the LSTM's.

    :param min_seeds: seeds every memory needs before the I-Maze target is judged.
    """
    budget = distinct(r["cell"]["budget"] for group in by_memory.values() for r in group)
    env_kwargs = next(iter(by_memory.values()))[0]["metrics"]["env_kwargs"]
    options = f" with `{env_kwargs}`" if env_kwargs else ""
    rows, mean_steps, intervals = [], {}, {}
    for name in ordered(by_memory, MEMORIES):
        row, steps, all_reached = _memory_row(env_id, name, sorted(by_memory[name], key=lambda r: r["cell"]["seed"]), csv_rows)
        rows.append(row)
        mean_steps[name] = (steps[0], all_reached)
        intervals[name] = steps[1:]
    lstm = mean_steps.get("LSTM")
    for row in rows:
        if lstm is not None and row[0] != "LSTM":
            ratio = mean_steps[row[0]][0] / lstm[0]
            row[5] = f"{ratio:.2f}" + ("" if mean_steps[row[0]][1] and lstm[1] else " (bounds)")
    header = ["memory", "seeds", "final success", f"seeds reaching {THRESHOLD:.0%}", f"steps to {THRESHOLD:.0%}"]
    lines = [f"#### `{env_id}`{options}, budget {budget} env steps per run", ""]
    lines += [*markdown_table([*header, "/ LSTM", "fps (shared CPU)", "thesis DMLab-30 HNR"], rows, "lrrrrrrr"), ""]
    # The target is stated for I-Maze (the thesis's Fig. 7.1); other envs show the ratios only.
    if lstm is not None and "GTrXL (GRU)" in mean_steps and "IMaze" in env_id:
        fewest = min(len(group) for group in by_memory.values())
        if fewest < min_seeds:
            lines += [f"Target: not judged yet ({fewest} seed(s) of some memory; the verdict needs {min_seeds}).", ""]
        else:
            lines += _verdict(mean_steps, intervals)
    if "LSTM" in by_memory and min(len(group) for group in by_memory.values()) >= AGGREGATE_MIN_SEEDS:
        lines += _aggregate(by_memory)
    return lines


#: Seeds per memory before the I-Maze target is judged: in the first round's sections, and in the decided
#: grid of issue 15 (its config names the env options), which asks for at least 10.
VERDICT_MIN_SEEDS = 2
DECIDED_VERDICT_MIN_SEEDS = 10
#: Seeds per memory before the rliable aggregate is shown (IQM trims a quarter at each end).
AGGREGATE_MIN_SEEDS = 4


def _aggregate(by_memory: ByMemory) -> list[str]:
    """rliable's aggregates of the final success: IQM per memory, and the probability that a run of a memory
    ends above a run of the LSTM, each with its 95% interval."""
    finals = {name: [final_success(r["metrics"]["success"]) for r in group] for name, group in by_memory.items()}
    rows = []
    for name in ordered(finals, MEMORIES):
        iqm, low, high = bootstrap_iqm(finals[name])
        row = [name, str(len(finals[name])), f"{iqm:.3f} [{low:.3f}, {high:.3f}]"]
        if name == "LSTM":
            row.append("")
        else:
            p, p_low, p_high = bootstrap_probability_of_improvement(finals[name], finals["LSTM"])
            row.append(f"{p:.2f} [{p_low:.2f}, {p_high:.2f}]")
        rows.append(row)
    header = ["memory", "seeds", "IQM of final success", "P(run above an LSTM run)"]
    return [
        "rliable aggregates of the final success (IQM: the mean of the middle half of the runs; probability of "
        "improvement: ties count half; 0.5 is no difference):",
        "",
        *markdown_table(header, rows, "lrrr"),
        "",
    ]


def build_gtrxl_sample_efficiency(raw: Path, out: Path) -> list[Path]:
    """``gtrxl_sample_efficiency.md``, ``.csv`` and ``.png`` from ``raw/gtrxl_sample_efficiency/*.jsonl``.

    One section per config (a quick and a default budget are never mixed), the largest window
    first and, within it, the decided grid (I-Maze ending at the horizon) first; the README's excerpt
    starts in the first, and the plot shows it.

    :return: the files written.
    """
    runs = [record for _, record in load_table(raw, TABLE, "learning")]
    by_config: dict[str, dict[str, ByMemory]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for record in runs:
        by_config[json.dumps(record["config"], sort_keys=True)][record["cell"]["env_id"]][record["cell"]["policy"]].append(record)
    # The decided grid of issue 15 (the only configs that name the env options) first within a window size.
    configs = sorted(by_config, key=lambda key: (-json.loads(key)["window"], "env_kwargs" not in json.loads(key)))
    lines, csv_rows = [*_header(runs), "## Learning curves by setting", ""], []
    for index, config_key in enumerate(configs):
        lines += _config_lines(json.loads(config_key), by_config[config_key])
        if index == 0:
            lines += [README_EXCERPT, ""]
        for env_id, by_memory in by_config[config_key].items():
            decided = "env_kwargs" in json.loads(config_key)
            min_seeds = DECIDED_VERDICT_MIN_SEEDS if decided else VERDICT_MIN_SEEDS
            lines += _env_section(env_id, by_memory, csv_rows, min_seeds)
    lines += [f"![success vs env steps]({TABLE}.png)", ""]
    header = ["env_id", "memory", "seeds", "final_success", "final_low", "final_high", "seeds_reaching"]
    written = write_table(out, TABLE, lines, [*header, "steps_to_threshold_mean", "all_reached", "fps"], csv_rows)
    png_path = out / f"{TABLE}.png"
    _plot(png_path, by_config[configs[0]])
    return [*written, png_path]
