"""Table ``distill``: ALD against MemoryPPO-LSTM, -GTrXL and Asymm. AC (thesis Fig. 7.1, 7.3, 7.4, 7.7)."""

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
    generated_line,
    interval_cells,
    load_records,
    load_table,
    machine_text,
    markdown_table,
    number,
    ordered,
    versions_text,
    write_table,
)

TABLE = "distill"
METHODS = ("LSTM", "GTrXL", "Asymm. AC", "ALD", "ALD (DpRL 4)", "ALD (no value distill.)")
#: The share of the last windows whose mean success is a run's final success.
FINAL_SHARE = 0.2
#: Points of the success-against-wall-clock curve (from 0 to the common horizon) for its area.
WALL_POINTS = 200
#: The issue's target for the actor's speed: ALD's actor steps/s within this factor of the LSTM alone.
ACTOR_SPEED_FACTOR = 1.5
#: What the thesis states (its curves have no numbers; §7.2 and §7.5.1 describe them).
THESIS = {
    "LSTM": "slowest to learn in env steps; fastest of the baselines in wall-clock (Fig. 7.1, 7.4)",
    "GTrXL": "~100% success well before the LSTM in env steps, slow in wall-clock; actor SPS over 15x below the LSTM's",
    "Asymm. AC": "between LSTM and ALD; spends most of its time near 0.5 success on 15x15 (Fig. 7.7)",
    "ALD": "close to the GTrXL in env steps, best of all in wall-clock (Fig. 7.4)",
    "ALD (DpRL 4)": "a higher DpRL ratio learns faster per env step (saturating near 10, Fig. 7.3)",
    "ALD (no value distill.)": "slightly below ALD with value distillation (Fig. 7.7 left)",
}

Runs = list[dict[str, Any]]


def _final(run: dict[str, Any]) -> float:
    rates = [rate or 0.0 for rate in run["metrics"]["success"]]
    tail = max(1, round(FINAL_SHARE * len(rates)))
    return float(np.mean(rates[-tail:])) if rates else 0.0


def _steps_curve(runs: Runs) -> tuple[np.ndarray, np.ndarray]:
    """Mean success over seeds per window of env steps (a window without episode counts 0)."""
    length = min(len(r["metrics"]["window_end"]) for r in runs)
    steps = np.asarray(runs[0]["metrics"]["window_end"][:length])
    rates = np.asarray([[rate or 0.0 for rate in r["metrics"]["success"][:length]] for r in runs])
    return steps, rates.mean(axis=0)


def _held_success(run: dict[str, Any], times: np.ndarray) -> np.ndarray:
    """A run's success at each wall-clock time: its last window ended by then (0 before the first; its final after its end)."""
    ends = np.asarray(run["metrics"]["window_seconds"])
    rates = np.asarray([rate or 0.0 for rate in run["metrics"]["success"]])
    index = np.searchsorted(ends, times, side="right") - 1
    return np.where(index >= 0, rates[np.clip(index, 0, None)], 0.0)


def _wall_auc(runs: Runs, horizon: float) -> list[float]:
    """Per run, the mean success over ``[0, horizon]`` seconds of wall-clock (the area under its curve / horizon)."""
    times = np.linspace(0.0, horizon, WALL_POINTS + 1)[1:]
    return [float(_held_success(run, times).mean()) for run in runs]


def _envs(runs: Runs) -> str:
    return ", ".join(sorted({"`" + run["cell"]["env_id"] + "`" for run in runs}))


def _spread(runs: Runs) -> str:
    """The widest spread of run times of one method over its seeds (how much the shared machine's load moved)."""
    seconds: dict[str, list[float]] = defaultdict(list)
    for run in runs:
        seconds[run["cell"]["policy"]].append(run["metrics"]["seconds"])
    method = max(seconds, key=lambda m: max(seconds[m]) / min(seconds[m]))
    low, high = min(seconds[method]), max(seconds[method])
    return f"the runs of {method} took from {low:,.0f} s to {high:,.0f} s, {high / low:.1f}x, for the same work"


