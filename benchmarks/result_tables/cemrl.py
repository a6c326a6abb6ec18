"""Table ``cemrl``: CEMRL vs RL² and ERL² on 10-Monty-Hall, 3-Color-Choice and 3-Reacher (thesis Tables 5.1-5.2, Fig. 5.5-5.6)."""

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
    load_table,
    machine_text,
    markdown_table,
    ordered,
    versions_text,
    write_table,
)

TABLE = "cemrl"
MODELS = ("RL2", "ERL2", "CEMRL-max", "CEMRL-stdev", "CEMRL-max+stdev", "CEMRL-zero", "CEMRL-max-nodiv")
#: Thesis Tables 5.1-5.2, 10-Monty-Hall: model -> (AuC, final success %, updates to 25/50/75/95/100 %, visited goals).
THESIS = {
    "RL2": (19.83, 0.0, (None, None, None, None, None), 0.00),
    "ERL2": (2939.17, 59.5, (7500, 9250, None, None, None), 6.42),
    "CEMRL-max": (9575.42, 100.0, (1250, 2750, 3750, 4500, 5000), 9.00),
    "CEMRL-stdev": (9501.67, 99.7, (1250, 2500, 3750, 5000, 6500), 9.00),
    "CEMRL-max+stdev": (9448.75, 99.0, (1250, 2750, 4000, 5000, 6500), 9.00),
    "CEMRL-zero": (9417.92, 92.0, (750, 1750, 3000, None, None), 8.67),
    "CEMRL-max-nodiv": (51.67, 4.67, (None, None, None, None, None), 9.00),
}
THRESHOLDS = (0.25, 0.5, 0.75, 0.95, 1.0)
#: Table 5.1's 3-Color-Choice and 3-Reacher blocks: model -> (AuC, final success %, updates to 10/20/40 %, visited goals).
#: The thesis's header there reads 10%, 20%, 40%, 100% over five columns; the first three are taken as 10/20/40 %.
THESIS_GOAL_TASKS = {
    "color-choice": {
        "RL2": (3408.67, 8.0, (0, None, None), 0.00),
        "ERL2": (6811.58, 22.0, (2750, 23750, None), 1.49),
        "CEMRL-max": (10374.25, 43.7, (5000, 15750, 30750), 2.13),
        "CEMRL-stdev": (11436.83, 43.9, (0, 14500, 28000), 2.14),
    },
    "reacher": {
        "RL2": (2500.25, 26.0, (7500, 16250, None), 0.87),
        "ERL2": (3521.38, 29.4, (0, 11250, None), 1.16),
        "CEMRL-max": (9399.12, 61.4, (1250, 1750, 4000), 1.70),
        "CEMRL-stdev": (9626.29, 58.9, (0, 1500, 4000), 1.70),
    },
}
GOAL_THRESHOLDS = (0.1, 0.2, 0.4)
GOAL_TASK_NAMES = {"color-choice": "Color-Choice", "reacher": "Reacher"}
GOAL_TASK_LABELS = {"color-choice": "ColorChoice", "reacher": "Reacher"}
#: Updates per point of the learning curve (the "updates until" columns read the seed-mean curve).
WINDOW = 25
#: The share of the last updates whose mean is the final performance.
FINAL_SHARE = 0.1
CSV_HEADER = ["config", "model", "seeds", "updates", "metric", "mean", "ci_low", "ci_high", "thesis"]


def _final(values: list[float]) -> float:
    count = max(1, round(len(values) * FINAL_SHARE))
    return float(np.nanmean(values[-count:]))


def _windows(values: list[float], window: int = WINDOW) -> np.ndarray:
    length = len(values) // window * window
    return np.nanmean(np.asarray(values[:length], dtype=float).reshape(-1, window), axis=1)


def _updates_until(runs: list[dict[str, Any]], thresholds: tuple[float, ...] = THRESHOLDS, window: int = WINDOW) -> list[str]:
    """Per threshold, the end of the first window where the seed-mean success reaches it ("-": never)."""
    length = min(len(r["metrics"]["success"]) for r in runs)
    curve = np.mean([_windows(r["metrics"]["success"][:length], window) for r in runs], axis=0)
    cells = []
    for threshold in thresholds:
        hit = np.flatnonzero(curve >= threshold - 1e-9)
        cells.append(f"{(hit[0] + 1) * window:,}" if hit.size else "-")
    return cells


