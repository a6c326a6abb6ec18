"""Table ``numpad``: GTrXL (GRU) against the LSTM on Numpad, with the random and oracle references (thesis Fig. 6.9)."""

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

TABLE = "numpad"
MEMORIES = ("LSTM", "GTrXL (GRU)")
REFERENCES = ("Random", "Oracle")
#: The thesis's training budget per pad size (Fig. 6.9's caption), in env steps.
THESIS_BUDGETS = {2: 150_000_000, 3: 1_000_000_000, 4: 2_000_000_000}
#: Fig. 6.9 (left) of the thesis, final return per pad size: a figure without numbers, so its words.
THESIS_FIG_6_9 = {
    "LSTM": "bad on every pad size (2, 3, 4)",
    "GTrXL (GRU)": "much better than the LSTM",
}
#: A run's final training return: the mean over its last training episodes, as Fig. 6.9's "last 200 episodes".
FINAL_EPISODES = 200
#: Seeds of each memory before the target is judged.
VERDICT_MIN_SEEDS = 3
TARGET = "Target: GTrXL (GRU) above the LSTM in test-split return with separated intervals"
CSV_HEADER = [
    "size",
    "sequence_length",
    "budget",
    "agent",
    "seeds",
    "final_train_return",
    "final_train_low",
    "final_train_high",
    "test_return",
    "test_low",
    "test_high",
    "test_sequences",
    "fps",
]

Interval = tuple[float, float, float]


def split_text(size: int, sequence_length: int | None) -> str:
    """How the env splits the sequences of a pad (its default ``test_fraction``): counts, and first pads per split."""
    from sb3_memory.envs.numpad import Numpad, split_sequences

    length = sequence_length or size * size
    fraction = Numpad(size=size, sequence_length=length).test_fraction
    if size > 3:
        return f"Sequences: random walks, held out for the test split by a hash (`test_fraction={fraction:g}`)."
    counts = {}
    for split in ("train", "test"):
        sequences = split_sequences(size, length, fraction, split)
        first = np.bincount([sequence[0] for sequence in sequences], minlength=size * size)
        counts[split] = (len(sequences), " ".join(str(int(n)) for n in first))
    return (
        f"Sequences: {counts['train'][0]} for training, {counts['test'][0]} held out for the test split "
        f"(`test_fraction={fraction:g}`); how many start at pad 0, 1, ...: training {counts['train'][1]}, "
        f"test {counts['test'][1]}."
    )


def final_return(mean_return: list[float | None], episodes: list[int], last: int = FINAL_EPISODES) -> float | None:
    """The mean return of a run's last ``last`` training episodes, at the resolution of its windows.

    Windows are taken from the end until they hold at least ``last`` episodes (all of them if the run
    has fewer); each window counts with its number of episodes. None: no episode ended.
    """
    if len(mean_return) != len(episodes):
        raise ValueError(f"a curve pairs each window's return with its episodes: {len(mean_return)} != {len(episodes)}")
    total = count = 0.0
    for value, n in zip(reversed(mean_return), reversed(episodes), strict=True):
        if value is None or n == 0:
            continue
        total, count = total + value * n, count + n
        if count >= last:
            break
    return total / count if count else None


def mean_test_return(record: dict[str, Any]) -> float:
    """A run's mean return over its test-split episodes."""
    return float(np.mean(record["metrics"]["test"]["return"]))


def verdict(tests: dict[str, list[float]]) -> str:
    """The target line from the per-seed test-split returns of each memory (:data:`VERDICT_MIN_SEEDS` seeds of each).

    Met when the lower end of GTrXL (GRU)'s 95% interval lies above the upper end of the LSTM's.
    """
    seeds = {name: len(tests.get(name, [])) for name in MEMORIES}
    if min(seeds.values()) < VERDICT_MIN_SEEDS:
        counts = ", ".join(f"{name} {n}" for name, n in seeds.items())
        return f"{TARGET}: not judged (fewer than {VERDICT_MIN_SEEDS} seeds: {counts})."
    (lstm, _, lstm_high), _ = interval_cells(tests["LSTM"])
    (gtrxl, gtrxl_low, _), _ = interval_cells(tests["GTrXL (GRU)"])
    met = gtrxl_low > lstm_high
    return (
        f"{TARGET}: **{'met' if met else 'NOT MET'}** (GTrXL (GRU) {gtrxl:.2f}, lower end {gtrxl_low:.2f}; "
        f"LSTM {lstm:.2f}, upper end {lstm_high:.2f})."
    )


