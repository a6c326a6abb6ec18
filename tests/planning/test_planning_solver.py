"""The batched shortest-path solver against a plain breadth-first search written from the definitions."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from sb3_memory.planning.data import sample_goals
from sb3_memory.planning.kernels import KERNELS, get_kernel
from sb3_memory.planning.mazes import generate_layouts
from sb3_memory.planning.solver import UNREACHABLE, optimal_actions, shortest_distances

NEWS_STEPS = [(-1, 0), (0, 1), (1, 0), (0, -1)]
MOORE_STEPS = [*NEWS_STEPS, (-1, 1), (1, 1), (1, -1), (-1, -1)]


def plain_step(kernel: str, free: np.ndarray, state: tuple[int, int, int], action: int) -> tuple[int, int, int]:
    """One action from the thesis's words (§3.2.2), independent of the kernel's tables."""
    orientation, row, col = state
    if kernel == "diffdrive" and action != 0:  # 1 a quarter turn left, 2 right
        return (orientation + (3 if action == 1 else 1)) % 4, row, col
    d_row, d_col = {"news": NEWS_STEPS, "moore": MOORE_STEPS, "diffdrive": NEWS_STEPS}[kernel][
        orientation if kernel == "diffdrive" else action
    ]
    to_row, to_col = row + d_row, col + d_col
    if 0 <= to_row < free.shape[0] and 0 <= to_col < free.shape[1] and free[to_row, to_col]:
        return orientation, to_row, to_col
    return state


def plain_distances(kernel: str, free: np.ndarray, goal: tuple[int, int, int]) -> dict[tuple[int, int, int], int]:
    """Distances to the goal by a forward BFS from every free state (slow, obviously right)."""
    n_orientations, n_actions = get_kernel(kernel).num_orientations, get_kernel(kernel).num_actions
    distances = {}
    for start in [(o, r, c) for o in range(n_orientations) for r, c in np.argwhere(free).tolist()]:
        seen, queue = {start: 0}, deque([start])
        while queue:
            state = queue.popleft()
            if state == goal:
                distances[start] = seen[state]
                break
            for action in range(n_actions):
                after = plain_step(kernel, free, state, action)
                if after not in seen:
                    seen[after] = seen[state] + 1
                    queue.append(after)
    return distances


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize(("generator", "size"), [("dfs", 7), ("kruskal", 8)])
def test_distances_and_optimal_actions_match_a_plain_search(kernel: str, generator: str, size: int) -> None:
    rng = np.random.default_rng(3)
    maps, _ = generate_layouts(4, size, generator, rng)
    transition = get_kernel(kernel)
    goals = sample_goals(maps, transition.num_orientations, rng)
    distances = shortest_distances(maps, goals, transition)
    actions = optimal_actions(maps, distances, transition)
    for maze in range(len(maps)):
        free = maps[maze] != 0
        goal = tuple(int(v) for v in goals[maze])
        expected = plain_distances(kernel, free, goal)  # type: ignore[arg-type]
        for (o, r, c), value in np.ndenumerate(distances[maze]):
            assert value == expected.get((o, r, c), UNREACHABLE), (maze, o, r, c)
        for (a, o, r, c), optimal in np.ndenumerate(actions[maze]):
            after = plain_step(kernel, free, (o, r, c), a)
            closer = (o, r, c) in expected and expected[(o, r, c)] > 0 and expected.get(after) == expected[(o, r, c)] - 1
            assert optimal == closer, (maze, a, o, r, c)


def test_a_goal_on_a_wall_is_refused() -> None:
    maps = np.ones((1, 3, 3), dtype=np.uint8)
    maps[0, 1, 1] = 0
    with pytest.raises(ValueError, match="free cell"):
        shortest_distances(maps, np.array([[0, 1, 1]]), get_kernel("news"))
