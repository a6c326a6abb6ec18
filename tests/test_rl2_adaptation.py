"""RL² adaptation on fixed-length trials: the memory is carried across trials when acting, and the
``rl2_metaworld`` benchmark trains through the trial boundaries (its chunks once were the trials)."""

from __future__ import annotations

import dataclasses
import importlib
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from benchmark_scripts import load_benchmark
from gymnasium import spaces

from sb3_memory.evaluation import evaluate_meta
from sb3_memory.tasks import SeedTasks

bench = load_benchmark("rl2_metaworld")
table = importlib.import_module("result_tables.rl2_metaworld")

#: The settings the table's first Meta-World runs used: 4 trials of 100 steps, chunks of 100 in rollouts of 200.
CHUNKS_ARE_TRIALS = dict(n_trials=4, max_episode_steps=100, n_steps=200, seq_len=100)


@pytest.mark.parametrize("budget", ["QUICK", "default", "FULL", "MULTIREACHER", "MULTIREACHER_QUICK"])
def test_rl2_budgets_back_propagate_across_every_trial_boundary(budget: str) -> None:
    """Named for the bug of the first runs: every BPTT chunk was one trial, so RL² could not learn to adapt."""
    config = bench.Config() if budget == "default" else getattr(bench, budget)
    assert config.seq_len >= config.n_trials * config.max_episode_steps
    assert bench.cut_trial_boundaries(dataclasses.replace(config, env="metaworld")) == []
    bench.check_config(config)


def test_check_config_refuses_chunks_that_are_trials() -> None:
    config = dataclasses.replace(bench.Config(), **CHUNKS_ARE_TRIALS)
    assert bench.cut_trial_boundaries(config) == [100, 200, 300]
    with pytest.raises(ValueError, match=r"seq_len = n_steps = n_trials \* max_episode_steps \(400\)"):
        bench.check_config(config)
    # A chunk boundary on a meta-episode end is no cut: the memory is reset there anyway.
    assert bench.cut_trial_boundaries(dataclasses.replace(config, n_trials=2, n_steps=200, seq_len=200)) == []
    # Chunks of 200 in rollouts of 400 still cut the middle boundary of 4 trials.
    assert bench.cut_trial_boundaries(dataclasses.replace(config, n_steps=400, seq_len=200)) == [200]


class FixedTrial(gym.Env[np.ndarray, np.ndarray]):
    """Every episode is the same 5 steps from the same observation, as a Meta-World trial on one goal is."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._t = 0
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._t += 1
        return np.full(2, self._t / 5, dtype=np.float32), float(action[0]), False, self._t >= 5, {}


class CountingModel:
    """A model whose state counts its calls since the last episode start, and whose action is that count."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []

    def predict(self, obs: Any, state: Any, episode_start: np.ndarray, deterministic: bool) -> tuple[np.ndarray, np.ndarray]:
        previous = np.zeros(len(episode_start)) if state is None else np.asarray(state)
        count = np.where(episode_start, 0.0, previous + 1.0)
        self.calls.append((episode_start.copy(), count))
        return (count[:, None] / 100).astype(np.float32), count


@pytest.mark.parametrize("n_envs", [1, 3])
def test_evaluate_meta_carries_the_memory_across_trials(n_envs: int) -> None:
    """The memory is reset at meta-episode starts only: trial 2 starts with trial 1's final state."""
    model = CountingModel()
    result = evaluate_meta(model, FixedTrial, SeedTasks("test"), n_tasks=3, n_trials=4, n_envs=n_envs)
    assert result.lengths.tolist() == [[5] * 4] * 3
    starts = np.array([start for start, _ in model.calls])
    counts = np.array([count for _, count in model.calls])
    # 20 steps per meta-episode: a reset at its first step, then the count runs on through the trials.
    assert starts[:, 0].tolist() == [step % 20 == 0 for step in range(len(starts))]
    assert counts[:20, 0].tolist() == list(range(20))
    # The actions were the counts: each trial's return shows the memory went on counting across trials.
    assert np.allclose(result.returns[0], [sum(range(5 * k, 5 * k + 5)) / 100 for k in range(4)])


def _record(config: Any, seed: int, first: float, last: float) -> dict[str, Any]:
    n = config.n_trials
    per_trial = list(np.linspace(first, last, n))
    return {
        "kind": "rl2",
        "budget": "custom",
        "config": dataclasses.asdict(config),
        "seed": seed,
        "metrics": {
            "fps": 1000.0,
            "train_success_per_trial": per_trial,
            "test_success_per_trial": per_trial,
            "test_identical_trials": 1.0 if first == last else 0.0,
        },
        "machine": {"processor": "test", "cpu_count": 2},
        "torch_threads": 1,
        "published_rl2": bench.PUBLISHED_RL2,
    }


def _build(tmp_path: Path, records: list[dict[str, Any]]) -> str:
    raw = tmp_path / "raw" / "rl2_metaworld"
    raw.mkdir(parents=True)
    (raw / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    table.build_rl2_metaworld(tmp_path / "raw", tmp_path / "out")
    return (tmp_path / "out" / "rl2_metaworld.md").read_text(encoding="utf-8")


def test_table_verdict_needs_the_last_trial_interval_above_the_first(tmp_path: Path) -> None:
    adapts = dataclasses.replace(bench.MULTIREACHER, timesteps=1000)
    lone = dataclasses.replace(bench.MULTIREACHER, timesteps=3000)
    flat = dataclasses.replace(bench.Config(), timesteps=1000)
    old = dataclasses.replace(bench.Config(), timesteps=2000, **CHUNKS_ARE_TRIALS)
    records = [_record(adapts, seed, 0.3 + seed / 100, 0.9 + seed / 100) for seed in range(3)]
    records += [_record(flat, seed, 0.2, 0.2 + seed / 10) for seed in range(3)]
    records += [_record(old, seed, 0.2, 0.2) for seed in range(3)]
    records += [_record(lone, 0, 0.2, 0.3)]  # one seed: its "interval" is a point
    text = _build(tmp_path, records)
    sections = text.split("\n## ")[1:5]
    # Meta-World's sections first, then MultiReacher's, each in the order of the records.
    assert [section.split(",")[0] for section in sections] == [
        "reach-v3",
        "reach-v3",
        "MultiReacher (bad_reward=0.0",
        "MultiReacher (bad_reward=0.0",
    ]
    assert "3 trials of at most 100 steps, 1,000 steps per seed, chunks of 300 steps" in sections[2]
    verdicts = [line for line in text.splitlines() if line.startswith(f"- {table.TARGET}")]
    assert [v.split("**")[1] for v in verdicts] == ["NOT MET", "NOT MET", "met", "not judged"]
    assert "every trial boundary lies inside a chunk" in sections[0]
    assert "start at 3 of the 3 trial boundaries" in sections[1]
    assert "Test share of tasks whose every trial has the first trial's success: 1.000" in sections[1]
