"""Table ``planning_sweep``: VIN vs GPPN over (K, F) on 15x15 NEWS and over maze size (thesis Tables 3.1-3.3, 3.5-3.7, Fig. 3.2).

Every number comes from ``raw/planning_sweep/*.jsonl`` (:mod:`planning_sweep`'s records, kinds ``sweep``
and ``size``); the thesis's NEWS numbers are the constants below, each named for its table. A
model's best setting is the one of highest mean validation %Opt (the best epoch's, over the seeds
done); the tables report the test scores of the best-on-validation weights.
"""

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
    number,
    versions_text,
    write_table,
)

TABLE = "planning_sweep"
MODELS = ("VIN", "GPPN")
#: What Table 3.6 shows for a level never reached.
NEVER = "never"
#: Validation %Opt levels of Table 3.6.
THRESHOLDS = (50, 75, 90, 95)
#: Table 3.2's kernel sizes, the columns of :data:`THESIS_TABLE_3_2`.
THESIS_F = (3, 5, 7, 9, 11)

# The thesis's NEWS columns (15x15 mazes, 25k/5k/5k split, 30 epochs, unless said otherwise).
#: Table 3.1, best K per F: model -> F -> (%Opt, %Suc).
THESIS_TABLE_3_1 = {
    "VIN": {3: (93.4, 93.5), 5: (93.9, 94.1), 7: (92.7, 93.0), 9: (86.8, 87.8), 11: (87.6, 88.3)},
    "GPPN": {3: (97.6, 98.3), 5: (98.6, 99.0), 7: (99.0, 99.3), 9: (99.0, 99.4), 11: (99.2, 99.5)},
}
#: Table 3.2, test %Opt: model -> K -> %Opt at F = 3, 5, 7, 9, 11.
THESIS_TABLE_3_2 = {
    "VIN": {
        5: (55.6, 87.7, 84.6, 86.3, 86.6),
        10: (79.0, 83.3, 92.2, 86.8, 86.7),
        15: (91.3, 92.9, 92.7, 85.4, 87.6),
        20: (93.4, 93.9, 91.4, 86.3, 85.5),
        30: (71.2, 92.8, 84.5, 86.5, 86.4),
    },
    "GPPN": {
        5: (66.2, 86.5, 90.8, 92.4, 93.0),
        10: (91.2, 96.1, 97.1, 97.6, 97.7),
        15: (95.3, 98.1, 98.5, 98.3, 98.8),
        20: (97.4, 98.4, 99.0, 99.0, 99.2),
        30: (97.6, 98.6, 99.0, 98.6, 98.8),
    },
}
#: Table 3.3, best F per K: model -> K -> (%Opt, %Suc).
THESIS_TABLE_3_3 = {
    "VIN": {5: (87.7, 88.4), 10: (92.2, 92.5), 15: (92.9, 93.0), 20: (93.9, 94.1), 30: (92.8, 93.2)},
    "GPPN": {5: (93.0, 94.3), 10: (97.7, 98.4), 15: (98.8, 99.2), 20: (99.2, 99.5), 30: (99.0, 99.3)},
}
#: Table 3.5 (N = 100k, 3 runs, best F per K), as printed: model -> K -> (train mean, std, validation mean, std).
THESIS_TABLE_3_5 = {
    "VIN": {
        5: ("90.1", "0.1", "90.1", "1.5"),
        10: ("92.8", "0.6", "92.7", "1.4"),
        15: ("93.4", "1.2", "94.2", "0.6"),
        20: ("93.1", "1.5", "94.3", "0.8"),
    },
    "GPPN": {
        5: ("95.5", "0.2", "95.2", "<0.1"),
        10: ("99.1", "0.1", "99.0", "<0.1"),
        15: ("99.6", "<0.1", "99.6", "<0.1"),
        20: ("99.7", "<0.1", "99.7", "0.1"),
    },
}
#: Table 3.6, epochs to reach 50/75/90/95 validation %Opt at the best (K, F); None: never.
THESIS_TABLE_3_6: dict[str, tuple[int | None, ...]] = {"VIN": (1, 6, 17, None), "GPPN": (1, 1, 3, 5)}
#: Table 3.7 (N = 25k; 28x28: 100 epochs, K in {14, 28, 56}): maze size -> model -> (%Opt, %Suc).
THESIS_TABLE_3_7 = {15: {"VIN": (93.9, 94.1), "GPPN": (99.2, 99.5)}, 28: {"VIN": (93.0, 93.2), "GPPN": (98.3, 98.9)}}

