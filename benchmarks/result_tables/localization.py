"""Table ``localization``: accuracy and time per 1000 episodes of Markov, Active Markov and Active Neural
Localization (thesis Table 3.9).

AML (fast) and AML (slow) are picked per maze size and episode length from the recorded sweep of
AML settings, by the thesis's rule (§3.4.3) at our scale: (fast) the most accurate setting whose
time per 1000 episodes is at most :data:`FAST_RUNTIME_FACTOR` times the Active Neural Localizer's in
that column ("comparable", the thesis's fast AML ran at 1.3x to 2.4x its ANL's time); (slow) the
most accurate setting whose time for 1000 episodes is below the ANL's training time of that maze
size (the thesis: below 24 hours, its training time). A setting over the benchmark's runtime cap is
never picked. The pick uses the same episodes it is scored on, as a sweep that reports its best does.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
    bootstrap_mean,
    bootstrap_text,
    distinct,
    generated_line,
    load_records,
    load_table,
    machine_text,
    markdown_table,
    number,
    versions_text,
    write_table,
)

TABLE = "localization"
#: Thesis Table 3.9: method -> (size, episode length) -> (seconds per 1000 episodes, accuracy).
_THESIS_COLUMNS = [(7, 15), (7, 30), (15, 20), (15, 40), (21, 30), (21, 60)]
#: Thesis Table 3.9: method -> (size, episode length) -> (seconds per 1000 episodes, accuracy).
THESIS_TABLE_3_9: dict[str, dict[tuple[int, int], tuple[float, float]]] = {
    method: dict(zip(_THESIS_COLUMNS, zip(times, accuracies, strict=True), strict=True))
    for method, times, accuracies in [
        ("Markov", (12, 15, 29, 31, 49, 51), (0.334, 0.529, 0.351, 0.606, 0.414, 0.661)),
        ("AML (fast)", (29, 53, 72, 165, 159, 303), (0.436, 0.619, 0.468, 0.657, 0.512, 0.735)),
        ("AML (slow)", (1698, 3066, 3791, 8649, 8409, 13554), (0.854, 0.938, 0.846, 0.984, 0.845, 0.958)),
        ("ANL", (22, 34, 44, 66, 82, 124), (0.936, 0.939, 0.905, 0.939, 0.899, 0.984)),
    ]
}
METHODS = ("Markov", "AML (fast)", "AML (slow)", "ANL")
#: AML (fast) may take up to this many times the ANL's time per 1000 episodes.
FAST_RUNTIME_FACTOR = 2.0
CSV_HEADER = [
    *("size", "episode_length", "method", "setting", "seeds", "episodes", "accuracy", "ci_low", "ci_high"),
    *("seconds_per_1000", "thesis_accuracy", "thesis_seconds_per_1000"),
]

Column = tuple[int, int]


def _label(label: str) -> Column:
    size, length = label.removeprefix("maze").split("-L")
    return int(size), int(length)


class Scores:
    """The runs of one method (or AML setting) in one column: per-seed accuracy and time, pooled episodes."""

    def __init__(self) -> None:
        self.correct: list[int] = []
        self.seconds_per_1000: list[float] = []
        self.seeds: list[int] = []
        self.over_cap = False

    def add(self, seed: int, metrics: dict[str, Any]) -> None:
        self.correct += metrics["correct"]
        self.seconds_per_1000.append(metrics["seconds_per_1000"])
        self.seeds.append(seed)
        self.over_cap |= bool(metrics.get("over_cap", False))

    @property
    def accuracy(self) -> float:
        return float(np.mean(self.correct))

    @property
    def time(self) -> float:
        return float(np.mean(self.seconds_per_1000))

    def interval(self) -> tuple[float, float, float]:
        """Mean accuracy over the pooled episodes and its 95% bootstrap interval."""
        return bootstrap_mean([float(c) for c in self.correct])


def _collect(raw: Path) -> tuple[list[dict[str, Any]], dict[str, dict[Column, Scores]], dict[int, list[float]], dict[str, Any]]:
    """Per method (AML per setting) and column, the scores; per size, the ANL training times; one config."""
    records = [record for _, record in load_table(raw, TABLE) if record["kind"] != "views"]
    config = records[-1]["config"]
    records = [r for r in records if r["config"] == config]  # the latest budget only
    scores: dict[str, dict[Column, Scores]] = defaultdict(lambda: defaultdict(Scores))
    training: dict[int, list[float]] = defaultdict(list)
    for record in records:
        cell, metrics = record["cell"], record["metrics"]
        if record["kind"] == "anl":
            size = int(cell["env_id"].removeprefix("maze"))
            training[size].append(metrics["train_seconds"])
            for length, result in metrics["by_length"].items():
                scores["ANL"][(size, int(length))].add(cell["seed"], result)
        else:
            scores[cell["policy"]][_label(cell["env_id"])].add(cell["seed"], metrics)
    return records, scores, training, config


def _pick(
    scores: dict[str, dict[Column, Scores]], training: dict[int, list[float]], column: Column
) -> dict[str, tuple[str, Scores] | None]:
    """AML (fast) and (slow) of one column by the module's runtime rules (None where nothing qualifies)."""
    anl = scores.get("ANL", {}).get(column)
    sweep = [(name, by[column]) for name, by in scores.items() if name.startswith("AML") and column in by]
    sweep = [(name, s) for name, s in sweep if not s.over_cap]

    def best(limit: float | None) -> tuple[str, Scores] | None:
        fitting = [(name, s) for name, s in sweep if limit is not None and s.time <= limit]
        return max(fitting, key=lambda item: (item[1].accuracy, -item[1].time)) if fitting else None

    budget = float(np.mean(training[column[0]])) if training.get(column[0]) else None
    return {
        "AML (fast)": best(FAST_RUNTIME_FACTOR * anl.time if anl is not None else None),
        "AML (slow)": best(budget),
    }