def _pad_text(env_kwargs: dict[str, Any]) -> str:
    size, length = env_kwargs["size"], env_kwargs["sequence_length"]
    full = size * size
    return f"{size}x{size} pad, sequences of {full if length is None else length} pads" + (
        " (the full N^2, as the thesis's)" if length in (None, full) else f" (reduced from the thesis's {full})"
    )


def _interval_text(values: Interval) -> str:
    return f"{values[0]:.2f} [{values[1]:.2f}, {values[2]:.2f}]"


Section = dict[str, list[dict[str, Any]]]


def _sections(runs: list[dict[str, Any]]) -> list[tuple[dict[str, Any], int, Section]]:
    """``(config, budget, agent -> runs)`` per config and memory budget; the references join every budget of their config.

    Largest window first (``--full``, then the default, then ``--quick``), then the largest budget.
    """
    by_config: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for record in runs:
        by_config[json.dumps(record["config"], sort_keys=True)].append(record)
    sections = []
    for key, records in by_config.items():
        references = [r for r in records if r["cell"]["policy"] in REFERENCES]
        budgets = sorted({r["cell"]["budget"] for r in records if r["cell"]["policy"] not in REFERENCES}) or [0]
        for budget in budgets:
            section: Section = defaultdict(list)
            for record in [*references, *(r for r in records if r["cell"]["budget"] == budget and r not in references)]:
                section[record["cell"]["policy"]].append(record)
            sections.append((json.loads(key), budget, section))
    return sorted(sections, key=lambda s: (-s[0]["window"], -s[1]))


def _returns_text(section: Section) -> str:
    """Each memory's mean test-split return in a section, and as a multiple of Random's (the header's account of the probes)."""
    random = float(np.mean([mean_test_return(r) for r in section["Random"]])) if "Random" in section else None
    parts = []
    for name in ordered((n for n in section if n in MEMORIES), MEMORIES):
        value = float(np.mean([mean_test_return(r) for r in section[name]]))
        parts.append(f"{name} {value:.2f}" + (f" ({value / random:.1f} x Random's {random:.2f})" if random else ""))
    return ", ".join(parts)


