"""OdometryNoise: drift variance grows as sigma^2 t, clipped to the map; the env's own randomness is untouched."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_memory  # noqa: F401  (registers the envs)
from sb3_memory.wrappers import OdometryNoise


def make(sigma: float) -> gym.Env:
    return OdometryNoise(gym.make("sb3_memory/GoalSearch-v0", position_signals=True), sigma=sigma)


def test_drift_variance_grows_linearly_with_time() -> None:
    env = make(0.5)
    errors: list[np.ndarray] = []
    for episode in range(300):
        obs, info = env.reset(seed=episode)
        per_step = []
        for _ in range(20):
            obs, _, terminated, truncated, info = env.step(env.action_space.sample())
            per_step.append(obs["position"] - info["true_position"])
            if terminated or truncated:
                break
        if len(per_step) == 20:
            errors.append(np.array(per_step))
    # Unclipped cells dominate for small t: the variance at step t is near sigma^2 t.
    variance = np.concatenate(errors, axis=1).var(axis=1)  # [20]
    assert len(errors) > 100
    assert 0.15 < variance[0] < 0.35  # sigma^2 * 1 = 0.25
    assert variance[9] > 4 * variance[0]


def test_positions_are_clipped_to_the_map_and_the_env_is_unchanged() -> None:
    noisy, clean = make(3.0), gym.make("sb3_memory/GoalSearch-v0", position_signals=True)
    obs_noisy, _ = noisy.reset(seed=1)
    obs_clean, _ = clean.reset(seed=1)
    space = clean.observation_space["position"]
    for _ in range(50):
        action = clean.action_space.sample()
        obs_noisy, r_noisy, _, _, info = noisy.step(action)
        obs_clean, r_clean, term_clean, trunc_clean, _ = clean.step(action)
        assert space.contains(obs_noisy["position"])
        assert np.array_equal(info["true_position"], obs_clean["position"])
        assert np.array_equal(obs_noisy["observation"], obs_clean["observation"]) and r_noisy == r_clean
        if term_clean or trunc_clean:
            break


def test_zero_sigma_is_the_identity_and_seeding_repeats_the_drift() -> None:
    env = make(0.0)
    obs, info = env.reset(seed=0)
    obs, *_, info = env.step(0)
    assert np.array_equal(obs["position"], info["true_position"])
    a, b = make(0.2), make(0.2)
    a.reset(seed=3)
    b.reset(seed=3)
    assert np.array_equal(a.step(0)[0]["position"], b.step(0)[0]["position"])


def test_bad_input_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="position_signals=True"):
        OdometryNoise(gym.make("sb3_memory/GoalSearch-v0"), sigma=0.01)
    with pytest.raises(ValueError, match="sigma"):
        OdometryNoise(gym.make("sb3_memory/GoalSearch-v0", position_signals=True), sigma=-1.0)
