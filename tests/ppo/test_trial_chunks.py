"""MemoryPPO warns when the BPTT chunks cut a meta-episode at every trial boundary (RL² could not adapt)."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_memory import MemoryPPO, MetaEpisode

TRIAL = 8


class FixedLength(gym.Env[np.ndarray, int]):
    """Episodes of exactly ``TRIAL`` steps (as Meta-World's trials: never ending early)."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._t += 1
        return np.zeros(2, np.float32), float(action), self._t >= TRIAL, False, {}


def _learn(seq_len: int, n_steps: int) -> list[str]:
    model = MemoryPPO(
        "MultiInputGruPolicy",
        MetaEpisode(FixedLength(), n_trials=4),
        n_steps=n_steps,
        seq_len=seq_len,
        batch_size=n_steps,
        n_epochs=1,
        policy_kwargs=dict(lstm_hidden_size=8),
        seed=0,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(3 * n_steps)
    return [str(w.message) for w in caught if "trial boundaries" in str(w.message)]


@pytest.mark.parametrize(("seq_len", "n_steps"), [(TRIAL, 4 * TRIAL), (TRIAL // 2, 2 * TRIAL), (TRIAL, TRIAL)])
def test_chunks_that_start_at_every_trial_boundary_warn_once(seq_len: int, n_steps: int) -> None:
    (message,) = _learn(seq_len, n_steps)  # once, not at every rollout
    assert f"seq_len={seq_len}" in message and "seq_len = n_steps = n_trials x trial length" in message


@pytest.mark.parametrize(("seq_len", "n_steps"), [(4 * TRIAL, 4 * TRIAL), (12, 48), (2 * TRIAL, 2 * TRIAL)])
def test_chunks_that_reach_across_trial_boundaries_do_not_warn(seq_len: int, n_steps: int) -> None:
    # Whole meta-episodes per chunk; chunks of 12 steps, whose starts hit only some trial boundaries; or two
    # trials per chunk, the boundary inside each chunk crossed.
    assert _learn(seq_len, n_steps) == []
