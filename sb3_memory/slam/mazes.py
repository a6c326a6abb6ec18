"""Prim's-algorithm mazes and their shortest paths, for the pose-estimation trajectories (thesis §4.3.1).

A layout is a wall grid ``[m, m]`` bool (True = wall block) with ``m = 2 * cells + 1``: cells sit at
odd coordinates, the blocks between two cells are passages or walls, and the border is wall. The
passages form a spanning tree of the cells grown by (randomised) Prim's algorithm: start from one
cell, then repeatedly open the wall to a random frontier cell, so every cell reaches every other.
Each block of a maze also gets a random colour (what the sensor sees when its ray hits it).

Coordinates: block ``(row, col)`` covers ``x in [col, col + 1]``, ``y in [row, row + 1]``, so the
centre of block ``(r, c)`` is ``(c + 0.5, r + 0.5)``.
"""

from __future__ import annotations

import hashlib
from collections import deque

import numpy as np

_STEPS = ((-1, 0), (0, 1), (1, 0), (0, -1))


def prim_maze(cells: int, rng: np.random.Generator) -> np.ndarray:
    """A ``cells x cells`` perfect maze by randomised Prim's algorithm, as a wall grid ``[2 cells + 1] * 2`` bool."""
    if cells < 2:
        raise ValueError(f"a maze needs cells >= 2 per side, got {cells}")
    size = 2 * cells + 1
    walls = np.ones((size, size), dtype=bool)
    start = (int(rng.integers(cells)), int(rng.integers(cells)))
    inside = {start}
    walls[2 * start[0] + 1, 2 * start[1] + 1] = False
    # Frontier edges (cell in the maze, neighbour outside); a random one is opened each round.
    frontier = [(start, (start[0] + dr, start[1] + dc)) for dr, dc in _STEPS]
    while frontier:
        cell, other = frontier.pop(int(rng.integers(len(frontier))))
        if not (0 <= other[0] < cells and 0 <= other[1] < cells) or other in inside:
            continue
        inside.add(other)
        walls[cell[0] + other[0] + 1, cell[1] + other[1] + 1] = False  # the passage between them
        walls[2 * other[0] + 1, 2 * other[1] + 1] = False
        frontier += [(other, (other[0] + dr, other[1] + dc)) for dr, dc in _STEPS]
    return walls


def layout_key(walls: np.ndarray) -> bytes:
    """A 16-byte hash identifying a layout (its shape and walls), to keep test layouts out of training."""
    return hashlib.blake2b(np.packbits(walls).tobytes() + bytes(str(walls.shape), "ascii"), digest_size=16).digest()


def random_colours(size: int, rng: np.random.Generator) -> np.ndarray:
    """A random RGB colour per block: ``[size, size, 3]`` uint8."""
    return rng.integers(0, 256, size=(size, size, 3), dtype=np.uint8)


def corner_cells(walls: np.ndarray) -> list[tuple[int, int]]:
    """The blocks ``(row, col)`` of the maze's four corner cells."""
    last = walls.shape[0] - 2
    return [(1, 1), (1, last), (last, last), (last, 1)]


def shortest_path(walls: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """The blocks of a shortest free path from ``start`` to ``goal`` (both included), by breadth-first search.

    Every step costs one, so this is Dijkstra's algorithm (the thesis's) with a queue for the heap.
    """
    if walls[start] or walls[goal]:
        raise ValueError(f"start {start} and goal {goal} must be free blocks")
    previous = {start: start}
    queue = deque([start])
    while queue:
        block = queue.popleft()
        if block == goal:
            break
        for dr, dc in _STEPS:
            nxt = (block[0] + dr, block[1] + dc)
            if nxt not in previous and not walls[nxt]:
                previous[nxt] = block
                queue.append(nxt)
    if goal not in previous:
        raise ValueError(f"goal {goal} cannot be reached from {start}")
    path = [goal]
    while path[-1] != start:
        path.append(previous[path[-1]])
    return path[::-1]
