"""Table ``env_speed``: steps per second of every env of the suite, beside its target."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from result_tables import (
    README_EXCERPT,
    bootstrap_text,
    distinct,
    generated_line,
    interval_cells,
    load_table,
    machine_text,
    markdown_table,
    write_table,
)

TABLE = "env_speed"


def build_env_speed(raw: Path, out: Path) -> list[Path]:
    """``env_speed.md`` and ``.csv`` from ``raw/env_speed/*.jsonl``: steps/s per env against its target.

    :return: the files written.
    """
    records = [record for _, record in load_table(raw, TABLE)]
    by_env: dict[str, list[float]] = defaultdict(list)
    latest: dict[str, dict[str, Any]] = {}
    for record in records:
        by_env[record["env_id"]].append(float(record["steps_per_second"]))
        latest[record["env_id"]] = record
    rows, csv_rows = [], []
    for env_id in sorted(by_env):
        (mean, low, high), cells = interval_cells(by_env[env_id])
        record = latest[env_id]
        target = record.get("target")
        met = "" if target is None else ("yes" if mean >= target else "no")
        target_text = "" if target is None else f"{target:,.0f}"
        section, observation, actions, horizon = (
            record.get(key, "") for key in ("thesis_section", "observation_space", "action_space", "horizon")
        )
        rows.append(
            [
                f"`{env_id}`",
                section,
                f"`{observation}`",
                f"`{actions}`",
                horizon,
                str(len(by_env[env_id])),
                f"{mean:,.0f}",
                f"[{low:,.0f}, {high:,.0f}]",
                target_text,
                met,
            ]
        )
        described = [section, observation, actions, horizon]
        csv_rows.append([env_id, *described, len(by_env[env_id]), *cells, target_text, met])
    lines = [
        "# Env speed",
        "",
        generated_line(TABLE, f"{len(records)} measurements"),
        "",
        f"- Single process, uniformly random actions, resets included; "
        f"{distinct(r['n_steps'] for r in records)} steps per measurement, envs built by `gymnasium.make` "
        "with their registered defaults.",
        f"- Machine: {machine_text(records)}.",
        f"- Mean steps/s with a 95% bootstrap interval of the mean over the repetitions ({bootstrap_text()}).",
        "",
        README_EXCERPT,
        *markdown_table(
            ["env", "thesis §", "observation", "actions", "horizon", "n", "steps/s", "95% CI", "target", "met"],
            rows,
            "llllrrrrrl",
        ),
        "",
    ]
    header = ["env_id", "thesis_section", "observation_space", "action_space", "horizon", "n", "mean", "ci_low", "ci_high"]
    return write_table(out, TABLE, lines, [*header, "target", "met"], csv_rows)
