"""Optimal distances and all optimal actions of every state of many mazes at once.

One breadth-first search per batch: the transitions of all mazes form one block-diagonal graph, its
edges are reversed, and :func:`scipy.sparse.csgraph.dijkstra` (unweighted, ``min_only``) runs from
every maze's goal at the same time; the blocks share no edge, so each state gets the distance to its
own maze's goal.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from sb3_memory.planning.kernels import TransitionKernel

#: Distance of a state from which the goal cannot be reached (and of every wall state).
UNREACHABLE = -1


def goal_states(goals: np.ndarray, height: int, width: int) -> np.ndarray:
    """Flat state indices ``[B]`` of goals ``[B, 3]`` given as ``(orientation, row, col)``."""
    goals = np.asarray(goals, dtype=np.int64)
    return goals[:, 0] * height * width + goals[:, 1] * width + goals[:, 2]


def goal_maps(goals: np.ndarray, num_orientations: int, height: int, width: int) -> np.ndarray:
    """One-hot goal maps ``[B, O, H, W]`` float32 of goals ``[B, 3]`` ``(orientation, row, col)``."""
    goals = np.asarray(goals, dtype=np.int64)
    maps = np.zeros((len(goals), num_orientations, height, width), dtype=np.float32)
    maps[np.arange(len(goals)), goals[:, 0], goals[:, 1], goals[:, 2]] = 1.0
    return maps


def shortest_distances(maps: np.ndarray, goals: np.ndarray, kernel: TransitionKernel) -> np.ndarray:
    """Fewest actions from every state to the goal, for a batch of mazes.

    :param maps: ``[B, H, W]`` map designs (nonzero = free).
    :param goals: ``[B, 3]`` goal ``(orientation, row, col)`` on a free cell.
    :param kernel: the transition kernel.
    :return: ``[B, O, H, W]`` int16 distances; :data:`UNREACHABLE` on walls and where the goal
        cannot be reached.
    """
    maps = np.asarray(maps)
    n_mazes, height, width = maps.shape
    goal = goal_states(goals, height, width)
    if not (maps.reshape(n_mazes, -1)[np.arange(n_mazes), goal % (height * width)] != 0).all():
        raise ValueError("every goal must be on a free cell of its map")
    successors = kernel.successors(maps)  # [B, A, S]
    n_states = successors.shape[-1]
    offsets = np.arange(n_mazes)[:, None, None] * n_states
    sources = np.broadcast_to(np.arange(n_states), successors.shape) + offsets
    ends = successors + offsets
    moves = sources != ends  # a blocked move keeps the state and never shortens a path
    # Reversed edges (next state -> state): a search from the goals gives distances *to* the goal.
    graph = csr_matrix(
        (np.ones(int(moves.sum()), dtype=np.float64), (ends[moves], sources[moves])), shape=(n_mazes * n_states,) * 2
    )
    distance = dijkstra(graph, indices=goal + np.arange(n_mazes) * n_states, unweighted=True, min_only=True)
    distance = np.where(np.isfinite(distance), distance, UNREACHABLE).astype(np.int16)
    return distance.reshape(n_mazes, kernel.num_orientations, height, width)


def optimal_actions(maps: np.ndarray, distances: np.ndarray, kernel: TransitionKernel) -> np.ndarray:
    """Every action that brings each state one step closer to the goal.

    :param maps: ``[B, H, W]`` map designs.
    :param distances: ``[B, O, H, W]`` from :func:`shortest_distances`.
    :param kernel: the transition kernel.
    :return: ``[B, A, O, H, W]`` bool; no action is optimal at the goal, on walls or where the
        goal cannot be reached.
    """
    n_mazes = len(maps)
    flat = np.asarray(distances, dtype=np.int64).reshape(n_mazes, 1, -1)
    successors = kernel.successors(maps)
    after = np.take_along_axis(np.broadcast_to(flat, successors.shape), successors, axis=-1)
    optimal = (flat > 0) & (after == flat - 1)
    return optimal.reshape(n_mazes, kernel.num_actions, *np.shape(distances)[1:])