def _header(runs: Runs) -> list[str]:
    return [
        "# Actor-Learner Distillation vs its actor and learner alone and Asymm. AC (thesis Fig. 7.1, 7.3, 7.4, 7.7)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        f"- Reduced setting: {_envs(runs)}, budgets as in the section "
        "titles, a 32-unit LSTM and a 2-layer GTrXL with `d_model=64` (the thesis: a 2-layer (9x9) or 4-layer (15x15, "
        "Meta-Fetch) GTrXL with `d_model=256`, 30 actors, V-MPO, millions of env steps, 9x9 and 15x15 I-Maze and "
        "Meta-Fetch). ALD runs on one machine (`backend='local'`: the processes of §7.3 in turn).",
        "- I-Maze's ending: with `imaze_timeout_terminates=True` in a section's settings the episode ends at the horizon "
        "without reward (`terminated`), as the thesis's; the sections without it ran the env's default, a truncation that "
        "PPO and V-trace bootstrap from the value.",
        "- Success: the success rate of the training episodes (stochastic actions, the actor's for ALD) that ended in each "
        f"window; final: the mean of the last {FINAL_SHARE:.0%} of the windows; steps AUC: the mean success over the "
        "windows (the area under the curve against env steps); wall AUC: the mean success over `[0, T]` seconds of "
        "wall-clock, `T` the longest mean run time of the methods of the section, a run holding its last window's "
        "success after it ends (the area under the curve against wall-clock). Means over seeds with 95% bootstrap "
        f"intervals ({bootstrap_text()}).",
        "- Actor steps/s: env steps per second of acting only (the rollouts of MemoryPPO, the actor process of ALD); "
        "learner idle: the share of the run the learner was not learning (MemoryPPO: its rollouts; ALD on one machine: "
        "acting, its runner and the distillation).",
        "- Wall-clock caveat: the runs ran one after the other in one process with one torch thread, on 2 CPU cores shared "
        f"with other jobs whose load changed during the grid ({_spread(runs)}); wall-clock numbers and their ratios carry "
        "that noise.",
        f"- Thesis: {'; '.join(f'{name}: {text}' for name, text in THESIS.items())}.",
        f"- Machine: {machine_text(runs)}; 1 worker process with one torch thread.",
        f"- Versions: {versions_text(runs)}.",
        budgets_line(TABLE),
        "",
    ]


def _section(env_id: str, budget: int, by_method: dict[str, Runs], csv_rows: list[list[Any]]) -> list[str]:
    methods = ordered(by_method, METHODS)
    horizon = max(float(np.mean([r["metrics"]["seconds"] for r in by_method[m]])) for m in methods)
    rows, values = [], {}
    for method in methods:
        runs = by_method[method]
        final, final_cells = interval_cells([_final(r) for r in runs])
        steps_auc, steps_cells = interval_cells([float(np.mean([x or 0.0 for x in r["metrics"]["success"]])) for r in runs])
        wall_auc, wall_cells = interval_cells(_wall_auc(runs, horizon))
        seconds = float(np.mean([r["metrics"]["seconds"] for r in runs]))
        actor_sps = float(np.mean([r["metrics"]["actor_steps_per_second"] for r in runs]))
        idle = float(np.mean([r["metrics"]["learner_idle_fraction"] for r in runs]))
        values[method] = {"wall_auc": wall_auc[0], "actor_sps": actor_sps, "steps_auc": steps_auc}
        rows.append(
            [
                method,
                str(len(runs)),
                f"{final[0]:.3f} [{final[1]:.3f}, {final[2]:.3f}]",
                f"{steps_auc[0]:.3f} [{steps_auc[1]:.3f}, {steps_auc[2]:.3f}]",
                f"{wall_auc[0]:.3f} [{wall_auc[1]:.3f}, {wall_auc[2]:.3f}]",
                f"{seconds:,.0f}",
                f"{actor_sps:,.0f}",
                f"{idle:.2f}",
                THESIS.get(method, ""),
            ]
        )
        csv_rows.append(
            [
                env_id,
                budget,
                method,
                len(runs),
                *final_cells,
                *steps_cells,
                *wall_cells,
                number(horizon),
                number(seconds),
                number(actor_sps),
                number(idle),
            ]
        )
    lines = [f"### `{env_id}`, {budget:,} env steps per run, wall AUC over T = {horizon:,.0f} s", ""]
    header = ["method", "seeds", "final success", "steps AUC", "wall AUC", "run s", "actor steps/s", "learner idle", "thesis"]
    lines += markdown_table(header, rows, "lrrrrrrrl")
    lines += ["", *_verdicts(by_method, values), *ablation_verdicts(values), ""]
    return lines


#: The thesis's direction of each ablation against ALD (DpRL 1, value distillation on), in steps AUC:
#: +1 the ablation learns faster per env step, -1 slower.
ABLATIONS = {
    "ALD (DpRL 4)": (+1, "a higher DpRL ratio learns faster per env step (Fig. 7.3)"),
    "ALD (no value distill.)": (-1, "without value distillation ALD learns slower (Fig. 7.7 left)"),
}


