"""A tiny image env for the CLI tests, registered on import as ``PixelCue-v0``, as a user's package would be.

``sb3-memory train --gym-packages pixel_envs --env PixelCue-v0`` (or ``--env pixel_envs:PixelCue-v0``)
reaches it; its images are large enough for SB3's NatureCNN (36 x 36 pixels) unless ``side`` is smaller.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ENV_ID = "PixelCue-v0"


class PixelCue(gym.Env[np.ndarray, np.int64]):
    """Report the cue of the first image at the second step: a bright or a dark ``[side, side, 1]`` uint8 image, then grey.

    Reward 1 for the right cue at the second step, which ends the episode; ``info["is_success"]``
    at every step says whether the cue has been reported so far.

    :param side: height and width of the images in pixels.
    """

    def __init__(self, side: int = 36) -> None:
        self.observation_space = spaces.Box(0, 255, (side, side, 1), dtype=np.uint8)
        self.action_space = spaces.Discrete(2)
        self._cue = 0
        self._step = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._cue, self._step = int(self.np_random.integers(2)), 0
        return np.full(self.observation_space.shape, 255 * self._cue, dtype=np.uint8), {"is_success": False}

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._step += 1
        done = self._step == 2
        success = done and int(action) == self._cue
        return np.full(self.observation_space.shape, 128, dtype=np.uint8), float(success), done, False, {"is_success": success}


gym.register(ENV_ID, entry_point=PixelCue)
