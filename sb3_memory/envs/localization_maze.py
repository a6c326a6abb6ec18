"""Global localization in a known 2D maze (thesis §3.4): where am I, and which way do I face?

The agent is dropped at an unknown pose ``(orientation, row, col)`` of a random Kruskal maze whose
map design it is shown, senses only the depth to the first wall in front, and moves by the
Differential Drive actions. Its answer is its belief: the exact Bayes filter of the one-hot depth
model (:func:`predict_belief`, :func:`correct_belief`) that the env itself runs alongside the agent.

Poses index the belief as ``[O, M, N]`` with ``O = 4`` orientations (0 north, 1 east, 2 south,
3 west, :data:`~sb3_memory.observation_keys.HEADING_STEPS`) over the ``M x N`` map.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs.base import HEADING_STEPS, TaskEnv
from sb3_memory.envs.grid import FORWARD, TURN_LEFT, TURN_RIGHT, heading_arrow
from sb3_memory.envs.maze import maze_key
from sb3_memory.planning.mazes import spanning_tree_maps

__all__ = [
    "FORWARD",
    "LIKELIHOOD_FLOOR",
    "NEGLIGIBLE_BELIEF",
    "N_TEST_MAZES",
    "THESIS_EPISODE_LENGTHS",
    "TURN_LEFT",
    "TURN_RIGHT",
    "LocalizationMaze",
    "correct_belief",
    "forward_free",
    "held_out_maps",
    "pose_depths",
    "predict_belief",
    "uniform_belief",
]

#: Episode lengths of thesis Table 3.9 by maze size: the short and the long setting.
THESIS_EPISODE_LENGTHS = {7: (15, 30), 15: (20, 40), 21: (30, 60)}
#: Size of the held-out test set by maze size. A 7 x 7 maze has 3 x 3 cells and only 192 Kruskal
#: layouts, so a third of them are held out (the thesis's 1000 test episodes repeat layouts there).
N_TEST_MAZES = {7: 64}
DEFAULT_N_TEST_MAZES = 1000
#: The likelihood of an observation at a pose whose depth differs from it: small but not zero, so
#: that a belief never becomes all zeros.
LIKELIHOOD_FLOOR = 1e-6
#: A belief below this after a correction is set to 0: products of floors would otherwise sink into
#: denormal floats, which CPUs compute tens of times slower.
NEGLIGIBLE_BELIEF = 1e-30
#: Seed of the held-out mazes: the same test set on every machine and in every process.
TEST_MAP_SEED = 2018_03_4
ORIENTATIONS = 4


def _depth_up(free: np.ndarray) -> np.ndarray:
    """Free cells straight up (row decreasing) from each cell before the first wall ``[..., M, N]``."""
    rows = np.arange(free.shape[-2]).reshape(-1, 1)
    wall_rows = np.where(free, -1, rows)  # beyond the map reads as a wall at row -1
    last_wall = np.maximum.accumulate(wall_rows, axis=-2)  # nearest wall at or above each row
    above = np.concatenate([np.full_like(last_wall[..., :1, :], -1), last_wall[..., :-1, :]], axis=-2)
    return rows - above - 1


def pose_depths(free: np.ndarray) -> np.ndarray:
    """The depth seen from every pose: free cells in front of it before the first wall.

    Loop-free (cumulative maxima along rows and columns), over any batch of maps.

    :param free: ``[..., M, N]`` bool, True where a cell is free (outside the map counts as wall).
    :return: ``[..., 4, M, N]`` int64 depths by orientation (north, east, south, west); 0 on walls.
    """
    free = np.asarray(free, dtype=bool)

    def flip_rows(a: np.ndarray) -> np.ndarray:
        return np.flip(a, -2)

    def swap(a: np.ndarray) -> np.ndarray:
        return np.swapaxes(a, -1, -2)

    north = _depth_up(free)
    south = flip_rows(_depth_up(flip_rows(free)))
    west = swap(_depth_up(swap(free)))
    east = swap(flip_rows(_depth_up(flip_rows(swap(free)))))
    return np.where(free[..., None, :, :], np.stack([north, east, south, west], axis=-3), 0)


def forward_free(free: np.ndarray) -> np.ndarray:
    """Whether ``FORWARD`` moves from each pose: the next cell along its orientation is free.

    :param free: ``[..., M, N]`` bool (outside the map counts as wall).
    :return: ``[..., 4, M, N]`` bool by orientation (north, east, south, west).
    """
    free = np.asarray(free, dtype=bool)
    pad = [(0, 0)] * (free.ndim - 2) + [(1, 1), (1, 1)]
    padded = np.pad(free, pad, constant_values=False)
    rows, cols = free.shape[-2:]
    return np.stack(
        [padded[..., 1 + d_row : 1 + d_row + rows, 1 + d_col : 1 + d_col + cols] for d_row, d_col in HEADING_STEPS.tolist()],
        axis=-3,
    )


def uniform_belief(free: np.ndarray) -> np.ndarray:
    """The prior of global localization: uniform over the free cells and the four orientations.

    :param free: ``[M, N]`` bool. :return: ``[4, M, N]`` float64 summing to 1.
    """
    prior = np.broadcast_to(np.asarray(free, dtype=np.float64), (ORIENTATIONS, *free.shape))
    return prior / prior.sum()


def predict_belief(belief: np.ndarray, free: np.ndarray, action: int) -> np.ndarray:
    """The belief after ``action`` (Differential Drive transition), before the next observation.

    Turns rotate the orientation channels; ``FORWARD`` shifts each channel's mass one cell along its
    orientation where the next cell is free and keeps it in place where a wall blocks it.

    :param belief: ``[4, M, N]``. :param free: ``[M, N]`` bool. :param action: one of the actions.
    """
    if action == TURN_LEFT:
        return np.roll(belief, -1, axis=0)  # the new orientation h - 1 holds the old h's mass
    if action == TURN_RIGHT:
        return np.roll(belief, 1, axis=0)
    can_move = forward_free(free)
    predicted = np.empty_like(belief)
    for heading, (d_row, d_col) in enumerate(HEADING_STEPS.tolist()):
        moved = np.where(can_move[heading], belief[heading], 0.0)
        # Mass never leaves the map (the next cell of a moving pose is inside), so roll does not wrap it.
        predicted[heading] = belief[heading] - moved + np.roll(moved, (d_row, d_col), axis=(0, 1))
    return predicted


def correct_belief(belief: np.ndarray, depths: np.ndarray, depth: int) -> np.ndarray:
    """The belief after observing ``depth``: times the one-hot depth likelihood, normalised.

    :param belief: ``[4, M, N]`` predicted belief. :param depths: ``[4, M, N]`` :func:`pose_depths`.
    :param depth: the observed depth.
    """
    posterior = belief * np.where(depths == depth, 1.0, LIKELIHOOD_FLOOR)
    posterior /= posterior.sum()
    return np.where(posterior < NEGLIGIBLE_BELIEF, 0.0, posterior)


def _rotation_symmetric(maps: np.ndarray) -> np.ndarray:
    """``[B]`` whether each square map ``[B, M, M]`` equals itself turned by 90, 180 or 270 degrees."""
    turned = np.stack([(np.rot90(maps, k, axes=(1, 2)) == maps).all(axis=(1, 2)) for k in (1, 2, 3)])
    return np.asarray(turned.any(axis=0))


def _localizable_maps(n_maps: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """Kruskal mazes ``[<= n_maps, size, size]`` uint8, without the rotation-symmetric ones.

    A maze equal to its own rotation has two poses that no action sequence tells apart, so the
    authors' code rejects them; so do both splits here.
    """
    maps = spanning_tree_maps(n_maps, size, "kruskal", rng)
    return maps[~_rotation_symmetric(maps)]


@lru_cache(maxsize=8)
def held_out_maps(size: int) -> tuple[np.ndarray, ...]:
    """The fixed test set of one maze size: distinct layouts from a fixed seed, read-only ``[M, M]`` uint8.

    :param size: maze side (odd, >= 7); :data:`N_TEST_MAZES` gives the count.
    """
    count = N_TEST_MAZES.get(size, DEFAULT_N_TEST_MAZES)
    rng = np.random.default_rng([TEST_MAP_SEED, size])
    found: dict[bytes, np.ndarray] = {}
    for _ in range(100):
        for layout in _localizable_maps(2 * count, size, rng):
            layout.setflags(write=False)
            found.setdefault(maze_key(layout == 0), layout)
            if len(found) == count:
                return tuple(found.values())
    raise RuntimeError(f"cannot find {count} distinct {size}x{size} mazes")


@lru_cache(maxsize=8)
def _held_out_keys(size: int) -> frozenset[bytes]:
    return frozenset(maze_key(layout == 0) for layout in held_out_maps(size))


class LocalizationMaze(TaskEnv[Any, np.int64]):
    """Active localization in a 2D maze (thesis §3.4, Table 3.9).

    **Task**: the map design, ``[M, M]`` uint8 (1 free, 0 wall; ``M = maze_size``), a perfect maze
    by Kruskal's algorithm (:mod:`sb3_memory.planning.mazes`) that is not symmetric under a rotation.
    ``split="test"`` draws from the fixed :func:`held_out_maps` (1000 layouts; 64 for 7 x 7); the
    train split rejects every one of them by a hash of the layout. The start pose is drawn uniformly
    over the free cells and the four orientations at every reset.

    **Observation** ``Dict``:

    * ``"depth"`` ``Box(0, 1, (M,))``: the one-hot depth, the number of free cells in front before
      the first wall (0 facing a wall);
    * ``"map"`` ``Box(0, 1, (M, M))``: the map design (the same all episode);
    * ``"last_action"`` ``Box(0, 1, (3,))``: the one-hot action of the last step (zeros at reset),
      which a filter needs for its prediction (a blocked forward is not visible in the depth).

    **Actions** ``Discrete(3)``: 0 forward (blocked by a wall in the next cell: no change), 1 turn
    left, 2 turn right (the suite's forward/turn order, :mod:`sb3_memory.envs.grid`).

    **Belief and accuracy.** The env runs the exact Bayes filter of the one-hot depth model from the
    uniform prior (:func:`uniform_belief`, then :func:`correct_belief` after each observation,
    :func:`predict_belief` after each action). With this perceptual model the filter's belief is a
    function of the map, the actions and the depths alone, so it is the belief of every agent that
    filters exactly (Markov Localization, the Active Neural Localizer's 2D model); an agent with its
    own estimate scores it against ``info["pose"]``.

    **Reward**: the belief at the true pose after each step's observation (the Active Neural
    Localizer's reward for localizing early). **Ends**: ``terminated`` after ``episode_length``
    steps; the episode's answer is the belief's argmax then.

    **info**: ``"pose"`` (``[orientation, row, col]`` int64, the true pose), ``"belief_at_pose"``,
    ``"success"`` and ``"is_success"`` (False until the last step, then whether the belief's argmax
    is the true pose) and, at the last step only, ``"accuracy"`` (1.0 or 0.0: thesis Table 3.9's
    accuracy is its mean over episodes).

    :param maze_size: map side ``M`` (odd, >= 7); the thesis uses 7, 15 and 21.
    :param episode_length: steps per episode; None gives the short setting of Table 3.9
        (15, 20, 30) and must be given for other sizes.
    :param split: ``"train"`` or ``"test"``. :param resample_task: draw a new maze at every reset.
    :param render_mode: None or ``"rgb_array"``.

    >>> env = LocalizationMaze(maze_size=7)
    >>> obs, info = env.reset(seed=0)
    >>> obs["map"].shape, obs["depth"].shape, env.episode_length
    ((7, 7), (7,), 15)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        maze_size: int = 7,
        *,
        episode_length: int | None = None,
        split: str = "train",
        resample_task: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        if isinstance(maze_size, bool) or not isinstance(maze_size, (int, np.integer)) or maze_size < 7 or maze_size % 2 == 0:
            raise ValueError(f"maze_size must be an odd integer >= 7 (the thesis uses 7, 15, 21), got {maze_size!r}")
        self.maze_size = int(maze_size)
        if episode_length is None:
            if self.maze_size not in THESIS_EPISODE_LENGTHS:
                raise ValueError(f"episode_length must be given for sizes other than {sorted(THESIS_EPISODE_LENGTHS)}")
            episode_length = THESIS_EPISODE_LENGTHS[self.maze_size][0]
        if int(episode_length) < 1:
            raise ValueError(f"episode_length must be at least 1, got {episode_length}")
        self.episode_length = int(episode_length)
        size = self.maze_size
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Dict(
            {
                "depth": spaces.Box(0.0, 1.0, (size,), dtype=np.float32),
                "map": spaces.Box(0.0, 1.0, (size, size), dtype=np.float32),
                "last_action": spaces.Box(0.0, 1.0, (3,), dtype=np.float32),
            }
        )
        self._free = np.zeros((size, size), dtype=bool)
        self._depths = np.zeros((ORIENTATIONS, size, size), dtype=np.int64)
        self._belief = np.zeros((ORIENTATIONS, size, size))
        self._pose = np.zeros(3, dtype=np.int64)
        self._t = 0

    # -- tasks ---------------------------------------------------------------------------------------

    def sample_task(self, rng: np.random.Generator) -> np.ndarray:
        """A map design ``[M, M]`` uint8 of this env's split (see the class docstring)."""
        if self.split == "test":
            mazes = held_out_maps(self.maze_size)
            return mazes[int(rng.integers(len(mazes)))].copy()
        held_out = _held_out_keys(self.maze_size)
        for _ in range(1000):
            for layout in _localizable_maps(1, self.maze_size, rng):
                if maze_key(layout == 0) not in held_out:
                    return layout
        raise RuntimeError(f"every sampled {self.maze_size}x{self.maze_size} maze is held out")

    def validate_task(self, task: Any) -> None:
        shape = (self.maze_size, self.maze_size)
        if not isinstance(task, np.ndarray) or task.shape != shape or not np.isin(task, (0, 1)).all():
            raise ValueError(f"a LocalizationMaze task is a map design of shape {shape} with 1 free and 0 wall, got {task!r}")
        if not task.any():
            raise ValueError("the map design has no free cell")

    # -- episode -------------------------------------------------------------------------------------

    def _observe(self, action: int | None) -> dict[str, np.ndarray]:
        depth = self._depths[tuple(self._pose)]
        self._belief = correct_belief(self._belief, self._depths, int(depth))
        last_action = np.zeros(3, dtype=np.float32)
        if action is not None:
            last_action[action] = 1.0
        return {
            "depth": np.eye(self.maze_size, dtype=np.float32)[depth],
            "map": self._free.astype(np.float32),
            "last_action": last_action,
        }

    def _info(self, end: bool) -> dict[str, Any]:
        info: dict[str, Any] = {"pose": self._pose.copy(), "belief_at_pose": float(self._belief[tuple(self._pose)])}
        guess = np.unravel_index(int(np.argmax(self._belief)), self._belief.shape)  # the first maximum, as torch
        info["success"] = end and bool(np.array_equal(guess, self._pose))
        if end:
            info["accuracy"] = float(info["success"])
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        layout = self._select_task(options)
        self._free = np.asarray(layout, dtype=bool)
        self._depths = pose_depths(self._free)
        cells = np.argwhere(self._free)
        row, col = cells[int(self.np_random.integers(len(cells)))]
        self._pose = np.array([int(self.np_random.integers(ORIENTATIONS)), row, col], dtype=np.int64)
        self._belief = uniform_belief(self._free)
        self._t = 0
        obs = self._observe(None)
        return obs, self._with_is_success(self._info(end=False), new_episode=True)

    def step(self, action: np.int64 | int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not 0 <= action < 3:
            raise ValueError(f"action must be 0 (forward), 1 (turn left) or 2 (turn right), got {action}")
        heading, row, col = self._pose.tolist()
        if action == TURN_LEFT:
            heading = (heading - 1) % ORIENTATIONS
        elif action == TURN_RIGHT:
            heading = (heading + 1) % ORIENTATIONS
        else:
            d_row, d_col = HEADING_STEPS[heading].tolist()
            if 0 <= row + d_row < self.maze_size and 0 <= col + d_col < self.maze_size and self._free[row + d_row, col + d_col]:
                row, col = row + d_row, col + d_col
        self._pose = np.array([heading, row, col], dtype=np.int64)
        self._belief = predict_belief(self._belief, self._free, action)
        obs = self._observe(action)
        self._t += 1
        terminated = self._t >= self.episode_length
        info = self._info(end=terminated)
        return obs, info["belief_at_pose"], terminated, False, self._with_is_success(info)

    # -- rendering -----------------------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """Top-down RGB image ``[16 M, 16 M, 3]``: walls black, free cells shaded blue by the belief
        summed over orientations (darkest where it is largest), the true pose an orange arrow."""
        if self.render_mode != "rgb_array":
            return None
        cell = 16
        mass = self._belief.sum(axis=0)
        shade = mass / max(float(mass.max()), 1e-12)
        colours = np.stack([255 * (1 - shade), 255 * (1 - 0.6 * shade), np.full_like(shade, 255)], axis=-1)
        colours = np.where(self._free[..., None], colours, 0).astype(np.uint8)
        image = colours.repeat(cell, axis=0).repeat(cell, axis=1)
        heading, row, col = self._pose.tolist()
        arrow = heading_arrow(cell)[heading]
        image[row * cell : (row + 1) * cell, col * cell : (col + 1) * cell][arrow] = (255, 140, 0)
        return image
