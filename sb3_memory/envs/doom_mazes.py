"""The three 3D Doom maze tasks of the thesis (§2.5.2, Table 2.2) as ray-cast grid mazes.

The thesis built Indicator, Repeating and Minotaur in ViZDoom and fed the agent 100x60 RGB-D
frames. ViZDoom cannot run here, so these envs keep the tasks and replace the engine: a random
perfect maze of ``n x n`` cells (:mod:`sb3_memory.envs.maze`, sizes 4-8 as in the thesis) is a grid
of unit blocks, the agent stands on a block with one of four headings, and it sees **one row of a
first-person ray-cast image**: for each of ``n_rays`` rays spread over a ``fov``-degree field of
view, the RGB colour of the first block the ray hits and its depth (:mod:`sb3_memory.envs.raycast`).

**World.** The wall grid ``[2n + 1, 2n + 1]`` of :func:`~sb3_memory.envs.maze.generate_maze` is the
block grid: cells at odd coordinates, passages between them, corridors one block wide. Walls are
grey (faces across rows and across columns in two shades, so corners read as corners), the torch
indicator is a wall block in orange-red or lime-green, and the two goal towers are a pure red and a
pure green block standing in two cells. The agent always starts in the middle cell
``(n // 2, n // 2)`` of the maze (as in the thesis' Fig. 2.1 caption, "the agent starts in the middle
of a maze looking in the direction of a torch indicator"), facing a random heading; the torch is the
first wall straight ahead, so it is in view at the first step. No tower stands between the start
and the torch, and (Indicator, Repeating) neither tower lies on the one path from the start to the
other, so the correct tower is always reachable without touching the wrong one.

**Actions** ``Discrete(3)``: 0 move forward one block (no-op into a wall), 1 turn left, 2 turn right
(quarter turns). Moving from one cell to the next takes two forward steps.

**Observation** ``Box(0, 1, (n_rays, 4), float32)``: rays left to right, channels R, G, B and depth
(the perpendicular distance to the camera plane in blocks, divided by the longest one possible in
the largest maze, ``sqrt(2) (2 max(maze_sizes) - 1)``). With ``position_signals=True`` it is a Dict
with this row under ``"observation"`` plus ``"position"`` (the agent's block ``(row, col)``),
``"heading"`` and ``"ego_motion"`` (see :mod:`sb3_memory.envs.base`).

**Horizon**: ``horizon`` steps if given, else ``horizon_per_cell * n**2`` for a maze of ``n x n``
cells (defaults: Indicator 10, Repeating 20, Minotaur 20 steps per cell); ``truncated=True`` then.

**Splits**: ``split="test"`` plays the 10 held-out mazes of each size (``n_test_mazes``), the
training split never draws one of them (:func:`~sb3_memory.envs.maze.sample_maze`); tower places,
heading and torch colour are drawn fresh in both.

``info`` carries each task's ``success`` and, as every env of the suite, ``is_success`` (see
:mod:`sb3_memory.envs.base`).

The tasks differ only in what entering a tower does (:class:`IndicatorMaze`, :class:`RepeatingMaze`,
:class:`MinotaurMaze`); :func:`oracle_action` plays each optimally from the hidden task.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from sb3_memory.envs import grid
from sb3_memory.envs.base import (
    EGO_MOTION_KEY,
    HEADING_KEY,
    OBSERVATION_KEY,
    POSITION_KEY,
    TaskEnv,
    add_position_signals,
)
from sb3_memory.envs.grid import EGO_STILL, STEPS, UNREACHABLE, bfs_distances, cell_successors, grid_step, shortest_paths
from sb3_memory.envs.maze import sample_maze
from sb3_memory.envs.raycast import first_person_views, ray_angles

RED, GREEN = 0, 1
FORWARD, TURN_LEFT, TURN_RIGHT = grid.FORWARD, grid.TURN_LEFT, grid.TURN_RIGHT  # the actions
EMPTY, WALL, TORCH, RED_TOWER, GREEN_TOWER = 0, 1, 2, 3, 4

# Colours [torch colour, material, side, rgb]; the second side is darker, as a lit Doom wall is.
_BASE_COLOURS = np.array(
    [
        [0.0, 0.0, 0.0],  # empty (never hit: rays stop at walls)
        [0.55, 0.55, 0.55],  # wall
        [0.0, 0.0, 0.0],  # torch, filled in per colour below
        [1.0, 0.0, 0.0],  # red tower
        [0.0, 1.0, 0.0],  # green tower
    ],
    dtype=np.float32,
)
_TORCH_COLOURS = np.array([[1.0, 0.45, 0.1], [0.55, 1.0, 0.1]], dtype=np.float32)  # red, green; unlike the towers
PALETTE = np.stack([_BASE_COLOURS.copy(), _BASE_COLOURS.copy()])
PALETTE[:, TORCH] = _TORCH_COLOURS
PALETTE = np.stack([PALETTE, PALETTE * 0.75], axis=2)  # [2, 5, 2, 3]

Block = tuple[int, int]


@dataclass(frozen=True, eq=False)
class DoomMazeTask:
    """The hidden part of one episode. Blocks are ``(row, col)`` of the wall grid.

    :param walls: ``[2n + 1, 2n + 1]`` bool wall grid (True = wall), read-only.
    :param start: the start block (an open block).
    :param heading: the start heading (0 north, 1 east, 2 south, 3 west).
    :param torch: the wall block that is the torch indicator.
    :param torch_color: 0 red, 1 green (Indicator, Repeating: the correct tower).
    :param red: the red tower's block; :param green: the green tower's block.
    """

    walls: np.ndarray
    start: Block
    heading: int
    torch: Block
    torch_color: int
    red: Block
    green: Block

    @property
    def maze_size(self) -> int:
        """Cells per side."""
        return (self.walls.shape[0] - 1) // 2

    def tower(self, color: int) -> Block:
        """The block of the tower of ``color`` (0 red, 1 green)."""
        return self.red if color == RED else self.green

    def __post_init__(self) -> None:
        # Blocks given as lists or arrays would index numpy grids as fancy indices: store int tuples.
        for name in ("start", "torch", "red", "green"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        object.__setattr__(self, "heading", int(self.heading))
        object.__setattr__(self, "torch_color", int(self.torch_color))

    def _key(self) -> tuple[Any, ...]:
        return self.start, self.heading, self.torch, self.torch_color, self.red, self.green

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DoomMazeTask):
            return NotImplemented
        return self._key() == other._key() and np.array_equal(self.walls, other.walls)

    def __hash__(self) -> int:
        return hash((self._key(), np.asarray(self.walls).tobytes(), np.shape(self.walls)))


class DoomMaze(TaskEnv[Any, np.int64]):
    """Base of the three Doom maze tasks: maze, agent, ray-cast view, splits and metrics.

    Subclasses say what entering a tower does (:meth:`_enter_tower`), which tower the oracle heads
    for (:meth:`oracle_goal`) and what ``info`` reports (:meth:`_task_info`).

    :param maze_sizes: cells per side to draw from, uniformly (each >= 3; the thesis: 4 to 8).
    :param n_rays: rays (image columns) of the first-person view.
    :param fov: horizontal field of view in degrees (Doom's default is 90).
    :param horizon: steps per episode for every maze size; None: ``horizon_per_cell * n**2``.
    :param horizon_per_cell: steps per maze cell when ``horizon`` is None (None: the task's default).
    :param n_test_mazes: held-out mazes per size (the thesis: 10).
    :param position_signals: add ``position``, ``heading`` and ``ego_motion`` to the observation.
    :param towers: False leaves the towers out (nothing ends an episode before the horizon): the
        maze of the backtracking experiment (thesis §2.5.6, Table 2.4), whose score is
        ``info["visited_fraction"]`` at the horizon.
    :param split: ``"train"`` or ``"test"``; :param resample_task: see :class:`TaskEnv`.
    :param render_mode: None or ``"rgb_array"`` (a top-down view, never shown to the agent).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012
    default_horizon_per_cell: ClassVar[int] = 20
    #: Minotaur: the green tower stands in a cell next to the start.
    green_next_to_start: ClassVar[bool] = False

    def __init__(
        self,
        maze_sizes: Sequence[int] | int = (4, 5, 6, 7, 8),
        n_rays: int = 32,
        fov: float = 90.0,
        horizon: int | None = None,
        horizon_per_cell: int | None = None,
        n_test_mazes: int = 10,
        position_signals: bool = False,
        *,
        towers: bool = True,
        split: str = "train",
        resample_task: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        sizes = (int(maze_sizes),) if isinstance(maze_sizes, int) else tuple(int(size) for size in maze_sizes)
        if not sizes or min(sizes) < 3:
            raise ValueError(f"maze_sizes must be a non-empty sequence of sizes >= 3, got {maze_sizes!r}")
        if n_rays < 1:
            raise ValueError(f"n_rays must be at least 1, got {n_rays}")
        if not 0.0 < fov < 180.0:
            raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
        if horizon is not None and horizon < 1:
            raise ValueError(f"horizon must be at least 1 or None, got {horizon}")
        if horizon_per_cell is not None and horizon_per_cell < 1:
            raise ValueError(f"horizon_per_cell must be at least 1 or None, got {horizon_per_cell}")
        if n_test_mazes < 1:
            raise ValueError(f"n_test_mazes must be at least 1, got {n_test_mazes}")
        self.maze_sizes = sizes
        self.n_rays = int(n_rays)
        self.fov = float(fov)
        self.fixed_horizon = None if horizon is None else int(horizon)
        self.horizon_per_cell = self.default_horizon_per_cell if horizon_per_cell is None else int(horizon_per_cell)
        self.n_test_mazes = int(n_test_mazes)
        self.position_signals = bool(position_signals)
        self.towers = bool(towers)

        self._angles = ray_angles(self.n_rays, self.fov)
        side = 2 * max(sizes) + 1
        self._depth_scale = np.sqrt(2.0) * (side - 2)
        view = spaces.Box(0.0, 1.0, (self.n_rays, 4), dtype=np.float32)
        self.observation_space = add_position_signals(view, (side, side)) if self.position_signals else view
        self.action_space = spaces.Discrete(3)

        # Episode state; filled by reset.
        self._walls = np.ones((3, 3), dtype=bool)
        self._towers = np.zeros((3, 3), dtype=np.int8)
        self._views = np.zeros((3, 3, 4, self.n_rays, 4), dtype=np.float32)
        self._view_parts: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._row = self._col = self._heading = 0
        self._t = 0
        self.horizon = 1
        self._shown_torch = RED
        self._visited = np.zeros((3, 3), dtype=bool)
        self._n_visited = 0
        self._distance_cache: dict[tuple[Block, Block | None], np.ndarray] = {}

    # ----------------------------------------------------------------- tasks

    def sample_task(self, rng: np.random.Generator) -> DoomMazeTask:
        """Draw a maze of this env's split, the start heading, torch colour and tower places.

        :param rng: the generator to draw from (``self.np_random`` inside ``reset``).
        """
        for _ in range(100):
            n = int(self.maze_sizes[int(rng.integers(len(self.maze_sizes)))])
            walls = sample_maze(n, n, rng, self.split, self.n_test_mazes)
            walls.setflags(write=False)
            task = self._place_objects(walls, rng)
            if task is not None:
                return task
        raise RuntimeError("could not place the towers in 100 mazes")  # pragma: no cover (needs a 1-path maze every time)

    def _place_objects(self, walls: np.ndarray, rng: np.random.Generator) -> DoomMazeTask | None:
        """Start, heading, torch and towers in ``walls``; None when this maze cannot hold them."""
        n = (walls.shape[0] - 1) // 2
        start = (2 * (n // 2) + 1, 2 * (n // 2) + 1)
        headings = list(range(4))
        green: Block | None = None
        if self.green_next_to_start:
            open_sides = [h for h in range(4) if not walls[start[0] + STEPS[h][0], start[1] + STEPS[h][1]]]
            green_side = open_sides[int(rng.integers(len(open_sides)))]
            green = (start[0] + 2 * STEPS[green_side][0], start[1] + 2 * STEPS[green_side][1])
            headings.remove(green_side)  # the green tower must not hide the torch
        heading = headings[int(rng.integers(len(headings)))]
        d_row, d_col = STEPS[heading]
        row, col = start
        in_sight = set()
        while not walls[row + d_row, col + d_col]:
            row, col = row + d_row, col + d_col
            in_sight.add((row, col))
        torch = (row + d_row, col + d_col)
        torch_color = int(rng.integers(2))
        free = [
            (r, c)
            for r in range(1, 2 * n, 2)
            for c in range(1, 2 * n, 2)
            if (r, c) != start and (r, c) not in in_sight and (r, c) != green
        ]
        if len(free) < 2:
            return None
        if green is not None:
            red = free[int(rng.integers(len(free)))]
            return DoomMazeTask(walls, start, heading, torch, torch_color, red, green)
        path_to_start = _paths_to(walls, start)
        for _ in range(50):  # rejection: neither tower may lie on the path from the start to the other
            first, second = (free[i] for i in rng.choice(len(free), size=2, replace=False))
            if first not in path_to_start(second) and second not in path_to_start(first):
                return DoomMazeTask(walls, start, heading, torch, torch_color, first, second)
        return None

    def validate_task(self, task: Any) -> None:
        """Raise a ``ValueError`` unless ``task`` is a :class:`DoomMazeTask` this env can play."""
        if not isinstance(task, DoomMazeTask):
            raise ValueError(f"task must be a DoomMazeTask, got {type(task).__name__}")
        walls = np.asarray(task.walls)
        if walls.ndim != 2 or walls.dtype != bool or walls.shape[0] != walls.shape[1] or walls.shape[0] % 2 == 0:
            raise ValueError(f"task.walls must be a square bool grid of odd side, got {walls.dtype} {walls.shape}")
        if not (walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()):
            raise ValueError("task.walls must have a wall border")
        if (walls.shape[0] - 1) // 2 > max(self.maze_sizes):
            raise ValueError(
                f"task.walls has {task.maze_size} cells per side, more than max(maze_sizes) = {max(self.maze_sizes)}"
            )
        inside = walls.shape[0]
        for name in ("start", "red", "green", "torch"):
            block = getattr(task, name)
            if len(block) != 2 or not all(0 <= int(v) < inside for v in block):
                raise ValueError(f"task.{name} must be a block inside the maze, got {block!r}")
            if (name == "torch") != bool(walls[block]):
                raise ValueError(f"task.{name} must be {'a wall' if name == 'torch' else 'an open'} block, got {block!r}")
        if len({task.start, task.red, task.green}) != 3:
            raise ValueError("task.start, task.red and task.green must be three different blocks")
        if task.heading not in range(4):
            raise ValueError(f"task.heading must be 0, 1, 2 or 3, got {task.heading!r}")
        if task.torch_color not in (RED, GREEN):
            raise ValueError(f"task.torch_color must be 0 (red) or 1 (green), got {task.torch_color!r}")

    # --------------------------------------------------------------- episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        task: DoomMazeTask = self._select_task(options)
        walls = np.asarray(task.walls, dtype=bool)
        self._walls = walls
        self._towers = np.zeros(walls.shape, dtype=np.int8)
        if self.towers:
            self._towers[task.red] = RED_TOWER
            self._towers[task.green] = GREEN_TOWER
        grid = walls.astype(np.int8)
        grid[task.torch] = TORCH
        grid += self._towers
        # Every view of this maze at once: a step is then one table lookup (see raycast.py).
        blocks = np.argwhere(~walls)
        material, side, depth = first_person_views(grid, blocks, self._angles)
        self._view_parts = (blocks, material, side)
        self._views = np.zeros((*walls.shape, 4, self.n_rays, 4), dtype=np.float32)
        self._views[blocks[:, 0], blocks[:, 1], :, :, 3] = np.minimum(depth / self._depth_scale, 1.0)
        self._paint_torch(task.torch_color)

        n = task.maze_size
        self.horizon = self.fixed_horizon if self.fixed_horizon is not None else self.horizon_per_cell * n * n
        self._row, self._col = task.start
        self._heading = task.heading
        self._t = 0
        self._visited = np.zeros(walls.shape, dtype=bool)
        self._n_visited = 0
        self._visit()
        self._distance_cache = {}
        self._reset_task_state()
        return self._observation(EGO_STILL), self._with_is_success(self._info(), new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = int(action)
        if action not in (FORWARD, TURN_LEFT, TURN_RIGHT):
            raise ValueError(f"action must be 0 (forward), 1 (turn left) or 2 (turn right), got {action}")
        reward, terminated = 0.0, False
        row, col, self._heading, ego = grid_step(self._walls, self._row, self._col, self._heading, action)
        if (row, col) != (self._row, self._col):
            self._row, self._col = row, col
            self._visit()
            tower = self._towers[row, col]
            if tower:
                reward, terminated, teleported = self._enter_tower(RED if tower == RED_TOWER else GREEN)
                if teleported:
                    ego = EGO_STILL  # a jump to the start, reported like a reset
        self._t += 1
        truncated = not terminated and self._t >= self.horizon
        return self._observation(ego), reward, terminated, truncated, self._with_is_success(self._info())

    def _visit(self) -> None:
        # Cells sit at odd coordinates; passages between them do not count as visited places.
        if self._row % 2 and self._col % 2 and not self._visited[self._row, self._col]:
            self._visited[self._row, self._col] = True
            self._n_visited += 1

    def _teleport_to_start(self) -> None:
        self._row, self._col = self.task.start
        self._heading = self.task.heading

    def _paint_torch(self, color: int) -> None:
        """Colour every view for a torch of ``color`` (once per reset, and when Repeating switches it)."""
        assert self._view_parts is not None
        blocks, material, side = self._view_parts
        self._views[blocks[:, 0], blocks[:, 1], :, :, :3] = PALETTE[color][material, side]
        self._shown_torch = color

    def _observation(self, ego: np.ndarray) -> Any:
        view = self._views[self._row, self._col, self._heading].copy()
        if not self.position_signals:
            return view
        return {
            OBSERVATION_KEY: view,
            POSITION_KEY: np.array([self._row, self._col], dtype=np.float32),
            HEADING_KEY: np.array([self._heading], dtype=np.float32),
            EGO_MOTION_KEY: ego.copy(),
        }

    def _info(self) -> dict[str, Any]:
        n = self.task.maze_size
        return {"maze_size": n, "visited_fraction": self._n_visited / (n * n), **self._task_info()}

    # ------------------------------------------------------- task-specific

    def _reset_task_state(self) -> None:
        """Reset the counters of the task's rules (called at the end of ``reset``)."""

    def _enter_tower(self, color: int) -> tuple[float, bool, bool]:
        """The agent entered the tower of ``color``: ``(reward, terminated, teleported)``."""
        raise NotImplementedError

    def _task_info(self) -> dict[str, Any]:
        """The task's metrics for ``info``."""
        raise NotImplementedError

    def oracle_goal(self) -> tuple[Block, Block | None]:
        """The block the oracle heads for now, and a block it must not enter (or None)."""
        raise NotImplementedError

    # ------------------------------------------------------------ helpers

    @property
    def agent_block(self) -> Block:
        """The agent's block ``(row, col)`` in the wall grid."""
        return self._row, self._col

    @property
    def agent_heading(self) -> int:
        """The agent's heading (0 north, 1 east, 2 south, 3 west)."""
        return self._heading

    def distances_to(self, target: Block, avoid: Block | None = None) -> np.ndarray:
        """Shortest-path steps (forward moves) from every block to ``target``, not entering ``avoid``.

        :return: ``[2n + 1, 2n + 1]`` int array, -1 for walls and unreachable blocks; cached per episode.
        """
        key = (target, avoid)
        if key not in self._distance_cache:
            free = ~self._walls
            if avoid is not None:
                free[avoid] = False
            distance = bfs_distances(cell_successors(free), target[0] * free.shape[1] + target[1])
            self._distance_cache[key] = np.where(distance == UNREACHABLE, -1, distance).reshape(free.shape)
        return self._distance_cache[key]

    def render(self) -> np.ndarray | None:
        """A top-down RGB view ``[8 (2n + 1), 8 (2n + 1), 3]`` (the agent in yellow, its heading in black)."""
        if self.render_mode != "rgb_array":
            return None
        scale = 8
        image = np.where(self._walls[..., None], np.uint8(90), np.uint8(235)).repeat(3, axis=2)
        image[self._visited] = (200, 215, 240)
        task = self.task
        image[task.torch] = (PALETTE[self._shown_torch, TORCH, 0] * 255).astype(np.uint8)
        image[task.red] = (255, 0, 0)
        image[task.green] = (0, 255, 0)
        image = image.repeat(scale, axis=0).repeat(scale, axis=1)
        top, left = self._row * scale, self._col * scale
        image[top + 1 : top + scale - 1, left + 1 : left + scale - 1] = (250, 210, 0)
        d_row, d_col = STEPS[self._heading]
        centre = scale // 2
        mark_row, mark_col = top + centre + d_row * (centre - 2), left + centre + d_col * (centre - 2)
        image[mark_row - 1 : mark_row + 1, mark_col - 1 : mark_col + 1] = (0, 0, 0)
        return image


def _paths_to(walls: np.ndarray, root: Block) -> Callable[[Block], set[Block]]:
    """A function giving the open blocks of a shortest path from a block to ``root`` (both ends included).

    In a perfect maze that is the one path between the two.
    """
    width = walls.shape[1]
    _, path = shortest_paths(cell_successors(~walls), root[0] * width + root[1])

    def path_to_root(block: Block) -> set[Block]:
        found = path(block[0] * width + block[1])
        assert found is not None, f"block {block} cannot reach {root}"
        return {block} | {divmod(state, width) for state in found[1]}

    return path_to_root


class IndicatorMaze(DoomMaze):
    """Indicator (thesis §2.5.2): find the tower whose colour the torch at the start showed.

    +1 and the end of the episode on entering the tower of the torch's colour, -1 and the end on
    entering the other one; otherwise 0 until the horizon (default ``10 n**2`` steps). See the
    module docstring for the world, the observation (a ray-cast RGB-D row instead of Doom's 100x60
    frames) and the actions.

    ``info``: ``success`` and ``correct_goal`` (entered the matching tower), ``wrong_goal``,
    ``maze_size``, ``visited_fraction`` (share of the maze's cells stood on).

    Random policy (sizes 4-8, train split): return 0.02 over 1000 episodes (17% correct goals, 15%
    wrong, the rest time out); :func:`oracle_action`: 100% correct, in 32 steps on average.

    :param maze_sizes: see :class:`DoomMaze`, which documents every option.

    >>> env = IndicatorMaze(maze_sizes=(4,), n_rays=16)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["maze_size"]
    ((16, 4), 4)
    """

    default_horizon_per_cell = 10

    def _reset_task_state(self) -> None:
        self._outcome: int | None = None  # the colour of the tower entered

    def _enter_tower(self, color: int) -> tuple[float, bool, bool]:
        self._outcome = color
        return (1.0 if color == self.task.torch_color else -1.0), True, False

    def _task_info(self) -> dict[str, Any]:
        correct = self._outcome is not None and self._outcome == self.task.torch_color
        wrong = self._outcome is not None and not correct
        return {"success": correct, "correct_goal": correct, "wrong_goal": wrong}

    def oracle_goal(self) -> tuple[Block, Block | None]:
        color = self.task.torch_color
        return self.task.tower(color), self.task.tower(1 - color)


class RepeatingMaze(DoomMaze):
    """Repeating (thesis §2.5.2): reach the torch's tower as often as possible in a fixed horizon.

    Entering a tower gives +1 (the torch's colour) or -1 (the other) and teleports the agent back
    to its start block and heading; the episode goes on (memory kept) until the horizon, which
    depends on the maze size: ``horizon_per_cell * n**2`` steps, 20 per cell by default (320 steps
    for 4x4 cells, 1280 for 8x8). After the first tower the torch shows red whatever the correct
    colour, so the agent must remember the first answer. The return is Table 2.2's "Rew" (correct
    minus wrong visits). With position signals, ``ego_motion`` is zero on the teleporting step.

    ``info``: ``goal_visits`` (correct tower entries), ``wrong_visits``, ``success`` (at least one
    correct visit), ``maze_size``, ``visited_fraction``.

    Random policy (sizes 4-8, train split): return 0.11 over 1000 episodes (0.79 correct and 0.68
    wrong visits; the two are equal in expectation); :func:`oracle_action` (shortest path on every
    trip): 32 visits on 4x4 cells rising to 64 on 8x8 (test mazes, 100 episodes each).

    :param maze_sizes: see :class:`DoomMaze`, which documents every option.

    >>> env = RepeatingMaze(maze_sizes=(4,))
    >>> _, info = env.reset(seed=0)
    >>> env.horizon, info["goal_visits"]
    (320, 0)
    """

    default_horizon_per_cell = 20

    def _reset_task_state(self) -> None:
        self._goal_visits = 0
        self._wrong_visits = 0

    def _enter_tower(self, color: int) -> tuple[float, bool, bool]:
        correct = color == self.task.torch_color
        if correct:
            self._goal_visits += 1
        else:
            self._wrong_visits += 1
        self._teleport_to_start()
        if self._shown_torch != RED:
            self._paint_torch(RED)  # from now on the torch tells nothing
        return (1.0 if correct else -1.0), False, True

    def _task_info(self) -> dict[str, Any]:
        return {"goal_visits": self._goal_visits, "wrong_visits": self._wrong_visits, "success": self._goal_visits > 0}

    def oracle_goal(self) -> tuple[Block, Block | None]:
        color = self.task.torch_color
        return self.task.tower(color), self.task.tower(1 - color)


class MinotaurMaze(DoomMaze):
    """Minotaur (thesis §2.5.2): reach the red tower, then find the way back to the green one.

    The green tower stands in a cell next to the start, the red one in a random cell. +0.5 on
    first entering the red tower, then +1.0 on entering the green tower, which ends the episode
    (best return 1.5); entering the green tower before the red one does nothing. The torch is shown
    (in a random colour) but has no function. Horizon ``20 n**2`` steps by default.

    ``info``: ``reached_red``, ``returned`` (back at green after red), ``success`` (= ``returned``,
    Table 2.2's "Acc"), ``maze_size``, ``visited_fraction``.

    Random policy (sizes 4-8, train split): return 0.20 over 1000 episodes (24% reached red, 8.5%
    returned); :func:`oracle_action`: 1.5 always.

    :param maze_sizes: see :class:`DoomMaze`, which documents every option.

    >>> env = MinotaurMaze(maze_sizes=(5,))
    >>> obs, info = env.reset(seed=0)
    >>> info["reached_red"], info["returned"]
    (False, False)
    """

    default_horizon_per_cell = 20
    green_next_to_start = True

    def _reset_task_state(self) -> None:
        self._reached_red = False
        self._returned = False

    def _enter_tower(self, color: int) -> tuple[float, bool, bool]:
        if color == RED and not self._reached_red:
            self._reached_red = True
            return 0.5, False, False
        if color == GREEN and self._reached_red:
            self._returned = True
            return 1.0, True, False
        return 0.0, False, False

    def _task_info(self) -> dict[str, Any]:
        return {"reached_red": self._reached_red, "returned": self._returned, "success": self._returned}

    def oracle_goal(self) -> tuple[Block, Block | None]:
        return (self.task.green if self._reached_red else self.task.red), None


def oracle_action(env: Any) -> int:
    """The action of the scripted oracle, which reads the hidden task: the next step of the shortest
    path to :meth:`DoomMaze.oracle_goal` (turning towards it first, to the right when it is behind).

    :param env: a :class:`DoomMaze` (or a wrapper of one) after ``reset``.
    """
    maze: DoomMaze = env.unwrapped
    target, avoid = maze.oracle_goal()
    distance = maze.distances_to(target, avoid)
    row, col = maze.agent_block
    here = distance[row, col]
    heading = maze.agent_heading
    for side in (heading, (heading + 1) % 4, (heading + 3) % 4, (heading + 2) % 4):
        d_row, d_col = STEPS[side]
        if here > 0 and distance[row + d_row, col + d_col] == here - 1:
            break
    else:
        return FORWARD  # at the target or cut off from it: nothing to steer for
    if side == heading:
        return FORWARD
    return TURN_LEFT if side == (heading + 3) % 4 else TURN_RIGHT