def _header(runs: list[dict[str, Any]], sections: list[tuple[dict[str, Any], int, Section]]) -> list[str]:
    """The table's header; the first section is the default run, the others the probes that chose it."""
    _, budget, section = sections[0]
    env_kwargs = next(iter(section.values()))[0]["metrics"]["env_kwargs"]
    minutes = {name: np.mean([r["wall_seconds"] for r in section[name]]) / 60 for name in MEMORIES if name in section}
    timing = ", ".join(f"{name} {value:.0f} min" for name, value in minutes.items())
    estimate = (
        f"; 3 seeds of both memories at these speeds: about {3 * sum(minutes.values()):.0f} minutes of one core"
        if len(minutes) == 2
        else ""
    )
    probes = "; ".join(
        f"{_pad_text(s[2][next(iter(s[2]))][0]['metrics']['env_kwargs'])}, {s[1]:,} steps: {_returns_text(s[2])}"
        for s in sections[1:]
        if s[1] > 0 and s[0]["window"] >= sections[0][0]["window"]
    )
    pad = "the thesis's 3x3 pad" if env_kwargs["size"] == 3 else f"the {env_kwargs['size']}x{env_kwargs['size']} pad"
    return [
        "# Numpad: GTrXL (GRU) vs LSTM (thesis §6.3.1, Fig. 6.9)",
        "",
        generated_line(TABLE, f"{len(runs)} run(s)"),
        "",
        "- Return: the undiscounted return of a 500-step episode (+1 per correct new pad of the hidden sequence). "
        f"Final train: the mean over a run's last {FINAL_EPISODES} training episodes (sampled actions; Fig. 6.9's "
        "measure), taken at the resolution of the curve's windows. Test split: sampled actions on sequences held out of "
        "training. Means over seeds with 95% bootstrap intervals of the mean "
        f"({bootstrap_text()}); each seed's value is its mean over its episodes.",
        "- References, evaluated on the test split in the same grid: Random (uniform actions) and Oracle "
        "(`NumpadOracle`: knows the sequence, presses it again and again without a wrong pad).",
        "- Thesis: V-MPO, 1.0B env steps on the 3x3 pad (0.15B on the 2x2), a 12-layer GTrXL (GRU) (8 heads x 64, "
        "memory 512) against a 3-layer LSTM of 256 units (Table 6.7), 5 hyperparameter settings each; Fig. 6.9 has no "
        "numbers, so its words stand beside ours.",
        f"- Reduction: MemoryPPO with the small memories of the `gtrxl_sample_efficiency` table, {budget:,} env steps per "
        f"run ({budget / THESIS_BUDGETS[env_kwargs['size']]:.2%} of the thesis's {THESIS_BUDGETS[env_kwargs['size']] / 1e9:g}B "
        f"for this pad) on {pad}, chosen so that 3 seeds of both memories fit in about "
        "90 minutes of one core on the reference machine (2 CPU cores, shared with other runs; estimated from the probes' "
        "speed). Measured per run (the speed changes with the machine's load): "
        f"{timing or 'none yet'}{estimate}."
        + (
            f" Why this pad, not the thesis's 3x3: the single-seed probes of the sections after the first, mean "
            f"test-split return: {probes}."
            if probes and env_kwargs["size"] != 3
            else (f" Probes (sections below): {probes}." if probes else "")
        ),
        f"- Machine: {machine_text(runs)}; {distinct(r['workers'] for r in runs)} worker process(es) with one torch thread each.",
        f"- Versions: {versions_text(runs)}.",
        budgets_line(TABLE),
        "",
    ]


def _section(config: dict[str, Any], budget: int, section: Section, csv_rows: list[list[Any]]) -> list[str]:
    env_kwargs = next(iter(section.values()))[0]["metrics"]["env_kwargs"]
    lines = [
        f"### {_pad_text(env_kwargs)}, {budget:,} env steps per run",
        "",
        f"{config['n_envs']} envs, `n_steps={config['n_steps']}`, `batch_size={config['batch_size']}`, "
        f"`seq_len={config['seq_len']}`, `n_epochs={config['n_epochs']}`, `learning_rate={config['learning_rate']}`, "
        f"`ent_coef={config['ent_coef']}`, `gamma={config['gamma']}`"
        + (", VecNormalize of the observations (frozen for the test split)" if config.get("norm_obs") else "")
        + f"; curve windows of {config['window']:,} steps; {config['eval_episodes']} test episodes per run.",
        "",
        split_text(env_kwargs["size"], env_kwargs["sequence_length"]),
        "",
    ]
    for name in ordered((n for n in section if n in MEMORIES), MEMORIES):
        metrics = section[name][0]["metrics"]
        lines.append(f"- {name}: `{metrics['policy_name']}`, `{metrics['policy_kwargs']}`")
    lines.append("")
    rows, tests = [], {}
    for name in ordered(section, [*MEMORIES, *REFERENCES]):
        group = sorted(section[name], key=lambda r: r["cell"]["seed"])
        tests[name] = [mean_test_return(r) for r in group]
        test, test_cells = interval_cells(tests[name])
        sequences = float(np.mean([np.mean(r["metrics"]["test"]["completed_sequences"]) for r in group]))
        finals = [
            final_return(r["metrics"]["mean_return"], r["metrics"]["episodes"]) for r in group if "mean_return" in r["metrics"]
        ]
        finals_known = [value for value in finals if value is not None]
        final_text, final_cells = "", ["", "", ""]
        if finals_known:
            final, final_cells = interval_cells(finals_known)
            final_text = _interval_text(final)
        fps = [r["metrics"]["fps"] for r in group if "fps" in r["metrics"]]
        fps_text = f"{np.mean(fps):,.0f}" if fps else ""
        rows.append(
            [name, str(len(group)), final_text, _interval_text(test), f"{sequences:.2f}", fps_text, THESIS_FIG_6_9.get(name, "")]
        )
        csv_rows.append(
            [
                env_kwargs["size"],
                env_kwargs["sequence_length"] or env_kwargs["size"] ** 2,
                budget if name in MEMORIES else 0,
                name,
                len(group),
                *final_cells,
                *test_cells,
                number(sequences),
                number(float(np.mean(fps))) if fps else "",
            ]
        )
    header = ["agent", "seeds", "final train return", "test-split return", "test sequences / episode", "fps (shared CPU)"]
    lines += [*markdown_table([*header, "thesis (Fig. 6.9)"], rows, "lrrrrrl"), ""]
    lines += [verdict({name: tests[name] for name in MEMORIES if name in tests}), ""]
    return lines