CSV_HEADER = ["section", "table", "model", "size", "K", "F", "seeds", "metric", "value", "ci_low", "ci_high", "thesis"]
#: The config entries that vary within a section (the setting of a cell).
SETTING_KEYS = ("size", "iterations", "kernel_size")

Runs = list[dict[str, Any]]
Setting = tuple[int, int, int]  # (maze size, K, F)


# --- what the verdicts compute: pure functions of the numbers, so that tests can feed them ---------


def top_n_averages(scores: dict[Any, float]) -> list[float]:
    """Fig. 3.2's curve: the mean of the n best scores, for n = 1 .. len(scores)."""
    ranked = sorted(scores.values(), reverse=True)
    return [float(np.mean(ranked[:n])) for n in range(1, len(ranked) + 1)]


def first_epochs(curve: list[float], thresholds: tuple[int, ...] = THRESHOLDS) -> list[int | None]:
    """The first epoch (1-based) whose validation %Opt reaches each threshold; None where none does."""
    return [next((epoch for epoch, value in enumerate(curve, start=1) if value >= level), None) for level in thresholds]


def held(condition: bool) -> str:
    return "**held**" if condition else "**not held**"


def better_verdict(claim: str, gppn: float, vin: float) -> str:
    """``claim``: GPPN's number against VIN's, held when GPPN's is at least VIN's."""
    return f"{claim}: GPPN {gppn:.1f} vs VIN {vin:.1f}, {held(gppn >= vin)}."


def robustness_verdicts(curves: dict[str, list[float]]) -> list[str]:
    """Fig. 3.2's claim, two lines: GPPN's top-n average is >= VIN's at every n, and it falls less from n = 1 to the last n."""
    gppn, vin = curves["GPPN"], curves["VIN"]
    below = [n for n, (g, v) in enumerate(zip(gppn, vin, strict=True), start=1) if g < v]
    where = "at every n" if not below else f"GPPN below VIN at n = {', '.join(map(str, below))}"
    drop_g, drop_v = gppn[0] - gppn[-1], vin[0] - vin[-1]
    n = len(gppn)
    return [
        f"Fig. 3.2, GPPN's top-n average test %Opt >= VIN's at every n = 1..{n}: {where}, {held(not below)}.",
        f"Fig. 3.2, GPPN flatter (falls less from the best setting to the mean of all {n}): "
        f"GPPN {gppn[0]:.1f} -> {gppn[-1]:.1f} (-{drop_g:.1f}) vs VIN {vin[0]:.1f} -> {vin[-1]:.1f} (-{drop_v:.1f}), "
        f"{held(drop_g <= drop_v)}.",
    ]


def variance_verdict(stds: dict[str, list[float]]) -> str:
    """GPPN's seed std of test %Opt, averaged over the settings, is below VIN's (thesis Table 3.5)."""
    gppn, vin = float(np.mean(stds["GPPN"])), float(np.mean(stds["VIN"]))
    return (
        f"GPPN lower seed variance (std of test %Opt over seeds, mean over the {len(stds['GPPN'])} settings with two "
        f"seeds or more of both models): GPPN {gppn:.2f} vs VIN {vin:.2f}, {held(gppn < vin)}."
    )


def speed_verdict(epochs: dict[str, list[float]], limit: int) -> str:
    """GPPN learns faster (Table 3.6): its mean first epoch is <= VIN's at every level and < at one at least.

    :param epochs: model -> mean over seeds of the first epoch at each of :data:`THRESHOLDS`, a seed that
        never reaches a level counting ``limit`` (one past the last epoch).
    """
    gppn, vin = epochs["GPPN"], epochs["VIN"]
    faster = all(g <= v for g, v in zip(gppn, vin, strict=True)) and any(g < v for g, v in zip(gppn, vin, strict=True))

    def text(values: list[float]) -> str:
        return ", ".join("never" if value >= limit else f"{value:g}" for value in values)

    levels = "/".join(map(str, THRESHOLDS))
    same = " (no difference at this budget)" if gppn == vin else ""
    return (
        f"GPPN learns faster (mean first epoch at {levels}% validation %Opt, each model at its best setting; "
        f"'never' within {limit - 1} epochs): GPPN {text(gppn)} vs VIN {text(vin)}, {held(faster)}{same}."
    )


