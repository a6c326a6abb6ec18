"""``sb3-memory planning-data``: the CLI subcommand that writes a maze dataset through sb3_memory.planning.data."""

from __future__ import annotations

from pathlib import Path

import pytest

from sb3_memory.cli import main
from sb3_memory.planning.data import MazeDataset


def test_planning_data_writes_the_dataset_it_is_asked_for(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mazes.npz"
    argv = ["planning-data", "--out", str(out), "--size", "7", "--kernel", "diffdrive", "--train", "6"]
    assert main([*argv, "--validation", "3", "--test", "2", "--seed", "4", "--no-progress"]) == 0
    assert "generated in" in capsys.readouterr().out
    dataset = MazeDataset.load(out)
    assert (dataset.size, dataset.kernel, dataset.seed) == (7, "diffdrive", 4)
    assert {split: len(mazes) for split, mazes in dataset.splits.items()} == {"test": 2, "validation": 3, "train": 6}


def test_planning_data_help_and_errors_name_the_subcommand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as shown:
        main(["planning-data", "--help"])
    assert shown.value.code == 0 and "usage: sb3-memory planning-data" in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:  # bad split sizes: a one-line error, not a traceback
        main(["planning-data", "--out", str(tmp_path / "never.npz"), "--train", "-1", "--no-progress"])
    assert refused.value.code == 2 and "sb3-memory planning-data: error: split sizes must be >= 0" in capsys.readouterr().err
    assert not (tmp_path / "never.npz").exists()
