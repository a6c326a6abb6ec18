"""The grid harness of the benchmarks: which cells it builds, runs, skips and records."""

from __future__ import annotations

import dataclasses
import json
import os
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch as th
from benchmark_scripts import load_benchmark
from harness_cells import double_seed

STAMP_FIELDS = {"versions", "machine", "source", "cell", "config", "metrics", "wall_seconds"}


harness = load_benchmark("harness")
CONFIG = {"offset": 0, "window": 10}


@pytest.fixture(autouse=True)
def _keep_torch_threads() -> Iterator[None]:
    """``workers=1`` trains in this process and sets torch to one thread there; later tests get theirs back."""
    threads = th.get_num_threads()
    yield
    th.set_num_threads(threads)


def _records(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for path in sorted(folder.glob("*.jsonl")) for line in path.read_text().splitlines() if line.strip()]


def _cells() -> list[Any]:
    return harness.grid(["EnvA-v0", "EnvB-v0"], ["LSTM", "GRU"], [0, 1], {"EnvA-v0": 100, "EnvB-v0": 50})


def _run(cells: list[Any], out: Path, config: dict[str, Any] = CONFIG, workers: int = 1) -> tuple[Path | None, list[str]]:
    lines: list[str] = []
    path = harness.run_grid(
        cells, double_seed, table="harness_test", kind="learning", config=config, out=out, workers=workers, log=lines.append
    )
    return path, lines


def test_grid_is_env_x_policy_x_seed_with_budgets_per_env() -> None:
    cells = _cells()
    assert [(c.env_id, c.policy, c.seed, c.budget) for c in cells] == [
        (env_id, policy, seed, budget)
        for env_id, budget in (("EnvA-v0", 100), ("EnvB-v0", 50))
        for policy in ("LSTM", "GRU")
        for seed in (0, 1)
    ]
    assert len(set(cells)) == 8  # frozen dataclasses: hashable, so done cells form a set
    assert {c.budget for c in harness.grid(["EnvA-v0"], ["LSTM"], range(3), 7)} == {7}  # one budget for every env


def test_run_grid_runs_every_cell_once_in_workers_and_skips_what_is_done(tmp_path: Path) -> None:
    cells = _cells()
    path, lines = _run(cells, tmp_path, workers=2)
    assert path is not None and path.parent == tmp_path and path.suffix == ".jsonl"
    records = _records(tmp_path)
    assert Counter(harness.Cell(**r["cell"]) for r in records) == Counter(cells)  # each cell exactly once
    for record in records:
        assert set(record) >= STAMP_FIELDS
        assert record["table"] == "harness_test" and record["kind"] == "learning" and record["workers"] == 2
        assert record["config"] == CONFIG
        assert record["metrics"]["value"] == record["cell"]["seed"] * 2
        assert record["metrics"]["pid"] != os.getpid()  # trained in a worker process
        assert record["wall_seconds"] >= 0
        assert {"python", "torch", "numpy"} <= set(record["versions"]) and "cpu_count" in record["machine"]
        assert "git_commit" in record["source"] and "dirty" in record["source"]
    assert lines[0] == "harness_test: 0 of 8 cells done already, 8 to run"
    assert sum(line.startswith("done ") for line in lines) == 8

    # The same grid and config again: nothing to run, no new file.
    again, lines = _run(cells, tmp_path)
    assert again is None and lines == ["harness_test: 8 of 8 cells done already, 0 to run"]
    assert len(list(tmp_path.glob("*.jsonl"))) == 1

    # Another config is another experiment: every cell runs again, into a new file.
    changed = {**CONFIG, "offset": 1}
    new, _ = _run(cells, tmp_path, config=changed)
    assert new is not None and new != path
    fresh = [json.loads(line) for line in new.read_text().splitlines()]
    assert len(fresh) == 8 and all(r["config"] == changed and r["metrics"]["value"] == r["cell"]["seed"] * 2 + 1 for r in fresh)
    assert harness.done_cells(tmp_path, "learning", CONFIG) == set(cells) == harness.done_cells(tmp_path, "learning", changed)
    assert harness.done_cells(tmp_path, "other kind", CONFIG) == set()


def test_a_killed_run_is_completed_by_running_only_the_missing_cells(tmp_path: Path) -> None:
    cells = _cells()
    # What a run killed after three cells leaves: three finished records (and one of another config).
    done = cells[:3]
    killed = [{"table": "harness_test", "kind": "learning", "cell": dataclasses.asdict(c), "config": CONFIG} for c in done]
    killed.append({"table": "harness_test", "kind": "learning", "cell": dataclasses.asdict(cells[5]), "config": {"offset": 9}})
    # The kill came while the fourth record was being written: half a line.
    half_line = json.dumps({"table": "harness_test", "kind": "learning", "cell": dataclasses.asdict(cells[3])})[:40]
    (tmp_path / "20260101T000000Z.jsonl").write_text("".join(json.dumps(r) + "\n" for r in killed) + half_line)
    path, lines = _run(cells, tmp_path, workers=1)
    assert path is not None and lines[0] == "harness_test: 3 of 8 cells done already, 5 to run"
    ran = [json.loads(line) for line in path.read_text().splitlines()]
    # One worker runs in this process, in grid order.
    assert [harness.Cell(**r["cell"]) for r in ran] == cells[3:]
    assert all(r["metrics"]["pid"] == os.getpid() and r["workers"] == 1 for r in ran)
    assert harness.done_cells(tmp_path, "learning", CONFIG) == set(cells)
    assert _run(cells, tmp_path)[0] is None


def test_workers_must_be_positive(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="workers"):
        _run(_cells(), tmp_path / "raw", workers=0)
    assert not (tmp_path / "raw").exists()  # nothing written
