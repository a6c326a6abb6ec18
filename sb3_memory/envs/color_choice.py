"""ColorChoice: find which of N coloured goals in a room holds the reward (thesis §5.3, Fig. 5.4).

N absorbing goals of distinct colours sit in an empty square room. Each goal hides a reward of +1
(exactly one of them) or -1 (all the others) that no observation reveals: within one episode the
agent can only guess, and entering any goal ends the episode. The task (the goal cells and which
goal is good) stays fixed across the trials of a meta-episode, so a memory agent explores goals in
early trials and walks straight to the good one afterwards. The agent sees only a small rectangle of
pixels in front of it (the blue rectangle of Fig. 5.4).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs import grid
from sb3_memory.envs.base import (
    HEADING_STEPS,
    OBSERVATION_KEY,
    TaskEnv,
    add_position_signals,
    grid_ego_motion,
    in_test_split,
    position_signals,
)
from sb3_memory.envs.images import check_image_scale, scale_image, scaled_image_space

FORWARD, LEFT, RIGHT = grid.FORWARD, grid.TURN_LEFT, grid.TURN_RIGHT  # the actions

# Goal colours, in goal order (goal i always has colour i, so a colour names a goal across trials).
GOAL_COLOURS = np.array(
    [
        [1.0, 0.0, 0.0],  # red
        [0.0, 1.0, 0.0],  # green
        [0.0, 0.0, 1.0],  # blue
        [1.0, 1.0, 0.0],  # yellow
        [1.0, 0.0, 1.0],  # magenta
        [0.0, 1.0, 1.0],  # cyan
        [1.0, 0.5, 0.0],  # orange
        [0.5, 0.0, 1.0],  # purple
    ],
    dtype=np.float32,
)
WALL_COLOUR = np.array([0.5, 0.5, 0.5], dtype=np.float32)
FLOOR_COLOUR = np.array([0.0, 0.0, 0.0], dtype=np.float32)

_CELL_PIXELS = 16  # render scale
_IMAGE_AXES = (0, 1)  # the height and width axes of the view (channel last)


@dataclass(frozen=True)
class ColorChoiceTask:
    """A ColorChoice task.

    :param goals: the ``(row, col)`` room cell of each goal; goal ``i`` has colour ``GOAL_COLOURS[i]``.
    :param good: the index of the goal that gives the positive reward.
    """

    goals: tuple[tuple[int, int], ...]
    good: int


def placement_is_open(goals: tuple[tuple[int, int], ...], room_size: int) -> bool:
    """Whether the free cells of the room form one 4-connected region that touches every goal.

    Placements that fail (a corner cell walled in by two goals, say) would leave a goal unreachable
    or trap a start cell, so :meth:`ColorChoice.sample_task` never draws them.
    """
    return grid.placement_is_open(np.ones((room_size, room_size), dtype=bool), goals)


def placement_in_test_split(goals: tuple[tuple[int, int], ...], room_size: int, test_fraction: float) -> bool:
    """Whether a goal placement is held out for the test split.

    A hash of the room size and the *set* of goal cells decides, so the split is the same on every
    machine, and a held-out configuration of cells stays held out whatever colours sit on it.
    """
    return in_test_split(("color-choice", room_size, tuple(sorted(goals))), test_fraction)


class ColorChoice(TaskEnv[Any, np.int64]):
    """N-Color-Choice: a grid room with ``n_goals`` coloured absorbing goals, one of them rewarding.

    The agent starts on a random free cell facing a random direction (north, east, south, west);
    both are drawn at every reset, independently of the task (``reset(options={"start": (row, col,
    heading)})`` sets them; headings are quarter turns clockwise from north). Actions ``Discrete(3)``: 0 moves one
    cell forward (into a wall: no move), 1 turns left, 2 turns right. Moving onto a goal enters it:
    the episode terminates with the goal's hidden reward (``good_reward`` for the good goal,
    ``bad_reward`` for the others). Every other step gives 0; the episode is truncated after
    ``max_steps`` steps.

    Observation ``Box(0, 1, (view_depth, view_width, 3), float32)``: the RGB colours of the
    ``view_depth x view_width`` cells in front of the agent, in its own frame. Row 0 is the farthest
    row, the last row the one right in front of the agent; column ``view_width // 2`` is straight
    ahead, lower columns to its left. Floor is black, walls (and everything past them) grey, goal
    ``i`` has colour ``GOAL_COLOURS[i]``. With ``position_signals=True`` the observation is a Dict:
    the view under ``"observation"`` plus ``"position"`` (room cell ``(row, col)``), ``"heading"``
    and ``"ego_motion"`` (see :mod:`sb3_memory.envs.base`).

    With ``image_scale=k`` the view is an SB3 image instead, large enough for the ``Cnn*``
    policies from ``k = 8`` on (40 x 40 pixels with the default view; :mod:`sb3_memory.envs.images`):
    ``Box(0, 255, (k view_depth, k view_width, 3), uint8)``, each cell ``k x k`` pixels of its colour
    times 255 (channel last, which SB3 transposes for its CNN).

    The task is a :class:`ColorChoiceTask`: the goal cells (distinct, never walling a free cell or
    a goal in, see :func:`placement_is_open`) and the good goal, both uniform. The test split holds
    out a fixed ``test_fraction`` of the goal placements (by a hash of the set of goal cells,
    :func:`placement_in_test_split`); training never draws one of them.

    ``info`` at every step (the metrics of the thesis's Tab. 5.1): ``"success"`` and ``"is_success"``
    (the good goal was entered; at reset ``is_success`` alone), ``"goal_entered"`` (the index of the
    goal entered at this step, or -1), and ``"goal_reward"`` (its reward, 0 when none). The "visited
    goals" of an exploration phase is the number of distinct entered goals over its trials.

    Scores per episode (defaults, measured over 20,000 episodes): the BFS oracle
    (:func:`oracle_action`) always succeeds, return 1.0, in 6.3 steps on average; a uniformly random
    policy returns -0.155 with success rate 0.154, and enters a goal in 46% of the episodes (the rest
    time out after 50 steps).

    Thesis choices that the text leaves open (it gives no room size, view size or horizon): a 7x7
    room, a 5x5 view in front of the agent, 50 steps.

    :param n_goals: number of goals N (2 to 8; the thesis uses 3).
    :param room_size: side of the square room in cells (walls lie outside it).
    :param view_depth: rows of the view ahead of the agent (>= 1).
    :param view_width: columns of the view, odd (>= 1).
    :param max_steps: horizon; the episode is truncated after this many steps.
    :param good_reward: reward of the good goal (+1).
    :param bad_reward: reward of the other goals (-1).
    :param test_fraction: share of goal placements held out for the test split, in (0, 1).
    :param position_signals: add the position-signal keys (a Dict observation).
    :param split: ``"train"`` or ``"test"``.
    :param resample_task: draw a new task at every reset (True) or keep it (False).
    :param render_mode: None or ``"rgb_array"`` (a top-down view of the room).
    :param image_scale: None for the float view, or pixels per view cell of a ``uint8`` image (>= 1;
        8 or more for a ``Cnn*`` policy).

    >>> env = ColorChoice()
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (5, 5, 3)
    >>> ColorChoice(image_scale=8).reset(seed=0)[0].shape
    (40, 40, 3)
    >>> env.task.good in range(3)
    True
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}  # noqa: RUF012

    def __init__(
        self,
        n_goals: int = 3,
        room_size: int = 7,
        view_depth: int = 5,
        view_width: int = 5,
        max_steps: int = 50,
        good_reward: float = 1.0,
        bad_reward: float = -1.0,
        test_fraction: float = 0.2,
        position_signals: bool = False,
        *,
        split: str = "train",
        resample_task: bool = True,
        render_mode: str | None = None,
        image_scale: int | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        self.image_scale = check_image_scale(image_scale)
        if not 2 <= n_goals <= len(GOAL_COLOURS):
            raise ValueError(f"n_goals must be in [2, {len(GOAL_COLOURS)}] (one distinct colour each), got {n_goals}")
        if room_size < 3 or room_size * room_size < 2 * n_goals + 1:
            raise ValueError(f"room_size must be >= 3 with at least {2 * n_goals + 1} cells for {n_goals} goals, got {room_size}")
        if view_depth < 1:
            raise ValueError(f"view_depth must be at least 1, got {view_depth}")
        if view_width < 1 or view_width % 2 == 0:
            raise ValueError(f"view_width must be odd and at least 1, got {view_width}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, got {max_steps}")
        if not 0.0 < test_fraction < 1.0:
            raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
        self.n_goals = int(n_goals)
        self.room_size = int(room_size)
        self.view_depth = int(view_depth)
        self.view_width = int(view_width)
        self.max_steps = int(max_steps)
        self.good_reward = float(good_reward)
        self.bad_reward = float(bad_reward)
        self.test_fraction = float(test_fraction)
        self.position_signals = bool(position_signals)

        view_space: spaces.Box = spaces.Box(0.0, 1.0, (self.view_depth, self.view_width, 3), dtype=np.float32)
        if self.image_scale is not None:
            view_space = scaled_image_space(view_space, self.image_scale, _IMAGE_AXES)
        self.observation_space: spaces.Space[Any] = (
            add_position_signals(view_space, (self.room_size, self.room_size)) if self.position_signals else view_space
        )
        self.action_space = spaces.Discrete(3)

        # Room-cell offsets of the view pixels for each heading: pixel (i, j) lies depth - i cells ahead
        # and j - width // 2 cells to the right.
        ahead = np.arange(self.view_depth, 0, -1)[:, None]
        right = np.arange(self.view_width)[None, :] - self.view_width // 2
        forward_steps, right_steps = HEADING_STEPS, np.roll(HEADING_STEPS, -1, axis=0)
        self._view_rows = ahead * forward_steps[:, 0, None, None] + right * right_steps[:, 0, None, None]
        self._view_cols = ahead * forward_steps[:, 1, None, None] + right * right_steps[:, 1, None, None]
        self._pad = max(self.view_depth, self.view_width // 2)

        self._views = np.zeros((4, self.room_size, self.room_size, self.view_depth, self.view_width, 3), np.float32)
        self._views_task: ColorChoiceTask | None = None
        self._goal_at: dict[tuple[int, int], int] = {}
        self._free_cells: list[tuple[int, int]] = []
        self._row = self._col = self._heading = 0
        self._t = 0
        self._ego_motion = np.zeros(3, dtype=np.float32)

    # ----------------------------------------------------------------- tasks

    def _draw_placement(self, rng: np.random.Generator) -> tuple[tuple[int, int], ...]:
        cells = rng.choice(self.room_size * self.room_size, size=self.n_goals, replace=False)
        return tuple((int(cell) // self.room_size, int(cell) % self.room_size) for cell in cells)

    def sample_task(self, rng: np.random.Generator) -> ColorChoiceTask:
        """Uniform goal cells of this split (rejecting closed-in placements) and a uniform good goal."""
        want_test = self.split == "test"
        for _ in range(10_000):
            goals = self._draw_placement(rng)
            if placement_is_open(goals, self.room_size) and (
                placement_in_test_split(goals, self.room_size, self.test_fraction) == want_test
            ):
                return ColorChoiceTask(goals=goals, good=int(rng.integers(self.n_goals)))
        raise RuntimeError(f"no open {self.split} placement of {self.n_goals} goals in a {self.room_size}-room was found")

    def validate_task(self, task: Any) -> None:
        if not isinstance(task, ColorChoiceTask):
            raise ValueError(f"a ColorChoice task is a ColorChoiceTask, got {type(task).__name__}")
        if len(task.goals) != self.n_goals:
            raise ValueError(f"the task has {len(task.goals)} goals, the env {self.n_goals}")
        if len(set(task.goals)) != self.n_goals:
            raise ValueError(f"the goal cells must be distinct, got {task.goals}")
        for row, col in task.goals:
            if not (0 <= row < self.room_size and 0 <= col < self.room_size):
                raise ValueError(f"goal cell {(row, col)} lies outside the {self.room_size}x{self.room_size} room")
        if not 0 <= task.good < self.n_goals:
            raise ValueError(f"the good goal must be in [0, {self.n_goals}), got {task.good}")

    def _build_views(self, task: ColorChoiceTask) -> None:
        """Precompute the view of every (heading, cell) of this task, so a step is one lookup."""
        size, pad = self.room_size, self._pad
        colours = np.tile(WALL_COLOUR, (size + 2 * pad, size + 2 * pad, 1))
        colours[pad : pad + size, pad : pad + size] = FLOOR_COLOUR
        for index, (row, col) in enumerate(task.goals):
            colours[pad + row, pad + col] = GOAL_COLOURS[index]
        cells = np.arange(size)
        rows = pad + cells[None, :, None, None, None] + self._view_rows[:, None, None]
        cols = pad + cells[None, None, :, None, None] + self._view_cols[:, None, None]
        self._views = colours[rows, cols]
        self._goal_at = {cell: index for index, cell in enumerate(task.goals)}
        self._free_cells = [divmod(c, size) for c in range(size * size) if divmod(c, size) not in self._goal_at]
        self._views_task = task

    # ------------------------------------------------------------------- API

    def _observation(self) -> Any:
        view = self._views[self._heading, self._row, self._col]
        view = view.copy() if self.image_scale is None else scale_image(view, self.image_scale, _IMAGE_AXES)
        if not self.position_signals:
            return view
        return {
            OBSERVATION_KEY: view,
            **position_signals(np.array([self._row, self._col]), self._heading, self._ego_motion),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        task = self._select_task(options)
        if task != self._views_task:
            self._build_views(task)
        start = (options or {}).get("start")
        if start is not None:
            row, col, heading = (int(v) for v in start)
            if (row, col) not in self._free_cells or not 0 <= heading < 4:
                raise ValueError(f"the start {start} must be a free room cell and a heading in [0, 4)")
            self._row, self._col, self._heading = row, col, heading
        else:
            self._row, self._col = self._free_cells[int(self.np_random.integers(len(self._free_cells)))]
            self._heading = int(self.np_random.integers(4))
        self._t = 0
        self._ego_motion = np.zeros(3, dtype=np.float32)
        return self._observation(), self._with_is_success({}, new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = int(action)
        row, col, heading = self._row, self._col, self._heading
        goal = -1
        if action == FORWARD:
            d_row, d_col = grid.STEPS[heading]
            next_row, next_col = row + d_row, col + d_col
            if 0 <= next_row < self.room_size and 0 <= next_col < self.room_size:
                self._row, self._col = next_row, next_col
                goal = self._goal_at.get((next_row, next_col), -1)
        elif action == LEFT:
            self._heading = (heading - 1) % 4
        elif action == RIGHT:
            self._heading = (heading + 1) % 4
        else:
            raise ValueError(f"action must be 0 (forward), 1 (left) or 2 (right), got {action}")
        self._t += 1
        if self.position_signals:
            self._ego_motion = grid_ego_motion(np.array([row, col]), np.array([self._row, self._col]), heading, self._heading)
        reward = 0.0
        if goal >= 0:
            reward = self.good_reward if goal == self._task.good else self.bad_reward
        info = {"success": goal >= 0 and goal == self._task.good, "goal_entered": goal, "goal_reward": reward}
        return self._observation(), reward, goal >= 0, goal < 0 and self._t >= self.max_steps, self._with_is_success(info)

    def render(self) -> np.ndarray | None:
        """Top-down RGB ``uint8`` image of the room and its walls, 16 pixels a cell.

        Goals in their colours (the good one with a white centre), the agent as a white triangle
        pointing along its heading, and its field of view outlined in blue as in the thesis's Fig. 5.4.
        """
        if self.render_mode != "rgb_array":
            return None
        size, cell = self.room_size, _CELL_PIXELS
        grid = np.tile(WALL_COLOUR, (size + 2, size + 2, 1))
        grid[1:-1, 1:-1] = FLOOR_COLOUR
        for index, (row, col) in enumerate(self._task.goals):
            grid[1 + row, 1 + col] = GOAL_COLOURS[index]
        image = (np.repeat(np.repeat(grid, cell, axis=0), cell, axis=1) * 255).astype(np.uint8)
        good_row, good_col = self._task.goals[self._task.good]
        centre = slice(cell // 2 - 2, cell // 2 + 2)
        image[(1 + good_row) * cell :][centre, (1 + good_col) * cell :][:, centre] = 255
        # Field of view: the outline of the view cells that fall inside the image.
        view_rows = 1 + self._row + self._view_rows[self._heading]
        view_cols = 1 + self._col + self._view_cols[self._heading]
        top, bottom = max(int(view_rows.min()), 0) * cell, min(int(view_rows.max()) + 1, size + 2) * cell - 1
        left, right = max(int(view_cols.min()), 0) * cell, min(int(view_cols.max()) + 1, size + 2) * cell - 1
        blue = np.array([40, 90, 255], dtype=np.uint8)
        image[top : bottom + 1, [left, right]] = blue
        image[[top, bottom], left : right + 1] = blue
        # The agent: a triangle drawn for north, rotated to the heading.
        ys, xs = np.mgrid[0:cell, 0:cell]
        triangle = (ys >= 2) & (ys <= cell - 3) & (np.abs(xs - (cell - 1) / 2) <= (ys - 1) / 2)
        triangle = np.rot90(triangle, k=-self._heading)
        patch = image[(1 + self._row) * cell : (2 + self._row) * cell, (1 + self._col) * cell : (2 + self._col) * cell]
        patch[triangle] = 255
        return image


@lru_cache(maxsize=4096)
def _goal_distances(room_size: int, goal: tuple[int, int], blocked: frozenset[tuple[int, int]]) -> np.ndarray:
    distance = grid.turn_move_distances(np.ones((room_size, room_size), dtype=bool), goal, blocked)
    distance.setflags(write=False)
    return distance


def oracle_action(env: ColorChoice) -> int:
    """The first action of a shortest path to the good goal (over cells and headings).

    The other goals count as walls (entering one would end the episode with -1). Ties go to the
    lowest action (forward, then left). Reads the hidden task; returns ``FORWARD`` when the good
    goal cannot be reached.

    :param env: a :class:`ColorChoice` (or a wrapper of one) after ``reset``.
    """
    base: ColorChoice = env.unwrapped  # type: ignore[assignment]
    task = base.task
    if task is None:
        raise ValueError("reset the env before asking the oracle")
    target = task.goals[task.good]
    blocked = frozenset(task.goals) - {target}
    distance = _goal_distances(base.room_size, target, blocked)
    free = np.ones((base.room_size, base.room_size), dtype=bool)
    return grid.turn_move_action(distance, free, base._row, base._col, base._heading, blocked)