def build_localization(raw: Path, out: Path) -> list[Path]:
    """``localization.md`` and ``.csv`` from ``raw/localization/*.jsonl``."""
    records, scores, training, config = _collect(raw)
    columns = sorted({column for by in scores.values() for column in by})
    lines = [
        "# Active Neural Localization vs Markov and Active Markov Localization, 2D mazes (thesis Table 3.9)",
        "",
        generated_line(TABLE, f"{len(records)} run(s)"),
        "",
        "- Accuracy: the share of test episodes (held-out mazes, `split='test'`) whose belief argmax at the last step is the "
        f"true pose; mean over the pooled episodes of all seeds, 95% bootstrap interval over episodes ({bootstrap_text()}). "
        "Time: seconds per 1000 episodes, mean over seeds, every method in the same loop (the exact filter, "
        f"{config['n_envs']} episodes in lock-step, one torch thread), so the times compare the action choices.",
        f"- Reduced setting: Markov {config['markov_episodes']} episodes x seeds {config['markov_seeds']}; each AML setting "
        f"{config['aml_episodes']} episodes x seeds {config['aml_seeds']} (probed on {config['aml_probe']} episodes, dropped "
        f"above {config['aml_cap_seconds']:g} s per 1000); ANL trained by MemoryPPO (the thesis: A3C, 24 h) for "
        f"{distinct(config['anl_steps'])} steps on sizes {distinct(config['sizes'])} (seeds {config['anl_seeds']}, "
        f"{config['n_train_envs']} envs, n_steps {config['n_steps']}, batch {config['batch_size']}, {config['n_epochs']} epochs, "
        f"lr {config['learning_rate']:g}, ent_coef {config['ent_coef']:g}) at the short episode length, scored on "
        f"{config['anl_episodes']} episodes per length with sampled actions.",
        f"- AML (fast): the most accurate AML setting at most {FAST_RUNTIME_FACTOR:g}x the ANL's time; AML (slow): the most "
        "accurate one whose 1000 episodes take less than the ANL's training time of that size (the thesis: 24 h).",
        "- Thesis: Table 3.9 (its own machine, 1000 episodes, A3C-trained ANL). Its mazes come from the authors' Eller "
        "generator; ours are Kruskal mazes, as the thesis text says.",
        f"- Machine: {machine_text(records)}; shared with other jobs while it ran, so times vary between runs.",
        f"- Versions: {versions_text(records)}.",
        "",
        README_EXCERPT,
        "",
    ]
    header = [
        "maze",
        "steps",
        "method",
        "setting",
        "seeds",
        "accuracy [95% CI]",
        "s / 1000 ep.",
        "thesis acc.",
        "thesis s / 1000",
    ]
    rows, csv_rows = [], []
    means: dict[str, dict[Column, tuple[float, float]]] = defaultdict(dict)
    for column in columns:
        picks = _pick(scores, training, column)
        for method in METHODS:
            chosen = (
                picks.get(method)
                if method.startswith("AML")
                else ((method, scores[method][column]) if column in scores.get(method, {}) else None)
            )
            thesis = THESIS_TABLE_3_9[method].get(column)
            thesis_cells = [f"{thesis[1]:.3f}", f"{thesis[0]:g}"] if thesis else ["", ""]
            size_text, length_text = f"{column[0]}x{column[0]}", str(column[1])
            if chosen is None:
                rows.append([size_text, length_text, method, "none qualifies", "", "", "", *thesis_cells])
                continue
            setting, found = chosen
            mean, low, high = found.interval()
            means[method][column] = (mean, found.time)
            setting_text = setting.removeprefix("AML ") if method.startswith("AML") else ""
            interval = f"{mean:.3f} [{low:.3f}, {high:.3f}]"
            seeds = f"{len(found.seeds)} x {len(found.correct) // len(found.seeds)}"
            rows.append([size_text, length_text, method, setting_text, seeds, interval, f"{found.time:.1f}", *thesis_cells])
            counts = [len(found.seeds), len(found.correct)]
            numbers = [number(mean), number(low), number(high), number(found.time)]
            csv_rows.append([*column, method, setting_text, *counts, *numbers, *(thesis[::-1] if thesis else ["", ""])])
    lines += [*markdown_table(header, rows, "lrllrrrrr"), ""]
    lines += _summary(means, columns)
    lines += _verdicts(means, columns)
    lines += ["### Every AML setting", "", *_sweep(scores, columns), ""]
    anl_train = [f"{size}x{size}: {np.mean(times):.0f} s" for size, times in sorted(training.items())]
    if anl_train:
        lines += [f"ANL training time (mean over seeds): {', '.join(anl_train)}.", ""]
    lines += _views_section(raw, csv_rows)
    return write_table(out, TABLE, lines, CSV_HEADER, csv_rows)


