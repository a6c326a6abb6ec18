"""The three maze transition kernels of thesis §3.2.2, as batched successor tables.

A state of a maze is an orientation and a cell ``(o, row, col)``, numbered ``o * H * W + row * W + col``
so that a ``[O, H, W]`` array read flat is indexed by state. NEWS and Moore have one orientation;
Differential Drive has four headings (0 north, 1 east, 2 south, 3 west,
:data:`~sb3_memory.observation_keys.HEADING_STEPS`, as the suite's grid envs).

- ``news``: 4 actions, one cell north, east, south or west.
- ``moore``: 8 actions, one cell to any of the Moore neighbours (N, E, S, W, NE, SE, SW, NW).
- ``diffdrive``: 3 actions, one cell forward along the heading, a quarter turn left, a quarter
  turn right (the order of the suite's :data:`~sb3_memory.envs.grid.FORWARD`,
  :data:`~sb3_memory.envs.grid.TURN_LEFT`, :data:`~sb3_memory.envs.grid.TURN_RIGHT`).

A move is allowed when the cell it *enters* is free and inside the map; a move that is not allowed
keeps the state. (The authors' Differential Drive checked the cell it leaves, so the agent walked
into walls; ``tests/planning/test_kernels.py`` guards against that.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_memory.envs.grid import FORWARD, TURN_LEFT, TURN_RIGHT
from sb3_memory.observation_keys import HEADING_STEPS

_MOORE_STEPS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1], [-1, 1], [1, 1], [1, -1], [-1, -1]], dtype=np.int64)


@dataclass(frozen=True)
class TransitionKernel:
    """A deterministic grid transition kernel: action ``a`` at orientation ``o`` moves by
    ``steps[a, o]`` and turns to ``next_orientation[a, o]``.

    :param name: the kernel's name (``news``, ``moore``, ``diffdrive``).
    :param steps: ``[A, O, 2]`` row and column displacement of each action at each orientation.
    :param next_orientation: ``[A, O]`` orientation after each action.
    :param action_names: a short name per action, for plots and error messages.
    """

    name: str
    steps: np.ndarray
    next_orientation: np.ndarray
    action_names: tuple[str, ...]

    @property
    def num_actions(self) -> int:
        """A, the number of actions."""
        return int(self.steps.shape[0])

    @property
    def num_orientations(self) -> int:
        """O, the number of orientations (the goal map's channels)."""
        return int(self.steps.shape[1])

    def successors(self, maps: np.ndarray) -> np.ndarray:
        """The state each action leads to, from every state of every maze.

        :param maps: ``[B, H, W]`` map designs, nonzero where free.
        :return: ``[B, A, O * H * W]`` int64 flat next-state indices (the state itself where the
            move is blocked, and everywhere for states on a wall, which no path visits).
        """
        maps = np.asarray(maps)
        if maps.ndim != 3:
            raise ValueError(f"maps must be [B, H, W], got shape {maps.shape}")
        free = maps != 0
        n_mazes, height, width = free.shape
        rows, cols = np.divmod(np.arange(height * width), width)  # [H * W]
        to_rows = rows + self.steps[..., 0, None]  # [A, O, H * W]
        to_cols = cols + self.steps[..., 1, None]
        inside = (to_rows >= 0) & (to_rows < height) & (to_cols >= 0) & (to_cols < width)
        to_cells = np.where(inside, to_rows * width + to_cols, rows * width + cols)
        flat = free.reshape(n_mazes, height * width)
        # The cell entered must be free (not only the cell left): a wall ahead blocks the forward step.
        allowed = inside & flat[:, to_cells] & flat[:, None, None, :]  # [B, A, O, H * W]
        here = np.arange(self.num_orientations)[:, None] * height * width + rows * width + cols  # [O, H * W]
        there = self.next_orientation[..., None] * height * width + to_cells
        return np.where(allowed, there, here).reshape(n_mazes, self.num_actions, -1)


def _news() -> TransitionKernel:
    return TransitionKernel("news", HEADING_STEPS[:, None, :].copy(), np.zeros((4, 1), dtype=np.int64), ("N", "E", "S", "W"))


def _moore() -> TransitionKernel:
    names = ("N", "E", "S", "W", "NE", "SE", "SW", "NW")
    return TransitionKernel("moore", _MOORE_STEPS[:, None, :].copy(), np.zeros((8, 1), dtype=np.int64), names)


def _differential_drive() -> TransitionKernel:
    headings = np.arange(4)
    steps = np.zeros((3, 4, 2), dtype=np.int64)
    steps[FORWARD] = HEADING_STEPS  # forward along the heading; turns stay on the cell
    next_orientation = np.empty((3, 4), dtype=np.int64)
    next_orientation[FORWARD] = headings
    next_orientation[TURN_LEFT] = (headings + 3) % 4
    next_orientation[TURN_RIGHT] = (headings + 1) % 4
    names = [""] * 3
    names[FORWARD], names[TURN_LEFT], names[TURN_RIGHT] = "F", "L", "R"
    return TransitionKernel("diffdrive", steps, next_orientation, tuple(names))


#: The kernels by name.
KERNELS: dict[str, TransitionKernel] = {kernel.name: kernel for kernel in (_news(), _moore(), _differential_drive())}


def get_kernel(name: str) -> TransitionKernel:
    """The kernel called ``name``; a ValueError lists the names when there is none."""
    if name not in KERNELS:
        raise ValueError(f"unknown transition kernel {name!r}: choose one of {sorted(KERNELS)}")
    return KERNELS[name]
