"""Generalized Active Markov Localization (thesis §3.4.3): choose the actions that reduce the belief's entropy most.

The utility of an action sequence ``a`` of length ``n_l`` (the look-ahead) is the expected entropy
reduction ``U_t(a) = H(Bel_t) - E_a[H(Bel_{t + n_l})]``, the expectation over the true pose (drawn
from the belief) and so over the observations it produces along ``a``; each action costs one step,
so the best sequence maximises ``U``. The agent takes its first ``n_g`` actions (the greediness)
before it plans again, and acts at random until the belief is concentrated on at most ``n_m`` poses
(the concentration; poses below a threshold are ignored), since planning costs ``O(n_m^2 |A|^n_l)``.

The world is deterministic (Differential Drive moves, the one-hot depth model), so given a true
pose ``y`` the observations along ``a`` are fixed, and the belief after them is the prior belief
over the hypotheses times ``floor ** (number of steps where hypothesis h sees another depth than y)``,
normalised: the filter restricted to the hypotheses, exactly. :func:`expected_entropy` enumerates
the ``3 ** n_l`` sequences as a prefix tree (one expansion per step, so the work is ``1.5 * 3 ** n_l``
poses per hypothesis, not ``n_l * 3 ** n_l``), for a batch of envs at once.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from sb3_memory.envs.base import HEADING_STEPS
from sb3_memory.envs.grid import FORWARD, TURN_LEFT, TURN_RIGHT
from sb3_memory.envs.localization_maze import LIKELIHOOD_FLOOR

__all__ = ["ActiveMarkovSettings", "action_sequences", "belief_entropy", "expected_entropy", "hypotheses", "step_poses"]

N_ACTIONS = 3
#: Look-aheads above this enumerate more than 3 ** 12 = 531441 sequences per plan, which no CPU budget here affords.
MAX_LOOK_AHEAD = 12


@dataclass(frozen=True)
class ActiveMarkovSettings:
    """The three knobs of generalized AML (thesis §3.4.3).

    :param look_ahead: ``n_l``, the length of the action sequences whose utility is maximised.
    :param greediness: ``n_g`` in ``1 .. n_l``, actions of the best sequence taken before planning again.
    :param concentration: ``n_m``, plan only once at most this many poses have a belief above ``threshold``.
    :param threshold: beliefs at or below it are ignored (neither counted nor used as hypotheses).
    """

    look_ahead: int = 5
    greediness: int = 1
    concentration: int = 10
    threshold: float = 1e-3

    def __post_init__(self) -> None:
        if not 1 <= self.look_ahead <= MAX_LOOK_AHEAD:
            raise ValueError(f"look_ahead must be in 1..{MAX_LOOK_AHEAD} (3 ** n_l sequences per plan), got {self.look_ahead}")
        if not 1 <= self.greediness <= self.look_ahead:
            raise ValueError(f"greediness must be in 1..look_ahead={self.look_ahead}, got {self.greediness}")
        if self.concentration < 1:
            raise ValueError(f"concentration must be at least 1, got {self.concentration}")
        if not 0 <= self.threshold < 1:
            raise ValueError(f"threshold must be in [0, 1), got {self.threshold}")

    @property
    def name(self) -> str:
        """``n_l=5 n_g=1 n_m=10``: how a table names the setting."""
        return f"n_l={self.look_ahead} n_g={self.greediness} n_m={self.concentration}"


@functools.lru_cache(maxsize=MAX_LOOK_AHEAD)
def action_sequences(look_ahead: int) -> np.ndarray:
    """All ``3 ** n_l`` action sequences, lexicographic (:func:`expected_entropy`'s order), ``[S, n_l]`` read-only."""
    sequences = np.array(list(itertools.product(range(N_ACTIONS), repeat=look_ahead)), dtype=np.int64).reshape(-1, look_ahead)
    sequences.setflags(write=False)
    return sequences


def belief_entropy(belief: np.ndarray) -> np.ndarray:
    """``H = -sum p log p`` over the last three axes of ``[..., 4, M, N]`` (0 log 0 = 0)."""
    flat = belief.reshape(*belief.shape[:-3], -1)
    logs = np.log(np.where(flat > 0, flat, 1.0))
    return -(flat * logs).sum(-1)


def step_poses(poses: np.ndarray, moves: np.ndarray, action: int) -> np.ndarray:
    """The poses after one action, for a batch of maps.

    :param poses: ``[B, ...,  3]`` int64 ``(orientation, row, col)``.
    :param moves: ``[B, 4, M, N]`` bool, whether forward moves from each pose (``forward_free``).
    :param action: one of the three actions. :return: ``[B, ..., 3]``.
    """
    orientation, row, col = poses[..., 0], poses[..., 1], poses[..., 2]
    if action == TURN_LEFT:
        return np.stack([(orientation - 1) % 4, row, col], axis=-1)
    if action == TURN_RIGHT:
        return np.stack([(orientation + 1) % 4, row, col], axis=-1)
    if action != FORWARD:
        raise ValueError(f"action must be 0 (forward), 1 (turn left) or 2 (turn right), got {action}")
    env = np.arange(len(poses)).reshape(-1, *([1] * (poses.ndim - 2)))
    free = moves[env, orientation, row, col]
    steps = HEADING_STEPS[orientation]
    return np.stack([orientation, row + free * steps[..., 0], col + free * steps[..., 1]], axis=-1)


def hypotheses(belief: np.ndarray, concentration: int, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses a plan considers: the ``n_m`` most likely, those at or below ``threshold`` weighted 0.

    :param belief: ``[B, 4, M, N]``.
    :return: poses ``[B, n_m, 3]`` int64, weights ``[B, n_m]`` (normalised over the kept poses) and
        ``[B]`` bool, whether the belief is concentrated (at most ``n_m`` poses above ``threshold``).
    """
    flat = belief.reshape(len(belief), -1)
    k = min(concentration, flat.shape[1])
    top = np.argsort(-flat, axis=1, kind="stable")[:, :k]
    weights = np.take_along_axis(flat, top, axis=1)
    weights = np.where(weights > threshold, weights, 0.0)
    weights = weights / np.maximum(weights.sum(1, keepdims=True), 1e-300)
    shape = belief.shape[1:]
    poses = np.stack([top // (shape[1] * shape[2]), top // shape[2] % shape[1], top % shape[2]], axis=-1)
    above = (flat > threshold).sum(1)
    concentrated = (above >= 1) & (above <= concentration)
    return poses, weights, concentrated


def expected_entropy(
    poses: np.ndarray,
    weights: np.ndarray,
    depths: np.ndarray,
    moves: np.ndarray,
    look_ahead: int,
    floor: float = LIKELIHOOD_FLOOR,
) -> np.ndarray:
    """``E_a[H(Bel_{t + n_l})]`` of every action sequence ``a``, over the hypotheses' belief.

    :param poses: ``[B, K, 3]`` hypotheses. :param weights: ``[B, K]`` their belief (sums to 1; zeros pad).
    :param depths: ``[B, 4, M, N]`` int depth seen from each pose. :param moves: ``[B, 4, M, N]`` forward moves.
    :param look_ahead: ``n_l``. :param floor: the likelihood of a depth that a pose does not see.
    :return: ``[B, 3 ** n_l]``, in :func:`action_sequences`' order.
    """
    batch, k = weights.shape
    env = np.arange(batch).reshape(-1, 1, 1)
    current = poses[:, :, None, :]  # [B, K, P, 3] with P = 1 prefix
    # mismatch[b, y, h, p]: steps of prefix p where hypothesis h sees another depth than the true pose y.
    mismatch = np.zeros((batch, k, k, 1), dtype=np.int8)
    for _ in range(look_ahead):
        current = np.stack([step_poses(current, moves, action) for action in range(N_ACTIONS)], axis=3)
        current = current.reshape(batch, k, -1, 3)  # prefix p then action a -> p * 3 + a: lexicographic
        seen = depths[env, current[..., 0], current[..., 1], current[..., 2]]  # [B, K, 3P]
        mismatch = np.repeat(mismatch, N_ACTIONS, axis=-1) + (seen[:, :, None, :] != seen[:, None, :, :])
    log_prior = np.log(np.where(weights > 0, weights, 1.0))[:, :, None]  # [B, H, 1]; zero weights masked below
    expected = np.zeros((batch, mismatch.shape[-1]))
    for y in range(k):  # one true pose at a time keeps the work array at [B, H, S]
        log_post = np.where(weights[:, :, None] > 0, log_prior + mismatch[:, y] * np.log(floor), -np.inf)
        log_post = log_post - log_post.max(axis=1, keepdims=True)
        post = np.exp(log_post)
        post /= post.sum(axis=1, keepdims=True)
        entropy = -(post * np.log(np.where(post > 0, post, 1.0))).sum(axis=1)  # [B, S]
        expected += weights[:, y, None] * entropy
    return expected
