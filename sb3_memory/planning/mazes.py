"""Random maze layouts for the planning datasets (thesis §3.2.1), generated many at a time.

A layout is a map design ``[m, m]`` (1 free, 0 wall, as the thesis). Cells sit at odd coordinates
``1, 3, ...`` (``m // 2`` per side: 7 for m = 15, 14 for m = 28), the pixels between two cells are
passages or walls, row and column 0 are wall (and the last row and column too when m is odd). The
passages form a spanning tree of the cells, so every cell reaches every other:

- ``dfs``: the recursive backtracker, run in lock-step over all mazes of a batch (each maze walks
  from a random cell to a random unvisited neighbour, and backs up when it has none);
- ``kruskal``: Kruskal's algorithm on random edge weights (:func:`scipy.sparse.csgraph.minimum_spanning_tree`
  over the block-diagonal grid graph of the whole batch).

Then each maze draws a probability d ~ U[0, 1] and deletes every inner wall pixel with probability d
(the border stays), which adds loops and open rooms.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree

#: The generators by name.
GENERATORS = ("dfs", "kruskal")
#: Cell steps of the four neighbours (north, east, south, west).
_STEPS = np.array([[-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int64)


def _check_size(size: int) -> int:
    if size < 3:
        raise ValueError(f"a maze needs size >= 3 (at least one cell inside its border), got {size}")
    return size // 2


def _dfs_passages(n_mazes: int, cells: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Recursive-backtracker spanning trees of ``cells x cells`` grids.

    :return: ``(from, to)`` flat cell indices ``[n_mazes, cells**2 - 1]`` of each tree edge.
    """
    n_cells = cells * cells
    rows, cols = np.divmod(np.arange(n_cells), cells)
    to_rows, to_cols = rows[:, None] + _STEPS[:, 0], cols[:, None] + _STEPS[:, 1]
    inside = (to_rows >= 0) & (to_rows < cells) & (to_cols >= 0) & (to_cols < cells)  # [C, 4]
    neighbours = np.where(inside, to_rows * cells + to_cols, 0)
    mazes = np.arange(n_mazes)
    visited = np.zeros((n_mazes, n_cells), dtype=bool)
    stack = np.zeros((n_mazes, n_cells), dtype=np.int64)
    depth = np.ones(n_mazes, dtype=np.int64)  # stack[b, :depth[b]] is maze b's path from its start
    stack[:, 0] = rng.integers(n_cells, size=n_mazes)
    visited[mazes, stack[:, 0]] = True
    edges_from = np.zeros((n_mazes, n_cells - 1), dtype=np.int64)
    edges_to = np.zeros((n_mazes, n_cells - 1), dtype=np.int64)
    n_edges = np.zeros(n_mazes, dtype=np.int64)
    # Every step carves one edge or backs up one cell in every unfinished maze: 2 (C - 1) steps at most.
    while (n_edges < n_cells - 1).any():
        busy = n_edges < n_cells - 1
        current = stack[mazes, np.maximum(depth - 1, 0)]
        options = inside[current] & ~visited[mazes[:, None], neighbours[current]]  # [B, 4]
        carve = busy & options.any(axis=1)
        choice = np.where(options, rng.random(options.shape), -1.0).argmax(axis=1)  # a uniform open neighbour
        chosen = neighbours[current, choice]
        b = mazes[carve]
        edges_from[b, n_edges[b]] = current[b]
        edges_to[b, n_edges[b]] = chosen[b]
        n_edges[b] += 1
        visited[b, chosen[b]] = True
        stack[b, depth[b]] = chosen[b]
        depth[b] += 1
        back = busy & ~carve
        depth[back] -= 1
    return edges_from, edges_to


