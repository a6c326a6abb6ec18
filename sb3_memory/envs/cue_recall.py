"""CueRecall: the smallest task that needs memory.

A cue (one of ``n_cues`` symbols) is shown at the first step only; ``delay`` steps later a query
flag asks the agent to report it. Reward 1 for the right symbol at the query step, 0 otherwise, and
the episode ends there. A feed-forward policy cannot do better than chance (``1 / n_cues``); a
memory policy can reach the optimum of 1.

The cue is the env's task (a :class:`~sb3_memory.envs.base.TaskEnv`), so ``MetaEpisode`` holds it
fixed across the trials of a meta-episode (each trial shows it again) and draws a new one for the next.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs.base import TaskEnv


class CueRecall(TaskEnv[np.ndarray, np.int64]):
    """Report, ``delay`` steps later, the cue shown at step 0.

    Observation ``Box(0, 1, (n_cues + 1,))``: the one-hot cue at step 0, zeros while waiting, and
    the last entry set at the query step. Action ``Discrete(n_cues)``, read only at the query step.
    Episodes last ``delay + 1`` steps. ``info`` at every step: ``"is_success"`` and ``"success"``,
    whether the cue has been reported (False until the query step, which decides).

    The task is the cue, an ``int`` in ``[0, n_cues)``, drawn uniformly from ``self.np_random`` at
    each reset (unless kept, see :mod:`sb3_memory.envs.base`). There are no held-out tasks: a cue that
    training never showed could not be reported by name, so ``split="test"`` draws the same cues.

    :param n_cues: number of distinct cues (chance level ``1 / n_cues``).
    :param delay: steps between the cue and the query (>= 1).
    :param render_mode: None or ``"rgb_array"`` (the observation as a row of grey cells).
    :param split: ``"train"`` or ``"test"`` (the same cues, see above).
    :param resample_task: draw a new cue at every reset (True) or keep it (False).

    >>> env = CueRecall(n_cues=2, delay=3)
    >>> obs, info = env.reset(seed=0, options={"task": 1})
    >>> obs
    array([0., 1., 0.], dtype=float32)
    >>> for _ in range(3):
    ...     obs, reward, terminated, truncated, info = env.step(0)
    >>> env.step(1)[1:]  # the query step: report cue 1
    (1.0, True, False, {'is_success': True, 'success': True})
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        n_cues: int = 2,
        delay: int = 8,
        render_mode: str | None = None,
        *,
        split: str = "train",
        resample_task: bool = True,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        if isinstance(n_cues, bool) or int(n_cues) != n_cues or n_cues < 2:
            raise ValueError(f"n_cues must be an integer >= 2, got {n_cues!r}")
        if isinstance(delay, bool) or int(delay) != delay or delay < 1:
            raise ValueError(f"delay must be an integer >= 1, got {delay!r}")
        self.n_cues = int(n_cues)
        self.delay = int(delay)
        self.observation_space = spaces.Box(0.0, 1.0, (self.n_cues + 1,), dtype=np.float32)
        self.action_space = spaces.Discrete(self.n_cues)
        self._t = 0

    def sample_task(self, rng: np.random.Generator) -> int:
        """The cue, uniform over ``[0, n_cues)`` (both splits)."""
        return int(rng.integers(self.n_cues))

    def validate_task(self, task: Any) -> None:
        if isinstance(task, bool) or not isinstance(task, (int, np.integer)) or not 0 <= task < self.n_cues:
            raise ValueError(f"a CueRecall task is the cue, an int in [0, {self.n_cues}), got {task!r}")

    def _observation(self) -> np.ndarray:
        obs = np.zeros(self.n_cues + 1, dtype=np.float32)
        if self._t == 0:
            obs[self._task] = 1.0
        elif self._t == self.delay:
            obs[-1] = 1.0
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._task = int(self._select_task(options))
        self._t = 0
        return self._observation(), {}

    def step(self, action: np.int64 | int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._t == self.delay:
            success = int(action) == self._task
            return self._observation(), float(success), True, False, {"is_success": success, "success": success}
        self._t += 1
        return self._observation(), 0.0, False, False, {"is_success": False, "success": False}

    def render(self) -> np.ndarray | None:
        """The current observation as an RGB image ``[16, 16 * (n_cues + 1), 3]``: white = 1."""
        if self.render_mode != "rgb_array":
            return None
        row = (self._observation() * 255).astype(np.uint8)
        return np.repeat(np.repeat(row[None, :, None], 16, axis=0), 16, axis=1).repeat(3, axis=2)
