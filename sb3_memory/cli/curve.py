"""The learning curve of ``sb3-memory train``: the callback that records it, its CSV and its PNG.

:class:`LearningCurve` also logs ``memory/success_rate`` and the per-trial scalars of meta-episodes
to TensorBoard. An episode's success is the ``info["is_success"]`` of its last step, which SB3 reads
too (``rollout/success_rate``): the envs of the suite report there whether the episode succeeded at
any step.
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class LearningCurve(BaseCallback):
    """Record every finished episode (return, length, success; per trial under MetaEpisode) and log their means.

    TensorBoard gets ``memory/success_rate`` (episodes whose env reported ``info["is_success"]``; for
    meta-episodes the last trial's) and,
    for meta-episodes, ``memory/trial_<k>_return`` and ``memory/trial_<k>_success``, as means over the
    last ``window`` episodes at the end of every rollout.

    :param algorithm: the name written in the ``algorithm`` column.
    :param n_trials: trials per meta-episode; None for plain episodes.
    :param window: episodes averaged in the logged scalars.
    """

    def __init__(self, algorithm: str, n_trials: int | None, window: int = 100) -> None:
        super().__init__()
        self.algorithm = algorithm
        self.n_trials = n_trials
        self.window = window
        self.rows: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if not done:
                continue
            episode = info.get("episode", {})
            success = info.get("is_success")
            row: dict[str, Any] = {
                "algorithm": self.algorithm,
                "timesteps": self.num_timesteps,
                "return": float(episode.get("r", math.nan)),
                "length": int(episode.get("l", 0)),
                "success": None if success is None else bool(success),
            }
            summary = info.get("meta_episode")
            if self.n_trials is not None and summary is not None:
                # Under a meta-episode the score is the last trial's, after adapting in the earlier ones.
                row["success"] = summary["successes"][-1]
                for trial, (trial_return, success) in enumerate(zip(summary["returns"], summary["successes"], strict=True)):
                    row[f"trial_{trial + 1}_return"] = trial_return
                    row[f"trial_{trial + 1}_success"] = success
            self.rows.append(row)
        return True

    def _on_rollout_end(self) -> None:
        recent = self.rows[-self.window :]
        successes = [row["success"] for row in recent if row["success"] is not None]
        if successes:
            self.logger.record("memory/success_rate", float(np.mean(successes)))
        for trial in range(1, (self.n_trials or 0) + 1):
            returns = [row[f"trial_{trial}_return"] for row in recent if f"trial_{trial}_return" in row]
            trial_successes = [row[f"trial_{trial}_success"] for row in recent if row.get(f"trial_{trial}_success") is not None]
            if returns:
                self.logger.record(f"memory/trial_{trial}_return", float(np.mean(returns)))
            if trial_successes:
                self.logger.record(f"memory/trial_{trial}_success", float(np.mean(trial_successes)))


def write_curve_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """One line per finished episode: algorithm, timesteps, return, length, success (empty if none), per-trial columns."""
    columns = ["algorithm", "timesteps", "return", "length", "success"]
    columns += sorted({key for row in rows for key in row} - set(columns), key=_trial_column_order)
    with path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.DictWriter(file, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({key: "" if row.get(key) is None else _csv_value(row[key]) for key in columns})


def _trial_column_order(column: str) -> tuple[int, str]:
    _, number, what = column.split("_", 2)
    return int(number), what


def _csv_value(value: Any) -> Any:
    return int(value) if isinstance(value, bool) else value


def binned_means(steps: np.ndarray, values: np.ndarray, bins: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the episodes that end in each of ``bins`` equal windows of env steps (empty windows left out).

    Windows of steps rather than of episodes: early episodes are often long and late ones short, and
    a window of episodes would stretch over the whole early phase.

    :param steps: ``[episodes]`` env steps at each episode's end.
    :param values: ``[episodes]`` the episode's return or success.
    :return: the end of each non-empty window and its mean.
    """
    edges = np.linspace(0.0, float(steps.max()), bins + 1)
    index = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, bins - 1)
    counts = np.bincount(index, minlength=bins)
    sums = np.bincount(index, weights=values, minlength=bins)
    filled = counts > 0
    return edges[1:][filled], sums[filled] / counts[filled]


def plot_curves(rows: Sequence[dict[str, Any]], path: Path, title: str) -> bool:
    """Plot return (and success, where reported) against env steps, one line per algorithm; False without matplotlib."""
    try:
        # A bare Figure renders with Agg and leaves pyplot's global backend alone.
        from matplotlib.figure import Figure
    except ImportError:
        print("matplotlib is not installed: no learning-curve PNG (the CSV has the numbers)", file=sys.stderr)
        return False
    has_success = any(row["success"] is not None for row in rows)
    figure = Figure(figsize=(11 if has_success else 6, 4))
    axes = figure.subplots(1, 2 if has_success else 1, squeeze=False)
    for algorithm in dict.fromkeys(row["algorithm"] for row in rows):
        mine = [row for row in rows if row["algorithm"] == algorithm]
        panels = [("return", "episode return")] + ([("success", "success rate")] if has_success else [])
        for axis, (key, label) in zip(axes[0], panels, strict=True):
            points = [(row["timesteps"], float(row[key])) for row in mine if row[key] is not None]
            if not points:
                continue
            steps, values = np.asarray(points, dtype=float).T
            window_end, means = binned_means(steps, values)
            axis.plot(window_end, means, label=algorithm)
            axis.set_xlabel("env steps")
            axis.set_ylabel(label)
    if any("trial_1_return" in row for row in rows):
        axes[0][0].set_ylabel("meta-episode return (training reward)")
        if has_success:
            axes[0][-1].set_ylabel("success rate of the last trial")
    for axis in axes[0]:
        axis.grid(alpha=0.3)
        if axis.get_lines():  # a run too short to finish an episode has none
            axis.legend()
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    return True
