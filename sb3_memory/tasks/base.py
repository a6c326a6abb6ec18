"""The task-distribution protocol: what a meta-episode needs to know about an env's hidden task.

A :class:`TaskDistribution` draws tasks (``sample(rng)``), fixes one on an env (``set(env, task)``)
and says how to reset that env so the task stays (``reset_options``), and what a trial's success is.
:class:`~sb3_memory.wrappers.MetaEpisode` drives it: one ``sample`` and one ``set`` per
meta-episode, one inner reset per trial.
"""

from __future__ import annotations

import abc
from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np

from sb3_memory.envs.base import SPLITS

TaskT = TypeVar("TaskT")


def check_split(split: str) -> str:
    """``split`` if it is ``"train"`` or ``"test"``; a ``ValueError`` otherwise."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return split


class TaskDistribution(abc.ABC, Generic[TaskT]):
    """A family of tasks of one kind of env, with a train and a test split.

    Subclasses implement :meth:`sample`, :meth:`set` and :meth:`with_split`; the other methods have
    defaults that suit most envs.

    :param split: ``"train"`` or ``"test"`` (held-out tasks).
    """

    #: How a trial's success is aggregated over its steps' :meth:`step_success`: ``"any"`` (solved
    #: once, as Meta-World counts it) or ``"all"`` (e.g. no crash at any step); see
    #: :class:`~sb3_memory.tasks.success.EpisodeSuccess`.
    success_mode: str = "any"

    def __init__(self, split: str = "train") -> None:
        self.split = check_split(split)

    @abc.abstractmethod
    def sample(self, rng: np.random.Generator) -> TaskT:
        """Draw a task of this split.

        :param rng: the generator to draw from (the meta-episode's own, so seeding is reproducible).
        """

    @abc.abstractmethod
    def set(self, env: gym.Env, task: TaskT) -> None:
        """Make ``env`` play ``task`` from its next reset on.

        :param env: an env accepted by :meth:`check_env` (wrappers allowed).
        :param task: a value from :meth:`sample`.
        """

    @abc.abstractmethod
    def with_split(self, split: str) -> TaskDistribution[TaskT]:
        """The same family restricted to ``split`` (``"train"`` or ``"test"``)."""

    def check_env(self, env: gym.Env) -> None:
        """Raise a ``ValueError`` saying what to do if this distribution cannot fix the task of ``env``."""

    def reset_options(self, task: TaskT, trial: int) -> dict[str, Any] | None:
        """Options of the inner ``reset`` that starts trial ``trial`` (0-based) of a meta-episode on ``task``.

        The default passes none: :meth:`set` already fixed the task, and the env keeps it across resets.
        """
        return None

    def reset_seed(self, task: TaskT, trial: int) -> int | None:
        """The seed of the inner ``reset`` that starts trial ``trial`` (0-based) of a meta-episode on ``task``.

        The default, None, seeds trial 0 with the meta-episode's own seed and leaves the later trials
        unseeded (the env's generator runs on); a distribution whose task *is* a seed returns it for
        every trial (:class:`~sb3_memory.tasks.seed.SeedTasks`).
        """
        return None

    def step_success(self, info: dict[str, Any]) -> bool | None:
        """The success signal of one step (None when the env reports none).

        The default reads ``info["is_success"]`` (the package's contract: the episode's success so far),
        else ``info["success"]``; either aggregates correctly under ``success_mode = "any"``.
        """
        success = info.get("is_success", info.get("success"))
        return None if success is None else bool(success)

    def make_env(self, **kwargs: Any) -> gym.Env:
        """A fresh env that this distribution can set tasks on (where the family knows how to build one)."""
        raise NotImplementedError(f"{type(self).__name__} cannot build its env; build it yourself and pass it")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(split={self.split!r})"


def optional_import(module: str, extra: str) -> Any:
    """Import an optional dependency, or raise an ``ImportError`` that names the extra to install.

    :param module: the module to import (``"metaworld"``).
    :param extra: the sb3-memory extra that installs it (``"metaworld"``).
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise ImportError(
            f"{module} is not installed (or failed to import: {error}); install it with: pip install 'sb3-memory[{extra}]'"
        ) from error
