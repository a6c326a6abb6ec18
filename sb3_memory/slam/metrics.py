"""Pose-error metrics of thesis §4.3: global RMSE (Table 4.1), drift per distance travelled (Table 4.2),
error against trajectory length (Fig. 4.7-4.10).

All take global poses ``[N, T, 3]`` in the frame of each trajectory's first pose (positions in
blocks, unwrapped headings in radians).
"""

from __future__ import annotations

import numpy as np


def _pair(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    estimate, truth = np.asarray(estimate, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if estimate.shape != truth.shape or estimate.ndim != 3 or estimate.shape[-1] != 3:
        raise ValueError(f"estimate and truth must both be [N, T, 3], got {estimate.shape} and {truth.shape}")
    return estimate, truth


def global_rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Root mean squared position error (blocks) over every pose of every trajectory (Table 4.1's metric)."""
    estimate, truth = _pair(estimate, truth)
    return float(np.sqrt(np.mean(np.sum((estimate[..., :2] - truth[..., :2]) ** 2, axis=-1))))


def distance_travelled(truth: np.ndarray) -> np.ndarray:
    """Path length up to each pose: ``[N, T]`` (0 at the first)."""
    steps = np.linalg.norm(np.diff(np.asarray(truth)[..., :2], axis=1), axis=-1)
    return np.concatenate((np.zeros_like(steps[:, :1]), np.cumsum(steps, axis=1)), axis=1)


def drift_percent(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Table 4.2's % translation and rotation error: the drift at a trajectory's last pose divided by the
    distance it travelled, times 100, averaged over trajectories.

    :return: ``(translation %, rotation %)``: position error (blocks) and heading error (rad) per block travelled.
    """
    estimate, truth = _pair(estimate, truth)
    length = np.maximum(distance_travelled(truth)[:, -1], 1e-9)
    translation = np.linalg.norm(estimate[:, -1, :2] - truth[:, -1, :2], axis=-1) / length
    rotation = np.abs(estimate[:, -1, 2] - truth[:, -1, 2]) / length
    return float(100 * translation.mean()), float(100 * rotation.mean())


def error_by_step(estimate: np.ndarray, truth: np.ndarray) -> dict[str, np.ndarray]:
    """Per step t: translational and rotational RMSE over trajectories, and both over the mean distance travelled.

    :return: ``{"translation", "rotation", "translation_per_distance", "rotation_per_distance", "distance"}``, ``[T]`` each.
    """
    estimate, truth = _pair(estimate, truth)
    translation = np.sqrt(np.mean(np.sum((estimate[..., :2] - truth[..., :2]) ** 2, axis=-1), axis=0))
    rotation = np.sqrt(np.mean((estimate[..., 2] - truth[..., 2]) ** 2, axis=0))
    distance = distance_travelled(truth).mean(axis=0)
    safe = np.maximum(distance, 1e-9)
    return {
        "translation": translation,
        "rotation": rotation,
        "translation_per_distance": np.where(distance > 0, translation / safe, 0.0),
        "rotation_per_distance": np.where(distance > 0, rotation / safe, 0.0),
        "distance": distance,
    }
