"""MontyHall: N doors, one small prize, many bombs, and a safe NOOP (thesis §5.2-5.3, Fig. 5.3).

One initial state and ``n_doors + 1`` absorbing choices. Action 0 is the NOOP: the episode ends with
reward 0. Action ``1 + d`` opens door ``d``: the one good door gives +0.1, every other door -1.
Each episode is a single step. The good door is the task: it stays the same across resets until a
reset draws a new one, so a meta-episode of several trials (RL², ERL², CEMRL) can find it by
exploration and then exploit it. A policy that maximises the return of every trial learns the NOOP
(the risk-averse collapse of RL² that the thesis reports); the optimum needs risky exploration.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs.base import TaskEnv

NOOP = 0

# Render colours: closed door, NOOP cell, opened good door (gold), opened bad door (bomb red).
_CLOSED = np.array([120, 80, 40], dtype=np.uint8)
_NOOP_COLOUR = np.array([90, 90, 90], dtype=np.uint8)
_GOLD = np.array([230, 190, 30], dtype=np.uint8)
_BOMB = np.array([200, 30, 30], dtype=np.uint8)


class MontyHall(TaskEnv[np.ndarray, np.int64]):
    """N-Monty-Hall: pick the one good door out of ``n_doors``, or play safe with the NOOP.

    Observation ``Box(0, 1, (1,))``, always zero: the thesis's class has a single initial state, so
    the observation carries nothing; what the agent learns about the task comes from the previous
    actions and rewards that a meta-episode wrapper feeds it. Action ``Discrete(n_doors + 1)``:
    0 is the NOOP, ``1 + d`` opens door ``d``. Every episode lasts one step and terminates.

    The task is the good door, an ``int`` in ``[0, n_doors)``, drawn uniformly. There are no
    held-out tasks (the family is ``n_doors`` values, all of which training must see), so
    ``split="test"`` draws from the same distribution as ``"train"``.

    ``info`` (the metrics of the thesis's Tab. 5.1) at the step:

    * ``"success"`` and ``"is_success"`` — the good door was opened (at reset ``is_success`` alone);
    * ``"goal_entered"`` — the door opened, or -1 for the NOOP (the "visited goals" count of an
      exploration phase is the number of distinct non-negative values over its trials);
    * ``"goal_reward"`` — the reward of the door opened (0 for the NOOP).

    Scores per episode (``n_doors=10``): the oracle (:func:`oracle_action`) gets 0.1 with success 1;
    a uniformly random policy gets ``(0.1 - 9) / 11 = -0.809`` with success ``1 / 11 = 0.091``
    (measured: -0.809 and 0.091 over 100,000 episodes); the NOOP policy gets 0.

    :param n_doors: number of doors N (>= 2); the thesis uses 10 ("10-Monty-Hall").
    :param good_reward: reward of the good door (+0.1).
    :param bad_reward: reward of every other door (-1).
    :param noop_reward: reward of the NOOP (0).
    :param split: ``"train"`` or ``"test"`` (the same distribution here, see above).
    :param resample_task: draw a new good door at every reset (True) or keep it (False).
    :param render_mode: None or ``"rgb_array"`` (the NOOP cell and a row of doors).

    >>> env = MontyHall(n_doors=10)
    >>> obs, info = env.reset(seed=0, options={"task": 3})
    >>> env.step(1 + 3)[1:4]
    (0.1, True, False)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}  # noqa: RUF012

    def __init__(
        self,
        n_doors: int = 10,
        good_reward: float = 0.1,
        bad_reward: float = -1.0,
        noop_reward: float = 0.0,
        *,
        split: str = "train",
        resample_task: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        if int(n_doors) != n_doors or n_doors < 2:
            raise ValueError(f"n_doors must be an integer >= 2, got {n_doors}")
        self.n_doors = int(n_doors)
        self.good_reward = float(good_reward)
        self.bad_reward = float(bad_reward)
        self.noop_reward = float(noop_reward)
        self.observation_space = spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
        self.action_space = spaces.Discrete(self.n_doors + 1)
        self._observation = np.zeros(1, dtype=np.float32)
        self._opened = -1  # the door opened in this episode, -1 before the step or after the NOOP

    def sample_task(self, rng: np.random.Generator) -> int:
        """The good door, uniform over ``[0, n_doors)`` (both splits)."""
        return int(rng.integers(self.n_doors))

    def validate_task(self, task: Any) -> None:
        if isinstance(task, bool) or not isinstance(task, (int, np.integer)) or not 0 <= task < self.n_doors:
            raise ValueError(f"a MontyHall task is the good door, an int in [0, {self.n_doors}), got {task!r}")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._select_task(options)
        self._task = int(self._task)
        self._opened = -1
        return self._observation.copy(), self._with_is_success({}, new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not 0 <= action <= self.n_doors:
            raise ValueError(f"action must be in [0, {self.n_doors}], got {action}")
        door = action - 1
        reward = self.noop_reward if action == NOOP else self.good_reward if door == self._task else self.bad_reward
        self._opened = door
        info = self._with_is_success({"success": door == self._task, "goal_entered": door, "goal_reward": reward})
        return self._observation.copy(), reward, True, False, info

    def render(self) -> np.ndarray | None:
        """A row of ``n_doors + 1`` cells ``[32, 32 (n_doors + 1), 3]``: the NOOP, then the doors.

        Closed doors are brown; the door opened in this episode is gold (good) or red (bomb).
        """
        if self.render_mode != "rgb_array":
            return None
        cells = np.tile(_CLOSED, (self.n_doors + 1, 1))
        cells[0] = _NOOP_COLOUR
        if self._opened >= 0:
            cells[1 + self._opened] = _GOLD if self._opened == self._task else _BOMB
        image = np.repeat(np.repeat(cells[None], 32, axis=0), 32, axis=1)
        image[:, ::32] = 0  # thin separators between the cells
        return image


def oracle_action(env: MontyHall) -> int:
    """The optimal action of the current task: open the good door (reads the hidden task).

    :param env: a :class:`MontyHall` after ``reset``.
    """
    task = getattr(env.unwrapped, "task", None)
    if task is None:
        raise ValueError("reset the env before asking the oracle")
    return 1 + int(task)
