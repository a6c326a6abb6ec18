"""What every env of the suite shares: an explicit task, train/test splits, position signals.

**Tasks.** The hidden part of an env (maze layout, goal cells, hidden sequence, correct door, target
rewards) is a value. ``sample_task(rng)`` draws one from the env's split, ``set_task(task)`` fixes
the task of the next episode, and ``reset`` either draws a new task or keeps the current one:

* ``reset(options={"task": task})`` plays ``task``;
* ``reset(options={"keep_task": True})`` keeps the current task (a multi-trial meta-episode does this
  between its trials);
* otherwise ``reset()`` draws a new task when the env was built with ``resample_task=True`` (the
  default), and keeps it with ``resample_task=False``. A task given to ``set_task`` is always played
  by the next reset.

``split="test"`` draws from the held-out tasks; ``"train"`` never produces one of them.

**Success.** Every env of the suite reports its own ``info["success"]`` and SB3's
``info["is_success"]``: whether the episode has succeeded at some step so far, so that the info of
the last step holds the episode's answer (SB3's ``Monitor`` and ``EvalCallback`` read it there) even
where a success was reached earlier (Repeating, MetaFetch, Numpad). :meth:`TaskEnv._with_is_success`
computes it for all of them.

**Position signals** (for the Neural Map). With ``position_signals=True`` a navigation env adds to
its observation (a Dict; a non-Dict observation moves under the key ``"observation"``):

* ``"position"`` — ``Box(2,)``: the agent's map cell ``(row, col)`` (continuous envs: coordinates);
* ``"heading"`` — ``Box(1,)``: the agent's heading in quarter turns clockwise from north (0 north,
  1 east, 2 south, 3 west; continuous envs: the angle in radians);
* ``"ego_motion"`` — ``Box(3,)``: the motion of the last step in the agent's previous frame,
  ``(forward, right, turn)`` (grid envs: cells and quarter turns clockwise, each in {-1, 0, 1}; zeros
  at reset).
"""

from __future__ import annotations

import hashlib
from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# The keys live below the envs, so that a memory or a policy reads them without importing an env;
# they are re-exported here for the envs and their users.
from sb3_memory.observation_keys import (
    EGO_MOTION_KEY,
    HEADING_KEY,
    HEADING_STEPS,
    OBSERVATION_KEY,
    POSITION_KEY,
    POSITION_SIGNAL_KEYS,
)

__all__ = [
    "EGO_MOTION_KEY",
    "HEADING_KEY",
    "HEADING_STEPS",
    "OBSERVATION_KEY",
    "POSITION_KEY",
    "POSITION_SIGNAL_KEYS",
    "SPLITS",
    "TaskEnv",
    "add_position_signals",
    "grid_ego_motion",
    "in_test_split",
    "position_signal_spaces",
    "position_signals",
]

ObsType = TypeVar("ObsType")
ActType = TypeVar("ActType")

SPLITS = ("train", "test")


