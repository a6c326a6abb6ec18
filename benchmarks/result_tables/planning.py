"""Table ``planning``: VIN vs GPPN test %Opt and %Suc by training-set size (thesis Table 3.4)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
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

TABLE = "planning"
MODELS = ("VIN", "GPPN")
#: Thesis Table 3.4 (15x15 mazes, each model's best (K, F)): N -> model -> kernel -> (%Opt, %Suc).
THESIS_TABLE_3_4: dict[int, dict[str, dict[str, tuple[float, float]]]] = {
    10_000: {
        "VIN": {"news": (90.3, 90.6), "moore": (88.1, 90.5), "diffdrive": (97.5, 98.4)},
        "GPPN": {"news": (97.8, 98.6), "moore": (97.6, 98.4), "diffdrive": (98.0, 99.4)},
    },
    25_000: {
        "VIN": {"news": (93.9, 94.1), "moore": (96.3, 96.6), "diffdrive": (98.4, 99.1)},
        "GPPN": {"news": (99.2, 99.5), "moore": (98.8, 99.3), "diffdrive": (99.3, 99.7)},
    },
    100_000: {
        "VIN": {"news": (97.3, 97.3), "moore": (97.1, 97.5), "diffdrive": (98.9, 99.4)},
        "GPPN": {"news": (99.9, 99.9), "moore": (99.7, 99.8), "diffdrive": (99.9, 99.9)},
    },
}
#: The issue's target: on 15x15 NEWS at N = 10k, GPPN within this many points of the thesis's %Opt.
TARGET_GAP = 3.0
CSV_HEADER = ["config", "n_train", "model", "seeds", "metric", "mean", "ci_low", "ci_high", "thesis_n_train", "thesis"]

Runs = list[dict[str, Any]]
Interval = tuple[float, float, float]


#: The kernels in the order the tables list them.
KERNEL_ORDER = ("news", "moore", "diffdrive")


def _thesis(n_train: int, model: str, kernel: str) -> tuple[int, tuple[float, float]] | None:
    """The thesis's row at the smallest N >= ``n_train`` (its smallest is 10k), with that N."""
    for n in sorted(THESIS_TABLE_3_4):
        if n >= n_train and kernel in THESIS_TABLE_3_4[n][model]:
            return n, THESIS_TABLE_3_4[n][model][kernel]
    return None


def _header(runs: Runs) -> list[str]:
    return [
        "# Differentiable planning: VIN vs GPPN by training-set size (thesis Table 3.4)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- Test %Opt and %Suc (percent of the states that can reach the goal whose greedy path is optimal / reaches "
        "the goal, averaged over test mazes) of the weights with the best validation %Opt; mean over seeds with a "
        f"95% bootstrap interval of the mean ({bootstrap_text()}).",
        "- Thesis: Table 3.4, each model at its best (K, F) of a 25-setting sweep, 25k/5k/5k-style splits; here one "
        "shared (K, F) and fewer mazes and epochs, so the thesis column is the row at the nearest N at or above ours.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread each.",
        f"- Versions: {versions_text(runs)}.",
        budgets_line(TABLE),
        "",
    ]


def _config_line(config: dict[str, Any]) -> str:
    return (
        f"### {config['size']}x{config['size']} {config['kernel']} mazes ({config['generator']}), K = {config['iterations']}, "
        f"F = {config['kernel_size']}, {config['epochs']} epochs, batch {config['batch_size']}, RMSprop lr {config['lr']}, "
        f"clip {config['clip_grad']:g}; {config['n_validation']} validation and {config['n_test']} test mazes"
    )


def _rows(config: dict[str, Any], by_cell: dict[tuple[int, str], Runs], csv_rows: list[list[Any]]) -> tuple[list[str], dict]:
    """Per N and model: seeds, test %Opt and %Suc with intervals, minutes per epoch, the thesis's numbers."""
    rows, means = [], {}
    label = f"{config['size']}-{config['kernel']}-{config['generator']}"
    by_cell_models = {model for _, model in by_cell}
    for n_train, model in sorted(by_cell, key=lambda key: (key[0], ordered(by_cell_models, MODELS).index(key[1]))):
        group = by_cell[(n_train, model)]
        row = [f"{n_train:,}", model, str(len(group))]
        thesis = _thesis(n_train, model, config["kernel"])
        for index, metric in enumerate(("percent_optimal", "percent_success")):
            (mean, low, high), cells = interval_cells([r["metrics"]["test"][metric] for r in group])
            row.append(f"{mean:.1f} [{low:.1f}, {high:.1f}]")
            thesis_n, thesis_value = ("", "") if thesis is None else (thesis[0], thesis[1][index])
            csv_rows.append([label, n_train, model, len(group), metric, *cells, thesis_n, thesis_value])
            means[(n_train, model, metric)] = (mean, low, high)
        row.append(f"{np.mean([r['metrics']['epoch_seconds'] for r in group]):.0f}")
        row.append("" if thesis is None else f"{thesis[1][0]:g} / {thesis[1][1]:g} (N = {thesis[0]:,})")
        rows.append(row)
    header = ["N train", "model", "seeds", "test %Opt", "test %Suc", "s / epoch", "thesis %Opt / %Suc"]
    return [*markdown_table(header, rows, "rlrrrrr"), ""], means


