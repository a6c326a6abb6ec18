"""The grid helpers that IMaze, MetaFetch, ColorChoice, GoalSearch and the Doom mazes share."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pytest

from sb3_memory.envs.base import grid_ego_motion
from sb3_memory.envs.grid import (
    EGO_FORWARD,
    FORWARD,
    TURN_LEFT,
    TURN_RIGHT,
    UNREACHABLE,
    bfs_distances,
    cell_successors,
    grid_step,
    placement_is_open,
    shortest_paths,
    turn_move_successors,
)
from sb3_memory.envs.maze import generate_maze


def random_grid(seed: int) -> np.ndarray:
    """``[H, W]`` free cells of a maze with loops, so that shortest paths are not unique."""
    return ~generate_maze(4, 5, np.random.default_rng(seed), extra_openings=0.3)


def naive_distances(successors: np.ndarray, target: int) -> list[float]:
    """Distances to ``target`` by repeated relaxation of every edge (Bellman-Ford), the slow reference."""
    distance = [float("inf")] * len(successors)
    distance[target] = 0
    for _ in range(len(successors)):
        for state, row in enumerate(successors.tolist()):
            distance[state] = min(distance[state], 1 + min(distance[s] for s in row))
    return distance


TABLES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "cells": cell_successors,
    "turn_moves": turn_move_successors,
    "turn_moves_backward": lambda free: turn_move_successors(free, backward=True),
}


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("kind", TABLES)
def test_bfs_distances_agree_with_a_naive_relaxation(seed: int, kind: str) -> None:
    free = random_grid(seed)
    successors = TABLES[kind](free)
    target = int(np.flatnonzero(np.repeat(free.ravel(), len(successors) // free.size))[-1])
    expected = [UNREACHABLE if d == float("inf") else d for d in naive_distances(successors, target)]
    np.testing.assert_array_equal(bfs_distances(successors, target), expected)


def test_shortest_paths_walk_one_step_closer_each_time_and_end_on_a_target() -> None:
    free = random_grid(0)
    successors = turn_move_successors(free)
    targets = np.flatnonzero(free.ravel())[:2] * 4 + 1  # two cells, facing east
    distance, path = shortest_paths(successors, targets)
    for state in np.flatnonzero(distance != UNREACHABLE).tolist():
        found = path(state)
        assert found is not None
        actions, states = found
        assert len(actions) == len(states) == distance[state]
        walked = [state, *states]
        assert all(successors[a, action] == b for a, b, action in zip(walked, walked[1:], actions, strict=False))
        assert distance[walked[-1]] == 0
    wall_state = int(np.flatnonzero(~free.ravel())[0]) * 4
    assert path(wall_state) is None


def test_goal_search_moves_each_have_an_inverse() -> None:
    # GoalSearch reads distances *to* its start as distances *from* it: that needs reversible moves.
    successors = turn_move_successors(random_grid(1), backward=True)
    for state, row in enumerate(successors.tolist()):
        assert all(state in successors[nxt] for nxt in row)


def test_placement_is_open_needs_a_connected_floor_that_borders_every_object() -> None:
    free = np.ones((3, 3), dtype=bool)
    assert placement_is_open(free, ((0, 0), (2, 2)))
    assert not placement_is_open(free, ((0, 1), (1, 0)))  # the corner (0, 0) is cut off
    assert not placement_is_open(free, ((0, 0), (0, 1), (1, 0)))  # (0, 0) borders no floor
    assert not placement_is_open(np.ones((1, 2), dtype=bool), ((0, 0), (0, 1)))  # no floor left


@pytest.mark.parametrize("action", [FORWARD, TURN_LEFT, TURN_RIGHT])
def test_grid_step_reports_the_ego_motion_of_its_move(action: int) -> None:
    walls = np.ones((5, 5), dtype=bool)
    walls[1:-1, 1:-1] = False
    for row, col, heading in itertools.product(range(1, 4), range(1, 4), range(4)):
        new_row, new_col, new_heading, ego = grid_step(walls, row, col, heading, action)
        expected = grid_ego_motion(np.array([row, col]), np.array([new_row, new_col]), heading, new_heading)
        np.testing.assert_array_equal(ego, expected)
        assert (ego is EGO_FORWARD) == ((new_row, new_col) != (row, col))
        assert not ego.flags.writeable