def curve_area_verdict(areas: dict[str, float], epochs: int) -> str:
    """GPPN learns faster by the area under its validation curve (its mean validation %Opt over the epochs) > VIN's.

    The thresholds of Table 3.6 say nothing when neither model reaches 50% within a small budget; the
    area still ranks the curves.
    """
    gppn, vin = areas["GPPN"], areas["VIN"]
    return (
        f"GPPN learns faster by the area under the validation curve (mean validation %Opt over the {epochs} epochs, "
        f"each model at its best setting): GPPN {gppn:.1f} vs VIN {vin:.1f}, {held(gppn > vin)}."
    )


# --- reading the records ---------------------------------------------------------------------------


def _section_key(record: dict[str, Any]) -> str:
    """What a section's cells share: the record kind, N and the config without the cell's setting."""
    config = {k: v for k, v in record["config"].items() if k not in SETTING_KEYS}
    return json.dumps({"kind": record["kind"], "n_train": record["cell"]["budget"], "config": config}, sort_keys=True)


def _by_setting(records: Runs) -> dict[tuple[str, Setting], Runs]:
    """(model, setting) -> one record per seed (the first recorded, should a seed appear twice)."""
    cells: dict[tuple[str, Setting], dict[int, dict[str, Any]]] = defaultdict(dict)
    for record in records:
        config = record["config"]
        setting = (config["size"], config["iterations"], config["kernel_size"])
        cells[(record["cell"]["policy"], setting)].setdefault(record["cell"]["seed"], record)
    return {key: [by_seed[seed] for seed in sorted(by_seed)] for key, by_seed in sorted(cells.items())}


def _test(run: dict[str, Any], metric: str = "percent_optimal") -> float:
    return float(run["metrics"]["test"][metric])


def _validation_curve(run: dict[str, Any]) -> list[float]:
    return [float(epoch["validation_percent_optimal"]) for epoch in run["metrics"]["validation"]]


def _best_validation(run: dict[str, Any]) -> float:
    return _validation_curve(run)[run["metrics"]["best_epoch"] - 1]


def _best(cells: dict[tuple[str, Setting], Runs], model: str, settings: list[Setting]) -> Setting | None:
    """The setting of highest mean best-epoch validation %Opt among ``settings`` that ``model`` has run (first on ties)."""
    done = [s for s in settings if (model, s) in cells]
    if not done:
        return None
    return max(done, key=lambda s: float(np.mean([_best_validation(r) for r in cells[(model, s)]])))  # max keeps the first


def _mean(runs: Runs, metric: str = "percent_optimal") -> float:
    return float(np.mean([_test(r, metric) for r in runs]))


def _scores(runs: Runs) -> tuple[list[str], dict[str, list[Any]]]:
    """The ``%Opt [CI]`` and ``%Suc [CI]`` cells of a group of seeds, and their CSV numbers."""
    texts, numbers = [], {}
    for metric in ("percent_optimal", "percent_success"):
        (mean, low, high), cells = interval_cells([_test(r, metric) for r in runs])
        texts.append(f"{mean:.1f} [{low:.1f}, {high:.1f}]")
        numbers[metric] = cells
    return texts, numbers


def _pair(values: tuple[float, float] | None) -> str:
    return "" if values is None else f"{values[0]:.1f} / {values[1]:.1f}"


# --- the sections ----------------------------------------------------------------------------------


