"""Odometry noise on the agent's position (thesis §2.5.4): drift whose variance grows with time.

The Neural Map writes at the position the env reports. A real agent only has an estimate, e.g.
from visual odometry, whose error compounds. :class:`OdometryNoise` replaces the ``"position"``
entry of a Dict observation by ``clip(position + drift_t)``, where the drift is a Gaussian random
walk restarted at every reset: ``drift_t = sum of t draws of N(0, sigma^2)`` per axis, so
``drift_t ~ N(0, sigma^2 t)`` as in the thesis, and successive errors are correlated like the
error of integrated odometry. The result is clipped to the bounds of the position space (the map).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_memory.observation_keys import POSITION_KEY


class OdometryNoise(gym.ObservationWrapper[dict[str, Any], Any, dict[str, Any]]):
    """Add a Gaussian drift of variance ``sigma**2 * t`` to the observed position.

    The true position stays in ``info["true_position"]``. The observation space is unchanged. The
    drift has its own random generator, seeded by ``reset(seed=...)``, so the env's own random
    stream (maze layouts, goals) is the same with and without noise.

    :param env: an env with a Dict observation holding ``key`` (a bounded ``Box(2,)``), e.g. one
        of the suite's navigation envs built with ``position_signals=True``.
    :param sigma: standard deviation of one step's drift, in position units (grid cells); the
        thesis uses 0.01.
    :param key: the observation entry to corrupt.

    >>> import gymnasium as gym
    >>> import sb3_memory
    >>> env = OdometryNoise(gym.make("sb3_memory/GoalSearch-v0", position_signals=True), sigma=0.01)
    >>> obs, info = env.reset(seed=0)
    >>> bool((obs["position"] == info["true_position"]).all())  # no drift before the first step
    True
    """

    def __init__(self, env: gym.Env, sigma: float, key: str = POSITION_KEY) -> None:
        super().__init__(env)
        space = env.observation_space
        found = space.spaces.get(key) if isinstance(space, spaces.Dict) else None
        if not isinstance(found, spaces.Box) or not (np.isfinite(found.low).all() and np.isfinite(found.high).all()):
            raise ValueError(
                f"OdometryNoise needs a Dict observation with a bounded Box entry {key!r}; got {space}. "
                "Build the env with position_signals=True."
            )
        if not sigma >= 0:
            raise ValueError(f"sigma must be >= 0, got {sigma!r}")
        self.sigma, self.key = float(sigma), key
        self._low, self._high = found.low.astype(np.float64), found.high.astype(np.float64)
        self._drift = np.zeros(found.shape)
        self._true_position = np.zeros(found.shape, dtype=found.dtype)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._drift = np.zeros_like(self._drift)
        obs, info = self.env.reset(seed=seed, options=options)
        return self.observation(obs), {**info, "true_position": self._true_position.copy()}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        self._drift = self._drift + self._rng.normal(0.0, self.sigma, size=self._drift.shape)
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.observation(obs), float(reward), terminated, truncated, {**info, "true_position": self._true_position.copy()}

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """The observation with the drifted, clipped position (the true one is kept for ``info``)."""
        true_position = np.asarray(observation[self.key])
        self._true_position = true_position.copy()
        noisy = np.clip(true_position + self._drift, self._low, self._high).astype(true_position.dtype)
        return {**observation, self.key: noisy}