class TaskEnv(gym.Env[ObsType, ActType], Generic[ObsType, ActType]):
    """Base class of the envs whose hidden task is an explicit value (see the module docstring).

    Subclasses implement :meth:`sample_task` (drawing from ``self.split``) and start each episode
    from the task that :meth:`_select_task` returns in their ``reset``.

    :param split: ``"train"`` or ``"test"`` (held-out tasks).
    :param resample_task: draw a new task at every reset (True) or keep the current one (False).
    :param render_mode: None or ``"rgb_array"``.
    """

    def __init__(self, *, split: str = "train", resample_task: bool = True, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        self.split = split
        self.resample_task = bool(resample_task)
        self._task: Any = None
        self._task_pending = False
        self._episode_success = False

    @property
    def task(self) -> Any:
        """The task of the current episode (None before the first reset)."""
        return self._task

    def sample_task(self, rng: np.random.Generator) -> Any:
        """Draw a task of this env's split.

        :param rng: the generator to draw from (``self.np_random`` inside ``reset``).
        """
        raise NotImplementedError

    def validate_task(self, task: Any) -> None:
        """Raise a ``ValueError`` if ``task`` cannot be played by this env (override to check)."""

    def set_task(self, task: Any) -> None:
        """Play ``task`` from the next reset on (kept until a reset draws another one).

        :param task: a value as returned by :meth:`sample_task`.
        """
        self.validate_task(task)
        self._task = task
        self._task_pending = True

    def _with_is_success(self, info: dict[str, Any], *, new_episode: bool = False) -> dict[str, Any]:
        """``info`` with ``"is_success"``: whether ``info["success"]`` has held at some step of this episode.

        Pass the info of every ``reset`` (with ``new_episode=True``: nothing has succeeded yet, and
        a reset's info need not carry ``"success"``) and of every ``step`` through it.

        :param info: the info dict of the step (changed in place and returned).
        :param new_episode: True for the info of a ``reset``.
        """
        self._episode_success = not new_episode and (self._episode_success or bool(info["success"]))
        info["is_success"] = self._episode_success
        return info

    def _select_task(self, options: dict[str, Any] | None) -> Any:
        """The task of the episode a ``reset`` with these options starts; call it from ``reset``."""
        options = options or {}
        if "task" in options:
            self.set_task(options["task"])
        keep = self._task_pending or bool(options.get("keep_task", False)) or not self.resample_task
        if self._task is None or not keep:
            self._task = self.sample_task(self.np_random)
        self._task_pending = False
        return self._task


def in_test_split(key: object, test_fraction: float) -> bool:
    """Whether the task identified by ``key`` is held out for the test split.

    A hash of ``repr(key)`` decides, so the split is the same on every machine and in every process,
    needs no stored list, and the train split (which rejects held-out keys) is disjoint from it by
    construction. ``key`` should name the env family and the part of the task that is held out,
    e.g. ``("color-choice", room_size, sorted_goal_cells)``.

    :param key: a value whose ``repr`` is stable (ints, strings, tuples of them).
    :param test_fraction: the share of keys held out, in [0, 1].
    """
    digest = hashlib.blake2b(repr(key).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") < test_fraction * 2**64


def position_signal_spaces(map_shape: tuple[int, int]) -> dict[str, spaces.Box]:
    """The spaces of the position-signal keys for a grid of ``map_shape`` cells."""
    high = np.array(map_shape, dtype=np.float32) - 1
    return {
        POSITION_KEY: spaces.Box(np.zeros(2, np.float32), high, dtype=np.float32),
        HEADING_KEY: spaces.Box(0.0, 3.0, (1,), dtype=np.float32),
        EGO_MOTION_KEY: spaces.Box(-1.0, 1.0, (3,), dtype=np.float32),
    }


def add_position_signals(observation_space: spaces.Space, map_shape: tuple[int, int]) -> spaces.Dict:
    """``observation_space`` with the position-signal keys added (a non-Dict space moves under ``"observation"``)."""
    base = dict(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else {OBSERVATION_KEY: observation_space}
    clash = set(base) & set(POSITION_SIGNAL_KEYS)
    if clash:
        raise ValueError(f"the observation already has the keys {sorted(clash)}")
    return spaces.Dict({**base, **position_signal_spaces(map_shape)})


def grid_ego_motion(previous_cell: np.ndarray, cell: np.ndarray, previous_heading: int, heading: int) -> np.ndarray:
    """``(forward, right, turn)`` of a grid step, in the frame of the previous heading.

    :param previous_cell: ``(row, col)`` before the step; :param cell: after it.
    :param previous_heading: heading before the step (0 north .. 3 west); :param heading: after it.
    """
    d_row, d_col = (cell - previous_cell).tolist()
    forward_row, forward_col = HEADING_STEPS[previous_heading]
    right_row, right_col = HEADING_STEPS[(previous_heading + 1) % 4]
    if (heading - previous_heading) % 4 == 2:
        raise ValueError("a grid step turns by at most a quarter turn")
    turn = (heading - previous_heading + 1) % 4 - 1  # quarter turns clockwise: -1, 0 or 1
    return np.array([d_row * forward_row + d_col * forward_col, d_row * right_row + d_col * right_col, turn], dtype=np.float32)


def position_signals(cell: np.ndarray, heading: int, ego_motion: np.ndarray) -> dict[str, np.ndarray]:
    """The position-signal entries of an observation of a grid env."""
    return {
        POSITION_KEY: np.asarray(cell, dtype=np.float32),
        HEADING_KEY: np.array([heading], dtype=np.float32),
        EGO_MOTION_KEY: np.asarray(ego_motion, dtype=np.float32),
    }
