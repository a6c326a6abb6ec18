"""GoalSearch: the 2D Goal-Search maze of the thesis (§2.5.1, Fig. 2.1), adapted from Oh et al. [146].

The agent starts at the topmost cell of a random maze. An indicator tile right above the start is
green or blue; two goal tiles, red and teal, lie on random cells. Blue means the teal goal is the
correct one, green the red goal. Reaching the correct goal gives +1, the wrong one -1, and either
ends the episode. The indicator is out of view once the agent leaves the start, so it has to
remember it while it searches.

What the thesis fixes, and what we chose where it is silent:

* **Maze size** is the side of the wall grid (``sb3_memory.envs.maze``: ``2 n + 1`` squares for
  ``n x n`` cells), so the 15x15 Neural Map has one pixel per square. Sizes are odd, drawn uniformly
  from ``maze_sizes`` (default 7, 9, 11, 13, 15). The thesis tables split 7-11 from 13-15, and
  ``info["maze_size"]`` allows the same split.
* **Start**: the top-row cell ``(1, c)`` in the middle column (``c = 2 (n // 2) + 1``), facing
  south. The indicator is the border tile ``(0, c)`` just above it: fixed, near the start, "at the
  top of the maze" (Fig. 2.1a), and never in the way.
* **Goals** lie on two distinct cells other than the start. They are placed so that each one can be
  reached without stepping on the other, within ``TRAIN_EPISODE_STEPS`` (100) actions, so an
  oracle solves every episode. The mazes are trees, and for about half of all uniform placements
  (52-55% at every size) one goal lies on the other's only path from the start. With the
  indicator naming the far goal, about a quarter of all episodes would then be unwinnable, and the
  thesis's best agents solve up to 98% of mazes, so its placements cannot have allowed that.
  Placements that pass this rule but need more than 100 actions are rare (under 1% at size 15).
* **Actions** (the thesis does not list them): ``Discrete(4)``: 0 forward, 1 backward (one square
  along the heading, or none if a wall is there), 2 turn left, 3 turn right (a quarter turn in
  place). We chose egocentric moves because the thesis gives its baselines the orientation and the
  previous velocity as separate inputs, and a backward step moves against the heading. The
  ego-motion signal of ``sb3_memory.envs.base`` (forward in {-1, 0, 1}) is built for such moves.
  The exact action list of [146] is not given in the thesis.
* **Observation** (the thesis gives no size; it shows the red box of Fig. 2.1): a north-up
  ``view_size x view_size`` window centred on the agent (default 5x5, outside the maze reads as
  wall), followed by the one-hot heading. The result is a flat ``Box(0, 1, (view_size**2 * 5 + 4,))``
  of float32: the window ``[view_size, view_size, 5]`` in row-major order, with channels
  ``VIEW_CHANNELS`` (wall, green indicator, blue indicator, red goal, teal goal; floor is all zero),
  then the heading ``[4]`` (north, east, south, west). Every window shows the indicator from the
  start.
* **Horizon**: ``max_episode_steps`` (default ``TRAIN_EPISODE_STEPS`` = 100). The thesis evaluates
  with ``EVAL_EPISODE_STEPS`` = 500. Running out of steps truncates the episode. Through
  ``gym.make("sb3_memory/GoalSearch-v0", max_episode_steps=500)``, gymnasium's ``TimeLimit``
  applies the horizon (100 when none is given).
* **Held-out mazes**: 1000 layouts over the default sizes (``held_out_count``): 12 of size 7 and
  247 of each larger size. Size 7 has 3x3 cells and only 192 perfect mazes, and the recursive
  back-tracker draws just 88 of them, so a fair share of 200 would leave training almost nothing.
  The 12 held out carry about 17% of the generator's probability at size 7. The held-out identity
  is the layout alone, as the thesis tests on "maze geometries that have never been seen during
  training". Goals and indicator are drawn afresh in each test episode, as in its Doom protocol
  (§2.5.2). ``split="test"`` draws a size, then one of that size's held-out layouts.
  ``split="train"`` rejects every held-out layout (``sample_maze``), so the two splits are
  disjoint by construction.

Random-policy success with the default options (uniform actions, 10,000 episodes; the test
``test_random_policy_success_rate`` guards it): 15% of training episodes at horizon 100 (20% at
sizes 7-11, 7% at 13-15), and 29% at horizon 500 on either split. The thesis reports 38.1%
(train, horizon 100; 41.9% and 25.7%) and 38.8% (test, horizon 500) in Table 2.1. Its mazes must be
easier to stumble through than ours, and the text does not say how.

``info`` at every step: ``success`` and ``is_success`` (the correct goal is reached), ``correct_goal``, ``wrong_goal``,
``maze_size``, and ``visited_fraction`` (the share of the maze's open squares visited so far, the
start included). With ``position_signals=True`` the observation is a Dict with the keys of
``sb3_memory.envs.base`` (wall-grid ``(row, col)``, heading, ego-motion).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs.base import (
    HEADING_STEPS,
    OBSERVATION_KEY,
    TaskEnv,
    add_position_signals,
    grid_ego_motion,
    position_signals,
)
from sb3_memory.envs.grid import shortest_paths, turn_move_successors
from sb3_memory.envs.maze import sample_maze

TRAIN_EPISODE_STEPS = 100
EVAL_EPISODE_STEPS = 500
MAZE_SIZES = (7, 9, 11, 13, 15)
FORWARD, BACKWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
NORTH, EAST, SOUTH, WEST = 0, 1, 2, 3
START_HEADING = SOUTH
GREEN, BLUE = 0, 1  # indicator values: green -> the red goal is correct, blue -> the teal goal
VIEW_CHANNELS = ("wall", "green_indicator", "blue_indicator", "red_goal", "teal_goal")

# Tile codes of the internal grid; channel k of the view is tile code k + 1 (floor has no channel).
_FLOOR, _WALL, _GREEN, _BLUE, _RED, _TEAL = range(6)
_COLOURS = np.array([[255, 255, 255], [60, 60, 60], [0, 200, 0], [0, 0, 255], [230, 0, 0], [0, 200, 200]], dtype=np.uint8)
_AGENT_COLOUR = np.array([255, 220, 0], dtype=np.uint8)
_VIEW_BOX_COLOUR = np.array([255, 0, 0], dtype=np.uint8)


def held_out_count(maze_size: int) -> int:
    """How many held-out layouts the test split has for one maze size (1000 over the default sizes)."""
    return 12 if maze_size == 7 else 247


def start_cell(maze_size: int) -> tuple[int, int]:
    """The start ``(row, col)``: the top-row cell in the middle column; the indicator is just above it."""
    n_cells = (maze_size - 1) // 2
    return 1, 2 * (n_cells // 2) + 1


@dataclass(eq=False)
class GoalSearchTask:
    """One Goal-Search task: a layout, the two goal cells and the indicator colour.

    :param walls: the wall grid ``[S, S]`` (True = wall), S the maze size.
    :param red_goal: ``(row, col)`` of the red goal; :param teal_goal: of the teal goal.
    :param indicator: ``GREEN`` (0: the red goal is correct) or ``BLUE`` (1: the teal goal is).
    """

    walls: np.ndarray
    red_goal: tuple[int, int]
    teal_goal: tuple[int, int]
    indicator: int

    @property
    def maze_size(self) -> int:
        return int(self.walls.shape[0])

    @property
    def correct_goal(self) -> tuple[int, int]:
        return self.teal_goal if self.indicator == BLUE else self.red_goal

    @property
    def wrong_goal(self) -> tuple[int, int]:
        return self.red_goal if self.indicator == BLUE else self.teal_goal


def _state(walls: np.ndarray, cell: tuple[int, int], heading: int) -> int:
    """The index of ``(cell, heading)`` in the successor tables of :func:`~sb3_memory.envs.grid.turn_move_successors`."""
    return (int(cell[0]) * walls.shape[1] + int(cell[1])) * 4 + int(heading)


def plan_actions(
    walls: np.ndarray, cell: tuple[int, int], heading: int, goal: tuple[int, int], avoid: tuple[int, int] | None = None
) -> list[int] | None:
    """A shortest action sequence from ``(cell, heading)`` to ``goal`` that never enters ``avoid``.

    :return: the actions, or None if ``goal`` cannot be reached.
    """
    enterable = ~walls
    if avoid is not None:
        enterable[avoid] = False
    successors = turn_move_successors(~walls, enterable, backward=True)  # columns: FORWARD, BACKWARD, TURN_LEFT, TURN_RIGHT
    _, path = shortest_paths(successors, _state(walls, goal, 0) + np.arange(4))
    plan = path(_state(walls, cell, heading))
    return None if plan is None else plan[0]


class GoalSearch(TaskEnv[Any, np.int64]):
    """Find the goal whose colour the indicator at the start names, in a random maze (module docstring).

    :param maze_sizes: wall-grid sides to draw from, uniformly (odd, >= 7).
    :param view_size: side of the observed window around the agent (odd, >= 3).
    :param max_episode_steps: the horizon (``TRAIN_EPISODE_STEPS`` for training,
        ``EVAL_EPISODE_STEPS`` for the thesis's evaluation); None leaves it to an outer ``TimeLimit``.
    :param split: ``"train"`` or ``"test"`` (the held-out layouts).
    :param resample_task: draw a new task at every reset (see ``sb3_memory.envs.base``).
    :param position_signals: add the position, heading and ego-motion keys (a Dict observation).
    :param render_mode: None or ``"rgb_array"`` (a top-down view, as in Fig. 2.1a).

    >>> env = GoalSearch(maze_sizes=(9,))
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["maze_size"]
    ((129,), 9)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}  # noqa: RUF012

    def __init__(
        self,
        *,
        maze_sizes: tuple[int, ...] = MAZE_SIZES,
        view_size: int = 5,
        max_episode_steps: int | None = TRAIN_EPISODE_STEPS,
        split: str = "train",
        resample_task: bool = True,
        position_signals: bool = False,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        maze_sizes = tuple(int(size) for size in maze_sizes)
        if not maze_sizes or any(size < 7 or size % 2 == 0 for size in maze_sizes):
            raise ValueError(
                f"maze_sizes must be odd wall-grid sides >= 7 (smaller mazes are too few to hold out), got {maze_sizes}"
            )
        if view_size < 3 or view_size % 2 == 0:
            raise ValueError(f"view_size must be odd and at least 3, got {view_size}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be at least 1, got {max_episode_steps}")
        self.maze_sizes = maze_sizes
        self.view_size = int(view_size)
        self.view_shape = (self.view_size, self.view_size, len(VIEW_CHANNELS))
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.position_signals = bool(position_signals)
        self._map_shape = (max(maze_sizes), max(maze_sizes))
        self._obs_size = int(np.prod(self.view_shape)) + 4
        flat = spaces.Box(0.0, 1.0, (self._obs_size,), dtype=np.float32)
        self.observation_space = add_position_signals(flat, self._map_shape) if self.position_signals else flat
        self.action_space = spaces.Discrete(4)
        self._cell = np.zeros(2, dtype=np.int64)
        self._heading = START_HEADING
        self._ego_motion = np.zeros(3, dtype=np.float32)

    # -- tasks ---------------------------------------------------------------------------------

    def sample_task(self, rng: np.random.Generator) -> GoalSearchTask:
        """Draw a size, a layout of this split, goal cells and the indicator colour."""
        size = int(self.maze_sizes[int(rng.integers(len(self.maze_sizes)))])
        n_cells = (size - 1) // 2
        for _ in range(100):
            walls = sample_maze(n_cells, n_cells, rng, self.split, held_out_count(size))
            goals = self._place_goals(walls, rng)
            if goals is not None:
                return GoalSearchTask(walls, goals[0], goals[1], int(rng.integers(2)))
        raise RuntimeError(f"found no maze of size {size} with room for two reachable goals")

    @staticmethod
    def _place_goals(walls: np.ndarray, rng: np.random.Generator) -> tuple[tuple[int, int], tuple[int, int]] | None:
        """Two cells, each reachable within ``TRAIN_EPISODE_STEPS`` without entering the other (or None).

        A pair is accepted when the shortest action sequence to each goal avoids the other goal.
        In a tree maze that is exactly when neither goal lies on the other's path from the start.
        """
        size = walls.shape[0]
        start = start_cell(size)
        # Every move has an inverse (forward/backward, left/right), so the fewest actions to the start
        # state are the fewest from it, and a path from a cell to the start is one from the start, reversed.
        successors = turn_move_successors(~walls, backward=True)
        distance, path = shortest_paths(successors, _state(walls, start, START_HEADING))
        per_heading = distance.reshape(size, size, 4)
        cost, heading = per_heading.min(axis=2), per_heading.argmin(axis=2)
        cells = [
            (row, col)
            for row in range(1, size, 2)
            for col in range(1, size, 2)
            if (row, col) != start and cost[row, col] <= TRAIN_EPISODE_STEPS
        ]
        if len(cells) < 2:
            return None

        def plan_squares(cell: tuple[int, int], last_heading: int) -> set[int]:
            """The squares that a shortest plan to ``cell`` passes, as flat indices (in a tree maze, every one does)."""
            state = _state(walls, cell, last_heading)
            found = path(state)
            assert found is not None, f"{cell} is within reach"
            return {state // 4} | {entered // 4 for entered in found[1]}

        for _ in range(50):
            first, second = rng.choice(len(cells), 2, replace=False)
            red, teal = cells[int(first)], cells[int(second)]
            red_plan, teal_plan = plan_squares(red, heading[red]), plan_squares(teal, heading[teal])
            if teal[0] * size + teal[1] not in red_plan and red[0] * size + red[1] not in teal_plan:
                return red, teal
        return None

    def validate_task(self, task: Any) -> None:
        if not isinstance(task, GoalSearchTask):
            raise ValueError(f"a GoalSearch task is a GoalSearchTask, got {type(task).__name__}")
        walls = np.asarray(task.walls)
        size = walls.shape[0] if walls.ndim == 2 else -1
        if walls.dtype != bool or walls.shape != (size, size) or size % 2 == 0 or not 7 <= size <= self._map_shape[0]:
            raise ValueError(
                f"walls must be a square bool grid of odd side 7..{self._map_shape[0]}, got {walls.dtype} {walls.shape}"
            )
        if not (walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()):
            raise ValueError("the maze border must be wall")
        goals = [tuple(int(x) for x in goal) for goal in (task.red_goal, task.teal_goal)]
        for goal in goals:
            if len(goal) != 2 or not (0 <= goal[0] < size and 0 <= goal[1] < size) or walls[goal]:
                raise ValueError(f"goal {goal} is not an open square of the maze")
        if goals[0] == goals[1] or start_cell(size) in goals:
            raise ValueError("the two goals and the start must be three different squares")
        if task.indicator not in (GREEN, BLUE):
            raise ValueError(f"indicator must be GREEN (0) or BLUE (1), got {task.indicator!r}")

    # -- episode -------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        task: GoalSearchTask = self._select_task(options)
        walls = task.walls
        size = task.maze_size
        start = start_cell(size)
        self._walls = walls
        self._correct = (int(task.correct_goal[0]), int(task.correct_goal[1]))
        self._wrong = (int(task.wrong_goal[0]), int(task.wrong_goal[1]))
        tiles = np.where(walls, _WALL, _FLOOR)
        tiles[start[0] - 1, start[1]] = _GREEN if task.indicator == GREEN else _BLUE
        tiles[tuple(task.red_goal)] = _RED
        tiles[tuple(task.teal_goal)] = _TEAL
        self._tiles = tiles
        pad = self.view_size // 2
        padded = np.pad(tiles, pad, constant_values=_WALL)
        # One-hot tiles with the border padded, so the window of any square is a plain slice.
        self._view_grid = (padded[..., None] == np.arange(1, len(VIEW_CHANNELS) + 1)).astype(np.float32)
        self._cell = np.array(start, dtype=np.int64)
        self._heading = START_HEADING
        self._ego_motion = np.zeros(3, dtype=np.float32)
        self._t = 0
        self._visited = np.zeros_like(walls)
        self._visited[start] = True
        self._n_visited = 1
        self._n_open = int((~walls).sum())
        return self._observation(), self._with_is_success(self._info(correct=False, wrong=False), new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not 0 <= action < 4:
            raise ValueError(f"action must be in 0..3, got {action}")
        previous_cell, previous_heading = self._cell, self._heading
        if action in (FORWARD, BACKWARD):
            target = self._cell + (HEADING_STEPS[self._heading] if action == FORWARD else -HEADING_STEPS[self._heading])
            if not self._walls[target[0], target[1]]:
                self._cell = target
        else:
            self._heading = (self._heading + (1 if action == TURN_RIGHT else -1)) % 4
        if self.position_signals:
            self._ego_motion = grid_ego_motion(previous_cell, self._cell, previous_heading, self._heading)
        self._t += 1
        row, col = int(self._cell[0]), int(self._cell[1])
        if not self._visited[row, col]:
            self._visited[row, col] = True
            self._n_visited += 1
        correct, wrong = (row, col) == self._correct, (row, col) == self._wrong
        reward = 1.0 if correct else -1.0 if wrong else 0.0
        terminated = correct or wrong
        truncated = not terminated and self.max_episode_steps is not None and self._t >= self.max_episode_steps
        return self._observation(), reward, terminated, truncated, self._with_is_success(self._info(correct=correct, wrong=wrong))

    def _observation(self) -> Any:
        row, col = self._cell
        window = self._view_grid[row : row + self.view_size, col : col + self.view_size]
        obs = np.zeros(self._obs_size, np.float32)
        obs[: window.size] = window.ravel()
        obs[window.size + self._heading] = 1.0
        if not self.position_signals:
            return obs
        return {OBSERVATION_KEY: obs, **position_signals(self._cell, self._heading, self._ego_motion)}

    def _info(self, *, correct: bool, wrong: bool) -> dict[str, Any]:
        return {
            "success": correct,
            "correct_goal": correct,
            "wrong_goal": wrong,
            "maze_size": int(self._walls.shape[0]),
            "visited_fraction": self._n_visited / self._n_open,
        }

    def oracle_actions(self) -> list[int]:
        """The shortest action sequence from the current state to the correct goal (reads the task).

        It never enters the wrong goal; task sampling guarantees such a path exists from the start.
        """
        plan = plan_actions(self._walls, (int(self._cell[0]), int(self._cell[1])), self._heading, self._correct, self._wrong)
        if plan is None:
            raise RuntimeError("the correct goal cannot be reached from here without entering the wrong one")
        return plan

    def render(self) -> np.ndarray | None:
        """Top-down RGB view ``[8 S, 8 S, 3]``: walls grey, the agent yellow with a black mark on its
        heading side, goals red/teal, the indicator green/blue and the observed window outlined in red."""
        if self.render_mode != "rgb_array":
            return None
        tile = 8
        image = np.repeat(np.repeat(_COLOURS[self._tiles], tile, axis=0), tile, axis=1)
        row, col = (int(x) * tile for x in self._cell)
        image[row : row + tile, col : col + tile] = _AGENT_COLOUR
        d_row, d_col = HEADING_STEPS[self._heading]
        mark_row, mark_col = row + 3 + 3 * d_row, col + 3 + 3 * d_col
        image[max(mark_row, row) : min(mark_row + 2, row + tile), max(mark_col, col) : min(mark_col + 2, col + tile)] = 0
        half = self.view_size // 2
        top, left = max(row - half * tile, 0), max(col - half * tile, 0)
        bottom, right = min(row + (half + 1) * tile, image.shape[0]) - 1, min(col + (half + 1) * tile, image.shape[1]) - 1
        image[top, left : right + 1] = image[bottom, left : right + 1] = _VIEW_BOX_COLOUR
        image[top : bottom + 1, left] = image[top : bottom + 1, right] = _VIEW_BOX_COLOUR
        return image