def _plot(path: Path, section: Section) -> None:
    """Mean training return over seeds per memory (thick), each seed (thin), and the references' test returns (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4))
    for name in ordered((n for n in section if n in MEMORIES), MEMORIES):
        runs = section[name]
        length = min(len(r["metrics"]["window_end"]) for r in runs)
        steps = np.asarray(runs[0]["metrics"]["window_end"][:length])
        # A window without an ended episode (at the start) is drawn as a gap.
        curves = np.asarray([[np.nan if v is None else v for v in r["metrics"]["mean_return"][:length]] for r in runs])
        counts = np.isfinite(curves).sum(axis=0)
        mean = np.where(counts > 0, np.nansum(curves, axis=0) / np.maximum(counts, 1), np.nan)
        (line,) = axis.plot(steps, mean, label=f"{name} ({len(runs)} seeds)", linewidth=2)
        for curve in curves:
            axis.plot(steps, curve, color=line.get_color(), alpha=0.3, linewidth=0.8)
    for name, style in zip(REFERENCES, (":", "--"), strict=True):
        if name in section:
            value = float(np.mean([mean_test_return(r) for r in section[name]]))
            axis.axhline(value, color="grey", linestyle=style, linewidth=1, label=f"{name} (test split)")
    axis.set_yscale("symlog", linthresh=1.0)
    axis.set_xlabel("env steps")
    axis.set_ylabel("return of training episodes")
    axis.legend(fontsize=8, loc="center right")
    figure.tight_layout()
    # No software version in the metadata: the same raw runs give the same bytes.
    figure.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(figure)


def build_numpad(raw: Path, out: Path) -> list[Path]:
    """``numpad.md``, ``.csv`` and ``.png`` from ``raw/numpad/*.jsonl``.

    One section per config and memory budget (a quick and a default run are never mixed), the
    largest window and budget first; the README's excerpt is the first section, and the plot shows it.

    :return: the files written.
    """
    runs = [record for _, record in load_table(raw, TABLE, "numpad")]
    sections = _sections(runs)
    lines = _header(runs, sections)
    csv_rows: list[list[Any]] = []
    for index, (config, budget, section) in enumerate(sections):
        if index == 0:
            lines += [README_EXCERPT, ""]
        lines += _section(config, budget, section, csv_rows)
        if index == 0:
            lines += [f"![return vs env steps]({TABLE}.png)", "", README_EXCERPT_END, ""]
    written = write_table(out, TABLE, lines, CSV_HEADER, csv_rows)
    png_path = out / f"{TABLE}.png"
    _plot(png_path, sections[0][2])
    return [*written, png_path]
