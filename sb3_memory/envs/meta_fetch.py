"""Meta-Fetch (thesis §7.5.2): fetch identical-looking objects in a hidden order, learnt by trial.

An empty ``size x size`` grid (7 x 7 in the thesis, inside a border wall) holds ``n_objects``
objects (4) that all look the same. They must be collected, by moving into them, in a hidden
order drawn each episode. The next right object gives reward 1 and shows as "collected"; a wrong
one resets every collected object and the sequence restarts. Once all are collected they are all
reset and the same sequence can be fetched again for reward. An object gives its reward only
the first time it is collected correctly within one pass of the sequence: objects reset by a
mistake give nothing when collected again before the sequence is complete, so collecting a right
object and then a wrong one over and over earns nothing.

The agent sees a beam of ``15 x 3`` cells in front of it (15 deep, its ray and one cell on
either side), each a one-hot of free / wall / object / collected object.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs import grid
from sb3_memory.envs.base import HEADING_STEPS, TaskEnv, add_position_signals, in_test_split, position_signals
from sb3_memory.envs.grid import EGO_STILL, grid_step, heading_arrow, turn_move_distances
from sb3_memory.envs.images import check_image_scale, scale_image, scaled_image_space

FORWARD, TURN_LEFT, TURN_RIGHT = grid.FORWARD, grid.TURN_LEFT, grid.TURN_RIGHT  # the actions

# Cell types of the observation grid; OUTSIDE (beyond the border wall) is observed as all zeros.
OUTSIDE, FREE, WALL, OBJECT, COLLECTED = 0, 1, 2, 3, 4
N_CHANNELS = 4  # free, wall, object, collected object
_ONE_HOT = np.eye(5, dtype=np.float32)[1:]  # [channel, type]: column `type` is that type's pixel
_IMAGE_AXES = (1, 2)  # the height (depth) and width axes of the view (channel first)


@dataclass(frozen=True)
class MetaFetchTask:
    """Object cells ``(row, col)`` (1-based inside the border wall), **in their hidden fetch order**.

    The placement (which cells hold objects) decides the train/test split; the order is the
    hidden part the agent must discover by trial.
    """

    cells: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        # Normalise lists and numpy integers so that tasks compare and hash by value.
        object.__setattr__(self, "cells", tuple(tuple(int(v) for v in cell) for cell in self.cells))


def placement_is_held_out(cells: tuple[tuple[int, int], ...], test_fraction: float) -> bool:
    """Whether a placement (its set of cells, whatever the order) belongs to the test split.

    A hash of the sorted cells decides, so the split is the same on every machine, needs no stored
    list, and train never draws a test placement.
    """
    return in_test_split(("meta-fetch", tuple(sorted(cells))), test_fraction)


def placement_is_open(size: int, cells: tuple[tuple[int, int], ...]) -> bool:
    """Whether every object can be reached without entering another one.

    True when the object-free cells are connected and every object borders one of them; else some
    object can only be entered through another, which would make the sequence unfinishable.
    """
    free = np.zeros((size + 2, size + 2), dtype=bool)
    free[1:-1, 1:-1] = True  # inside the border wall
    return grid.placement_is_open(free, cells)


@lru_cache(maxsize=16)
def _view_index(size: int, length: int, width: int) -> tuple[np.ndarray, int]:
    """Flat indices ``[size + 2, size + 2, 4, length * width]`` of each beam cell in the padded type grid.

    :return: the read-only index table and the padding around the ``(size + 2)`` world.
    """
    pad = max(length, width // 2)
    side = size + 2 + 2 * pad
    rows, cols = np.mgrid[0 : size + 2, 0 : size + 2]
    depth = np.arange(1, length + 1)[:, None]  # the beam starts at the cell in front of the agent
    lateral = np.arange(width)[None, :] - width // 2  # left of the ray is negative
    index = np.zeros((size + 2, size + 2, 4, length * width), dtype=np.intp)
    for heading in range(4):
        forward, right = HEADING_STEPS[heading], HEADING_STEPS[(heading + 1) % 4]
        d_row = (depth * forward[0] + lateral * right[0]).ravel()
        d_col = (depth * forward[1] + lateral * right[1]).ravel()
        index[:, :, heading] = (rows[..., None] + pad + d_row) * side + cols[..., None] + pad + d_col
    index.setflags(write=False)
    return index, pad


class MetaFetch(TaskEnv[Any, np.int64]):
    """The Meta-Fetch env of thesis §7.5.2: discover a hidden fetch order of identical objects.

    **Task** :class:`MetaFetchTask`: the object cells in their fetch order. Placements are
    uniform over distinct cells, redrawn when some object could only be reached through another
    one (see :func:`placement_is_open`; 2.8% of 4-object placements on 7 x 7). The test split
    holds out a ``test_fraction`` of all placements by a hash of the cell set
    (:func:`placement_is_held_out`); the train split never draws them. Orders are uniform in both
    splits.

    **Rules.** Moving into an object that is not collected: if it is the next one of the order it
    becomes collected (and passable), with reward 1 unless it was already rewarded in this pass of
    the sequence; otherwise every collected object is reset and the sequence restarts (no reward).
    Collecting the last object completes the sequence: all objects reset, rewards are available
    again, and the agent stays on the last object's cell. Moving into a collected object, or
    leaving an object's cell, does nothing. So every completed pass pays exactly ``n_objects``.

    **Observation** ``Box(0, 1, (4, view_length, view_width), float32)``: channels free, wall,
    object, collected object (one-hot; cells beyond the border wall are all zeros, and nothing
    occludes: the grid is empty but for its border); depth 0 is the cell in front of the agent,
    width runs from its left to its right. With ``position_signals=True`` a Dict: ``"observation"``
    plus ``"position"``, ``"heading"``, ``"ego_motion"`` (positions in the ``size + 2`` bordered
    grid; see :mod:`sb3_memory.envs.base`). With ``image_scale=k`` the view is an SB3 image, large
    enough for the ``Cnn*`` policies from ``k = 12`` on (4 x 180 x 36 pixels with the default beam;
    :mod:`sb3_memory.envs.images`): ``Box(0, 255, (4, k view_length, k view_width), uint8)``, each
    cell ``k x k`` pixels of 0 or 255 (channel first).

    **Actions** ``Discrete(3)``: 0 forward (into the wall: no change), 1 turn left, 2 turn right.

    **Start**: a uniformly drawn object-free cell and heading; ``reset(options={"start": (row, col,
    heading)})`` places the agent instead. The episode is ``truncated`` after ``horizon`` steps; it
    never terminates.

    **info** (every step and at reset): ``"objects_fetched"`` (rewarded fetches this episode, the
    return; the y-axis of thesis Fig. 7.5, left), ``"completions"`` (full sequences fetched),
    ``"success"`` and ``"is_success"`` (at least one completion; Fig. 7.5, right), ``"sequence_resets"`` (wrong objects
    entered while some were collected; a wrong object with none collected changes nothing).

    **Scores** (300 steps): uniform random actions (2000 episodes) — 4 objects: return 0.93,
    success 0.015; 3 objects: return 1.02, success 0.085. The oracle :func:`oracle_action` (knows
    the order; 500 episodes) — 4 objects: return 48.8 (11.8 completions), success 1.0; 3 objects:
    return 52.7, success 1.0.

    :param size: side of the empty grid inside the border wall (>= 3).
    :param n_objects: objects to fetch (the thesis uses 4, and 3 in Fig. 7.3).
    :param horizon: steps per episode.
    :param view_length: beam depth in cells.
    :param view_width: beam width in cells (odd; the ray and ``view_width // 2`` cells either side).
    :param test_fraction: share of placements held out for ``split="test"``, in (0, 1).
    :param position_signals: add the position-signal keys to the observation.
    :param render_mode: None or ``"rgb_array"``.
    :param split: ``"train"`` or ``"test"``.
    :param resample_task: draw a new task at every reset.
    :param image_scale: None for the float view, or pixels per beam cell of a ``uint8`` image
        (>= 1; 12 or more for a ``Cnn*`` policy with the default 3-cell-wide beam).

    >>> env = MetaFetch()
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, len(env.task.cells)
    ((4, 15, 3), 4)
    >>> MetaFetch(image_scale=12).reset(seed=0)[0].shape
    (4, 180, 36)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}  # noqa: RUF012

    def __init__(
        self,
        size: int = 7,
        n_objects: int = 4,
        *,
        horizon: int = 300,
        view_length: int = 15,
        view_width: int = 3,
        test_fraction: float = 0.1,
        position_signals: bool = False,
        render_mode: str | None = None,
        split: str = "train",
        resample_task: bool = True,
        image_scale: int | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        self.image_scale = check_image_scale(image_scale)
        if size < 3:
            raise ValueError(f"size must be at least 3, got {size}")
        if not 1 <= n_objects < size * size:
            raise ValueError(f"n_objects must be between 1 and size * size - 1 = {size * size - 1}, got {n_objects}")
        if horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        if view_length < 1:
            raise ValueError(f"view_length must be at least 1, got {view_length}")
        if view_width < 1 or view_width % 2 == 0:
            raise ValueError(f"view_width must be a positive odd number, got {view_width}")
        if not 0.0 < test_fraction < 1.0:
            raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
        self.size = int(size)
        self.n_objects = int(n_objects)
        self.horizon = int(horizon)
        self.view_length = int(view_length)
        self.view_width = int(view_width)
        self.test_fraction = float(test_fraction)
        self.position_signals = bool(position_signals)

        world = self.size + 2
        self._walls = np.ones((world, world), dtype=bool)
        self._walls[1:-1, 1:-1] = False
        self._view, self._pad = _view_index(self.size, self.view_length, self.view_width)
        side = world + 2 * self._pad
        self._empty_types = np.full((side, side), OUTSIDE, dtype=np.int8)
        self._empty_types[self._pad : self._pad + world, self._pad : self._pad + world] = np.where(self._walls, WALL, FREE)
        self._types = self._empty_types.ravel().copy()  # flat, padded cell types the beam reads
        self._rank = np.full((world, world), -1, dtype=np.int64)  # fetch rank of the object on a cell, -1 none
        self._object_index = np.zeros(self.n_objects, dtype=np.intp)  # flat index of each object (by rank) in _types

        self.action_space = spaces.Discrete(3)
        view_space: spaces.Box = spaces.Box(0.0, 1.0, (N_CHANNELS, self.view_length, self.view_width), dtype=np.float32)
        if self.image_scale is not None:
            view_space = scaled_image_space(view_space, self.image_scale, _IMAGE_AXES)
        self.observation_space = add_position_signals(view_space, (world, world)) if self.position_signals else view_space

        self._row, self._col, self._heading = 1, 1, 0
        self._t = 0
        self._progress = 0  # objects of the order collected in the current attempt (ranks < progress)
        self._paid = 0  # objects of the order already rewarded in this pass (ranks < paid)
        self._fetched = self._completions = self._resets = 0

    # -- tasks ---------------------------------------------------------------------------------------

    def sample_task(self, rng: np.random.Generator) -> MetaFetchTask:
        """Distinct open cells in a uniform order, from this env's split (rejection sampling)."""
        want_test = self.split == "test"
        for _ in range(10_000):
            flat = rng.choice(self.size * self.size, self.n_objects, replace=False)  # in a random order
            cells = tuple((1 + int(i) // self.size, 1 + int(i) % self.size) for i in flat)
            if placement_is_held_out(cells, self.test_fraction) == want_test and placement_is_open(self.size, cells):
                return MetaFetchTask(cells)
        raise RuntimeError(
            f"no open placement of {self.n_objects} objects on {self.size}x{self.size} found for split {self.split!r}"
        )

    def validate_task(self, task: Any) -> None:
        if not isinstance(task, MetaFetchTask):
            raise ValueError(f"a MetaFetch task is a MetaFetchTask, got {type(task).__name__}")
        cells = task.cells
        if len(cells) != self.n_objects or len(set(cells)) != self.n_objects:
            raise ValueError(f"the task needs {self.n_objects} distinct object cells, got {task.cells}")
        if not all(len(cell) == 2 and 1 <= cell[0] <= self.size and 1 <= cell[1] <= self.size for cell in cells):
            raise ValueError(f"object cells must lie in 1..{self.size} (inside the border), got {task.cells}")

    # -- episode -------------------------------------------------------------------------------------

    def _observation(self, ego_motion: np.ndarray) -> Any:
        types = self._types[self._view[self._row, self._col, self._heading]]
        view = _ONE_HOT[:, types].reshape(N_CHANNELS, self.view_length, self.view_width)
        if self.image_scale is not None:
            view = scale_image(view, self.image_scale, _IMAGE_AXES)
        if not self.position_signals:
            return view
        return {"observation": view, **position_signals(np.array([self._row, self._col]), self._heading, ego_motion.copy())}

    def _info(self) -> dict[str, Any]:
        return {
            "objects_fetched": self._fetched,
            "completions": self._completions,
            "success": self._completions > 0,
            "sequence_resets": self._resets,
        }

    def _reset_objects(self) -> None:
        self._types[self._object_index] = OBJECT
        self._progress = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        task = self._select_task(options)
        self._types[:] = self._empty_types.ravel()
        self._rank[:] = -1
        side = self._empty_types.shape[1]
        for rank, (row, col) in enumerate(task.cells):
            self._rank[row, col] = rank
            self._object_index[rank] = (row + self._pad) * side + col + self._pad
        self._reset_objects()
        start = (options or {}).get("start")
        if start is not None:
            row, col, heading = (int(v) for v in start)
            if not (1 <= row <= self.size and 1 <= col <= self.size and 0 <= heading < 4):
                raise ValueError(
                    f"start must be (row, col, heading) with row, col in 1..{self.size}, heading in 0..3, got {start}"
                )
            self._row, self._col, self._heading = row, col, heading
        else:
            free = np.flatnonzero(self._rank[1:-1, 1:-1].ravel() < 0)
            cell = int(free[self.np_random.integers(len(free))])
            self._row, self._col = 1 + cell // self.size, 1 + cell % self.size
            self._heading = int(self.np_random.integers(4))
        self._t = 0
        self._paid = 0
        self._fetched = self._completions = self._resets = 0
        return self._observation(EGO_STILL), self._with_is_success(self._info(), new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not 0 <= action < 3:
            raise ValueError(f"action must be in 0..2, got {action}")
        self._t += 1
        reward = 0.0
        row, col, self._heading, ego = grid_step(self._walls, self._row, self._col, self._heading, action)
        if (row, col) != (self._row, self._col):
            self._row, self._col = row, col
            rank = int(self._rank[row, col])
            if rank == self._progress:  # the next right object
                self._types[self._object_index[rank]] = COLLECTED
                self._progress += 1
                if rank == self._paid:  # first correct collection in this pass
                    self._paid += 1
                    self._fetched += 1
                    reward = 1.0
                if self._progress == self.n_objects:  # sequence complete: everything resets
                    self._completions += 1
                    self._paid = 0
                    self._reset_objects()
            elif rank > self._progress and self._progress > 0:  # a wrong object: the collected ones reset
                self._resets += 1
                self._reset_objects()
        truncated = self._t >= self.horizon
        return self._observation(ego), reward, False, truncated, self._with_is_success(self._info())

    # -- rendering -----------------------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """Top-down RGB image ``[16 (size + 2), 16 (size + 2), 3]``: wall grey, the beam tinted yellow,
        objects brown (collected: tan) with a dot per fetch rank, the agent orange."""
        if self.render_mode != "rgb_array":
            return None
        cell, world = 16, self.size + 2
        palette = np.array([[0, 0, 0], [255, 255, 255], [90, 90, 90], [140, 80, 30], [215, 185, 140]], dtype=np.uint8)
        side = self._empty_types.shape[1]
        types = self._types.reshape(side, side)[self._pad : self._pad + world, self._pad : self._pad + world]
        colours = palette[types]
        beam = self._view[self._row, self._col, self._heading]
        beam_rows, beam_cols = beam // side - self._pad, beam % side - self._pad
        inside = (beam_rows >= 1) & (beam_rows <= self.size) & (beam_cols >= 1) & (beam_cols <= self.size)
        beam_rows, beam_cols = beam_rows[inside], beam_cols[inside]
        floor = types[beam_rows, beam_cols] == FREE
        colours[beam_rows[floor], beam_cols[floor]] = (255, 240, 170)
        image = colours.repeat(cell, axis=0).repeat(cell, axis=1)
        for rank, (row, col) in enumerate(self.task.cells):  # the hidden order: rank + 1 white dots
            for dot in range(rank + 1):
                y, x = row * cell + 3, col * cell + 3 + 3 * dot
                image[y : y + 2, x : x + 2] = 255
        arrow = heading_arrow(cell)[self._heading]
        image[self._row * cell : (self._row + 1) * cell, self._col * cell : (self._col + 1) * cell][arrow] = (255, 140, 0)
        return image


@lru_cache(maxsize=4096)
def _target_distances(size: int, target: tuple[int, int], blocked: frozenset[tuple[int, int]]) -> np.ndarray:
    free = np.zeros((size + 2, size + 2), dtype=bool)
    free[1:-1, 1:-1] = True
    dist = turn_move_distances(free, target, blocked)
    dist.setflags(write=False)
    return dist


def oracle_action(env: MetaFetch) -> int:
    """Knowing the order: the first action of a shortest path to the next object.

    The path avoids the objects not yet due while some are collected (collected ones are
    passable), so the sequence is never reset; with none collected it may cross them, which costs
    nothing. Each leg is shortest; the headings at the ends of legs are not optimised jointly, so
    the return is a near-optimal reference (48.8 per 300 steps with 4 objects), not a proven maximum.

    :param env: a :class:`MetaFetch` after ``reset``.
    """
    env = env.unwrapped  # type: ignore[assignment]
    cells = env.task.cells
    # With nothing collected, entering a wrong object changes nothing, so only then may the path cross one.
    blocked = frozenset(cells[env._progress + 1 :]) if env._progress > 0 else frozenset()
    dist = _target_distances(env.size, cells[env._progress], blocked)
    return grid.turn_move_action(dist, ~env._walls, env._row, env._col, env._heading, blocked)
