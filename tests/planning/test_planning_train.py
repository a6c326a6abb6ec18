"""The planner trainer: the loss, resuming a stopped run, the command line, a short learning run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from sb3_memory.planning.data import generate_dataset
from sb3_memory.planning.train import TrainConfig, main, planning_loss, train


@pytest.fixture(scope="module")
def mazes(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("planning") / "mazes.npz"
    generate_dataset(7, "news", n_train=24, n_validation=6, n_test=6, seed=0).save(path)
    return str(path)


def tiny(data: str, out: Path, **options: Any) -> TrainConfig:
    sizes: dict[str, Any] = {"model": "vin", "iterations": 3, "hidden": 4, "embedding": 4, "batch_size": 4, "epochs": 2}
    return TrainConfig(data=data, out=str(out), **{**sizes, **options})


def test_the_loss_counts_every_optimal_action_and_skips_states_without_one() -> None:
    logits = torch.zeros(1, 4, 1, 1, 3)
    optimal = torch.zeros(1, 4, 1, 1, 3, dtype=torch.bool)
    optimal[0, :2, 0, 0, 0] = True  # two optimal actions of four: probability 1/2
    optimal[0, 3, 0, 0, 1] = True  # one of four: 1/4; the third state (a goal or a wall) has none
    expected = -(np.log(0.5) + np.log(0.25)) / 2
    assert float(planning_loss(logits, optimal)) == pytest.approx(expected)
    logits.requires_grad_(True)
    planning_loss(logits, optimal).backward()
    grad = logits.grad
    assert grad is not None and torch.isfinite(grad).all() and (grad[..., 2] == 0).all()


class Stop(Exception):
    """Stands for the run being killed: nothing is saved after it."""


def test_a_stopped_run_resumes_from_its_checkpoint_and_ends_as_an_unstopped_one(mazes: str, tmp_path: Path) -> None:
    whole = train(tiny(mazes, tmp_path / "whole", checkpoint_every=2))

    def stop_after_step_9(info: dict[str, Any]) -> None:
        if info["epoch"] == 1 and info["step"] == 3:  # six steps per epoch: step 9 in all, saved at 8
            raise Stop

    with pytest.raises(Stop):
        train(tiny(mazes, tmp_path / "stopped", checkpoint_every=2), callback=stop_after_step_9)
    saved = torch.load(tmp_path / "stopped" / "checkpoint.pt", weights_only=False)
    assert (saved["epoch"], saved["step"]) == (1, 2)
    steps: list[tuple[int, int]] = []
    resumed = train(
        tiny(mazes, tmp_path / "stopped", checkpoint_every=2), callback=lambda i: steps.append((i["epoch"], i["step"]))
    )
    assert steps == [(1, 3), (1, 4), (1, 5), (1, 6)]  # it continues from the saved step
    weights = [torch.load(tmp_path / run / "checkpoint.pt", weights_only=False)["model"] for run in ("whole", "stopped")]
    for name, value in weights[0].items():
        torch.testing.assert_close(weights[1][name], value, rtol=0, atol=0)
    drop_time = [{k: v for k, v in record.items() if k != "elapsed"} for record in whole["history"]]
    assert drop_time == [{k: v for k, v in record.items() if k != "elapsed"} for record in resumed["history"]]
    assert resumed["test"] == whole["test"]


def test_resuming_with_other_options_is_refused(mazes: str, tmp_path: Path) -> None:
    train(tiny(mazes, tmp_path, epochs=1))
    with pytest.raises(ValueError, match="iterations"):
        train(tiny(mazes, tmp_path, epochs=1, iterations=4))
    more = train(tiny(mazes, tmp_path, epochs=2))  # more epochs is allowed: it trains one more
    assert [record["epoch"] for record in more["history"]] == [1, 2]


def test_command_line_trains_and_writes_metrics(mazes: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    main(["--data", mazes, "--out", str(tmp_path), "--model", "gppn", "--hidden", "4", "--iterations", "2", "--epochs", "1"])
    assert "test %Opt" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["best"]["epoch"] == 1 and 0 <= metrics["test"]["percent_optimal"] <= 100
    assert (tmp_path / "best.pt").exists()


def test_bad_options_say_what_to_change(mazes: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="embedding"):
        train(TrainConfig(data=mazes, out=str(tmp_path), model="gppn", embedding=3))
    with pytest.raises(ValueError, match="unknown model"):
        train(TrainConfig(data=mazes, out=str(tmp_path), model="cnn"))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["vin", "gppn"])
@pytest.mark.parametrize("seed", [0, 1])
def test_a_short_run_plans_far_better_than_a_random_policy(model: str, seed: int, tmp_path: Path) -> None:
    path = tmp_path / "mazes.npz"
    generate_dataset(7, "news", n_train=400, n_validation=50, n_test=50, seed=seed).save(path)
    embedding = 16 if model == "vin" else None
    config = TrainConfig(
        data=str(path), out=str(tmp_path / "run"), model=model, iterations=7, epochs=8, seed=seed, hidden=16, embedding=embedding
    )
    metrics = train(config)
    # 100 steps of small planners reach about 45-50 %Opt; a random policy scores about 5 (test_planning_metrics).
    assert metrics["test"]["percent_optimal"] > 30.0


def test_the_command_line_names_a_missing_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--data", str(tmp_path / "none.npz"), "--out", str(tmp_path / "run")])
    assert exit_info.value.code == 2 and "not found; generate one with" in capsys.readouterr().err