def _kruskal_passages(n_mazes: int, cells: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Kruskal spanning trees (random edge order = minimum spanning tree of random weights)."""
    n_cells = cells * cells
    grid = np.arange(n_cells).reshape(cells, cells)
    pairs = np.concatenate(
        [
            np.stack([grid[:, :-1].ravel(), grid[:, 1:].ravel()], axis=1),  # east-west neighbours
            np.stack([grid[:-1, :].ravel(), grid[1:, :].ravel()], axis=1),  # north-south neighbours
        ]
    )
    offsets = (np.arange(n_mazes) * n_cells)[:, None, None]
    pairs = (pairs[None] + offsets).reshape(-1, 2)
    weights = rng.random(len(pairs)) + 1e-3  # strictly positive: a zero weight would read as no edge
    graph = coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n_mazes * n_cells,) * 2)
    tree = minimum_spanning_tree(graph).tocoo()
    order = np.argsort(tree.row, kind="stable")  # group the edges by maze (each maze's edges are its block)
    edges_from, edges_to = tree.row[order] % n_cells, tree.col[order] % n_cells
    if len(edges_from) != n_mazes * (n_cells - 1):
        raise RuntimeError("a Kruskal tree is not spanning; the grid graph is disconnected")
    return edges_from.reshape(n_mazes, -1), edges_to.reshape(n_mazes, -1)


def spanning_tree_maps(n_mazes: int, size: int, generator: str, rng: np.random.Generator) -> np.ndarray:
    """``n_mazes`` perfect mazes (the passages form a spanning tree of the cells), before wall deletion.

    :param n_mazes: how many layouts.
    :param size: the map's side m (15 and 28 in the thesis).
    :param generator: ``dfs`` or ``kruskal`` (see the module docstring).
    :param rng: the generator to draw from.
    :return: ``[n_mazes, m, m]`` uint8 map designs (1 free, 0 wall).
    """
    if generator not in GENERATORS:
        raise ValueError(f"unknown maze generator {generator!r}: choose one of {GENERATORS}")
    if n_mazes < 0:
        raise ValueError(f"n_mazes must be >= 0, got {n_mazes}")
    cells = _check_size(size)
    passages = _dfs_passages if generator == "dfs" else _kruskal_passages
    edges_from, edges_to = passages(n_mazes, cells, rng)
    maps = np.zeros((n_mazes, size, size), dtype=np.uint8)
    maps[:, 1 : 2 * cells : 2, 1 : 2 * cells : 2] = 1
    # Cell (r, c) sits at pixel (2r + 1, 2c + 1); the passage between two cells is the pixel between them.
    (from_rows, from_cols), (to_rows, to_cols) = np.divmod(edges_from, cells), np.divmod(edges_to, cells)
    mazes = np.repeat(np.arange(n_mazes), edges_from.shape[1])
    maps[mazes, (from_rows + to_rows + 1).ravel(), (from_cols + to_cols + 1).ravel()] = 1
    return maps


def delete_walls(maps: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Draw d ~ U[0, 1] per maze and free each inner wall pixel with probability d (a copy).

    :param maps: ``[B, m, m]`` map designs.
    :return: the new maps and each maze's d ``[B]`` float32.
    """
    n_mazes, size, _ = maps.shape
    deletion = rng.random((n_mazes,), dtype=np.float32)
    inner = np.zeros((size, size), dtype=bool)
    last = size - 1 if size % 2 else size  # an even size has no wall row or column at its far side
    inner[1:last, 1:last] = True
    deleted = inner & (rng.random((n_mazes, size, size)) < deletion[:, None, None])
    return np.where(deleted, np.uint8(1), maps), deletion


def generate_layouts(n_mazes: int, size: int, generator: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n_mazes`` random map designs: :func:`spanning_tree_maps`, then :func:`delete_walls`.

    :return: the maps ``[n_mazes, m, m]`` uint8 (1 free, 0 wall) and each maze's wall-deletion
        probability d ``[n_mazes]`` float32.
    """
    return delete_walls(spanning_tree_maps(n_mazes, size, generator, rng), rng)