def _plot(path: Path, by_model: dict[str, list[dict[str, Any]]], window: int = WINDOW) -> None:
    """Fig. 5.5's two panels: exploit success and unique goals explored, per update window, seed mean."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name in ordered(by_model, MODELS):
        runs = by_model[name]
        length = min(len(r["metrics"]["success"]) for r in runs)
        for axis, key in zip(axes, ("success", "goals"), strict=True):
            curve = np.mean([_windows(r["metrics"][key][:length], window) for r in runs], axis=0)
            axis.plot((np.arange(len(curve)) + 1) * window, curve, label=f"{name} ({len(runs)} seeds)")
    axes[0].set_ylabel("exploit success rate")
    axes[1].set_ylabel("unique goals entered while exploring")
    for axis in axes:
        axis.set_xlabel("updates")
        axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(figure)


def build_cemrl(raw: Path, out: Path) -> list[Path]:
    """``cemrl.md``, ``.csv`` and ``.png`` from ``raw/cemrl/*.jsonl``: one section per config."""
    runs = [record for _, record in load_table(raw, TABLE, "learning")]
    by_config: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for record in runs:
        key = json.dumps({"config": record["config"], "budget": record["cell"]["budget"]}, sort_keys=True)
        by_config[key][record["cell"]["policy"]].append(record)
    # The goal tasks' configs name their task; Monty-Hall's (the first records) do not.
    goal_configs = {key: by_model for key, by_model in by_config.items() if "task" in json.loads(key)["config"]}
    by_config = {key: by_model for key, by_model in by_config.items() if key not in goal_configs}
    title = "on 10-Monty-Hall (thesis Tables 5.1-5.2, Fig. 5.5)"
    if goal_configs:
        title = "on 10-Monty-Hall, 3-Color-Choice and 3-Reacher (thesis Tables 5.1-5.2, Fig. 5.5-5.6)"
    lines = [
        f"# CEMRL vs RL² and ERL² {title}",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- **Reduced setting**: a few hundred to a few thousand A2C updates of 16 meta-episodes each per run "
        "(the thesis trains for 12k+ updates of a batch it does not state), 3 seeds, one process on a shared "
        "2-core machine; only the models of Table 5.1's 10-Monty-Hall block were run by default (the ablations of Table 5.2 are "
        "`--models CEMRL-max+stdev CEMRL-zero CEMRL-max-nodiv`).",
        "- Success: the exploit success rate of each update's batch of meta-episodes (sampled actions). Final: the "
        f"mean of the last {FINAL_SHARE:.0%} of the updates. AuC: here the mean success (%) over all updates; the "
        "thesis's AuC is a sum over its checkpoints (not on the same scale). Updates until x%: the end of the first "
        f"window of {WINDOW} updates where the seed-mean success reaches x. Visited goals: distinct doors entered by "
        f"the explore rollouts (trials) of a meta-episode, mean of the last {FINAL_SHARE:.0%} of the updates. "
        f"Intervals: 95% bootstrap of the mean over seeds ({bootstrap_text()}).",
        "- RL² / ERL²: MemoryPPO in its A2C setting (one epoch, one minibatch, no advantage normalisation, "
        "`gae_lambda=1`) with an LSTM shared by all trials; CEMRL: Meta-LSTM, A2C; both Adam, one step per batch.",
        f"- What each scheme can reach (exact, over the 10 good doors, with the thesis's rewards +0.1 / -1 / NOOP 0 and "
        f"an exploit that opens the door it knows and else the NOOP): {_optima_text()}. Nine distinct doors give 100%; "
        "the thesis's 100% with 9.00 doors visited is that configuration, which Max- and StDev-Until-Exploit do not prefer.",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es), one torch thread.",
        f"- Versions: {versions_text(runs)}.",
        "",
    ]
    csv_rows: list[list[Any]] = []
    first = True
    for key, by_model in sorted(by_config.items()):
        setting = json.loads(key)
        config = setting["config"]
        lines += [
            f"### {config['n_doors']}-Monty-Hall, K = {config['n_explore']} explore rollouts, {config['n_envs']} meta-episodes "
            f"per update, {setting['budget']:,} env steps per run; lr {config['learning_rate']}, ent_coef {config['ent_coef']}, "
            f"divergence {config['divergence']} x {config['divergence_coef']}; {_exploit_text(config)}",
            "",
        ]
        if first:
            lines += [README_EXCERPT, ""]
            out.mkdir(parents=True, exist_ok=True)
            _plot(out / f"{TABLE}.png", by_model)
        rows, means = [], {}
        label = f"{config['n_doors']}-MontyHall-{setting['budget']}"
        for name in ordered(by_model, MODELS):
            group = by_model[name]
            success = [r["metrics"]["success"] for r in group]
            auc, auc_cells = interval_cells([100 * float(np.nanmean(s)) for s in success])
            final, final_cells = interval_cells([100 * _final(s) for s in success])
            goals, goals_cells = interval_cells([_final(r["metrics"]["goals"]) for r in group])
            means[name] = (final, [100 * _final(s) for s in success])
            thesis = THESIS.get(name) if (config["n_doors"], config["n_explore"]) == (10, 9) else None
            updates = min(len(s) for s in success)
            rows.append(
                [
                    name,
                    str(len(group)),
                    f"{updates:,}",
                    f"{auc[0]:.1f}",
                    f"{final[0]:.1f} [{final[1]:.1f}, {final[2]:.1f}]",
                    *_updates_until(group),
                    f"{goals[0]:.2f} [{goals[1]:.2f}, {goals[2]:.2f}]",
                    "" if thesis is None else f"{thesis[1]:g}% / {thesis[3]:.2f} goals / AuC {thesis[0]:g}",
                ]
            )
            for metric, cells, thesis_value in (
                ("auc_percent", auc_cells, None if thesis is None else thesis[0]),
                ("final_success_percent", final_cells, None if thesis is None else thesis[1]),
                ("visited_goals", goals_cells, None if thesis is None else thesis[3]),
            ):
                csv_rows.append([label, name, len(group), updates, metric, *cells, "" if thesis_value is None else thesis_value])
        header = ["model", "seeds", "updates", "AuC", "final %", "25%", "50%", "75%", "95%", "100%", "visited goals", "thesis"]
        lines += [*markdown_table(header, rows, "lrrrrrrrrrrl"), ""]
        if (config["n_doors"], config["n_explore"]) == (10, 9):
            lines += [*_verdicts(means), ""]
        if first:
            lines += [f"![learning curves]({TABLE}.png)", "", README_EXCERPT_END, ""]
        first = False
    pictures = [] if first else [out / f"{TABLE}.png"]
    if goal_configs:
        out.mkdir(parents=True, exist_ok=True)
        goal_lines, goal_pictures = _goal_task_sections(goal_configs, out, csv_rows)
        lines += goal_lines
        pictures += goal_pictures
    return [*write_table(out, TABLE, lines, CSV_HEADER, csv_rows), *pictures]


# --- 3-Color-Choice and 3-Reacher -------------------------------------------------------------


def _step_weighted_mean(record: dict[str, Any]) -> float:
    """Success averaged over the env steps of training (each update weighs its env steps; without them, alike)."""
    success = np.asarray(record["metrics"]["success"], dtype=float)
    steps = record["metrics"].get("env_steps")
    if not steps:
        return float(np.nanmean(success))
    weights = np.diff(np.asarray(steps, dtype=float), prepend=0.0)
    known = ~np.isnan(success)
    return float((success[known] * weights[known]).sum() / weights[known].sum())


def _goal_window(by_model: dict[str, list[dict[str, Any]]]) -> int:
    """The learning-curve window of a goal-task section: 25 updates, fewer for runs under 250 updates."""
    shortest = min(len(r["metrics"]["success"]) for group in by_model.values() for r in group)
    return max(1, min(WINDOW, shortest // 10))


def _goal_task_sections(
    goal_configs: dict[str, dict[str, list[dict[str, Any]]]], out: Path, csv_rows: list[list[Any]]
) -> tuple[list[str], list[Path]]:
    """The sections of the goal tasks (one per config, Color-Choice first), their learning curves and Fig. 5.6."""
    lines = [
        "## 3-Color-Choice and 3-Reacher (Table 5.1's other blocks, Fig. 5.6)",
        "",
        "- Sub-episodes end at a goal or at the env's horizon (50 / 100 steps), so an update's env steps vary: a "
        "CEMRL update is `n_envs` concurrent meta-episodes, a baseline update a rollout of (K + 1) x horizon steps per "
        "env, whose success is that of the meta-episodes that ended in it. Runs of one task have the same env-step "
        "budget; `env steps / update` says how far apart the models' updates are. AuC: the mean success (%) over the "
        "env steps of training (each update weighted by its env steps). Final, visited goals, intervals: as above. "
        "Updates until x%: the thesis's thresholds of these blocks (10 / 20 / 40 %), windows of "
        f"{WINDOW} updates (a tenth of the shortest run, if fewer).",
        "- Goal coverage (Fig. 5.6): per goal cell, the share of the goals placed there that the explore phase entered, "
        "over the training meta-episodes of the last `coverage_share` of the budget (sampled actions; the thesis "
        "sampled 40,000 meta-episodes of its trained models), pooled over seeds. Color-Choice: the room cell; Reacher: "
        "the target's position on a grid over the target square, +y up. Grey: no goal was placed there.",
        "",
    ]
    pictures = []
    ordered_keys = sorted(goal_configs, key=lambda key: (list(GOAL_TASK_NAMES).index(json.loads(key)["config"]["task"]), key))
    plotted: set[str] = set()
    for key in ordered_keys:
        by_model = goal_configs[key]
        setting = json.loads(key)
        config, budget = setting["config"], setting["budget"]
        task = config["task"]
        name = f"{config['n_goals']}-{GOAL_TASK_NAMES[task]}"
        window = _goal_window(by_model)
        lines += [
            f"### {name}, K = {config['n_explore']} explore rollouts, {config['n_envs']} meta-episodes per CEMRL update, "
            f"{budget:,} env steps per run; lr {config['learning_rate']}, ent_coef {config['ent_coef']}, divergence "
            f"{config['divergence']} x {config['divergence_coef']}; {_exploit_text(config)}",
            "",
        ]
        thesis_rows = THESIS_GOAL_TASKS[task] if config["n_goals"] == 3 else {}
        rows, aucs = [], {}
        label = f"{config['n_goals']}-{GOAL_TASK_LABELS[task]}-{budget}"
        for model in ordered(by_model, MODELS):
            group = by_model[model]
            success = [r["metrics"]["success"] for r in group]
            auc_values = [100 * _step_weighted_mean(r) for r in group]
            auc, auc_cells = interval_cells(auc_values)
            final, final_cells = interval_cells([100 * _final(s) for s in success])
            goals, goals_cells = interval_cells([_final(r["metrics"]["goals"]) for r in group])
            aucs[model] = (auc, auc_values)
            updates = min(len(s) for s in success)
            per_update = np.mean([r["metrics"]["env_steps"][-1] / len(r["metrics"]["env_steps"]) for r in group])
            thesis = thesis_rows.get(model)
            rows.append(
                [
                    model,
                    str(len(group)),
                    f"{updates:,}",
                    f"{per_update:,.0f}",
                    f"{auc[0]:.1f} [{auc[1]:.1f}, {auc[2]:.1f}]",
                    f"{final[0]:.1f} [{final[1]:.1f}, {final[2]:.1f}]",
                    *_updates_until(group, GOAL_THRESHOLDS, window),
                    f"{goals[0]:.2f} [{goals[1]:.2f}, {goals[2]:.2f}]",
                    "" if thesis is None else _thesis_goal_text(thesis),
                ]
            )
            for metric, cells, thesis_value in (
                ("auc_percent", auc_cells, None if thesis is None else thesis[0]),
                ("final_success_percent", final_cells, None if thesis is None else thesis[1]),
                ("visited_goals", goals_cells, None if thesis is None else thesis[3]),
            ):
                csv_rows.append([label, model, len(group), updates, metric, *cells, "" if thesis_value is None else thesis_value])
        header = [
            "model",
            "seeds",
            "updates",
            "env steps / update",
            "AuC",
            "final %",
            "10%",
            "20%",
            "40%",
            "visited goals",
            "thesis",
        ]
        lines += [*markdown_table(header, rows, "lrrrrrrrrrl"), ""]
        if task == "color-choice" and config["n_goals"] == 3:
            lines += [_color_choice_verdict(aucs), ""]
        if task not in plotted:  # the first config of each task gets its learning curves
            picture = out / f"{TABLE}_{task}.png"
            _plot(picture, by_model, window)
            pictures.append(picture)
            plotted.add(task)
            lines += [f"![{name} learning curves]({picture.name})", ""]
    coverage_rows = _coverage_rows(goal_configs)
    if coverage_rows:
        picture = out / f"{TABLE}_coverage.png"
        _plot_coverage(picture, coverage_rows)
        pictures.append(picture)
        lines += ["### Goal coverage (Fig. 5.6): CEMRL left, ERL² right", ""]
        table_rows = []
        for task_name, budget, panels in coverage_rows:
            for model, counts in panels:
                sampled, reached = counts["sampled"], counts["reached"]
                rates = reached[sampled > 0] / sampled[sampled > 0]
                table_rows.append(
                    [
                        task_name,
                        f"{budget:,}",
                        model,
                        str(counts["seeds"]),
                        f"{counts['meta_episodes']:,}",
                        f"{100 * reached.sum() / max(1, sampled.sum()):.1f}",
                        f"{int((rates >= 0.5).sum())} / {rates.size}",
                    ]
                )
        header = ["task", "budget", "model", "seeds", "meta-episodes", "goals entered %", "cells entered >= 50%"]
        lines += [*markdown_table(header, table_rows, "lrlrrrr"), "", f"![goal coverage]({picture.name})", ""]
    return lines, pictures


def _thesis_goal_text(thesis: tuple[float, float, tuple[int | None, ...], float]) -> str:
    until = "/".join("-" if value is None else f"{value:,}" for value in thesis[2])
    return f"{thesis[1]:g}% / {thesis[3]:.2f} goals / AuC {thesis[0]:.2f} / until {until}"


def _color_choice_verdict(aucs: dict[str, tuple[tuple[float, float, float], list[float]]]) -> str:
    """The issue's target on 3-Color-Choice: CEMRL's (Max-Until-Exploit) AuC above ERL²'s."""
    cemrl, erl2 = aucs.get("CEMRL-max"), aucs.get("ERL2")
    if cemrl is None or erl2 is None:
        missing = " and ".join(name for name, value in (("CEMRL-max", cemrl), ("ERL2", erl2)) if value is None)
        return f"- Target: on 3-Color-Choice, CEMRL's AuC above ERL²'s: **not judged** ({missing} not run)."
    if min(len(cemrl[1]), len(erl2[1])) < 3:
        verdict = "not judged: fewer than 3 seeds"
    else:
        verdict = "met" if cemrl[0][0] > erl2[0][0] else "NOT MET"
    separated = "separated" if cemrl[0][1] > erl2[0][2] or erl2[0][1] > cemrl[0][2] else "overlapping"
    return (
        f"- Target: on 3-Color-Choice, CEMRL's AuC above ERL²'s: CEMRL-max {cemrl[0][0]:.1f} [{cemrl[0][1]:.1f}, "
        f"{cemrl[0][2]:.1f}] vs ERL² {erl2[0][0]:.1f} [{erl2[0][1]:.1f}, {erl2[0][2]:.1f}] ({separated} 95% intervals), "
        f"**{verdict}**."
    )


def _coverage_rows(
    goal_configs: dict[str, dict[str, list[dict[str, Any]]]],
) -> list[tuple[str, int, list[tuple[str, dict[str, Any]]]]]:
    """Per task (Color-Choice first): its name, budget and the pooled counts of CEMRL and ERL² (Fig. 5.6's panels).

    Of a task's configs, the one whose CEMRL and ERL² runs hold the most coverage records (then the largest
    budget); CEMRL is CEMRL-max, else the first CEMRL scheme recorded.
    """
    rows = []
    for task, task_name in GOAL_TASK_NAMES.items():
        best: tuple[tuple[int, int], str, list[tuple[str, dict[str, Any]]]] | None = None
        for key, by_model in goal_configs.items():
            setting = json.loads(key)
            if setting["config"]["task"] != task:
                continue
            cemrl = next((m for m in ordered(by_model, MODELS) if m.startswith("CEMRL") and _pooled(by_model[m])), None)
            panels = [(m, _pooled(by_model[m])) for m in (cemrl, "ERL2") if m is not None and m in by_model]
            panels = [(m, counts) for m, counts in panels if counts]
            if not panels:
                continue
            rank = (sum(counts["seeds"] for _, counts in panels), setting["budget"])
            if best is None or rank > best[0]:
                name = f"{setting['config']['n_goals']}-{task_name}"
                best = (rank, name, panels)
        if best is not None:
            rows.append((best[1], best[0][1], best[2]))
    return rows


def _pooled(group: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The coverage counts of a model's runs summed over seeds (None: no run recorded them)."""
    records = [r["metrics"]["coverage"] for r in group if "coverage" in r["metrics"]]
    if not records:
        return None
    shape = tuple(records[0]["shape"])
    return {
        "sampled": np.sum([np.reshape(c["sampled"], shape) for c in records], axis=0),
        "reached": np.sum([np.reshape(c["reached"], shape) for c in records], axis=0),
        "meta_episodes": sum(c["meta_episodes"] for c in records),
        "seeds": len(records),
    }


def _plot_coverage(path: Path, rows: list[tuple[str, int, list[tuple[str, dict[str, Any]]]]]) -> None:
    """Fig. 5.6: per task a row, CEMRL's entered share per goal cell left and ERL²'s right (brighter is better)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(len(rows), 2, figsize=(8, 3.6 * len(rows)), squeeze=False)
    colours = matplotlib.colormaps["viridis"].with_extremes(bad="0.6")
    image = None
    for axis_row, (task_name, _, panels) in zip(axes, rows, strict=True):
        for axis, (model, counts) in zip(axis_row, panels, strict=False):
            sampled = counts["sampled"].astype(float)
            rate = np.where(sampled > 0, counts["reached"] / np.maximum(sampled, 1), np.nan)
            image = axis.imshow(np.ma.masked_invalid(rate), cmap=colours, vmin=0, vmax=1)
            axis.set_title(
                f"{task_name}: {model}\n{counts['seeds']} seed(s), {counts['meta_episodes']:,} meta-episodes", fontsize=9
            )
            axis.set_xticks([])
            axis.set_yticks([])
        for axis in axis_row[len(panels) :]:
            axis.set_axis_off()
    if image is not None:
        figure.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label="share of the goals there entered while exploring")
    figure.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(figure)


def _scheme_best(scheme: str, n_doors: int = 10, n_explore: int = 9) -> tuple[int, float, float]:
    """Distinct doors (the other rollouts on the NOOP), exploit success % and expected shared return of the scheme's optimum."""
    best = (-np.inf, 0, 0.0)
    for opened in range(n_explore + 1):
        total, known_share = 0.0, 0.0
        for good in range(n_doors):
            returns = np.array([0.1 if door == good else -1.0 for door in range(opened)] + [0.0] * (n_explore - opened))
            known = good < opened or n_doors - opened == 1
            total += {"max": returns.max(), "stdev": returns.std(), "zero": 0.0}[scheme] + (0.1 if known else 0.0)
            known_share += known / n_doors
        best = max(best, (total / n_doors, opened, 100 * known_share))
    return best[1], best[2], best[0]


def _optima_text() -> str:
    """Each scheme's optimum (:func:`_scheme_best`) as a sentence."""
    parts = []
    for scheme in ("max", "stdev", "zero"):
        opened, success, value = _scheme_best(scheme)
        parts.append(f"{scheme}: best at {opened} doors (expected shared return {value:.3f}, exploit success {success:.0f}%)")
    return "; ".join(parts)


def _exploit_text(config: dict[str, Any]) -> str:
    """The exploit settings of a config (the first configs had none: one ent_coef, head gain 0.01, no normalisation)."""
    if "exploit_ent_start" not in config:
        return "exploit: ent_coef as explore, head gain 0.01, no normalised head inputs"
    return (
        f"exploit: ent_coef {config['exploit_ent_start']:g} -> {config['exploit_ent_end']:g} (geometric), head gain "
        f"{config['exploit_pi_gain']:g}, normalised head inputs {'on' if config['normalize'] else 'off'}"
    )


def _verdicts(means: dict[str, tuple[tuple[float, float, float], list[float]]]) -> list[str]:
    """The issue's targets on 10-Monty-Hall, each met or not."""
    lines = []
    cemrl, erl2, rl2 = means.get("CEMRL-max"), means.get("ERL2"), means.get("RL2")
    if cemrl is not None:
        every = all(value >= 95 for value in cemrl[1])
        lines.append(
            f"- Target: CEMRL (Max-Until-Exploit) >= 95% final exploit success in every seed: seeds "
            f"{', '.join(f'{v:.1f}' for v in cemrl[1])}%, **{'met' if every else 'NOT MET'}** (the scheme's optimum "
            f"has {_scheme_best('max')[1]:.0f}% exploit success, derived in the header of the table)."
        )
    if cemrl is not None and erl2 is not None:
        above = cemrl[0][0] > erl2[0][0] and cemrl[0][1] > erl2[0][2]
        verdict = ("met" if above else "NOT MET") if min(len(cemrl[1]), len(erl2[1])) >= 3 else "not judged: fewer than 3 seeds"
        lines.append(
            f"- Target: CEMRL above ERL² with separated 95% intervals: {cemrl[0][0]:.1f} [{cemrl[0][1]:.1f}, {cemrl[0][2]:.1f}] "
            f"vs {erl2[0][0]:.1f} [{erl2[0][1]:.1f}, {erl2[0][2]:.1f}], **{verdict}**."
        )
    if rl2 is not None:
        collapsed = rl2[0][0] < 5
        lines.append(f"- Target: RL² collapses (final success < 5%): {rl2[0][0]:.1f}%, **{'met' if collapsed else 'NOT MET'}**.")
    return lines + _ablation_verdicts(means)


def _ablation_verdicts(means: dict[str, tuple[tuple[float, float, float], list[float]]]) -> list[str]:
    """Table 5.2's directions against CEMRL-max: without the divergence loss CEMRL fails (thesis: 4.67%
    against 100%), and the other schemes come at or below it (thesis: max+stdev 99%, zero 92%)."""
    cemrl, lines = means.get("CEMRL-max"), []
    for name in ("CEMRL-max-nodiv", "CEMRL-max+stdev", "CEMRL-zero"):
        other = means.get(name)
        if cemrl is None or other is None:
            continue
        (mean, low, high), (best_mean, best_low, best_high) = other[0], cemrl[0]
        separated_below, separated_above = high < best_low, low > best_high
        if min(len(other[1]), len(cemrl[1])) < 3:
            verdict = "not judged: fewer than 3 seeds"
        elif name == "CEMRL-max-nodiv":
            verdict = "held" if separated_below else "not held"
        elif separated_below:
            verdict = "held (below, separated intervals)"
        elif mean <= best_mean:
            verdict = "held in the mean, the 95% intervals overlap"
        else:
            verdict = f"not held (above in the mean, {'separated intervals' if separated_above else 'the 95% intervals overlap'})"
        claim = (
            "without the divergence loss CEMRL-max fails (below it with separated 95% intervals)"
            if name == "CEMRL-max-nodiv"
            else f"{name} at or below CEMRL-max (the thesis's order)"
        )
        scores = f"{mean:.1f} [{low:.1f}, {high:.1f}] vs CEMRL-max {best_mean:.1f} [{best_low:.1f}, {best_high:.1f}]"
        lines.append(f"- Table 5.2: {claim}: {scores}, **{verdict}**.")
    return lines
