"""The exploration study: its table regenerates byte for byte, its rule picks the right setting, its cells train."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from benchmark_scripts import load_benchmark

study = load_benchmark("exploration_study")
regenerate = load_benchmark("regenerate")
from result_tables.exploration_study import SettingResult, chosen_setting  # noqa: E402  (needs benchmarks/ on sys.path)

IMAZE, GOAL_SEARCH = study.IMAZE, study.GOAL_SEARCH
DEFAULT_CONFIG = {"tasks": {env_id: dataclasses.asdict(task) for env_id, task in study.TASKS.items()}}


def _record(
    env_id: str, setting: str, seed: int, success: Sequence[float | None], config: dict[str, Any] | None = None
) -> dict[str, Any]:
    """A raw record as ``run_grid`` writes it, with a learning curve of ``success`` per window."""
    config = config or DEFAULT_CONFIG
    window = config["tasks"][env_id]["window"]
    return {
        "table": "exploration_study",
        "kind": "exploration",
        "cell": {"env_id": env_id, "policy": setting, "seed": seed, "budget": study.BUDGETS[env_id]},
        "config": config,
        "metrics": {
            "window_end": [window * (i + 1) for i in range(len(success))],
            "success": list(success),
            "episodes": [100] * len(success),
            "fps": 1000.0 + seed,
            "settings": study.resolve(config["tasks"][env_id], setting),
            "final_ent_coef": 0.01,
        },
        "wall_seconds": 60.0,
        "versions": {"python": "3.11", "torch": "2"},
        "machine": {"processor": "test CPU", "cpu_count": 2},
        "source": {"git_commit": None, "dirty": False},
        "workers": 1,
        "time": "2026-01-01T00:00:00Z",
    }


def _synthetic_raw(raw: Path) -> None:
    """Bimodal I-Maze outcomes under the default (two of four seeds solve it), every seed under ``ent_coef 0.03``;
    Goal-Search equal under both; one setting with too few seeds; a ``--quick`` section."""
    solved, stuck = [0.0, 0.5, 0.97, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0]
    records = [_record(IMAZE, "default", seed, solved if seed % 2 else stuck) for seed in range(4)]
    records += [_record(IMAZE, "ent_coef 0.03", seed, [0.0, 0.3 + 0.1 * seed, 0.96, 0.99, 1.0]) for seed in range(4)]
    records.append(_record(IMAZE, "ent_coef 0.1", 0, solved))  # one seed: not judged
    for setting in ("default", "n_envs 8"):
        records += [_record(GOAL_SEARCH, setting, seed, [0.3, 0.4, 0.5 + 0.05 * seed, 0.6]) for seed in range(4)]
    quick = {"tasks": {env_id: {**task, "window": 1024} for env_id, task in DEFAULT_CONFIG["tasks"].items()}}
    records.append(_record(IMAZE, "default", 0, [0.0, 0.1], quick))
    folder = raw / "exploration_study"
    folder.mkdir(parents=True)
    lines = [json.dumps(r) for r in records]
    (folder / "20260101T000000Z.jsonl").write_text("\n".join(lines[:10]) + "\n")
    # A cell recorded twice (a rerun of a grid whose first record was not yet seen) counts once.
    (folder / "20260102T000000Z.jsonl").write_text("\n".join([*lines[10:], lines[0]]) + "\n")


def test_the_table_regenerates_byte_identically_and_picks_the_setting_that_solves_every_seed(tmp_path: Path) -> None:
    _synthetic_raw(tmp_path / "raw")
    first, second = tmp_path / "first", tmp_path / "second"
    for out in (first, second):
        regenerate.regenerate(tmp_path / "raw", out, ["exploration_study"])
    for name in ("exploration_study.md", "exploration_study.csv"):
        assert (first / name).read_bytes() == (second / name).read_bytes(), f"{name} differs between two regenerations"
    table = (first / "exploration_study.md").read_text()
    assert "**Default grid: 17 of 88 cells done**" in table
    assert "Chosen setting for I-Maze 9x9: **ent_coef 0.03** (lower bound" in table
    assert "Chosen setting for Goal-Search 7: **default** (no setting's lower bound is above" in table
    assert "| ent_coef 0.03 | `ent_coef=0.03` | 4 |" in table and "| 4 / 4 |" in table
    assert "| default | the task's defaults | 4 | 0.500 [" in table  # bimodal: 0, 1, 0, 1
    assert "| 0.00, 1.00, 0.00, 1.00 | 0.00 / 0.25 / 0.50 |" in table  # per seed, then the mean curve
    assert "## Another budget (windows of 1024)" in table
    assert "### I-Maze 9x9 (`sb3_memory/IMaze-v0`), LSTM, 300,000 env steps per run, windows of 10,000" in table


def _results(**lows: float) -> list[SettingResult]:
    return [SettingResult(name, 4, low + 0.1, low) for name, low in lows.items()]


def test_the_rule_takes_the_highest_lower_bound() -> None:
    results = _results(default=0.2, a=0.5, b=0.4)
    assert chosen_setting(results)[0] == "a"
    # Lower bound, not mean: "b" has the higher mean but the lower bound of "a" is higher.
    results = [SettingResult("default", 4, 0.3, 0.2), SettingResult("a", 4, 0.6, 0.5), SettingResult("b", 4, 0.9, 0.1)]
    assert chosen_setting(results)[0] == "a"


def test_a_tie_keeps_the_default_and_a_tie_between_others_goes_to_the_higher_mean() -> None:
    assert chosen_setting(_results(default=0.4, a=0.4))[0] == "default"
    assert chosen_setting(_results(a=0.4, default=0.4, b=0.4))[0] == "default"
    results = [SettingResult("default", 4, 0.3, 0.1), SettingResult("a", 4, 0.5, 0.4), SettingResult("b", 4, 0.7, 0.4)]
    assert chosen_setting(results)[0] == "b"


def test_settings_with_too_few_seeds_are_not_judged() -> None:
    results = [SettingResult("default", 4, 0.3, 0.1), SettingResult("a", 3, 1.0, 1.0)]
    name, why = chosen_setting(results)
    assert name is None and "no other setting" in why
    results = [SettingResult("default", 3, 0.3, 0.1), SettingResult("a", 4, 1.0, 1.0)]
    name, why = chosen_setting(results)
    assert name is None and "default setting needs 4 seeds" in why


def test_resolve_changes_one_thing_and_rejects_an_unknown_setting() -> None:
    task = DEFAULT_CONFIG["tasks"][GOAL_SEARCH]
    assert study.resolve(task, "n_steps 64")["seq_len"] == 64  # MemoryPPO's limit seq_len <= n_steps
    assert study.resolve(task, "n_steps 256")["seq_len"] == 128
    changed = {key for key, value in study.resolve(task, "n_envs 32").items() if value != study.resolve(task, "default")[key]}
    assert changed == {"n_envs"}
    with pytest.raises(ValueError, match="unknown setting"):
        study.resolve(task, "ent_coef 7")


def test_a_cell_trains_with_the_entropy_schedule_and_with_normalised_observations() -> None:
    import torch as th
    from harness import Cell

    th.set_num_threads(1)  # as the harness's workers: two threads on the shared cores are slower
    config = {"tasks": {env_id: {**task, "window": 512} for env_id, task in DEFAULT_CONFIG["tasks"].items()}}
    # One rollout of 16 x 128 steps: its update uses the schedule's end, 0 (unscheduled it would be 0.1).
    metrics = study.train_cell(Cell(IMAZE, "ent_coef 0.1 -> 0 (linear)", 0, 2048), config)
    assert metrics["final_ent_coef"] == pytest.approx(0.0)
    assert metrics["window_end"] == [512, 1024, 1536, 2048] and len(metrics["success"]) == 4
    metrics = study.train_cell(Cell(GOAL_SEARCH, "VecNormalize obs", 0, 2048), config)
    assert metrics["settings"]["norm_obs"] and metrics["final_ent_coef"] == pytest.approx(0.01)
    assert sum(metrics["episodes"]) > 0


def test_the_quick_grid_records_a_cell_once(tmp_path: Path) -> None:
    args = ["--quick", "--envs", IMAZE, "--settings", "default", "--out", str(tmp_path)]
    study.main(args)
    study.main(args)  # a rerun finds the cell done and writes nothing
    files = list(tmp_path.glob("*.jsonl"))
    assert len(files) == 1 and len(files[0].read_text().splitlines()) == 1


def test_the_race_stops_only_settings_that_failed_every_early_seed() -> None:
    records = [
        _record(IMAZE, "ent_coef 0", 0, [0.0, 0.0]),
        _record(IMAZE, "ent_coef 0", 1, [0.0, 0.04]),  # final 0.04 (the last window): at most the 5% floor
        _record(IMAZE, "n_envs 8", 0, [0.0, 0.0]),
        _record(IMAZE, "n_envs 8", 1, [0.5, 1.0]),  # one early seed learned: it runs on
        _record(IMAZE, "n_steps 64", 0, [0.0, 0.0]),  # only one early seed recorded: not judged yet
        _record(IMAZE, "default", 0, [0.0, 0.0]),
        _record(IMAZE, "default", 1, [0.0, 0.0]),  # the rule needs the default: never stopped
    ]
    assert study.raced_out(records) == {(IMAZE, "ent_coef 0")}