def ablation_verdicts(values: dict[str, dict[str, Any]]) -> list[str]:
    """Per ablation with runs here: the thesis's direction against ALD, held or not, and whether the intervals separate.

    :param values: per method, ``steps_auc`` as ``(mean, low, high)``.
    """
    lines = []
    for method, (sign, claim) in ABLATIONS.items():
        if method not in values or "ALD" not in values:
            continue
        (mean, low, high), (ald, ald_low, ald_high) = values[method]["steps_auc"], values["ALD"]["steps_auc"]
        held = sign * (mean - ald) > 0
        separated = low > ald_high or high < ald_low
        strength = "intervals separated" if separated else "intervals overlap: not decided by these seeds"
        lines.append(
            f"- Ablation, thesis: {claim}: steps AUC {mean:.3f} [{low:.3f}, {high:.3f}] vs ALD's {ald:.3f} "
            f"[{ald_low:.3f}, {ald_high:.3f}], **{'held' if held else 'not held'}** ({strength})."
        )
    return lines


def _verdicts(by_method: dict[str, Runs], values: dict[str, dict[str, float]]) -> list[str]:
    """The issue's three targets, each met or not (or not judged where a method is missing)."""
    needed = {"ALD", "LSTM", "GTrXL"}
    if not needed <= set(by_method):
        missing = sorted(needed - set(by_method))
        command = f"python benchmarks/distill.py --methods {' '.join(repr(m) if ' ' in m else m for m in missing)}"
        line = f"Targets not judged: no runs of {', '.join(missing)} here (`{command}` runs them)."
        if "ALD" in missing:
            line += (
                " ALD's runs from before its learner's V-trace ran along whole trajectories (it was cut at every"
                " `seq_len` chunk, a bug fixed on 2026-12-23) were taken out of the raw records."
            )
        return [line]
    ald, lstm, gtrxl = (values[m] for m in ("ALD", "LSTM", "GTrXL"))
    wall_met = ald["wall_auc"] > lstm["wall_auc"] and ald["wall_auc"] > gtrxl["wall_auc"]
    _, ald_curve = _steps_curve(by_method["ALD"])
    _, lstm_curve = _steps_curve(by_method["LSTM"])
    _, gtrxl_curve = _steps_curve(by_method["GTrXL"])
    n = min(len(ald_curve), len(lstm_curve), len(gtrxl_curve))
    to_gtrxl = float(np.abs(ald_curve[:n] - gtrxl_curve[:n]).mean())
    to_lstm = float(np.abs(ald_curve[:n] - lstm_curve[:n]).mean())
    speed = ald["actor_sps"] / lstm["actor_sps"]
    verdict = lambda met: "**met**" if met else "**NOT MET**"  # noqa: E731
    return [
        f"- Target: ALD's success against wall-clock above both MemoryPPO-LSTM's and -GTrXL's: wall AUC "
        f"{ald['wall_auc']:.3f} vs {lstm['wall_auc']:.3f} and {gtrxl['wall_auc']:.3f}, {verdict(wall_met)}.",
        f"- Target: ALD's curve against env steps closer to the GTrXL's than to the LSTM's: mean distance of the mean "
        f"curves {to_gtrxl:.3f} to the GTrXL's, {to_lstm:.3f} to the LSTM's, {verdict(to_gtrxl < to_lstm)}.",
        f"- Target: ALD's actor steps/s within {ACTOR_SPEED_FACTOR}x of the LSTM alone, from the runs above (each at its "
        f"own moment of the machine's load; the back-to-back timing below is the fairer one): {speed:.2f}x the LSTM's, "
        f"{verdict(speed >= 1 / ACTOR_SPEED_FACTOR)}.",
    ]


def _acting_section(records: Runs, csv_rows: list[list[Any]]) -> list[str]:
    """Acting speed per model, timed back to back in one process, and its ratio to the LSTM's within each round."""
    lines = [
        "### Acting speed, models timed back to back (the table under Fig. 7.1)",
        "",
        "Env steps per second of acting only, one rollout of `n_envs x n_steps` steps per model per round, the models "
        "in turn in one process (`python benchmarks/distill.py --acting N`); ratios to the LSTM within each round.",
        "",
    ]
    thesis = {"GTrXL": "over 15x slower than the LSTM (4-layer GTrXL, §7.2)", "ALD actor": "the LSTM's speed (§7.2)"}
    for record in records:
        rounds = record["metrics"]["rounds"]
        rows = []
        for name in ordered(rounds[0], ("LSTM", "GTrXL", "Asymm. AC", "ALD actor")):
            (speed, low, high), speed_cells = interval_cells([r[name] for r in rounds])
            (ratio, r_low, r_high), ratio_cells = interval_cells([r[name] / r["LSTM"] for r in rounds])
            rows.append(
                [
                    name,
                    str(len(rounds)),
                    f"{speed:,.0f} [{low:,.0f}, {high:,.0f}]",
                    f"{ratio:.2f} [{r_low:.2f}, {r_high:.2f}]",
                    thesis.get(name, ""),
                ]
            )
            csv_rows.append(
                [record["env_id"], "acting", name, len(rounds), *speed_cells, *ratio_cells, "", "", "", "", "", "", ""]
            )
        lines += [f"#### `{record['env_id']}`", ""]
        lines += markdown_table(["model", "rounds", "acting steps/s", "/ LSTM", "thesis"], rows, "lrrrl")
        ald = float(np.mean([r["ALD actor"] / r["LSTM"] for r in rounds]))
        met = "**met**" if ald >= 1 / ACTOR_SPEED_FACTOR else "**NOT MET**"
        lines += [
            "",
            f"- Target: ALD's actor steps/s within {ACTOR_SPEED_FACTOR}x of the LSTM alone (back to back): {ald:.2f}x, {met}.",
            "",
        ]
    return lines