def _views_method(policy: str) -> tuple[str, str, str]:
    """``"AML (views, CNN) n_l=5 n_g=1 n_m=10"`` -> ``("AML", "CNN", "n_l=5 n_g=1 n_m=10")``."""
    method, rest = policy.split(" (views, ")
    perception, _, setting = rest.partition(")")
    return method, perception, setting.strip()


#: The row order of the views table within a landmark count.
_VIEWS_ORDER = {"Markov": 0, "AML": 1, "ANL": 2}


def _views_section(raw: Path, csv_rows: list[list[Any]]) -> list[str]:
    """The Table 3.10 analogue: Markov, AML and ANL from first-person views, by landmarks and colours."""
    records = [record for _, record in load_records(raw / TABLE) if record["kind"] == "views"]
    if not records:
        return []
    config = records[-1]["config"]
    records = [r for r in records if r["config"] == config]
    by_cell: dict[tuple[int, str, str], Scores] = defaultdict(Scores)
    trained: dict[tuple[int, str], list[float]] = defaultdict(list)
    anl_training: list[float] = []
    for record in records:
        landmarks = int(record["cell"]["env_id"].split("landmarks")[1])
        model = record["cell"]["policy"]
        trained[(landmarks, model)].append(record["metrics"]["train_seconds"])
        if "anl_train_seconds" in record["metrics"]:
            anl_training.append(record["metrics"]["anl_train_seconds"])
        for colours, result in record["metrics"]["by_colours"].items():
            by_cell[(landmarks, model, colours)].add(record["cell"]["seed"], result)
    anl_steps = sorted({r["cell"]["budget"] for r in records if r["cell"]["policy"].startswith("ANL")})
    lines = [
        "### First-person views with a learned perceptual model (a 2D analogue of thesis Table 3.10)",
        "",
        f"Localization on {config['size']}x{config['size']} test mazes (the short episode length) from first-person "
        "views of the suite's ray caster with landmark walls in colours of their own; observations carry a random "
        "brightness and pixel noise against the clean memory images. `CNN`: the perceptual model trained through the "
        f"filter for {config['train_steps']} training mazes whose landmarks take the seen colours (per seed, seeds "
        f"{config['seeds']}); `pixels`: the raw pixels' cosine (no training). Markov: random actions; AML: its actions, "
        "filtering with the CNN's likelihood and planning with the map design's geometry (the depth each pose sees); "
        "ANL: the Active Neural Localizer trained on the 2D mazes of this size"
        + (f" ({', '.join(f'{s:,}' for s in anl_steps)} steps)" if anl_steps else "")
        + " and run without fine-tuning on the views' beliefs (its policy reads only belief and map design, as the "
        f"thesis's transfer from ViZDoom to Unreal). {config['episodes']} episodes per cell and seed. Thesis Table 3.10 "
        "(ViZDoom, 10 / 5 / 0 landmarks, seen textures; unseen): Markov (ResNet) 0.716 / 0.657 / 0.641; 0.702 / 0.669 / "
        "0.652, AML (fast) 0.741 / 0.701 / 0.669; 0.745 / 0.687 / 0.689, AML (slow) 0.759 / 0.749 / 0.694; 0.787 / 0.730 / "
        "0.720, ANL 0.889 / 0.859 / 0.852; 0.858 / 0.839 / 0.871.",
        "",
    ]
    header = ["landmarks", "method", "perception", "setting", "seeds", "seen colours [95% CI]", "unseen colours [95% CI]"]
    header.append("s / 1000 ep.")
    rows = []

    def order(key: tuple[int, str]) -> tuple[int, int, str, str]:
        method, perception, setting = _views_method(key[1])
        return (-key[0], _VIEWS_ORDER.get(method, 3), perception, setting)

    for landmarks, model in sorted(trained, key=order):
        method, perception, setting = _views_method(model)
        row = [str(landmarks), method, perception, setting, str(len(trained[(landmarks, model)]))]
        for colours in ("seen", "unseen"):
            found = by_cell[(landmarks, model, colours)]
            mean, low, high = found.interval()
            row.append(f"{mean:.3f} [{low:.3f}, {high:.3f}]")
            counts = [len(found.seeds), len(found.correct)]
            numbers = [number(mean), number(low), number(high), number(found.time)]
            csv_rows.append([config["size"], f"views-{colours}", model, f"landmarks={landmarks}", *counts, *numbers, "", ""])
        row.append(f"{np.mean([by_cell[(landmarks, model, c)].time for c in ('seen', 'unseen')]):.0f}")
        rows.append(row)
    training = [f"ANL training time (2D, mean over seeds): {np.mean(anl_training):.0f} s.", ""] if anl_training else []
    return [*lines, *markdown_table(header, rows, "rlllrrrr"), "", *training, *_views_verdicts(by_cell)]


