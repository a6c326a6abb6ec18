"""Meta-evaluation: how a memory policy adapts over the trials of a meta-episode on held-out tasks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_memory.tasks.base import TaskDistribution
from sb3_memory.wrappers.meta_episode import MetaEpisode

#: Named protocols: (adaptation trials, evaluation trials). Meta-World's ``metalearning_evaluation``
#: adapts for 10 episodes and then scores 3 episodes from the adapted state.
PROTOCOLS: dict[str, tuple[int, int]] = {"metaworld": (10, 3)}


@dataclass
class MetaEvaluation:
    """Per-task, per-trial results of :func:`evaluate_meta` (the adaptation curve).

    Arrays are ``[n_tasks, n_trials + n_eval_trials]``, trials in order; the environment reward is
    reported (ERL² exploration rewards included), and success is NaN where the env reports none.
    """

    returns: np.ndarray
    successes: np.ndarray
    lengths: np.ndarray
    n_trials: int
    n_eval_trials: int
    tasks: list[Any] = field(default_factory=list)

    @property
    def mean_return(self) -> np.ndarray:
        """``[trials]``: the mean return of each trial over tasks."""
        return np.asarray(self.returns.mean(axis=0))

    @property
    def success_rate(self) -> np.ndarray:
        """``[trials]``: the success rate of each trial over tasks (NaN-ignoring)."""
        if np.isnan(self.successes).all():
            return np.full(self.successes.shape[1], np.nan)
        return np.asarray(np.nanmean(self.successes, axis=0))

    @property
    def evaluation_success_rate(self) -> float:
        """Mean success of the evaluation trials (of the last trial without any), as Meta-World reports it."""
        columns = self.successes[:, self.n_trials :] if self.n_eval_trials else self.successes[:, -1:]
        return float(np.nanmean(columns)) if not np.isnan(columns).all() else float("nan")

    @property
    def evaluation_return(self) -> float:
        """Mean return of the evaluation trials (of the last trial without any)."""
        columns = self.returns[:, self.n_trials :] if self.n_eval_trials else self.returns[:, -1:]
        return float(columns.mean())


def _stack(observations: list[Any]) -> Any:
    if isinstance(observations[0], dict):
        return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}
    return np.stack(observations)


def evaluate_meta(
    model: Any,
    env_fn: Callable[[], gym.Env],
    tasks: TaskDistribution[Any],
    n_tasks: int = 10,
    n_trials: int = 3,
    *,
    n_eval_trials: int = 0,
    protocol: str | None = None,
    n_exploit: int | None = None,
    flatten: bool = False,
    n_envs: int = 1,
    deterministic: bool = True,
    seed: int = 0,
) -> MetaEvaluation:
    """Run ``n_tasks`` meta-episodes on tasks drawn from ``tasks`` and return every trial's result.

    Each meta-episode is played by ``model.predict(obs, state, episode_start)`` with the memory state
    carried across its trials (``episode_start`` is 1 only at the meta-episode start), so it works
    with any MemoryPPO (or sb3-contrib RecurrentPPO) policy. The tasks and the env seeds are drawn from
    ``seed`` alone, so a call is deterministic for a deterministic policy.

    :param model: anything with ``predict(observation, state, episode_start, deterministic)``.
    :param env_fn: builds the inner env (as for training; it is wrapped in :class:`MetaEpisode` here).
    :param tasks: the tasks to adapt to, usually the test split (``tasks.with_split("test")``); for an
        env without a task family, ``SeedTasks("test")`` (held-out reset seeds).
    :param n_tasks: meta-episodes, one task each.
    :param n_trials: adaptation trials per meta-episode.
    :param n_eval_trials: trials played after the adaptation, from the adapted memory state.
    :param protocol: a name from :data:`PROTOCOLS` that sets ``n_trials`` and ``n_eval_trials``
        (``"metaworld"``: 10 adaptation trials, then 3 evaluation trials).
    :param n_exploit: the ``n_exploit`` the model was trained with (ERL²; adds the exploit flag).
    :param flatten: the ``flatten`` the model was trained with.
    :param n_envs: meta-episodes played side by side (batched ``predict``; the results do not depend on it).
    :param deterministic: deterministic actions.
    :param seed: seeds the task draws and the envs.
    :return: a :class:`MetaEvaluation`.

    >>> from sb3_memory import MemoryPPO
    >>> from sb3_memory.envs import MontyHall
    >>> from sb3_memory.tasks import TaskEnvTasks
    >>> env = MetaEpisode(MontyHall(n_doors=3), n_trials=3)
    >>> model = MemoryPPO("MultiInputGruPolicy", env, n_steps=16, batch_size=16, seed=0)
    >>> tasks = TaskEnvTasks.from_class(MontyHall, n_doors=3, split="test")
    >>> result = evaluate_meta(model, lambda: MontyHall(n_doors=3), tasks, n_tasks=4, n_trials=3)
    >>> result.returns.shape, result.success_rate.shape
    ((4, 3), (3,))
    """
    if protocol is not None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {sorted(PROTOCOLS)}, got {protocol!r}")
        n_trials, n_eval_trials = PROTOCOLS[protocol]
    if n_tasks < 1 or n_trials < 1 or n_eval_trials < 0 or n_envs < 1:
        raise ValueError(
            "need n_tasks >= 1, n_trials >= 1, n_eval_trials >= 0, n_envs >= 1; "
            f"got {n_tasks}, {n_trials}, {n_eval_trials}, {n_envs}"
        )
    total = n_trials + n_eval_trials
    rng = np.random.default_rng(seed)
    drawn = [tasks.sample(rng) for _ in range(n_tasks)]
    seeds = rng.integers(2**31 - 1, size=n_tasks)
    envs = [MetaEpisode(env_fn(), tasks, total, n_exploit=n_exploit, flatten=flatten) for _ in range(min(n_envs, n_tasks))]
    expected = getattr(model, "observation_space", None)
    if expected is not None and expected != envs[0].observation_space:
        raise ValueError(
            f"the model's observation space {expected} differs from the meta-episode's {envs[0].observation_space}; "
            "pass the n_exploit and flatten the model was trained with"
        )

    returns = np.zeros((n_tasks, total))
    successes = np.full((n_tasks, total), np.nan)
    lengths = np.zeros((n_tasks, total), dtype=np.int64)
    slots: list[int | None] = [None] * len(envs)
    observations: list[Any] = [None] * len(envs)
    next_task = 0

    def start(slot: int) -> None:
        nonlocal next_task
        slots[slot] = next_task
        observations[slot], _ = envs[slot].reset(seed=int(seeds[next_task]), options={"task": drawn[next_task]})
        next_task += 1

    for slot in range(len(envs)):
        start(slot)
    state: Any = None
    episode_start = np.ones(len(envs), dtype=bool)
    while any(index is not None for index in slots):
        actions, state = model.predict(
            _stack(observations), state=state, episode_start=episode_start, deterministic=deterministic
        )
        episode_start = np.zeros(len(envs), dtype=bool)
        for slot, env in enumerate(envs):
            index = slots[slot]
            if index is None:
                continue  # finished and no task left: its action is ignored
            observations[slot], _, terminated, truncated, info = env.step(actions[slot])
            if terminated or truncated:
                summary = info["meta_episode"]
                returns[index] = summary["returns"]
                lengths[index] = summary["lengths"]
                successes[index] = [np.nan if s is None else float(s) for s in summary["successes"]]
                slots[slot] = None
                if next_task < n_tasks:
                    start(slot)
                    episode_start[slot] = True
    for env in envs:
        env.close()
    return MetaEvaluation(returns, successes, lengths, n_trials, n_eval_trials, drawn)
