"""Markov Localization: above chance, longer episodes localize better, seeded, batches of any size."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_memory.localization.baselines import markov_localization


def test_markov_localization_is_far_above_chance_on_small_mazes() -> None:
    # A 7 x 7 maze has 17 free cells, 68 poses: chance is 1.5 %. Random walks of 15 steps localize
    # more than half of the time (1000 test episodes, 50 envs: 0.591), of 30 steps more (0.781).
    short = markov_localization(7, n_episodes=48, n_envs=16)
    long = markov_localization(7, episode_length=30, n_episodes=48, n_envs=16)
    assert short.episodes == 48 and short.correct.shape == (48,)
    assert 0.25 < short.accuracy < long.accuracy
    assert short.seconds > 0 and short.seconds_per_1000 == pytest.approx(1000 * short.seconds / 48)


def test_same_seed_same_result_with_a_last_partial_batch() -> None:
    # 10 episodes in batches of 4: the last batch has 2.
    first = markov_localization(7, n_episodes=10, n_envs=4, seed=3)
    again = markov_localization(7, n_episodes=10, n_envs=4, seed=3)
    assert first.episodes == 10
    np.testing.assert_array_equal(first.correct, again.correct)


def test_bad_counts_say_what_to_change() -> None:
    with pytest.raises(ValueError, match="n_episodes and n_envs must be at least 1"):
        markov_localization(7, n_episodes=0)
