"""The NEWS, Moore and Differential Drive transition kernels on hand-made maps."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_memory.envs.grid import FORWARD, TURN_LEFT, TURN_RIGHT
from sb3_memory.planning.kernels import KERNELS, get_kernel

# 0 wall, 1 free. The agent stands at (2, 2): a wall north of it, free east, south and west,
# a wall on the north-east diagonal and free on the south-east one.
MAP = np.array(
    [
        [0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0],
        [0, 1, 1, 1, 0],
        [0, 1, 1, 1, 0],
        [0, 0, 0, 0, 0],
    ],
    dtype=np.uint8,
)
NORTH, EAST, SOUTH, WEST = range(4)


def step(kernel_name: str, free: np.ndarray, state: tuple[int, int, int], action: int) -> tuple[int, int, int]:
    """``(orientation, row, col)`` after one action, read from the kernel's successor table."""
    kernel = get_kernel(kernel_name)
    height, width = free.shape
    orientation, row, col = state
    flat = int(kernel.successors(free[None])[0, action, orientation * height * width + row * width + col])
    orientation, cell = divmod(flat, height * width)
    return orientation, *divmod(cell, width)


def test_differential_drive_forward_is_blocked_by_a_wall_in_the_next_cell() -> None:
    # The authors' step checked the cell it leaves, so facing a wall the agent walked into it.
    assert step("diffdrive", MAP, (NORTH, 2, 2), FORWARD) == (NORTH, 2, 2)
    assert step("diffdrive", MAP, (EAST, 2, 3), FORWARD) == (EAST, 2, 3)  # wall ahead at (2, 4)
    assert step("diffdrive", MAP, (EAST, 2, 2), FORWARD) == (EAST, 2, 3)
    assert step("diffdrive", MAP, (SOUTH, 2, 2), FORWARD) == (SOUTH, 3, 2)
    assert step("diffdrive", MAP, (WEST, 2, 2), FORWARD) == (WEST, 2, 1)
    assert step("diffdrive", MAP, (NORTH, 2, 1), FORWARD) == (NORTH, 1, 1)


def test_differential_drive_turns_a_quarter_in_place() -> None:
    for heading in range(4):
        assert step("diffdrive", MAP, (heading, 2, 2), TURN_LEFT) == ((heading + 3) % 4, 2, 2)
        assert step("diffdrive", MAP, (heading, 2, 2), TURN_RIGHT) == ((heading + 1) % 4, 2, 2)
    assert step("diffdrive", MAP, (NORTH, 2, 2), TURN_LEFT) == (WEST, 2, 2)


def test_news_moves_one_cell_unless_a_wall_is_there() -> None:
    assert step("news", MAP, (0, 2, 2), 0) == (0, 2, 2)  # north: wall
    assert step("news", MAP, (0, 2, 2), 1) == (0, 2, 3)
    assert step("news", MAP, (0, 2, 2), 2) == (0, 3, 2)
    assert step("news", MAP, (0, 2, 2), 3) == (0, 2, 1)


def test_moore_moves_diagonally_onto_free_cells_only() -> None:
    names = get_kernel("moore").action_names
    assert step("moore", MAP, (0, 2, 2), names.index("NE")) == (0, 2, 2)  # wall at (1, 3)
    assert step("moore", MAP, (0, 2, 2), names.index("SE")) == (0, 3, 3)
    assert step("moore", MAP, (0, 2, 2), names.index("NW")) == (0, 1, 1)
    assert step("moore", MAP, (0, 2, 2), names.index("SW")) == (0, 3, 1)


@pytest.mark.parametrize("name", KERNELS)
def test_moves_never_leave_the_map_without_a_border(name: str) -> None:
    free = np.ones((3, 4), dtype=np.uint8)
    successors = get_kernel(name).successors(free[None])
    assert successors.min() >= 0 and successors.max() < successors.shape[-1]
    kernel = get_kernel(name)
    for action in range(kernel.num_actions):
        d_row, d_col = kernel.steps[action, 0]
        if (d_row, d_col) == (-1, 0):  # north from the top row stays
            assert step(name, free, (0, 0, 1), action) == (0, 0, 1)


def test_unknown_kernel_names_the_kernels() -> None:
    with pytest.raises(ValueError, match="diffdrive"):
        get_kernel("hex")
