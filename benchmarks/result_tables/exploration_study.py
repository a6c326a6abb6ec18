"""Table ``exploration_study``: which PPO setting makes the LSTM solve I-Maze and Goal-Search most reliably.

Per task and setting: the final success of the training episodes (mean and IQM over seeds, with 95%
bootstrap intervals), each seed's final success (the outcomes are bimodal), the seeds that reach the
task's threshold and the env steps they take; and the setting the memory grids will use, by the rule
of :func:`chosen_setting`.
"""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from exploration_study import BUDGETS, RACE_AFTER, RACE_FLOOR, SETTINGS, TASK_NAMES, TASKS, cells_in_order, raced_out

from result_tables import (
    bootstrap_iqm,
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
from result_tables.gtrxl_sample_efficiency import FINAL_SHARE, final_success, steps_to_threshold

TABLE = "exploration_study"
KIND = "exploration"
#: The success rate of training episodes at which a seed counts as solving the task. I-Maze: the thesis's
#: target of the memory grid (95%); Goal-Search 7: 60%, about twice the random policy's 25-30% on size-7
#: mazes at horizon 100 and near what the first round's LSTM reached on test mazes (64% at 1.5M steps).
THRESHOLDS = {"sb3_memory/IMaze-v0": 0.95, "sb3_memory/GoalSearch-v0": 0.6}
#: Seeds a setting needs before the rule judges it (the outcomes are bimodal).
MIN_SEEDS = 4
#: The seeds of the default grid (those the script runs by default).
DEFAULT_SEEDS = (0, 1, 2, 3)
#: Lower bounds closer than this are a tie (so the default keeps its place against float noise).
TIE = 1e-9


@dataclasses.dataclass(frozen=True)
class SettingResult:
    """What the rule reads of one setting of one task."""

    name: str
    seeds: int
    mean: float
    low: float


def chosen_setting(results: list[SettingResult], default: str = "default", min_seeds: int = MIN_SEEDS) -> tuple[str | None, str]:
    """The setting the memory grids use: the highest lower 95% bound of the mean final success.

    Only settings with at least ``min_seeds`` seeds are judged, and the default must be one of them.
    A setting replaces the default only when its lower bound is above the default's (a tie keeps the
    default); between other settings a tie goes to the higher mean, then to the first in ``results``.

    :return: ``(name, why)``; ``name`` is None while the default or every other setting lacks seeds.
    """
    judged = [r for r in results if r.seeds >= min_seeds]
    by_name = {r.name: r for r in judged}
    if default not in by_name:
        return None, f"not judged yet: the {default} setting needs {min_seeds} seeds"
    if len(judged) < 2:
        return None, f"not judged yet: no other setting has {min_seeds} seeds"
    best = by_name[default]
    for result in judged:
        if result.low > best.low + TIE or (
            best.name != default and abs(result.low - best.low) <= TIE and result.mean > best.mean + TIE
        ):
            best = result
    base = by_name[default]
    if best.name == default:
        why = f"no setting's lower bound is above the default's {base.low:.3f}"
    else:
        why = f"lower bound {best.low:.3f} against the default's {base.low:.3f}"
    return best.name, f"{why}; {len(judged)} of {len(results)} settings judged (>= {min_seeds} seeds)"


#: The points of the budget at which the table shows the mean learning curve.
CURVE_POINTS = (0.25, 0.5, 0.75)


def curve_points(group: list[dict[str, Any]]) -> list[float]:
    """Mean success over the seeds in the window that ends at each of :data:`CURVE_POINTS` of the run (None counts 0)."""
    points = []
    for share in CURVE_POINTS:
        rates = []
        for record in group:
            success = record["metrics"]["success"]
            index = max(0, min(len(success), round(len(success) * share)) - 1)
            rates.append((success[index] or 0.0) if success else 0.0)
        points.append(float(np.mean(rates)))
    return points


def _changes(setting: str) -> str:
    changes = SETTINGS.get(setting)
    if changes is None:
        return "(not in the script's settings)"
    if not changes:
        return "the task's defaults"
    if "ent_coef_final" in changes:
        return f"`ent_coef` {changes['ent_coef']:g} -> {changes['ent_coef_final']:g} linearly over the run"
    return ", ".join(f"`{key}={value}`" for key, value in changes.items())


def _setting_row(
    label: str, env_id: str, setting: str, group: list[dict[str, Any]], csv_rows: list[list[Any]]
) -> tuple[list[str], SettingResult]:
    threshold = THRESHOLDS.get(env_id, 0.95)
    finals = [final_success(r["metrics"]["success"]) for r in group]
    reached = [steps_to_threshold(r["metrics"]["window_end"], r["metrics"]["success"], threshold) for r in group]
    censored = [s if s is not None else int(r["cell"]["budget"]) for s, r in zip(reached, group, strict=True)]
    solved = sum(s is not None for s in reached)
    (mean, low, high), final_cells = interval_cells(finals)
    iqm, iqm_low, iqm_high = bootstrap_iqm(finals)
    steps, steps_low, steps_high = bootstrap_mean(censored)
    bound = "" if solved == len(group) else ">= "
    fps = float(np.mean([r["metrics"]["fps"] for r in group]))
    row = [
        setting,
        _changes(setting),
        str(len(group)),
        f"{mean:.3f} [{low:.3f}, {high:.3f}]",
        f"{iqm:.3f} [{iqm_low:.3f}, {iqm_high:.3f}]",
        ", ".join(f"{value:.2f}" for value in finals),
        " / ".join(f"{value:.2f}" for value in curve_points(group)),
        f"{solved} / {len(group)}",
        f"{bound}{steps:,.0f} [{steps_low:,.0f}, {steps_high:,.0f}]",
        f"{fps:,.0f}",
    ]
    csv_rows.append(
        [
            label,
            env_id,
            setting,
            len(group),
            *final_cells,
            number(iqm),
            number(iqm_low),
            number(iqm_high),
            solved,
            number(steps),
            number(fps),
        ]
    )
    return row, SettingResult(setting, len(group), mean, low)


def _task_section(label: str, env_id: str, by_setting: dict[str, list[dict[str, Any]]], csv_rows: list[list[Any]]) -> list[str]:
    threshold = THRESHOLDS.get(env_id, 0.95)
    budget = distinct(f"{r['cell']['budget']:,}" for group in by_setting.values() for r in group)
    window = distinct(f"{r['config']['tasks'][env_id]['window']:,}" for group in by_setting.values() for r in group)
    rows, results = [], []
    for setting in ordered(by_setting, list(SETTINGS)):
        group = sorted(by_setting[setting], key=lambda r: r["cell"]["seed"])
        row, result = _setting_row(label, env_id, setting, group, csv_rows)
        rows.append(row)
        results.append(result)
    name, why = chosen_setting(results)
    header = ["setting", "changes", "seeds", "final success", "IQM", "per seed", "mean at 25 / 50 / 75% of the run"]
    header += [f"seeds reaching {threshold:.0%}"]
    header += [f"steps to {threshold:.0%}", "fps (shared CPU)"]
    title = TASK_NAMES.get(env_id, env_id)
    lines = [f"### {title} (`{env_id}`), LSTM, {budget} env steps per run, windows of {window}", ""]
    lines += [*markdown_table(header, rows, "llrrrlrrrr"), ""]
    chosen = f"**{name}**" if name is not None else "none yet"
    lines += [f"Chosen setting for {title}: {chosen} ({why}).", ""]
    return lines


def _default_config() -> dict[str, Any]:
    return {"tasks": {env_id: dataclasses.asdict(task) for env_id, task in TASKS.items()}}


def _stopped_text(runs: list[dict[str, Any]]) -> str:
    """The settings of the default grid that the race stopped, by task, as ``I-Maze 9x9: ent_coef 0, n_steps 64``."""
    default = [r for r in runs if r["config"] == _default_config()]
    seeds = {(r["cell"]["env_id"], r["cell"]["policy"]): set() for r in default}
    for r in default:
        seeds[(r["cell"]["env_id"], r["cell"]["policy"])].add(r["cell"]["seed"])
    stopped = raced_out(default)
    later = {env_id for (env_id, _), found in seeds.items() if max(found) >= RACE_AFTER}
    by_task = defaultdict(list)
    for env_id, setting in sorted(stopped, key=lambda key: list(SETTINGS).index(key[1])):
        if env_id in later and max(seeds[(env_id, setting)]) < RACE_AFTER:
            by_task[env_id].append(setting)
    return "; ".join(f"{TASK_NAMES[env_id]}: {', '.join(names)}" for env_id, names in by_task.items())


def build_exploration_study(raw: Path, out: Path) -> list[Path]:
    """``exploration_study.md`` and ``.csv`` from ``raw/exploration_study/*.jsonl``.

    One section per config (the default grid first, then e.g. ``--quick`` runs), one table per task in it.
    A cell recorded twice counts once (its first record).

    :return: the files written.
    """
    records = [record for _, record in load_table(raw, TABLE, KIND)]
    default_key = json.dumps(_default_config(), sort_keys=True)
    by_config: dict[str, dict[str, dict[str, list[dict[str, Any]]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    seen, runs = set(), []
    for record in records:
        key = json.dumps(record["config"], sort_keys=True)
        identity = (key, json.dumps(record["cell"], sort_keys=True))
        if identity in seen:
            continue
        seen.add(identity)
        runs.append(record)
        by_config[key][record["cell"]["env_id"]][record["cell"]["policy"]].append(record)
    grid = cells_in_order(list(TASKS), list(SETTINGS), DEFAULT_SEEDS, BUDGETS)
    grid_keys = {json.dumps(dataclasses.asdict(cell), sort_keys=True) for cell in grid}
    done = sum(1 for key, cell in seen if key == default_key and cell in grid_keys)
    settings_text = "; ".join(f"{name}: {_changes(name)}" for name in SETTINGS)
    lines = [
        "# Exploration and PPO settings for the memory grids (issue 15, item 1)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        f"- **Default grid: {done} of {len(grid)} cells done** ({len(SETTINGS)} settings x {len(TASKS)} tasks x "
        f"{len(DEFAULT_SEEDS)} seeds; the script runs them seed by seed, so a partial grid holds the first seeds of "
        "every setting). The grid continues where it stopped: rerun the script.",
        "- Reduced setting: one factor at a time around each task's default PPO settings (those of its learning "
        "table), not the full product; the LSTM alone (128 units, the thesis's baseline); I-Maze 9x9 at "
        f"{BUDGETS['sb3_memory/IMaze-v0']:,} and Goal-Search on size-7 mazes at {BUDGETS['sb3_memory/GoalSearch-v0']:,} "
        f"env steps per run. Settings: {settings_text}.",
        "- Success: the success rate of the training episodes (sampled actions, as the thesis's learning curves) "
        f"that ended in each window of env steps; final success: the mean of the last {FINAL_SHARE:.0%} of the "
        f"windows; steps to the threshold ({', '.join(f'{TASK_NAMES[e]} {t:.0%}' for e, t in THRESHOLDS.items())}): the "
        "end of the first window at or above it, a seed that never reaches it counting its budget (a lower bound, "
        f"marked >=); the mean over seeds of the window ending at 25, 50 and 75% of the run shows where learning "
        f"stalls. Means and IQMs (rliable) over seeds with 95% bootstrap intervals ({bootstrap_text()}).",
        f"- **Race** (`--race`): from seed {RACE_AFTER} on, a setting whose final success was at most {RACE_FLOOR:.0%} "
        f"in each of seeds 0-{RACE_AFTER - 1} of its task is not run further"
        + (f" (stopped: {_stopped_text(runs)})" if _stopped_text(runs) else "")
        + "; its mean over 4 seeds could reach at most 0.5 with a lower bound near 0, so it cannot win against a "
        "setting that solves every seed.",
        f"- **Rule for the chosen setting**: among the settings with at least {MIN_SEEDS} seeds, the highest lower "
        "95% bound of the mean final success; a setting replaces the default only with a lower bound above the "
        "default's (a tie keeps the default), and between other settings a tie goes to the higher mean.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch "
        "thread each (a background process at nice 19 on a shared machine: fps are not comparable between settings).",
        f"- Versions: {versions_text(runs)}.",
        "- Thesis: no such study; it states its PPO/IMPALA settings per experiment, not how they were chosen.",
        "",
    ]
    csv_rows: list[list[Any]] = []
    configs = sorted(by_config, key=lambda key: (key != default_key, key))
    for key in configs:
        windows = distinct(task["window"] for task in json.loads(key)["tasks"].values())
        label = "default grid" if key == default_key else f"windows of {windows}"
        lines += [f"## {'Default grid' if key == default_key else 'Another budget (windows of ' + windows + ')'}", ""]
        for env_id in ordered(by_config[key], list(TASKS)):
            lines += _task_section(label, env_id, by_config[key][env_id], csv_rows)
    header = ["grid", "env_id", "setting", "seeds", "final_success", "final_low", "final_high", "iqm", "iqm_low", "iqm_high"]
    return write_table(out, TABLE, lines, [*header, "seeds_reaching", "steps_to_threshold_mean", "fps"], csv_rows)
