"""The task of an env without a task family: its reset seed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from sb3_memory.tasks.base import TaskDistribution, check_split

#: Train seeds are drawn from ``[0, 2**31)``, test seeds from ``[2**31, 2**32)``: disjoint by construction.
SPLIT_SEEDS = 2**31


class SeedTasks(TaskDistribution[int]):
    """Tasks that are reset seeds: every trial of a meta-episode resets the inner env with the same seed.

    This is what :class:`~sb3_memory.wrappers.MetaEpisode` uses for an env that has no
    :class:`~sb3_memory.envs.base.TaskEnv` family and no ``tasks=``. Where the env generates its
    layout from the seed of its reset (a procedurally generated maze, level or terrain), the layout is
    the task and stays fixed across the trials of a meta-episode; an env with a fixed layout repeats
    its episodes (the same start state in every trial, e.g. CartPole), so memory can still pay off
    wherever the dynamics after that start are deterministic. Nothing is set on the env.

    ``split="train"`` draws seeds from ``[0, 2**31)``, ``"test"`` from ``[2**31, 2**32)``: held-out
    seeds, which are held-out layouts where the layout comes from the seed.

    :param split: ``"train"`` or ``"test"``.

    >>> tasks = SeedTasks()
    >>> seed = tasks.sample(np.random.default_rng(0))
    >>> 0 <= seed < 2**31, tasks.reset_seed(seed, trial=2) == seed
    (True, True)
    """

    def sample(self, rng: np.random.Generator) -> int:
        offset = 0 if self.split == "train" else SPLIT_SEEDS
        return offset + int(rng.integers(SPLIT_SEEDS))

    def set(self, env: gym.Env, task: int) -> None:
        """Nothing to set: the task reaches the env as the seed of each trial's reset."""

    def reset_seed(self, task: int, trial: int) -> int | None:
        return int(task)

    def with_split(self, split: str) -> SeedTasks:
        return self if check_split(split) == self.split else SeedTasks(split)