class Section:
    """The tables of one section: the records of one kind, N and config; rows for the markdown and the CSV."""

    def __init__(self, key: str, records: Runs) -> None:
        meta = json.loads(key)
        self.kind, self.n_train, self.config = meta["kind"], meta["n_train"], meta["config"]
        self.cells = _by_setting(records)
        self.models = [m for m in MODELS if any(model == m for model, _ in self.cells)]
        self.label = f"{self.kind}-N{self.n_train}-{self.config['epochs']}ep"
        self.csv: list[list[Any]] = []
        self.verdicts: list[str] = []
        self.scope = ""  # what the verdicts are computed over, for their heading

    def seeds_planned(self) -> list[int]:
        return list(self.config["grid"]["seeds"])

    def settings_planned(self) -> list[Setting]:
        grid = self.config["grid"]
        if self.kind == "sweep":
            return [(15, k, f) for k in grid["iterations"] for f in grid["kernel_sizes"]]
        return [tuple(setting) for setting in grid["settings"]]  # type: ignore[misc]

    def done_line(self) -> str:
        grid, planned = self.config["grid"], self.settings_planned()
        total = len(grid["models"]) * len(planned) * len(grid["seeds"])
        done = sum(
            1 for (model, setting), runs in self.cells.items() for r in runs
            if model in grid["models"] and setting in planned and r["cell"]["seed"] in grid["seeds"]
        )  # fmt: skip
        if self.kind == "sweep":
            values = f"K in {{{', '.join(map(str, grid['iterations']))}}} x F in {{{', '.join(map(str, grid['kernel_sizes']))}}}"
        else:
            values = "(size, K, F) in " + ", ".join(f"({', '.join(map(str, s))})" for s in planned)
        seeds = ", ".join(map(str, grid["seeds"]))
        shape = f"{len(grid['models'])} models x {len(planned)} settings ({values}) x seeds {{{seeds}}}"
        legend = "a cell not run yet shows `…`, one with fewer seeds than the grid's `*`"
        return f"**Cells done: {done} of {total}** ({shape}); {legend}."

    def csv_row(self, table: str, model: str, setting: Setting, seeds: int, metric: str, cells: list[Any], thesis: Any) -> None:
        self.csv.append([self.label, table, model, *setting, seeds, metric, *cells, "" if thesis is None else thesis])

    # Table 3.2 -----------------------------------------------------------------------------------
    def table_3_2(self) -> list[str]:
        grid = self.config["grid"]
        ks, fs, n_seeds = grid["iterations"], grid["kernel_sizes"], len(grid["seeds"])
        thesis_fs = [f for f in fs if f in THESIS_F]
        rows = []
        for model in self.models:
            for k in ks:
                row = [model, str(k)]
                for f in fs:
                    runs = self.cells.get((model, (15, k, f)))
                    if runs is None:
                        row.append("…")
                        continue
                    mean = _mean(runs)
                    row.append(f"{mean:.1f}" + (" *" if len(runs) < n_seeds else ""))
                    thesis = THESIS_TABLE_3_2[model].get(k)
                    value = thesis[THESIS_F.index(f)] if thesis is not None and f in THESIS_F else None
                    self.csv_row("3.2", model, (15, k, f), len(runs), "test_percent_optimal", [number(mean), "", ""], value)
                for f in thesis_fs:
                    thesis = THESIS_TABLE_3_2[model].get(k)
                    row.append("" if thesis is None else f"{thesis[THESIS_F.index(f)]:.1f}")
                rows.append(row)
        header = ["model", "K", *[f"F = {f}" for f in fs], *[f"thesis F = {f}" for f in thesis_fs]]
        return [
            "### Table 3.2: test %Opt by iteration count K and kernel size F",
            "",
            "Mean over the seeds done. Thesis: Table 3.2's NEWS %Opt at the same (K, F) (N = 25k, 30 epochs); "
            "its sweep also has K = 20, 30 and F = 9, 11.",
            "",
            *markdown_table(header, rows, "lr" + "r" * (len(fs) + len(thesis_fs))),
            "",
        ]

    # Tables 3.1 and 3.3 ----------------------------------------------------------------------------
    def best_table(self, table: str) -> list[str]:
        """Table 3.1 (best K per F) or 3.3 (best F per K)."""
        grid = self.config["grid"]
        by_f = table == "3.1"
        fixed_values, name, other = (grid["kernel_sizes"], "F", "K") if by_f else (grid["iterations"], "K", "F")
        thesis_table = THESIS_TABLE_3_1 if by_f else THESIS_TABLE_3_3
        rows = []
        for model in self.models:
            for value in fixed_values:
                settings = [(15, k, f) for k in grid["iterations"] for f in grid["kernel_sizes"] if (f if by_f else k) == value]
                best = _best(self.cells, model, settings)
                if best is None:
                    continue
                runs = self.cells[(model, best)]
                texts, numbers = _scores(runs)
                thesis = thesis_table[model].get(value)
                rows.append([model, str(value), str(best[1] if by_f else best[2]), str(len(runs)), *texts, _pair(thesis)])
                for index, metric in enumerate(("percent_optimal", "percent_success")):
                    self.csv_row(table, model, best, len(runs), f"test_{metric}", numbers[metric], thesis and thesis[index])
        title = "best K per kernel size F" if by_f else "best F per iteration count K"
        header = [
            "model",
            name,
            f"best {other}",
            "seeds",
            "test %Opt [95% CI]",
            "test %Suc [95% CI]",
            f"thesis %Opt / %Suc (best {other} of its sweep)",
        ]
        return [f"### Table {table}: {title}", "", *markdown_table(header, rows, "lrrrrrr"), ""]

    # Table 3.5 -------------------------------------------------------------------------------------
    def table_3_5(self) -> list[str]:
        grid = self.config["grid"]
        rows = []
        for model in self.models:
            for k in grid["iterations"]:
                best = _best(self.cells, model, [(15, k, f) for f in grid["kernel_sizes"]])
                if best is None:
                    continue
                runs = self.cells[(model, best)]
                final = [_validation_curve(r)[-1] for r in runs]
                test = [_test(r) for r in runs]
                thesis = THESIS_TABLE_3_5[model].get(k)
                rows.append(
                    [
                        model,
                        str(k),
                        str(best[2]),
                        str(len(runs)),
                        f"{np.mean(final):.1f}",
                        f"{np.std(final):.1f}",
                        f"{np.mean(test):.1f}",
                        f"{np.std(test):.1f}",
                        "" if thesis is None else f"{thesis[0]} ± {thesis[1]}",
                        "" if thesis is None else f"{thesis[2]} ± {thesis[3]}",
                    ]
                )
                for metric, values in (("final_validation_percent_optimal", final), ("test_percent_optimal", test)):
                    for statistic, value in (("mean", float(np.mean(values))), ("std", float(np.std(values)))):
                        self.csv_row("3.5", model, best, len(runs), f"{metric}_{statistic}", [number(value), "", ""], None)
        header = [
            "model",
            "K",
            "best F",
            "seeds",
            "last-epoch val. %Opt mean",
            "std",
            "test %Opt mean",
            "std",
            "thesis train mean ± std",
            "thesis val. mean ± std",
        ]
        return [
            "### Table 3.5: mean and standard deviation over seeds",
            "",
            "At the best F for each K; std is the population std over the seeds done (one seed: 0). Training-set "
            "%Opt is not recorded here (the thesis's train columns have no counterpart). Thesis: NEWS, N = 100k, 3 runs, "
            "after 30 epochs.",
            "",
            *markdown_table(header, rows, "lrrrrrrrrr"),
            "",
        ]

    # Table 3.6 -------------------------------------------------------------------------------------
    def table_3_6(self) -> list[str]:
        """Epochs to each validation %Opt level at each model's best setting."""
        rows = []
        limit = self.config["epochs"] + 1
        for model in self.models:
            best = _best(self.cells, model, self.settings_planned())
            if best is None:
                continue
            runs = self.cells[(model, best)]
            per_seed, means = self._first_epochs(runs)
            cells = []
            for index, mean in enumerate(means):
                cells.append(" / ".join(NEVER if epochs[index] is None else str(epochs[index]) for epochs in per_seed))
                self.csv_row("3.6", model, best, len(runs), f"epochs_to_{THRESHOLDS[index]}", [number(mean), "", ""], None)
            thesis = " / ".join(NEVER if value is None else str(value) for value in THESIS_TABLE_3_6[model])
            rows.append([model, f"K = {best[1]}, F = {best[2]}", str(len(runs)), *cells, thesis])
        header = ["model", "best setting", "seeds", *[f"{level}%" for level in THRESHOLDS], "thesis 50 / 75 / 90 / 95"]
        return [
            f"### Table 3.6: epochs to reach 50 / 75 / 90 / 95% validation %Opt (within {limit - 1} epochs)",
            "",
            "One number per seed (`never`: not reached), at each model's best setting of the sweep. Thesis: NEWS, best (K, F).",
            "",
            *markdown_table(header, rows, "llrrrrrr"),
            "",
        ]

    # Fig. 3.2 --------------------------------------------------------------------------------------
    def figure_3_2(self) -> tuple[list[str], dict[str, list[float]], dict[str, list[float]]]:
        """Top-n average test %Opt over the settings both models have run; ours and the thesis's at the same settings."""
        common = [s for s in self.settings_planned() if all((m, s) in self.cells for m in MODELS)]
        if not common or len(self.models) < 2:
            return [], {}, {}
        ours = {m: top_n_averages({s: _mean(self.cells[(m, s)]) for s in common}) for m in MODELS}
        in_thesis = all(k in THESIS_TABLE_3_2["VIN"] and f in THESIS_F for _, k, f in common)
        thesis = (
            {m: top_n_averages({s: THESIS_TABLE_3_2[m][s[1]][THESIS_F.index(s[2])] for s in common}) for m in MODELS}
            if in_thesis
            else {}
        )
        rows = []
        for n in range(len(common)):
            row = [str(n + 1), *[f"{ours[m][n]:.1f}" for m in MODELS], *[f"{thesis[m][n]:.1f}" for m in thesis]]
            rows.append(row)
            for m in MODELS:
                metric = f"top_{n + 1}_average_test_percent_optimal"
                value = thesis[m][n] if thesis else None
                self.csv.append([self.label, "fig3.2", m, 15, "", "", "", metric, number(ours[m][n]), "", "", value or ""])
        header = ["top n", "VIN", "GPPN", *([f"thesis {m}" for m in MODELS] if thesis else [])]
        lines = [
            "### Fig. 3.2: average test %Opt of the top-n settings (K, F)",
            "",
            f"Over the {len(common)} settings both models have run, ranked by mean test %Opt. Thesis: the same average "
            "over the same settings of its Table 3.2 (its figure ranks all 25).",
            "",
            f"![top-n average test %Opt]({TABLE}.png)",
            "",
            *markdown_table(header, rows, "r" * len(header)),
            "",
        ]
        return lines, ours, thesis

    def sweep_verdicts(self, ours: dict[str, list[float]]) -> list[str]:
        """The verdicts, each over the settings both models have run (a fair comparison while the grid fills)."""
        shared = [s for s in self.settings_planned() if all((m, s) in self.cells for m in MODELS)]
        if not shared:
            return ["Not judged yet: no setting has runs of both models."]
        self.scope = f" (over the {len(shared)} settings (K, F) both models have run)"
        lines = []
        bests = {m: _best(self.cells, m, shared) for m in MODELS}
        vin_best, gppn_best = (self.cells[(m, bests[m])] for m in ("VIN", "GPPN"))  # type: ignore[index]
        lines.append(better_verdict("GPPN >= VIN test %Opt, each at its best (K, F)", _mean(gppn_best), _mean(vin_best)))
        grid = self.config["grid"]
        for name, values, pick in (("F", grid["kernel_sizes"], 2), ("K", grid["iterations"], 1)):
            wins, total = 0, 0
            for value in values:
                subset = [s for s in shared if s[pick] == value]
                best = {m: _best(self.cells, m, subset) for m in MODELS}
                if None in best.values():
                    continue
                total += 1
                wins += _mean(self.cells[("GPPN", best["GPPN"])]) >= _mean(self.cells[("VIN", best["VIN"])])  # type: ignore[index]
            other = "K" if name == "F" else "F"
            table = "3.1" if name == "F" else "3.3"
            lines.append(
                f"GPPN >= VIN test %Opt at every {name} (each model's best {other}, Table {table}): "
                f"{wins} of {total}, {held(wins == total > 0)}."
            )
        if len(shared) >= 2:
            lines += robustness_verdicts(ours)
        else:
            lines.append("Fig. 3.2, hyperparameter robustness: not judged yet (one setting has runs of both models).")
        common = [s for s in self.settings_planned() if all(len(self.cells.get((m, s), [])) >= 2 for m in MODELS)]
        if common:
            stds = {m: [float(np.std([_test(r) for r in self.cells[(m, s)]])) for s in common] for m in MODELS}
            lines.append(variance_verdict(stds))
        else:
            lines.append("GPPN lower seed variance: not judged yet (no setting has two seeds of both models).")
        limit = self.config["epochs"] + 1
        speed = {m: self._first_epochs(self.cells[(m, bests[m])])[1] for m in MODELS}  # type: ignore[index]
        lines.append(speed_verdict(speed, limit))
        areas = {m: float(np.mean([np.mean(_validation_curve(r)) for r in self.cells[(m, bests[m])]])) for m in MODELS}  # type: ignore[index]
        lines.append(curve_area_verdict(areas, limit - 1))
        return lines

    def _first_epochs(self, runs: Runs) -> tuple[list[list[int | None]], list[float]]:
        """Per seed, the first epoch at each of :data:`THRESHOLDS`; and their means, a level never reached counting epochs + 1."""
        limit = int(self.config["epochs"]) + 1
        per_seed = [first_epochs(_validation_curve(r)) for r in runs]
        counted = [[limit if epoch is None else epoch for epoch in epochs] for epochs in per_seed]
        means = [float(np.mean(column)) for column in zip(*counted, strict=True)]
        return per_seed, means

    # Table 3.7 -------------------------------------------------------------------------------------
    def table_3_7(self) -> list[str]:
        rows, results = [], {}
        for size in sorted({s[0] for s in self.settings_planned()}):
            for model in self.models:
                best = _best(self.cells, model, [s for s in self.settings_planned() if s[0] == size])
                if best is None:
                    continue
                runs = self.cells[(model, best)]
                texts, numbers = _scores(runs)
                thesis = THESIS_TABLE_3_7.get(size, {}).get(model)
                rows.append([f"{size}x{size}", model, str(best[1]), str(best[2]), str(len(runs)), *texts, _pair(thesis)])
                results[(size, model)] = _mean(runs)
                for index, metric in enumerate(("percent_optimal", "percent_success")):
                    self.csv_row("3.7", model, best, len(runs), f"test_{metric}", numbers[metric], thesis and thesis[index])
        header = ["maze", "model", "K", "F", "seeds", "test %Opt [95% CI]", "test %Suc [95% CI]", "thesis %Opt / %Suc"]
        for size in sorted({size for size, _ in results}):
            if (size, "GPPN") in results and (size, "VIN") in results:
                claim = f"Table 3.7, GPPN >= VIN test %Opt on {size}x{size} mazes"
                self.verdicts.append(better_verdict(claim, results[(size, "GPPN")], results[(size, "VIN")]))
        return [
            "### Table 3.7: test scores by maze size",
            "",
            "K grows with the maze (the thesis sweeps K in {14, 28, 56} on 28x28, for 100 epochs); thesis: NEWS, N = 25k, "
            "each model's best setting.",
            "",
            *markdown_table(header, rows, "llrrrrrr"),
            "",
        ]

    def config_line(self) -> str:
        c = self.config
        what = "(K, F) sweep on 15x15" if self.kind == "sweep" else "Maze size: 15x15 vs 28x28 on"
        return (
            f"## {what} {c['kernel']} mazes ({c['generator']}): N = {self.n_train:,}, {c['epochs']} epochs, batch "
            f"{c['batch_size']}, RMSprop lr {c['lr']}, clip {c['clip_grad']:g}; {c['n_validation']} validation and "
            f"{c['n_test']} test mazes"
        )

    def build(self) -> tuple[list[str], list[str], dict[str, list[float]], dict[str, list[float]]]:
        """The section's markdown, its verdict lines, and the Fig. 3.2 curves (ours, the thesis's) for the plot."""
        lines = [self.config_line(), "", self.done_line(), ""]
        if self.kind == "size":
            lines += self.table_3_7()
            return lines, self.verdicts or ["Not judged yet: no maze size has runs of both models."], {}, {}
        lines += self.table_3_2() + self.best_table("3.1") + self.best_table("3.3") + self.table_3_5()
        figure_lines, ours, thesis = self.figure_3_2()
        lines += self.table_3_6() + figure_lines
        return lines, self.sweep_verdicts(ours), ours, thesis


