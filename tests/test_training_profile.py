"""The training profile: its timers time what they are named for, and its table is built from the raw records."""

from __future__ import annotations

import json
from pathlib import Path

import torch as th
from benchmark_scripts import load_benchmark

training_profile = load_benchmark("training_profile")
regenerate = load_benchmark("regenerate")


def test_phases_nest_and_the_timers_are_taken_off_afterwards(tmp_path: Path) -> None:
    backward, clip = th.Tensor.backward, th.nn.utils.clip_grad_norm_
    metrics = training_profile.measure("MemoryPPO-LSTM-128", "CartPole-v1", 1024, 0)
    assert th.Tensor.backward is backward and th.nn.utils.clip_grad_norm_ is clip
    seconds = {phase: metrics[f"{phase}_seconds"] for phase in training_profile.PHASES}
    assert all(value > 0 for value in seconds.values()), seconds
    # One rollout of 8 x 128 steps, trained 10 epochs of 8 minibatches (the warm-up rollout not counted).
    assert metrics["minibatches"] == 80
    assert seconds["rollout"] + seconds["train"] <= seconds["learn"]
    assert seconds["rollout_policy"] + seconds["env_step"] <= seconds["rollout"]
    assert seconds["memory_forward"] <= seconds["forward"]
    assert seconds["forward"] + seconds["backward"] + seconds["clip"] + seconds["optimizer"] <= seconds["train"]
    assert metrics["memory_ms_real_starts"] > 0 and metrics["memory_ms_no_starts"] > 0

    record = {
        "table": "training_profile",
        "env_id": "CartPole-v1",
        "algo": "MemoryPPO-LSTM-128",
        "rep": 0,
        "seed": 0,
        "timesteps": 1024,
        **metrics,
        "config": {},
        "versions": {"torch": th.__version__},
        "machine": {"processor": "cpu", "cpu_count": 2},
        "torch_threads": 1,
    }
    raw = tmp_path / "raw" / "training_profile"
    raw.mkdir(parents=True)
    (raw / "run.jsonl").write_text(json.dumps(record) + "\n")
    regenerate.regenerate(tmp_path / "raw", tmp_path, ["training_profile"])
    table = (tmp_path / "training_profile.md").read_text()
    share = f"{100 * seconds['rollout'] / seconds['learn']:.0f}%"
    assert f"| `CartPole-v1` | MemoryPPO-LSTM-128 | 1 | {metrics['fps']:,.0f} | {share} |" in table
