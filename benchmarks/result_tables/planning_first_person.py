"""Table ``planning_first_person``: VIN vs GPPN planning from first-person views (thesis Table 3.8)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    README_EXCERPT_END,
    bootstrap_text,
    distinct,
    generated_line,
    interval_cells,
    load_records,
    load_table,
    machine_text,
    markdown_table,
    ordered,
    versions_text,
    write_table,
)

TABLE = "planning_first_person"
MODELS = ("VIN", "GPPN")
#: Thesis Table 3.8 (3D ViZDoom, 10k mazes, K = 30, best F, lr 5e-4, 100 epochs): kernel -> model ->
#: train (%Acc, %Opt, %Suc), validation (%Acc, %Opt, %Suc), test (%Opt, %Suc).
THESIS_TABLE_3_8: dict[str, dict[str, tuple[float, ...]]] = {
    "news": {"VIN": (99.9, 82.3, 83.0, 81.5, 80.8, 81.5, 79.0, 79.7), "GPPN": (99.9, 99.4, 99.7, 94.9, 93.2, 94.9, 94.1, 95.9)},
    "moore": {"VIN": (99.6, 86.5, 88.9, 89.1, 86.7, 89.1, 84.6, 87.6), "GPPN": (99.6, 98.1, 99.4, 97.4, 95.3, 97.4, 94.5, 97.2)},
    "diffdrive": {
        "VIN": (100.0, 99.4, 99.7, 90.5, 89.0, 90.5, 96.9, 97.9),
        "GPPN": (99.8, 99.5, 100.0, 85.0, 81.0, 85.0, 91.4, 96.0),
    },
}
#: The columns read at the best epoch (train and validation) and on the test split.
SCORES = [("train", "accuracy"), ("train", "optimal"), ("validation", "accuracy"), ("validation", "optimal")]
TEST_SCORES = ("accuracy", "optimal", "success")
#: The 2D planner's settings that must match for its row of ``planning_sweep`` to stand beside ours.
SWEEP_KEYS = ("size", "kernel", "generator", "n_validation", "n_test", "data_seed", "epochs", "batch_size", "lr", "clip_grad")
CSV_HEADER = ["config", "model", "K", "F", "seeds", "metric", "mean", "ci_low", "ci_high", "thesis"]

Runs = list[dict[str, Any]]


def _header(runs: Runs) -> list[str]:
    return [
        "# Differentiable planning from first-person views: VIN vs GPPN (thesis Table 3.8)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- The thesis renders ViZDoom screenshots at every cell and the 4 headings; here the suite's grid ray caster "
        "renders them (`sb3_memory.localization.perception.render_views`: walls as columns whose height falls with "
        "depth, shaded by face; a wall cell's views are blank, since the camera cannot stand in a wall). Model: the "
        "perception CNN per view (`ViewEncoder`), the 4 views of a cell concatenated, two 3x3 convolutions (64, 1) to the "
        "design logits (auxiliary BCE against the true design, weight 1), the planner on the predicted design and the goal "
        "map (`sb3_memory.planning.first_person`).",
        "- %Acc: percent of the m x m cells whose predicted design (logit > 0) is right; %Opt / %Suc: percent of the "
        "states that can reach the goal whose greedy path in the true maze is optimal / reaches the goal; each a mean "
        "over mazes. Train and validation columns at the epoch of the best validation %Opt (train: its first "
        "`train_eval_mazes` mazes); test: the weights of that epoch. Mean over seeds with a 95% bootstrap interval of "
        f"the mean ({bootstrap_text()}).",
        "- **Reduced setting** (the default budget; each section heading gives its own): 15x15 mazes, N = 500 "
        "training mazes (thesis 10k), 10 epochs (thesis 100), lr 1e-3 "
        "(thesis 5e-4), K = 5 with each model's best F of the 2D sweep at this budget (thesis K = 30, best F); NEWS only "
        "(thesis also Moore and Differential Drive). The `2D` column is the same planner, settings and mazes reading the "
        "true design (`planning_sweep`'s runs), so the gap between the two is the cost of perceiving the maze.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread "
        "each, on a CPU shared with other jobs.",
        f"- Versions: {versions_text(runs)}.",
        "",
    ]


def _config_line(config: dict[str, Any], n_train: int) -> str:
    return (
        f"### {config['size']}x{config['size']} {config['kernel']} mazes ({config['generator']}), N = {n_train:,}, "
        f"{config['epochs']} epochs, batch {config['batch_size']}, RMSprop lr {config['lr']}, clip {config['clip_grad']:g}; "
        f"{config['n_validation']} validation and {config['n_test']} test mazes; views {config['view_height']}x"
        f"{config['n_rays']} px, fov {config['fov']:g} deg, {config['view_features']} CNN features per view"
    )


def _sweep_scores(raw: Path, config: dict[str, Any], n_train: int) -> dict[tuple[str, int, int], list[float]]:
    """Test %Opt of the 2D planners of ``planning_sweep`` at this config, by (model, K, F)."""
    found: dict[tuple[str, int, int], list[float]] = defaultdict(list)
    for _, record in load_records(raw / "planning_sweep"):
        other, cell = record.get("config", {}), record.get("cell", {})
        if record.get("kind") != "sweep" or cell.get("budget") != n_train:
            continue
        if all(other.get(key) == config.get(key) for key in SWEEP_KEYS):
            found[(cell["policy"], other["iterations"], other["kernel_size"])].append(
                record["metrics"]["test"]["percent_optimal"]
            )
    return found


def _interval(values: list[float]) -> tuple[str, tuple[float, float, float], list[str]]:
    (mean, low, high), cells = interval_cells(values)
    return f"{mean:.1f} [{low:.1f}, {high:.1f}]", (mean, low, high), cells


def _section(raw: Path, config: dict[str, Any], n_train: int, by_model: dict[str, Runs], csv_rows: list[list[Any]]) -> list[str]:
    label = f"{config['size']}-{config['kernel']}-{config['generator']}-N{n_train}"
    sweep = _sweep_scores(raw, config, n_train)
    thesis_rows = THESIS_TABLE_3_8.get(config["kernel"], {})
    rows, means = [], {}
    for model in ordered(by_model, MODELS):
        group = by_model[model]
        k, f = group[0]["metrics"]["iterations"], group[0]["metrics"]["kernel_size"]
        row = [model, f"{k} / {f}", str(len(group))]
        for split, score in SCORES:
            text, interval, cells = _interval([r["metrics"]["best"][f"{split}_percent_{score}"] for r in group])
            row.append(text)
            csv_rows.append([label, model, k, f, len(group), f"{split}_percent_{score}", *cells, ""])
        for score in TEST_SCORES:
            text, interval, cells = _interval([r["metrics"]["test"][f"percent_{score}"] for r in group])
            row.append(text)
            means[(model, score)] = interval
            csv_rows.append([label, model, k, f, len(group), f"test_percent_{score}", *cells, ""])
        two_d = sweep.get((model, k, f))
        row.append("" if not two_d else f"{np.mean(two_d):.1f} ({len(two_d)} seed{'s' if len(two_d) > 1 else ''})")
        row.append(f"{np.mean([r['metrics']['epoch_seconds'] for r in group]):.0f}")
        thesis = thesis_rows.get(model)
        row.append(
            "" if thesis is None else " / ".join(f"{v:g}" for v in (thesis[0], thesis[1], thesis[3], thesis[4], thesis[6]))
        )
        if thesis is not None:
            csv_rows.append([label, model, k, f, len(group), "thesis_test_percent_optimal", "", "", "", thesis[6]])
        rows.append(row)
    header = [
        "model",
        "K / F",
        "seeds",
        "train %Acc",
        "train %Opt",
        "val %Acc",
        "val %Opt",
        "test %Acc",
        "test %Opt",
        "test %Suc",
        "2D test %Opt",
        "s / epoch",
        "thesis train %Acc / %Opt, val %Acc / %Opt, test %Opt",
    ]
    lines = [*markdown_table(header, rows, "llrrrrrrrrrrr"), ""]
    gppn, vin = means.get(("GPPN", "optimal")), means.get(("VIN", "optimal"))
    if gppn is not None and vin is not None:
        verdict = "held" if gppn[0] >= vin[0] else "not held"
        if gppn[1] <= vin[2] and vin[1] <= gppn[2]:
            verdict += " (the 95% intervals overlap)"
        lines.append(f"- Thesis: GPPN >= VIN test %Opt from first-person views: {gppn[0]:.1f} vs {vin[0]:.1f}, **{verdict}**.")
    gaps = []
    for model in ordered(by_model, MODELS):
        accuracy = means[(model, "accuracy")][0]
        two_d = sweep.get((model, by_model[model][0]["metrics"]["iterations"], by_model[model][0]["metrics"]["kernel_size"]))
        if two_d:
            gap = means[(model, "optimal")][0] - float(np.mean(two_d))
            gaps.append(gap)
            lines.append(
                f"- {model}: test %Acc {accuracy:.1f}; test %Opt {means[(model, 'optimal')][0]:.1f} from views against "
                f"{np.mean(two_d):.1f} from the true design ({gap:+.1f} points)."
            )
    accuracies = [means[(model, "accuracy")][0] for model in by_model]
    if min(accuracies) >= 99.5:
        low, high = (f([row[3] for rows in THESIS_TABLE_3_8.values() for row in rows.values()]) for f in (min, max))
        lines.append(
            "- Every model reads the design off the views without error (test %Acc >= 99.5): a wall cell's views are blank "
            "here, so perception is not the bottleneck it is in the thesis's ViZDoom mazes (validation %Acc "
            f"{low:g}-{high:g})."
        )
    if gaps and min(gaps) > -3.0:
        lines.append(
            "- No model plans more than 3 points worse from the views than from the true design: the thesis's drop from 2D "
            "to first-person %Opt does not appear at this setting."
        )
    return [*lines, ""]


def build_planning_first_person(raw: Path, out: Path) -> list[Path]:
    """``planning_first_person.md`` and ``.csv`` from ``raw/planning_first_person/*.jsonl``, one section per setting."""
    runs = [record for _, record in load_table(raw, TABLE, "first_person")]
    by_config: dict[tuple[str, int], dict[str, Runs]] = defaultdict(lambda: defaultdict(list))
    for record in runs:
        setting = (json.dumps(record["config"], sort_keys=True), record["cell"]["budget"])
        by_config[setting][record["cell"]["policy"]].append(record)
    lines = [*_header(runs), "## Scores by setting", ""]
    csv_rows: list[list[Any]] = []
    settings = sorted(by_config.items(), key=lambda item: (-json.loads(item[0][0])["epochs"], -item[0][1]))
    for index, ((key, n_train), by_model) in enumerate(settings):
        config = json.loads(key)
        lines += [_config_line(config, n_train), ""]
        if index == 0:
            lines += [README_EXCERPT, ""]
        lines += _section(raw, config, n_train, by_model, csv_rows)
        if index == 0:
            lines += [README_EXCERPT_END, ""]
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
