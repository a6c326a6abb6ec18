"""I-Maze (thesis §7.5.1): remember an indicator seen at the top of an "I" to pick a bottom corner.

The maze is a ``size x size`` grid (border walls included) shaped like an "I": a corridor along
the top row, one down the central column and one along the bottom row. The agent starts in the
top-left corner; the top-right corner holds an indicator tile, green or red, that says which
bottom corner is the goal (green: bottom-left, red: bottom-right). Entering the goal gives
reward 1 and ends the episode; entering the other bottom corner ends it with no reward. In the
15 x 15 maze a shaping reward of 0.01 is paid the first time in an episode the agent enters each
cell of the central column.

The agent sees a single row of pixels: its own cell and the cells straight ahead, as far as the
maze dimension, up to and including the first wall (everything behind it is occluded). It has
to carry the indicator's colour in memory from the top corridor to the bottom one.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs import grid
from sb3_memory.envs.base import TaskEnv, add_position_signals, position_signals
from sb3_memory.envs.grid import EGO_STILL, STEPS, grid_step, heading_arrow, turn_move_action, turn_move_distances

# The actions: those of every forward/turn grid env, and a no-op.
FORWARD, TURN_LEFT, TURN_RIGHT, NOOP = grid.FORWARD, grid.TURN_LEFT, grid.TURN_RIGHT, 3
GREEN, RED = 0, 1  # the task: indicator colour; green -> bottom-left goal, red -> bottom-right goal

# Channels of an observed pixel. A free cell has none set; occluded pixels (behind the first wall)
# are all zeros too, which is unambiguous because the wall in front of them is always visible.
WALL_CHANNEL, GREEN_CHANNEL, RED_CHANNEL = 0, 1, 2

# Thesis defaults per maze size: horizon, and the shaping reward of the central column.
THESIS_HORIZONS = {9: 150, 15: 350}
THESIS_SHAPING = {9: 0.0, 15: 0.01}


def imaze_walls(size: int) -> np.ndarray:
    """The wall grid ``[size, size]`` (True = wall) of the I-shaped maze of odd ``size`` >= 5."""
    walls = np.ones((size, size), dtype=bool)
    walls[1, 1:-1] = False
    walls[size - 2, 1:-1] = False
    walls[1:-1, size // 2] = False
    return walls


@lru_cache(maxsize=16)
def _view_tables(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Every observation, precomputed so that a step is a lookup.

    :return: ``views [2, size, size, 4, 3, size]`` (indicator colour, row, col, heading, channel,
        distance) and ``sees_indicator [size, size, 4]``; both read-only.
    """
    walls = imaze_walls(size)
    indicator = (1, size - 2)
    views = np.zeros((2, size, size, 4, 3, size), dtype=np.float32)
    sees = np.zeros((size, size, 4), dtype=bool)
    for row, col in np.argwhere(~walls).tolist():
        for heading in range(4):
            d_row, d_col = STEPS[heading]
            for distance in range(size):
                r, c = row + distance * d_row, col + distance * d_col
                if walls[r, c]:  # the border guarantees a wall before leaving the grid
                    views[:, row, col, heading, WALL_CHANNEL, distance] = 1.0
                    break
                if (r, c) == indicator:
                    views[GREEN, row, col, heading, GREEN_CHANNEL, distance] = 1.0
                    views[RED, row, col, heading, RED_CHANNEL, distance] = 1.0
                    sees[row, col, heading] = True
    views.setflags(write=False)
    sees.setflags(write=False)
    return views, sees


@lru_cache(maxsize=16)
def _goal_distances(size: int, indicator: int) -> np.ndarray:
    walls = imaze_walls(size)
    goal, other = (size - 2, 1), (size - 2, size - 2)
    if indicator == RED:
        goal, other = other, goal
    dist = turn_move_distances(~walls, goal, frozenset({other}))
    dist.setflags(write=False)
    return dist


