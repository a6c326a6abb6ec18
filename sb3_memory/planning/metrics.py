"""%Optimal and %Success of a predicted policy (thesis §3.3.1), from every state at once.

The greedy policy (the argmax action of each state) is rolled out from every state of a maze that
can reach the goal, the goal included (its path is empty): **%Opt** is the percentage of those
states whose path reaches the goal in exactly the optimal number of actions, **%Suc** the
percentage whose path reaches the goal at all. Each maze gets its own percentages; a split's are
their mean over mazes (each maze counts the same, as in the authors' evaluation).

The rollout is a pointer-doubling walk over the policy's successor table: ``ceil(log2 S)`` gathers
follow the policy for ``S`` steps from all S states of all mazes together (a path that reaches the
goal does so within S steps, or it cycles forever).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_memory.planning.kernels import TransitionKernel
from sb3_memory.planning.solver import goal_states


def policy_path_lengths(successors: np.ndarray, actions: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Actions to the goal when following a deterministic policy from every state.

    :param successors: ``[B, A, S]`` next state of each action
        (:meth:`~sb3_memory.planning.kernels.TransitionKernel.successors`).
    :param actions: ``[B, S]`` the policy's action at each state.
    :param goals: ``[B]`` flat goal state of each maze.
    :return: ``[B, S]`` int64 path lengths, -1 where the path never reaches the goal.
    """
    n_mazes, n_actions, n_states = successors.shape
    actions = np.asarray(actions, dtype=np.int64)
    if actions.shape != (n_mazes, n_states) or actions.min(initial=0) < 0 or actions.max(initial=0) >= n_actions:
        raise ValueError(f"actions must be [B, S] = {(n_mazes, n_states)} ints in [0, {n_actions}), got shape {actions.shape}")
    goals = np.asarray(goals, dtype=np.int64)[:, None]
    following = np.take_along_axis(successors, actions[:, None, :], axis=1)[:, 0]  # [B, S]
    at_goal = np.arange(n_states) == goals
    following = np.where(at_goal, goals, following)  # the walk stops at the goal
    steps = (~at_goal).astype(np.int64)  # actions taken by the first 2^k moves of the walk (k = 0 here)
    for _ in range(max(1, int(np.ceil(np.log2(n_states))))):
        steps = steps + np.take_along_axis(steps, following, axis=1)
        following = np.take_along_axis(following, following, axis=1)
    return np.where(following == goals, steps, -1)


@dataclass(frozen=True)
class PlanningScores:
    """Per-maze %Opt and %Suc (0-100) and their means over the mazes."""

    optimal: np.ndarray
    success: np.ndarray

    @property
    def percent_optimal(self) -> float:
        """Mean %Opt over the mazes."""
        return float(self.optimal.mean())

    @property
    def percent_success(self) -> float:
        """Mean %Suc over the mazes."""
        return float(self.success.mean())


def score_policy(
    maps: np.ndarray, goals: np.ndarray, distances: np.ndarray, actions: np.ndarray, kernel: TransitionKernel
) -> PlanningScores:
    """%Opt and %Suc of a predicted policy on a batch of mazes.

    :param maps: ``[B, H, W]`` map designs.
    :param goals: ``[B, 3]`` goal ``(orientation, row, col)``.
    :param distances: ``[B, O, H, W]`` optimal distances (-1 where the goal cannot be reached).
    :param actions: ``[B, O, H, W]`` the predicted action of each state (the argmax of the logits).
    :param kernel: the transition kernel.
    """
    n_mazes, height, width = np.shape(maps)
    lengths = policy_path_lengths(kernel.successors(maps), np.reshape(actions, (n_mazes, -1)), goal_states(goals, height, width))
    optimum = np.reshape(distances, (n_mazes, -1)).astype(np.int64)
    counted = optimum >= 0
    total = counted.sum(axis=1)
    optimal = ((lengths == optimum) & counted).sum(axis=1)
    success = ((lengths >= 0) & counted).sum(axis=1)
    return PlanningScores(100.0 * optimal / total, 100.0 * success / total)
