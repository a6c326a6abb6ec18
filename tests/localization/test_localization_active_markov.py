"""Active Markov Localization: the expected entropy against brute force on a tiny maze, planning, bad settings."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from sb3_memory.envs.localization_maze import LocalizationMaze, forward_free, pose_depths
from sb3_memory.localization.active_markov import (
    ActiveMarkovSettings,
    action_sequences,
    belief_entropy,
    expected_entropy,
    hypotheses,
)
from sb3_memory.localization.baselines import active_markov_localization, markov_localization


def env_after_random_steps(steps: int, seed: int = 0) -> LocalizationMaze:
    env = LocalizationMaze(7, episode_length=50)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        env.step(int(rng.integers(3)))
    return env


def brute_force_expected_entropy(env: LocalizationMaze, look_ahead: int) -> np.ndarray:
    """Every true pose of the belief's support, every sequence: the env's own dynamics and filter, entropy at the end."""
    belief = env._belief
    support = np.argwhere(belief > 0)
    expected = np.zeros(3**look_ahead)
    for pose in support:
        for s, sequence in enumerate(action_sequences(look_ahead)):
            world = copy.deepcopy(env)
            world._pose = pose.copy()
            for action in sequence:
                world.step(int(action))
            expected[s] += belief[tuple(pose)] * belief_entropy(world._belief)
    return expected


@pytest.mark.parametrize("steps", [2, 5])
def test_expected_entropy_equals_brute_force_over_the_whole_belief(steps: int) -> None:
    env = env_after_random_steps(steps, seed=steps)
    support = int((env._belief > 0).sum())
    assert support > 3  # a belief that is not localized yet: the sequences differ
    poses, weights, concentrated = hypotheses(env._belief[None], concentration=support, threshold=0.0)
    assert concentrated.all() and np.isclose(weights.sum(), 1.0)
    depths, moves = pose_depths(env._free)[None], forward_free(env._free)[None]
    ours = expected_entropy(poses, weights, depths, moves, look_ahead=3)[0]
    truth = brute_force_expected_entropy(env, 3)
    np.testing.assert_allclose(ours, truth, atol=1e-6)
    assert truth.max() - truth.min() > 0.1  # the test is not passed by any constant
    assert truth[ours.argmin()] == pytest.approx(truth.min(), abs=1e-6)  # our best sequence is a best one


def test_a_belief_spread_over_more_than_n_m_poses_is_not_planned() -> None:
    env = env_after_random_steps(0)
    _, _, concentrated = hypotheses(env._belief[None], concentration=5, threshold=1e-3)
    assert not concentrated[0]  # the first observation leaves many poses of its depth
    _, weights, concentrated = hypotheses(env._belief[None], concentration=10_000, threshold=1e-3)
    assert concentrated[0] and np.isclose(weights.sum(), 1.0)


def test_active_beats_passive_localization_on_the_same_episodes() -> None:
    # Same mazes and start poses (same seed); 7x7, 15 steps: 32 episodes gave AML 0.94, Markov 0.56.
    passive = markov_localization(7, n_episodes=48, n_envs=16, seed=1)
    active = active_markov_localization(7, ActiveMarkovSettings(5, 5, 10), n_episodes=48, n_envs=16, seed=1)
    assert active.accuracy > passive.accuracy + 0.15, (active.accuracy, passive.accuracy)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(look_ahead=0), "look_ahead must be in 1..12"),
        (dict(look_ahead=3, greediness=4), "greediness must be in 1..look_ahead=3"),
        (dict(concentration=0), "concentration must be at least 1"),
    ],
)
def test_bad_settings_say_what_to_change(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ActiveMarkovSettings(**kwargs)