def _views_verdicts(by_cell: dict[tuple[int, str, str], Scores]) -> list[str]:
    """CNN against pixels, landmarks against none, and the thesis's claim that ANL beats every baseline on views."""
    verdicts = []
    cnn, pixels, anl = "Markov (views, CNN)", "Markov (views, pixels)", "ANL (views, CNN)"
    pairs = [(k, c) for (k, m, c) in by_cell if m == cnn and (k, pixels, c) in by_cell]
    if pairs:
        wins = sum(by_cell[(k, cnn, c)].accuracy > by_cell[(k, pixels, c)].accuracy for k, c in pairs)
        verdict = "met" if wins == len(pairs) else "NOT MET"
        verdicts.append(
            f"The learned CNN more accurate than the raw pixels' cosine: {wins} of {len(pairs)} cells, **{verdict}**."
        )
    counts = sorted({k for (k, m, _) in by_cell if m == cnn})
    if len(counts) > 1:
        most, fewest = counts[-1], counts[0]
        colours = [c for c in ("seen", "unseen") if (most, cnn, c) in by_cell and (fewest, cnn, c) in by_cell]
        wins = sum(by_cell[(most, cnn, c)].accuracy > by_cell[(fewest, cnn, c)].accuracy for c in colours)
        verdict = "met" if wins == len(colours) else "NOT MET"
        verdicts.append(
            f"Landmarks make localization easier (thesis §3.4.4), CNN with {most} against {fewest} landmarks: "
            f"{wins} of {len(colours)} colour settings, **{verdict}**."
        )
    rivals = sorted({m for (_, m, _) in by_cell if m != anl and m != pixels}, key=lambda m: _VIEWS_ORDER[m.split()[0]])
    for rival in rivals:
        shared = [(k, c) for (k, m, c) in by_cell if m == anl and (k, rival, c) in by_cell]
        if not shared:
            continue
        wins = sum(by_cell[(k, anl, c)].accuracy > by_cell[(k, rival, c)].accuracy for k, c in shared)
        faster = sum(by_cell[(k, anl, c)].time < by_cell[(k, rival, c)].time for k, c in shared)
        verdict = "met" if wins == len(shared) else "NOT MET"
        method, _, setting = _views_method(rival)
        name = f"{method} {setting}".strip()
        verdicts.append(
            f"ANL (views) more accurate than {name} (thesis Table 3.10: in every setting): {wins} of {len(shared)} "
            f"cells, **{verdict}**; faster in {faster} of {len(shared)}."
        )
    return [*verdicts, ""]