def _plot(path: Path, by_env: dict[str, dict[str, Runs]]) -> None:
    """Per env: mean success against env steps and against wall-clock, per method."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    envs = list(by_env)
    figure, axes = plt.subplots(len(envs), 2, figsize=(12, 4 * len(envs)), squeeze=False)
    for row, env_id in zip(axes, envs, strict=True):
        by_method = by_env[env_id]
        horizon = max(float(np.mean([r["metrics"]["seconds"] for r in runs])) for runs in by_method.values())
        times = np.linspace(0.0, horizon, WALL_POINTS + 1)[1:]
        for method in ordered(by_method, METHODS):
            runs = by_method[method]
            steps, curve = _steps_curve(runs)
            (line,) = row[0].plot(steps, curve, label=f"{method} ({len(runs)} seeds)", linewidth=2)
            held = np.mean([_held_success(run, times) for run in runs], axis=0)
            row[1].plot(times, held, color=line.get_color(), label=method, linewidth=2)
        for axis, label in zip(row, ("env steps", "wall-clock seconds (shared CPU)"), strict=True):
            axis.set_title(env_id)
            axis.set_xlabel(label)
            axis.set_ylabel("success rate of training episodes")
            axis.set_ylim(-0.02, 1.02)
            axis.legend(fontsize=8, loc="upper left")
    figure.tight_layout()
    figure.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(figure)


def build_distill(raw: Path, out: Path) -> list[Path]:
    """``distill.md``, ``.csv`` and ``.png`` from ``raw/distill/*.jsonl``: one section per config, env and budget.

    :return: the files written.
    """
    runs = [record for _, record in load_table(raw, TABLE, "learning")]
    sections: dict[tuple[str, str, int], dict[str, Runs]] = defaultdict(lambda: defaultdict(list))
    for record in runs:
        cell = record["cell"]
        sections[(json.dumps(record["config"], sort_keys=True), cell["env_id"], cell["budget"])][cell["policy"]].append(record)
    # The largest windows first (the default budget before --quick), then env and budget.
    keys = sorted(sections, key=lambda key: (-json.loads(key[0])["window"], key[1], -key[2]))
    lines, csv_rows = [*_header(runs), "## Results by setting", ""], []
    shown: dict[str, dict[str, Runs]] = {}
    for index, (config_key, env_id, budget) in enumerate(keys):
        config = json.loads(config_key)
        settings = ", ".join(f"`{k}={v}`" for k, v in config.items() if k not in ("device",))
        lines += [f"Settings: {settings}.", ""]
        if index == 0:
            lines += [README_EXCERPT, ""]
        lines += _section(env_id, budget, sections[(config_key, env_id, budget)], csv_rows)
        if config_key == keys[0][0]:
            shown.setdefault(env_id, sections[(config_key, env_id, budget)])
    lines += [f"![success against env steps and wall-clock]({TABLE}.png)", ""]
    acting = [record for _, record in load_records(raw / TABLE) if record.get("kind") == "acting"]
    lines += _acting_section(acting, csv_rows) if acting else []
    header = ["env_id", "budget", "method", "seeds", "final", "final_low", "final_high", "steps_auc", "steps_auc_low"]
    header += [
        "steps_auc_high",
        "wall_auc",
        "wall_auc_low",
        "wall_auc_high",
        "wall_horizon_s",
        "run_s",
        "actor_sps",
        "learner_idle",
    ]
    written = write_table(out, TABLE, lines, header, csv_rows)
    png_path = out / f"{TABLE}.png"
    _plot(png_path, shown)
    return [*written, png_path]
