"""The Numpad benchmark: its grid evaluates on the test split beside the references, its table judges the target."""

from __future__ import annotations

import dataclasses
import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from benchmark_scripts import load_benchmark

from sb3_memory.envs.numpad import sequence_in_test_split

numpad = load_benchmark("numpad")
regenerate = load_benchmark("regenerate")
numpad_tables = importlib.import_module("result_tables.numpad")
TABLE = "numpad"


def _record(policy: str, seed: int, test_returns: list[float], budget: int = 100_000, **config: Any) -> dict[str, Any]:
    """A record as ``harness.run_grid`` writes it (on the 3x3 pad unless ``config`` says otherwise), with a made-up
    curve (memories) and test-split episodes."""
    config = {"size": 3, **config}
    settings = dataclasses.asdict(numpad.Config(**config))
    metrics: dict[str, Any] = {
        "env_kwargs": numpad.env_kwargs(numpad.Config(**config)),
        "test": {
            "return": test_returns,
            "completed_sequences": [0.0] * len(test_returns),
            "wrong_presses": [1.0] * len(test_returns),
        },
    }
    if policy in numpad.MEMORIES:
        metrics |= {
            "window_end": [50_000, 100_000],
            "mean_return": [0.5, float(np.mean(test_returns))],
            "episodes": [100, 200],
            "fps": 1_000.0,
            "policy_name": numpad.POLICIES[policy][0],
            "policy_kwargs": numpad.POLICIES[policy][1],
        }
    return {
        "table": TABLE,
        "kind": "numpad",
        "cell": {"env_id": numpad.ENV_ID, "policy": policy, "seed": seed, "budget": budget if policy in numpad.MEMORIES else 0},
        "config": settings,
        "metrics": metrics,
        "wall_seconds": 60.0,
        "machine": {"processor": "cpu", "cpu_count": 2},
        "versions": {"torch": "x"},
        "workers": 1,
    }


def _table(tmp_path: Path, records: list[dict[str, Any]]) -> str:
    folder = tmp_path / "raw" / TABLE
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    regenerate.regenerate(tmp_path / "raw", tmp_path / "out", [TABLE])
    return (tmp_path / "out" / f"{TABLE}.md").read_text(encoding="utf-8")


def _targets(md: str) -> list[str]:
    return [line for line in md.splitlines() if line.startswith("Target:")]


def _grid(lstm: list[float], gtrxl: list[float]) -> list[dict[str, Any]]:
    """Records of the references and both memories, one test return per seed (each of 4 episodes)."""
    records = []
    for seed, (lstm_value, gtrxl_value) in enumerate(zip(lstm, gtrxl, strict=True)):
        records += [_record("Random", seed, [0.4] * 4), _record("Oracle", seed, [37.0] * 4)]
        records += [_record("LSTM", seed, [lstm_value] * 4), _record("GTrXL (GRU)", seed, [gtrxl_value] * 4)]
    return records