def _summary(means: dict[str, dict[Column, tuple[float, float]]], columns: list[Column]) -> list[str]:
    """The thesis's "All" column: accuracy and time averaged over the columns a method has everywhere."""
    rows = []
    for method in METHODS:
        found = means.get(method, {})
        if len(found) != len(columns) or not columns:
            continue
        thesis = [THESIS_TABLE_3_9[method][c] for c in columns if c in THESIS_TABLE_3_9[method]]
        thesis_cells = (
            [f"{np.mean([t[1] for t in thesis]):.3f}", f"{np.mean([t[0] for t in thesis]):.1f}"]
            if len(thesis) == len(columns)
            else ["", ""]
        )
        rows.append(
            [
                method,
                f"{np.mean([found[c][0] for c in columns]):.3f}",
                f"{np.mean([found[c][1] for c in columns]):.1f}",
                *thesis_cells,
            ]
        )
    if not rows:
        return []
    header = ["method (all columns)", "accuracy", "s / 1000 ep.", "thesis acc.", "thesis s / 1000"]
    return [*markdown_table(header, rows, "lrrrr"), ""]


def _verdicts(means: dict[str, dict[Column, tuple[float, float]]], columns: list[Column]) -> list[str]:
    """The issue's target: ANL more accurate than Markov and AML (fast) in every column, at a time below AML (fast)'s."""
    lines = []
    anl = means.get("ANL", {})
    for rival in ("Markov", "AML (fast)"):
        found = means.get(rival, {})
        shared = [c for c in columns if c in anl and c in found]
        if not shared:
            continue
        wins = [c for c in shared if anl[c][0] > found[c][0]]
        verdict = "met" if len(wins) == len(columns) else "NOT MET"
        missing = f" ({len(columns) - len(shared)} without both)" if len(shared) < len(columns) else ""
        lines.append(
            f"Target: ANL accuracy above {rival} in every column: {len(wins)} of {len(columns)}{missing}, **{verdict}**."
        )
    fast = means.get("AML (fast)", {})
    shared = [c for c in columns if c in anl and c in fast]
    if shared:
        faster = [c for c in shared if anl[c][1] < fast[c][1]]
        verdict = "met" if len(faster) == len(columns) else "NOT MET"
        missing = f" ({len(columns) - len(shared)} without both)" if len(shared) < len(columns) else ""
        lines.append(
            f"Target: ANL time per 1000 episodes below AML (fast)'s: {len(faster)} of {len(columns)}{missing}, **{verdict}**."
        )
    return [*lines, ""] if lines else []


def _sweep(scores: dict[str, dict[Column, Scores]], columns: list[Column]) -> list[str]:
    """Accuracy and time of every AML setting in every column ("over cap": the probe exceeded the runtime cap)."""
    settings = sorted(
        (name for name in scores if name.startswith("AML")), key=lambda n: [int(p.split("=")[1]) for p in n.split()[1:]]
    )
    rows = []
    for name in settings:
        row = [name.removeprefix("AML ")]
        for column in columns:
            found = scores[name].get(column)
            if found is None:
                row.append("")
            elif found.over_cap:
                row.append(f"over cap ({found.time:.0f} s)")
            else:
                row.append(f"{found.accuracy:.3f} ({found.time:.0f} s)")
        rows.append(row)
    header = ["setting", *[f"{c[0]}x{c[0]}, {c[1]} steps" for c in columns]]
    return markdown_table(header, rows, "l" + "r" * len(columns)) if rows else []