def _plot(path: Path, ours: dict[str, list[float]], thesis: dict[str, list[float]], title: str) -> None:
    """Fig. 3.2: top-n average test %Opt against n, ours solid, the thesis's at the same settings dashed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import MaxNLocator

    figure, axis = plt.subplots(figsize=(6, 4))
    for model, color in zip(MODELS, ("tab:blue", "tab:orange"), strict=True):
        n = np.arange(1, len(ours[model]) + 1)
        axis.plot(n, ours[model], color=color, marker="o", label=f"{model} (ours)")
        if thesis:
            axis.plot(n, thesis[model], color=color, linestyle="--", label=f"{model} (thesis, same settings)")
    axis.xaxis.set_major_locator(MaxNLocator(integer=True))
    axis.set_xlabel("top n settings (K, F)")
    axis.set_ylabel("average test %Opt")
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=8)
    figure.tight_layout()
    # No software version in the metadata: the same raw runs give the same bytes.
    figure.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(figure)


def _header(runs: Runs) -> list[str]:
    return [
        "# Differentiable planning: VIN vs GPPN over (K, F) and maze size (thesis Tables 3.1-3.3, 3.5-3.7, Fig. 3.2)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- **Reduced setting**: a smaller (K, F) grid than the thesis's K in {5, 10, 15, 20, 30} x F in {3, 5, 7, 9, 11}, "
        "hundreds of training mazes instead of 25k, fewer epochs than its 30 (100 on 28x28), fewer seeds and "
        "validation and test mazes than its 3 and 5k, NEWS mazes only; each section's heading and cells-done line "
        "give its exact setting.",
        "- Test %Opt and %Suc (percent of the states that can reach the goal whose greedy path is optimal / reaches "
        "the goal, averaged over test mazes) of the weights with the best validation %Opt; a model's best setting is "
        "the one of highest mean validation %Opt (the thesis does not say how it picked its bests). Intervals: mean "
        f"over seeds with a 95% bootstrap interval of the mean ({bootstrap_text()}).",
        "- Thesis columns: its NEWS numbers, at 25k/5k/5k mazes and 30 epochs unless a table says otherwise.",
        "- Table 3.8 (planning from first-person 3D ViZDoom images) has its analogue in "
        "[`planning_first_person.md`](planning_first_person.md): the suite's ray caster renders the 4 x m x m "
        "first-person views in place of ViZDoom, at a reduced budget (not 100 epochs on 10k mazes).",
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread each.",
        f"- Versions: {versions_text(runs)}.",
        budgets_line(TABLE),
        "",
    ]


def build_planning_sweep(raw: Path, out: Path) -> list[Path]:
    """``planning_sweep.md``, ``.csv`` and ``.png`` from ``raw/planning_sweep/*.jsonl``.

    Sections: the sweeps, then the maze-size runs, each the most epochs first; the verdicts of every
    section at the end (the part the README shows). The plot is the first sweep section's Fig. 3.2.
    """
    runs = [record for _, record in load_table(raw, TABLE)]
    grouped: dict[str, Runs] = defaultdict(list)
    for record in runs:
        grouped[_section_key(record)].append(record)

    def order(key: str) -> tuple[int, int, int]:
        meta = json.loads(key)
        return (meta["kind"] != "sweep", -meta["config"]["epochs"], -meta["n_train"])

    lines, verdicts, csv_rows = _header(runs), ["## Verdicts at this budget", "", README_EXCERPT, ""], []
    plotted: tuple[dict[str, list[float]], dict[str, list[float]], str] | None = None
    for key in sorted(grouped, key=order):
        section = Section(key, grouped[key])
        body, judged, ours, thesis = section.build()
        lines += body
        csv_rows += section.csv
        verdicts += [f"{section.config_line()[3:]}{section.scope}:", "", *[f"- {line}" for line in judged], ""]
        if plotted is None and ours:
            c = section.config
            title = f"Fig. 3.2: 15x15 {c['kernel']}, N = {section.n_train:,}, {c['epochs']} epochs"
            plotted = (ours, thesis, title)
    written = write_table(out, TABLE, [*lines, *verdicts], CSV_HEADER, csv_rows)
    if plotted is None:
        return written
    png_path = out / f"{TABLE}.png"
    _plot(png_path, *plotted)
    return [*written, png_path]
