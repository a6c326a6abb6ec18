"""``sb3-memory train --algo cemrl`` and ``evaluate`` of its run: a round trip at a tiny budget, and the errors people meet."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from sb3_memory import CEMRL
from sb3_memory.cli import main

MONTY = ["--algo", "cemrl", "--env", "sb3_memory/MontyHall-v0", "--env-kwargs", "n_doors:3", "--no-progress-bar"]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def cemrl_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cemrl") / "run"
    argv = [*MONTY, "--algo-kwargs", "n_explore:2", "n_envs:4", "reward_scheme:stdev", "--timesteps", "240"]
    assert main(["train", *argv, "--eval-episodes", "8", "--out", str(out)]) == 0
    return out


def test_train_writes_a_run_that_evaluate_scores_the_same_way(cemrl_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = yaml.safe_load((cemrl_run / "config.yml").read_text())
    assert config["algo"] == "cemrl" and config["env_kwargs"] == {"n_doors": 3} and config["policy"] == "MetaLSTM"
    assert config["algo_kwargs"] == {"n_explore": 2, "n_envs": 4, "reward_scheme": "stdev"}
    model = CEMRL.load(cemrl_run / "model.zip")
    assert (model.n_explore, model.n_envs, model.reward_scheme, model.num_timesteps) == (2, 4, "stdev", 240)
    scores = json.loads((cemrl_run / "scores.json").read_text())["CEMRL MetaLSTM"]
    assert scores["meta_episodes"] == 8 and 0.0 <= scores["exploit_success_rate"] <= 1.0
    # evaluate's default seeds are train's score's: the same meta-episodes, the same numbers.
    code, printed, error = run(capsys, "evaluate", str(cemrl_run / "model.zip"), "--episodes", "8")
    assert code == 0, error
    success = re.search(r"exploit success ([\d.]+)%", printed)
    assert success is not None and float(success.group(1)) == pytest.approx(100 * scores["exploit_success_rate"], abs=0.05)
    code, printed, error = run(capsys, "evaluate", str(cemrl_run / "model.zip"), "--episodes", "4", "--test-split")
    assert code == 0 and "(test split, deterministic actions)" in printed and "over 4 meta-episodes" in printed, error


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([*MONTY, "--baseline"], "--baseline do not apply to --algo cemrl"),
        ([*MONTY, "--policy", "MlpLstmPolicy"], "--policy MetaLSTM or CentralLSTM"),
        ([*MONTY, "--algo-kwargs", "reward_scheme:best"], "CEMRL rejected the options"),
        ([*MONTY, "--algo-kwargs", "n_door:3"], "CEMRL rejected the options"),
        ([*MONTY, "--algo-kwargs", "exploit_ent_coef:geometric_1.0"], "exploit_ent_coef:geometric_1.0 is not a schedule"),
        ([*MONTY, "--algo-kwargs", "learning_rate:lin_fast"], "learning_rate:lin_fast is not a schedule"),
        (["--algo", "cemrl", "--env", "CartPole-v1"], "has no task family for CEMRL"),
        (["--env", "CartPole-v1", "--algo-kwargs", "n_explore:2"], "--algo-kwargs are CEMRL's options"),
    ],
)
def test_bad_command_lines_say_what_to_change(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, error = run(capsys, "train", *argv, "--timesteps", "60", "--out", str(tmp_path / "run"))
    assert code == 2 and message in error, error
    assert not (tmp_path / "run").exists()  # nothing written before the command line is checked


def test_schedules_from_the_command_line_train_and_save(tmp_path: Path) -> None:
    """``geometric_<start>_<end>`` and ``lin_<start>`` reach CEMRL as schedules; config.yml keeps what was typed."""
    options = ["n_explore:2", "n_envs:4", "exploit_ent_coef:geometric_1.0_0.01", "learning_rate:lin_0.001"]
    out = tmp_path / "run"
    argv = [*MONTY, "--algo-kwargs", *options, "--timesteps", "120", "--eval-episodes", "4", "--out", str(out)]
    assert main(["train", *argv]) == 0
    assert yaml.safe_load((out / "config.yml").read_text())["algo_kwargs"]["exploit_ent_coef"] == "geometric_1.0_0.01"
    model = CEMRL.load(out / "model.zip")
    assert repr(model.exploit_ent_coef) == "GeometricSchedule(1.0, 0.01)"
    model._current_progress_remaining = 0.5
    assert model.current_exploit_ent_coef() == pytest.approx(0.1)
    assert model.lr_schedule(0.5) == pytest.approx(0.0005)
