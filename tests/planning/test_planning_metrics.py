"""%Opt and %Suc on hand-made policies, the optimal policy and random ones."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from sb3_memory.planning.data import generate_dataset
from sb3_memory.planning.kernels import KERNELS, get_kernel
from sb3_memory.planning.metrics import policy_path_lengths, score_policy
from sb3_memory.planning.solver import shortest_distances

N, E, S, W = range(4)
# A 3 x 3 room inside a wall border; the goal is its top-left cell.
ROOM = np.pad(np.ones((3, 3), dtype=np.uint8), 1)[None]
GOAL = np.array([[0, 1, 1]])


def room_scores(policy: dict[tuple[int, int], int], default: int = N) -> tuple[float, float]:
    actions = np.full((1, 1, 5, 5), default)
    for (row, col), action in policy.items():
        actions[0, 0, row, col] = action
    kernel = get_kernel("news")
    scores = score_policy(ROOM, GOAL, shortest_distances(ROOM, GOAL, kernel), actions, kernel)
    return scores.percent_optimal, scores.percent_success


def test_a_detour_succeeds_without_being_optimal_and_a_blocked_move_fails() -> None:
    # (1, 2) steps west onto the goal: optimal. (1, 3) goes around: S, W, N, W takes 4 actions for 2.
    # Everything else tries north; the top row is stuck against the wall, the rest reaches row 1.
    policy = {(1, 2): W, (1, 3): S, (2, 3): W, (2, 2): N}
    optimal, success = room_scores(policy)
    # Of 9 states: the goal and (1, 2) optimal; (2, 2) -> (1, 2) -> goal optimal; (1, 3) detours;
    # (2, 3) -> (2, 2) -> ... optimal (3 = 3); (2, 1), (3, 1) go north onto the goal, optimal;
    # (3, 2) -> (2, 2) -> ... optimal; (3, 3) -> (2, 3) -> ... optimal.
    assert success == pytest.approx(100.0)
    assert optimal == pytest.approx(100.0 * 8 / 9)
    # Now (1, 2) steps east to (1, 3), which bumps north into the wall forever: only the goal's
    # column (the goal, (2, 1), (3, 1)) gets there; the other two columns end stuck at (1, 3).
    stuck_optimal, stuck_success = room_scores({(1, 2): E})
    assert stuck_success == pytest.approx(100.0 * 3 / 9)
    assert stuck_optimal == pytest.approx(100.0 * 3 / 9)


def test_path_lengths_follow_the_policy_and_stop_at_the_goal() -> None:
    # A corridor of 4 states 0-1-2-3 with the goal at 0: "left" everywhere takes s actions.
    successors = np.array([[[0, 0, 1, 2], [1, 2, 3, 3]]])  # action 0 left, 1 right
    np.testing.assert_array_equal(policy_path_lengths(successors, np.zeros((1, 4)), np.array([0])), [[0, 1, 2, 3]])
    np.testing.assert_array_equal(policy_path_lengths(successors, np.array([[0, 0, 1, 0]]), np.array([0])), [[0, 1, -1, -1]])
    with pytest.raises(ValueError, match="actions"):
        policy_path_lengths(successors, np.full((1, 4), 2), np.array([0]))


def first_optimal(optimal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return optimal.argmax(axis=1)


def uniform_random(optimal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.integers(optimal.shape[1], size=(optimal.shape[0], *optimal.shape[2:]))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize(("policy", "low", "high"), [(first_optimal, 100.0, 100.0), (uniform_random, 0.0, 20.0)])
def test_the_optimal_policy_scores_100_and_a_random_one_far_less(
    kernel: str, policy: Callable[[np.ndarray, np.random.Generator], np.ndarray], low: float, high: float
) -> None:
    mazes = generate_dataset(9, kernel, n_train=0, n_validation=0, n_test=30, seed=1).splits["test"]
    actions = policy(mazes.optimal_actions, np.random.default_rng(0))
    scores = score_policy(mazes.maps, mazes.goals, mazes.distances, actions, get_kernel(kernel))
    assert low <= scores.percent_optimal <= high
    assert scores.percent_success >= scores.percent_optimal
    if policy is first_optimal:
        assert scores.percent_success == 100.0
