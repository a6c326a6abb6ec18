"""The benchmark harness on Ray gives the records the process pool gives."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: benchmark_scripts, harness_cells

from benchmark_scripts import load_benchmark
from harness_cells import double_seed

pytest.importorskip("ray")
harness = load_benchmark("harness")
#: What differs between two runs of the same cell, whoever runs it (the commit moves when someone commits meanwhile).
RUN_FIELDS = {"time", "wall_seconds", "source"}


def _records(folder: Path) -> list[dict[str, Any]]:
    records = [json.loads(line) for path in folder.glob("*.jsonl") for line in path.read_text().splitlines() if line.strip()]
    for record in records:
        for field in RUN_FIELDS:
            record.pop(field)
        record["metrics"].pop("pid")
    return sorted(records, key=lambda r: json.dumps(r["cell"], sort_keys=True))


def test_ray_gives_the_records_of_the_process_pool(local_ray: Any, tmp_path: Path) -> None:
    cells = harness.grid(["EnvA-v0"], ["LSTM", "GRU"], [0, 1], 10)
    options = dict(table="harness_test", kind="learning", config={"offset": 3}, workers=2, log=lambda line: None)
    harness.run_grid(cells, double_seed, out=tmp_path / "pool", **options)
    harness.run_grid(cells, double_seed, out=tmp_path / "ray", ray=True, **options)
    pool, on_ray = _records(tmp_path / "pool"), _records(tmp_path / "ray")
    assert len(on_ray) == 4 and on_ray == pool
    assert [r["metrics"]["value"] for r in on_ray] == [3, 5, 3, 5]
    # Resumable as before: a rerun on Ray finds every cell done.
    assert harness.run_grid(cells, double_seed, out=tmp_path / "ray", ray=True, **options) is None


def test_ray_flags() -> None:
    import argparse

    parser = argparse.ArgumentParser()
    harness.add_ray_arguments(parser)
    args = parser.parse_args(["--ray-address", "ray://head:10001"])
    assert args.ray is False and args.ray_address == "ray://head:10001"