def _verdicts(config: dict[str, Any], means: dict[tuple[int, str, str], Interval]) -> list[str]:
    """GPPN >= VIN %Opt at each N (and whether the intervals separate); at N = 10k NEWS 15x15, GPPN near the thesis."""
    lines = []
    for n_train in sorted({n for n, _, _ in means}):
        gppn, vin = means.get((n_train, "GPPN", "percent_optimal")), means.get((n_train, "VIN", "percent_optimal"))
        if gppn is not None and vin is not None:
            verdict = "met" if gppn[0] >= vin[0] else "NOT MET"
            if gppn[0] >= vin[0] and gppn[1] <= vin[2]:
                verdict += " (the 95% intervals overlap)"
            lines.append(f"Target: GPPN >= VIN test %Opt at N = {n_train:,}: {gppn[0]:.1f} vs {vin[0]:.1f}, **{verdict}**.")
        thesis = THESIS_TABLE_3_4[10_000]["GPPN"]["news"][0]
        if gppn is not None and n_train == 10_000 and config["kernel"] == "news" and config["size"] == 15:
            verdict = "met" if gppn[0] >= thesis - TARGET_GAP else "NOT MET"
            target = f"GPPN within {TARGET_GAP:g} points of the thesis's {thesis:g} %Opt at N = 10,000"
            lines.append(f"Target: {target}: {gppn[0]:.1f}, **{verdict}**.")
    return [*lines, ""]


def build_planning(raw: Path, out: Path) -> list[Path]:
    """``planning.md`` and ``.csv`` from ``raw/planning/*.jsonl``: one section per config, the most epochs first."""
    runs = [record for _, record in load_table(raw, TABLE, "planning")]
    by_config: dict[str, dict[tuple[int, str], Runs]] = defaultdict(lambda: defaultdict(list))
    for record in runs:
        cell = record["cell"]
        by_config[json.dumps(record["config"], sort_keys=True)][(cell["budget"], cell["policy"])].append(record)
    lines, csv_rows = [*_header(runs), "## Test scores by setting", ""], []

    def order(item: tuple[str, dict[tuple[int, str], Runs]]) -> tuple[int, int, int]:
        config = json.loads(item[0])
        return -config["epochs"], -max(n for n, _ in item[1]), KERNEL_ORDER.index(config["kernel"])

    configs = sorted(by_config.items(), key=order)
    means_by_config = []
    for index, (key, by_cell) in enumerate(configs):
        config = json.loads(key)
        lines += [_config_line(config), ""]
        if index == 0:
            lines += [README_EXCERPT, ""]
        table, means = _rows(config, by_cell, csv_rows)
        lines += table + _verdicts(config, means)
        means_by_config.append((config, means))
    across = _kernel_verdicts(means_by_config)
    if across:
        lines += ["## Every kernel at one budget", "", *across, ""]
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)


def _kernel_verdicts(means_by_config: list[tuple[dict[str, Any], dict[tuple[int, str, str], Interval]]]) -> list[str]:
    """The thesis's "GPPN >= VIN %Opt on every kernel", for the settings run on more than one kernel.

    Configs that differ only in their kernel are one budget; at each N where both models ran on
    each of its kernels, one verdict over the kernels.
    """
    budgets: dict[str, dict[str, dict[tuple[int, str, str], Interval]]] = defaultdict(dict)
    for config, means in means_by_config:
        rest = json.dumps({k: v for k, v in config.items() if k != "kernel"}, sort_keys=True)
        budgets[rest][config["kernel"]] = means
    lines = []
    for rest, by_kernel in budgets.items():
        if len(by_kernel) < 2:
            continue
        config = json.loads(rest)
        kernels = sorted(by_kernel, key=KERNEL_ORDER.index)
        for n_train in sorted(set.intersection(*({n for n, _, _ in means} for means in by_kernel.values()))):
            pairs = []
            for kernel in kernels:
                gppn, vin = (by_kernel[kernel].get((n_train, model, "percent_optimal")) for model in ("GPPN", "VIN"))
                pairs.append((kernel, gppn, vin))
            if any(gppn is None or vin is None for _, gppn, vin in pairs):
                continue
            held = sum(gppn[0] >= vin[0] for _, gppn, vin in pairs)  # type: ignore[index]
            scores = "; ".join(f"{kernel} {gppn[0]:.1f} vs {vin[0]:.1f}" for kernel, gppn, vin in pairs)  # type: ignore[index]
            verdict = "met" if held == len(pairs) else "NOT MET"
            setting = f"{config['size']}x{config['size']}, K = {config['iterations']}, F = {config['kernel_size']}"
            lines.append(
                f"- Target: GPPN >= VIN test %Opt on every kernel ({setting}, {config['epochs']} epochs, N = {n_train:,}): "
                f"{scores}; {held} of {len(pairs)}, **{verdict}**."
            )
    return lines
