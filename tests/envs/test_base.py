"""The parts of :mod:`sb3_memory.envs.base` that every env of the suite relies on."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs.base import TaskEnv


class FlickeringSuccess(TaskEnv[np.ndarray, np.int64]):
    """``info["success"]`` holds at the steps whose action is 1 only (no env of the suite flickers so)."""

    observation_space = spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def sample_task(self, rng: np.random.Generator) -> int:
        return 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._select_task(options)
        return np.zeros(1, np.float32), self._with_is_success({}, new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return np.zeros(1, np.float32), 0.0, False, False, self._with_is_success({"success": action == 1})


def test_is_success_keeps_a_success_of_an_earlier_step_until_the_next_reset() -> None:
    env = FlickeringSuccess()
    assert env.reset(seed=0)[1] == {"is_success": False}
    infos = [env.step(action)[4] for action in (0, 1, 0, 0)]
    assert [info["success"] for info in infos] == [False, True, False, False]
    assert [info["is_success"] for info in infos] == [False, True, True, True]
    assert env.reset()[1]["is_success"] is False
    assert env.step(0)[4]["is_success"] is False