class IMaze(TaskEnv[Any, np.int64]):
    """The I-Maze of thesis §7.5.1: read the indicator at the top, enter the matching bottom corner.

    **Layout** (``size`` odd >= 5, border walls included): free cells are the top row
    ``(1, 1..size-2)``, the central column ``(1..size-2, size // 2)`` and the bottom row
    ``(size-2, 1..size-2)``. The agent starts at ``(1, 1)``; the indicator is at ``(1, size-2)``;
    the goals are the bottom corners ``(size-2, 1)`` (left) and ``(size-2, size-2)`` (right).

    **Task**: the indicator colour, an int — :data:`GREEN` (0, the goal is bottom-left) or
    :data:`RED` (1, bottom-right). The layout is fixed, so the task space has two values and both
    splits draw from it with equal probability: ``split="test"`` is the same distribution
    (I-Maze measures memory over a long horizon, not generalisation to unseen layouts).

    **Observation** ``Box(0, 1, (3, size), float32)``: the row of pixels from the agent's cell
    (distance 0) straight ahead to distance ``size - 1``; channel 0 = wall, 1 = green indicator,
    2 = red indicator; the first wall is shown, pixels behind it are zeros (occluded). With
    ``position_signals=True`` it is a Dict: ``"observation"`` plus ``"position"``, ``"heading"``,
    ``"ego_motion"`` (see :mod:`sb3_memory.envs.base`; positions are in the ``size x size`` grid).

    **Actions** ``Discrete(4)``: 0 forward (into a wall: no change), 1 turn left, 2 turn right,
    3 do nothing.

    **Reward and ends**: 1 and ``terminated`` on entering the goal; 0 and ``terminated`` on entering
    the other bottom corner; ``shaping_reward`` on first entering each central-column cell
    (including the junctions with the top and bottom rows) in an episode; ``truncated`` after
    ``horizon`` steps (``terminated`` with ``timeout_terminates=True``).

    **info** (every step and at reset): ``"success"`` and ``"is_success"`` (the goal was entered), ``"goal_reached"``
    (either bottom corner was entered: success rate 0.5 with this True means goals are reached
    but the indicator is not used, the local optimum of thesis Fig. 7.7), ``"indicator_seen"``
    (the indicator has been in view this episode).

    **Scores**: uniform random actions (4000 episodes) — 9 x 9: success 0.014, goal reached 0.032,
    return 0.014; 15 x 15: success 0.004, goal reached 0.007, return 0.033 (mostly shaping). The
    oracle :func:`oracle_action` — success 1.0, return 1.0 (9 x 9) and 1.13 (15 x 15: the goal and
    all 13 column cells, the most an episode can give).

    :param size: maze side in cells, border included (odd, >= 5); the thesis uses 9 and 15.
    :param horizon: steps before truncation; None gives the thesis's 150 (9 x 9) or 350 (15 x 15)
        and must be given for other sizes.
    :param shaping_reward: reward for first entering each central-column cell; None gives the
        thesis's 0 (9 x 9) or 0.01 (15 x 15), and 0.01 for other sizes >= 15, else 0.
    :param start_heading: heading at the start (0 north, 1 east, 2 south, 3 west); None draws it
        uniformly at every reset.
    :param position_signals: add the position-signal keys to the observation.
    :param timeout_terminates: end the episode at the horizon with ``terminated`` instead of
        ``truncated``. The thesis's I-Maze episode "ends without a reward" at its horizon H, a true
        end of the episode (its agents do not bootstrap there); SB3 bootstraps a truncated episode
        with the value of its last observation, which makes running out the clock worth about as
        much as entering a corner.
    :param render_mode: None or ``"rgb_array"``.
    :param split: ``"train"`` or ``"test"`` (the same two tasks, see above).
    :param resample_task: draw a new indicator colour at every reset.

    >>> env = IMaze(size=9)
    >>> obs, info = env.reset(seed=0, options={"task": RED})
    >>> obs.shape, env.horizon
    ((3, 9), 150)
    >>> env.step(TURN_RIGHT)[1]
    0.0
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}  # noqa: RUF012

    def __init__(
        self,
        size: int = 9,
        *,
        horizon: int | None = None,
        shaping_reward: float | None = None,
        start_heading: int | None = None,
        position_signals: bool = False,
        timeout_terminates: bool = False,
        render_mode: str | None = None,
        split: str = "train",
        resample_task: bool = True,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        if not isinstance(size, (int, np.integer)) or size < 5 or size % 2 == 0:
            raise ValueError(f"size must be an odd integer >= 5, got {size!r}")
        size = int(size)
        if horizon is None:
            if size not in THESIS_HORIZONS:
                raise ValueError(f"horizon must be given for sizes other than {sorted(THESIS_HORIZONS)}, got size {size}")
            horizon = THESIS_HORIZONS[size]
        if horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        if shaping_reward is None:
            shaping_reward = THESIS_SHAPING.get(size, 0.01 if size >= 15 else 0.0)
        if shaping_reward < 0:
            raise ValueError(f"shaping_reward must be >= 0, got {shaping_reward}")
        if start_heading is not None and start_heading not in range(4):
            raise ValueError(f"start_heading must be None or in 0..3, got {start_heading!r}")
        self.size = size
        self.horizon = int(horizon)
        self.shaping_reward = float(shaping_reward)
        self.start_heading = start_heading
        self.position_signals = bool(position_signals)
        self.timeout_terminates = bool(timeout_terminates)

        self._walls = imaze_walls(size)
        self._views, self._sees_indicator = _view_tables(size)
        self._centre = size // 2
        self.start = (1, 1)
        self.indicator_cell = (1, size - 2)
        self.goal_cells = ((size - 2, 1), (size - 2, size - 2))  # indexed by the task

        self.action_space = spaces.Discrete(4)
        view_space = spaces.Box(0.0, 1.0, (3, size), dtype=np.float32)
        self.observation_space = add_position_signals(view_space, (size, size)) if self.position_signals else view_space

        self._row, self._col, self._heading = 1, 1, 1
        self._t = 0
        self._column_visited = np.zeros(size, dtype=bool)  # rows of the central column entered this episode
        self._success = self._goal_reached = self._indicator_seen = False

    # -- tasks ---------------------------------------------------------------------------------------

    def sample_task(self, rng: np.random.Generator) -> int:
        """A uniformly drawn indicator colour (:data:`GREEN` or :data:`RED`); both splits alike."""
        return int(rng.integers(2))

    def validate_task(self, task: Any) -> None:
        if isinstance(task, (bool, np.bool_)) or not isinstance(task, (int, np.integer)) or task not in (GREEN, RED):
            raise ValueError(f"an IMaze task is the indicator colour, 0 (green) or 1 (red), got {task!r}")

    # -- episode -------------------------------------------------------------------------------------

    def _observation(self, ego_motion: np.ndarray) -> Any:
        view = self._views[self._task, self._row, self._col, self._heading].copy()
        if not self.position_signals:
            return view
        return {"observation": view, **position_signals(np.array([self._row, self._col]), self._heading, ego_motion.copy())}

    def _info(self) -> dict[str, Any]:
        return {"success": self._success, "goal_reached": self._goal_reached, "indicator_seen": self._indicator_seen}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self._task = int(self._select_task(options))
        self._row, self._col = self.start
        self._heading = int(self.np_random.integers(4)) if self.start_heading is None else int(self.start_heading)
        self._t = 0
        self._column_visited[:] = False
        self._success = self._goal_reached = False
        self._indicator_seen = bool(self._sees_indicator[self._row, self._col, self._heading])
        return self._observation(EGO_STILL), self._with_is_success(self._info(), new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not 0 <= action < 4:
            raise ValueError(f"action must be in 0..3, got {action}")
        self._t += 1
        reward = 0.0
        terminated = False
        row, col, self._heading, ego = grid_step(self._walls, self._row, self._col, self._heading, action)
        if (row, col) != (self._row, self._col):
            self._row, self._col = row, col
            if col == self._centre and not self._column_visited[row]:
                self._column_visited[row] = True
                reward += self.shaping_reward
            if row == self.size - 2 and col in (1, self.size - 2):
                terminated = self._goal_reached = True
                self._success = (row, col) == self.goal_cells[self._task]
                reward += float(self._success)
        if self._sees_indicator[self._row, self._col, self._heading]:
            self._indicator_seen = True
        timeout = not terminated and self._t >= self.horizon
        if timeout and self.timeout_terminates:
            terminated, timeout = True, False
        return self._observation(ego), reward, terminated, timeout, self._with_is_success(self._info())

    # -- rendering -----------------------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """Top-down RGB image ``[16 size, 16 size, 3]``: walls black, the cells in view tinted yellow,
        the indicator in its colour, the goal corner blue, the other corner grey, the agent orange."""
        if self.render_mode != "rgb_array":
            return None
        cell = 16
        colours = np.where(self._walls[..., None], 0, 255).astype(np.uint8).repeat(3, axis=2)
        d_row, d_col = STEPS[self._heading]
        row, col = self._row, self._col
        while not self._walls[row, col]:
            colours[row, col] = (255, 240, 170)
            row, col = row + d_row, col + d_col
        colours[self.indicator_cell] = (40, 180, 60) if self._task == GREEN else (220, 40, 40)
        colours[self.goal_cells[self._task]] = (90, 140, 255)
        colours[self.goal_cells[1 - self._task]] = (170, 170, 170)
        image = colours.repeat(cell, axis=0).repeat(cell, axis=1)
        arrow = heading_arrow(cell)[self._heading]
        image[self._row * cell : (self._row + 1) * cell, self._col * cell : (self._col + 1) * cell][arrow] = (255, 140, 0)
        return image


def oracle_action(env: IMaze) -> int:
    """The action of a shortest path to the goal that the (hidden) task names: success 1.0.

    On the 15 x 15 maze the shortest path runs down the whole central column, so it also earns
    every shaping reward (return 1.13, the most an episode can give).

    :param env: an :class:`IMaze` after ``reset``.
    """
    env = env.unwrapped  # type: ignore[assignment]
    other = frozenset({env.goal_cells[1 - env.task]})
    return turn_move_action(_goal_distances(env.size, env.task), ~env._walls, env._row, env._col, env._heading, other)