def test_the_quick_grid_records_every_agent_on_the_test_split_and_its_table_regenerates(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    numpad.main(["--quick", "--timesteps", "1024", "--seeds", "0", "--workers", "1", "--out", str(raw / TABLE)])
    records = [json.loads(line) for path in (raw / TABLE).glob("*.jsonl") for line in path.read_text().splitlines()]
    assert sorted(r["cell"]["policy"] for r in records) == sorted([*numpad.REFERENCES, *numpad.MEMORIES])
    for record in records:
        test = record["metrics"]["test"]
        assert len(test["return"]) == len(test["completed_sequences"]) == record["config"]["eval_episodes"] == 16
    oracle, random = (next(r for r in records if r["cell"]["policy"] == name) for name in ("Oracle", "Random"))
    assert np.mean(oracle["metrics"]["test"]["return"]) > 10 * max(1.0, np.mean(random["metrics"]["test"]["return"]))
    memory = next(r for r in records if r["cell"]["policy"] == "LSTM")["metrics"]
    assert memory["window_end"] == [2_048] and len(memory["mean_return"]) == len(memory["episodes"]) == 1
    regenerate.regenerate(raw, tmp_path / "out", [TABLE])
    md = (tmp_path / "out" / f"{TABLE}.md").read_text()
    assert _targets(md) == [f"{numpad_tables.TARGET}: not judged (fewer than 3 seeds: LSTM 1, GTrXL (GRU) 1)."]
    assert (tmp_path / "out" / f"{TABLE}.png").stat().st_size > 0
    # A rerun finds every cell done and runs nothing.
    cells = numpad.cells(list(numpad.MEMORIES), [0], 1_024)
    config = records[0]["config"]
    assert numpad.run_grid(cells, numpad.train_cell, table=TABLE, kind="numpad", config=config, out=raw / TABLE) is None


def test_the_evaluation_plays_held_out_sequences_only() -> None:
    settings = numpad.Config(size=3, n_envs=4)
    env = numpad.make_test_env(settings, seed=3)
    for _ in range(5):
        env.reset()
        for task in env.get_attr("task"):
            assert sequence_in_test_split(task, settings.size, 0.2), f"{task} is a training sequence"
    env.close()


def test_the_test_envs_normalise_observations_with_the_training_statistics_frozen() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    settings = numpad.Config(size=3, n_envs=2)
    train_env = VecNormalize(
        make_vec_env(numpad.ENV_ID, n_envs=2, seed=0, env_kwargs=numpad.env_kwargs(settings)), norm_obs=True, norm_reward=False
    )
    train_env.obs_rms.mean[:] = 1.0
    train_env.obs_rms.var[:] = 4.0
    env = numpad.make_test_env(settings, seed=0, train_env=train_env)
    raw = env.venv.reset()
    obs = env.normalize_obs(raw)
    np.testing.assert_allclose(obs, np.clip((raw - 1.0) / np.sqrt(4.0 + 1e-8), -10, 10), rtol=1e-5)
    env.step(np.zeros((2, 3), dtype=np.float32))
    assert env.obs_rms.mean[0] == 1.0  # frozen: the test episodes leave the statistics alone
    assert numpad.make_test_env(settings, seed=0).__class__.__name__ == "DummyVecEnv"  # references: raw observations
    env.close()
    train_env.close()


def test_a_bad_pad_is_refused_before_any_run(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        numpad.main(["--size", "3", "--sequence-length", "10", "--out", str(tmp_path)])
    assert "--size / --sequence-length: sequence_length must be in [1, 9]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        numpad.main(["--full", "--size", "2", "--out", str(tmp_path)])
    assert "--full is the thesis's 3x3 pad" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_the_return_curve_averages_the_episodes_ending_in_each_window() -> None:
    harness = load_benchmark("harness")
    curve = harness.return_curve(4)
    steps = [  # (env steps after the step, dones, episode returns of the envs that are done)
        (2, [False, False], {}),
        (4, [True, False], {0: 3.0}),
        (6, [True, True], {0: 1.0, 1: 7.0}),
        (8, [False, False], {}),
        (10, [False, False], {}),
        (12, [False, True], {1: 2.0}),
    ]
    for num_timesteps, dones, returns in steps:
        infos = [{"episode": {"r": returns[i]}} if i in returns else {} for i in range(2)]
        curve.num_timesteps, curve.locals = num_timesteps, {"dones": np.array(dones), "infos": infos}
        curve._on_step()
    # Each window holds only its own episodes: (3), then (1, 7), then (2).
    assert curve.window_end == [4, 8, 12] and curve.episodes == [1, 2, 1]
    assert curve.mean_return == [3.0, 4.0, 2.0]
    curve.locals = {"dones": np.array([True, False]), "infos": [{}, {}]}
    with pytest.raises(ValueError, match="Monitor"):
        curve._on_step()


def test_the_split_line_counts_the_sequences_of_each_split_and_their_first_pads() -> None:
    from sb3_memory.envs.numpad import split_sequences

    train, test = (split_sequences(2, 4, 0.2, split) for split in ("train", "test"))
    first = {
        name: " ".join(str(sum(s[0] == pad for s in seqs)) for pad in range(4))
        for name, seqs in (("train", train), ("test", test))
    }
    assert numpad_tables.split_text(2, None) == (
        f"Sequences: {len(train)} for training, {len(test)} held out for the test split (`test_fraction=0.2`); how many "
        f"start at pad 0, 1, ...: training {first['train']}, test {first['test']}."
    )
    assert len(train) + len(test) == 24 and len(train) > len(test)


def test_the_final_return_is_the_mean_of_the_last_200_episodes_weighted_by_window() -> None:
    # The last two windows hold 150 + 100 episodes: 200 are reached with both, weighted (not the mean 3.0 of 2 and 4).
    assert numpad_tables.final_return([9.0, 2.0, 4.0], [300, 150, 100]) == pytest.approx((2 * 150 + 4 * 100) / 250)
    assert numpad_tables.final_return([None, 1.0, None], [0, 20, 0]) == 1.0  # fewer episodes: all of them
    assert numpad_tables.final_return([None], [0]) is None
    with pytest.raises(ValueError, match="pairs each window"):
        numpad_tables.final_return([1.0], [1, 2])


def test_the_target_is_met_when_gtrxl_intervals_lie_above_the_lstm(tmp_path: Path) -> None:
    md = _table(tmp_path, _grid(lstm=[0.5, 0.6, 0.7], gtrxl=[5.0, 6.0, 7.0]))
    (target,) = _targets(md)
    assert target.startswith(f"{numpad_tables.TARGET}: **met** (GTrXL (GRU) 6.00, lower end 5.")
    assert "| Oracle | 3 |  | 37.00 [37.00, 37.00] |" in md and "| Random | 3 |  | 0.40 [0.40, 0.40] |" in md


@pytest.mark.parametrize(
    ("lstm", "gtrxl"),
    [
        ([1.0, 2.0, 3.0], [1.5, 2.5, 3.5]),  # GTrXL's mean above, the intervals overlapping: not separated
        ([5.0, 6.0, 7.0], [0.5, 0.6, 0.7]),  # the LSTM above, separated
    ],
)
def test_the_target_is_not_met_without_separated_intervals_in_gtrxl_favour(
    tmp_path: Path, lstm: list[float], gtrxl: list[float]
) -> None:
    (target,) = _targets(_table(tmp_path, _grid(lstm, gtrxl)))
    assert target.startswith(f"{numpad_tables.TARGET}: **NOT MET**")


def test_the_target_is_not_judged_on_fewer_than_3_seeds_of_each_memory(tmp_path: Path) -> None:
    records = _grid(lstm=[0.5, 0.6, 0.7], gtrxl=[5.0, 6.0, 7.0])
    records = [r for r in records if not (r["cell"]["policy"] == "LSTM" and r["cell"]["seed"] == 2)]
    (target,) = _targets(_table(tmp_path, records))
    assert target == f"{numpad_tables.TARGET}: not judged (fewer than 3 seeds: LSTM 2, GTrXL (GRU) 3)."


def test_each_budget_is_a_section_of_its_own_with_the_references_of_its_config(tmp_path: Path) -> None:
    records = _grid(lstm=[0.5], gtrxl=[5.0])
    records += [_record(name, 0, [9.0] * 4, budget=400_000) for name in numpad.MEMORIES]
    records += [_record(name, 0, [1.0] * 4, size=2) for name in (*numpad.REFERENCES, *numpad.MEMORIES)]
    md = _table(tmp_path, records)
    headings = [line for line in md.splitlines() if line.startswith("### ")]
    assert headings == [
        "### 3x3 pad, sequences of 9 pads (the full N^2, as the thesis's), 400,000 env steps per run",
        "### 3x3 pad, sequences of 9 pads (the full N^2, as the thesis's), 100,000 env steps per run",
        "### 2x2 pad, sequences of 4 pads (the full N^2, as the thesis's), 100,000 env steps per run",
    ]
    # Every section shows its config's references (run once, at budget 0), and no other config's.
    assert md.count("| Oracle | 1 |  | 37.00 [37.00, 37.00] |") == 2 and md.count("| Oracle | 1 |  | 1.00 [1.00, 1.00] |") == 1
    # The README's excerpt is the first section only.
    assert (
        md.index("<!-- readme excerpt -->") < md.index(headings[0]) < md.index("<!-- /readme excerpt -->") < md.index(headings[1])
    )
