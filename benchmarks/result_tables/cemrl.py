"""Table ``cemrl``: CEMRL vs RL² and ERL² on 10-Monty-Hall, and the ablations (thesis Tables 5.1-5.2)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from result_tables import (
    README_EXCERPT,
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
#: Updates per point of the learning curve (the "updates until" columns read the seed-mean curve).
WINDOW = 25
#: The share of the last updates whose mean is the final performance.
FINAL_SHARE = 0.1
CSV_HEADER = ["config", "model", "seeds", "updates", "metric", "mean", "ci_low", "ci_high", "thesis"]


def _final(values: list[float]) -> float:
    count = max(1, round(len(values) * FINAL_SHARE))
    return float(np.nanmean(values[-count:]))


def _windows(values: list[float]) -> np.ndarray:
    length = len(values) // WINDOW * WINDOW
    return np.nanmean(np.asarray(values[:length], dtype=float).reshape(-1, WINDOW), axis=1)


def _updates_until(runs: list[dict[str, Any]]) -> list[str]:
    """Per threshold, the end of the first window where the seed-mean success reaches it ("-": never)."""
    length = min(len(r["metrics"]["success"]) for r in runs)
    curve = np.mean([_windows(r["metrics"]["success"][:length]) for r in runs], axis=0)
    cells = []
    for threshold in THRESHOLDS:
        hit = np.flatnonzero(curve >= threshold - 1e-9)
        cells.append(f"{(hit[0] + 1) * WINDOW:,}" if hit.size else "-")
    return cells


def _plot(path: Path, by_model: dict[str, list[dict[str, Any]]]) -> None:
    """Fig. 5.5's two panels: exploit success and unique goals explored, per update window, seed mean."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name in ordered(by_model, MODELS):
        runs = by_model[name]
        length = min(len(r["metrics"]["success"]) for r in runs)
        for axis, key in zip(axes, ("success", "goals"), strict=True):
            curve = np.mean([_windows(r["metrics"][key][:length]) for r in runs], axis=0)
            axis.plot((np.arange(len(curve)) + 1) * WINDOW, curve, label=f"{name} ({len(runs)} seeds)")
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
    lines = [
        "# CEMRL vs RL² and ERL² on 10-Monty-Hall (thesis Tables 5.1-5.2, Fig. 5.5)",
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
            lines += [f"![learning curves]({TABLE}.png)", ""]
        first = False
    return [*write_table(out, TABLE, lines, CSV_HEADER, csv_rows), out / f"{TABLE}.png"]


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
            f"has {_scheme_best('max')[1]:.0f}% exploit success; see above)."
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
    return lines
