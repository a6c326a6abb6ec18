"""Markov Localization and Active Markov Localization (thesis §3.4.3): the exact belief filter, vectorised over envs.

The baselines of Table 3.9. Markov Localization (passive): the agent moves at random, filters its belief over the poses
with the one-hot depth model (:mod:`sb3_memory.localization.belief`), and answers the belief's
argmax at the episode's end; the accuracy is the share of episodes whose answer is the true pose.
Active Markov Localization chooses its actions by the expected entropy reduction
(:class:`ActiveMarkovActions`, :mod:`~sb3_memory.localization.active_markov`).
``n_envs`` episodes run in lock-step (every episode of a size lasts the same number of steps): one
batched filter step per time step, and each map's depth and move tables computed once per episode.

>>> result = markov_localization(7, n_episodes=8, n_envs=8)
>>> result.episodes, 0.0 <= result.accuracy <= 1.0
(8, True)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch as th

from sb3_memory.envs.localization_maze import LIKELIHOOD_FLOOR, LocalizationMaze
from sb3_memory.localization.active_markov import ActiveMarkovSettings, action_sequences, expected_entropy, hypotheses
from sb3_memory.localization.belief import belief_argmax, depth_likelihood, filter_step, map_tables, uniform_prior

__all__ = [
    "ActionChooser",
    "ActiveMarkovActions",
    "LocalizationResult",
    "Perception",
    "PolicyActions",
    "RandomActions",
    "active_markov_localization",
    "localize",
    "markov_localization",
]


@dataclass(frozen=True)
class LocalizationResult:
    """The score of a localization method on a set of episodes.

    :param accuracy: share of episodes whose belief argmax at the last step is the true pose.
    :param episodes: how many episodes were played.
    :param seconds: wall time of all of them; :attr:`seconds_per_1000` scales it as Table 3.9 does.
    :param correct: ``[episodes]`` bool, per episode.
    """

    accuracy: float
    episodes: int
    seconds: float
    correct: np.ndarray

    @property
    def seconds_per_1000(self) -> float:
        """Wall time per 1000 episodes (thesis Table 3.9's "Time")."""
        return 1000.0 * self.seconds / max(self.episodes, 1)


class ActionChooser(Protocol):
    """Picks the next action of every episode of a batch from its belief (the baselines' policies)."""

    def reset(self, n_envs: int) -> None:
        """A new batch of ``n_envs`` episodes starts."""

    def __call__(
        self, belief: th.Tensor, free: th.Tensor, depths: th.Tensor, moves: th.Tensor, rng: np.random.Generator
    ) -> np.ndarray:
        """``[B]`` int64 actions from the beliefs ``[B, 4, M, N]``, the maps ``[B, M, N]`` (bool, True free)
        and their depth and move tables (``[B, 4, M, N]``, :func:`~sb3_memory.localization.belief.map_tables`)."""


class Perception(Protocol):
    """A perceptual model inside :func:`localize`: the likelihood maps of the observations at the true poses."""

    def reset(self, free: th.Tensor) -> None:
        """New episodes on the maps ``[B, M, N]`` (bool, True free)."""

    def __call__(self, poses: np.ndarray) -> th.Tensor:
        """``[B, 4, M, N]`` likelihood maps of what the agents at ``poses`` ``[B, 3]`` observe."""


class RandomActions:
    """Markov Localization's policy: uniform random actions."""

    def reset(self, n_envs: int) -> None:
        pass

    def __call__(
        self, belief: th.Tensor, free: th.Tensor, depths: th.Tensor, moves: th.Tensor, rng: np.random.Generator
    ) -> np.ndarray:
        return rng.integers(3, size=len(belief))


class ActiveMarkovActions:
    """Generalized Active Markov Localization's policy (:mod:`~sb3_memory.localization.active_markov`).

    Each episode keeps a queue of planned actions; one whose queue is empty plans (the best of the
    ``3 ** n_l`` sequences, its first ``n_g`` actions queued) if its belief is concentrated on at most
    ``n_m`` poses, and acts at random otherwise. The episodes that plan at a step plan in one batch.

    :param settings: ``n_l``, ``n_g``, ``n_m`` and the threshold.
    """

    def __init__(self, settings: ActiveMarkovSettings) -> None:
        self.settings = settings
        self.queue = np.zeros((0, settings.greediness), dtype=np.int64)
        self.queued = np.zeros(0, dtype=np.int64)
        self.plans = 0

    def reset(self, n_envs: int) -> None:
        self.queue = np.zeros((n_envs, self.settings.greediness), dtype=np.int64)
        self.queued = np.zeros(n_envs, dtype=np.int64)  # actions left in each queue, taken from the end

    def __call__(
        self, belief: th.Tensor, free: th.Tensor, depths: th.Tensor, moves: th.Tensor, rng: np.random.Generator
    ) -> np.ndarray:
        settings = self.settings
        actions = rng.integers(3, size=len(belief))
        poses, weights, concentrated = hypotheses(belief.numpy(), settings.concentration, settings.threshold)
        plan = np.flatnonzero((self.queued == 0) & concentrated)
        if len(plan):
            table_depths, table_moves = depths.numpy()[plan], moves.numpy()[plan]
            expected = expected_entropy(poses[plan], weights[plan], table_depths, table_moves, settings.look_ahead)
            best = action_sequences(settings.look_ahead)[expected.argmin(axis=1), : settings.greediness]
            self.queue[plan] = best[:, ::-1]  # reversed: the next action is the last one queued
            self.queued[plan] = settings.greediness
            self.plans += len(plan)
        take = np.flatnonzero(self.queued > 0)
        self.queued[take] -= 1
        actions[take] = self.queue[take, self.queued[take]]
        return actions


class PolicyActions:
    """The Active Neural Localizer's actions: a trained :class:`~sb3_memory.localization.policy.ActiveNeuralLocalizationPolicy`
    read on the filter's belief (the policy's own memory is this filter, so the belief is the one it would compute).

    :param policy: the trained policy (``model.policy``). :param deterministic: the most likely action, not a sample.
    """

    def __init__(self, policy: Any, deterministic: bool = False) -> None:
        self.policy = policy
        self.deterministic = deterministic

    def reset(self, n_envs: int) -> None:
        pass

    @th.no_grad()
    def __call__(
        self, belief: th.Tensor, free: th.Tensor, depths: th.Tensor, moves: th.Tensor, rng: np.random.Generator
    ) -> np.ndarray:
        device = self.policy.device
        memory_output = th.cat([belief.reshape(len(belief), -1), free.reshape(len(free), -1).to(belief.dtype)], dim=1)
        latent = self.policy.mlp_extractor.forward_actor(memory_output.to(device))
        distribution = self.policy._get_action_dist_from_latent(latent)
        return distribution.get_actions(deterministic=self.deterministic).cpu().numpy()


def localize(
    maze_size: int,
    choose: ActionChooser,
    *,
    episode_length: int | None = None,
    n_episodes: int = 100,
    n_envs: int = 16,
    split: str = "test",
    seed: int = 0,
    perception: Perception | None = None,
) -> LocalizationResult:
    """Play ``n_episodes`` of :class:`LocalizationMaze` with the exact filter and the actions of ``choose``.

    :param maze_size: the map side (7, 15 or 21 in Table 3.9). :param choose: the policy.
    :param episode_length: steps per episode; None gives the env's default (the short setting).
    :param n_episodes: episodes to play. :param n_envs: episodes run at once.
    :param split: the mazes: ``"test"`` (the held-out set, as the thesis scores) or ``"train"``.
    :param seed: seeds the envs (env ``i`` of round ``r`` gets ``seed + r * n_envs + i``) and the actions.
    :param perception: the likelihood maps from the true poses (e.g. first-person views,
        :class:`~sb3_memory.localization.views.ViewPerception`); None: the one-hot depth model.
    :return: the accuracy, per episode and overall, and the wall time.
    """
    if n_episodes < 1 or n_envs < 1:
        raise ValueError(f"n_episodes and n_envs must be at least 1, got {n_episodes} and {n_envs}")
    envs = [LocalizationMaze(maze_size, episode_length=episode_length, split=split) for _ in range(min(n_envs, n_episodes))]
    rng = np.random.default_rng(seed)
    correct: list[np.ndarray] = []
    start = time.perf_counter()
    played = 0
    while played < n_episodes:
        batch = envs[: min(len(envs), n_episodes - played)]
        resets = [env.reset(seed=seed + played + i) for i, env in enumerate(batch)]
        observations = [obs for obs, _ in resets]
        poses = np.stack([info["pose"] for _, info in resets])
        free = th.as_tensor(np.stack([obs["map"] for obs in observations]) > 0.5)
        if perception is not None:
            perception.reset(free)
        depths, moves = map_tables(free)  # once per episode: the map does not change within it
        prior = uniform_prior(free)
        belief = th.zeros_like(prior)
        restart = th.ones(len(batch), dtype=th.bool)
        action = th.full((len(batch),), -1, dtype=th.int64)
        choose.reset(len(batch))
        for t in range(batch[0].episode_length + 1):
            if perception is None:
                observed = th.as_tensor(np.stack([obs["depth"] for obs in observations]).argmax(-1))
                likelihood = depth_likelihood(depths, observed, LIKELIHOOD_FLOOR)
            else:
                likelihood = perception(poses)
            belief = filter_step(belief, restart, prior, moves, action, likelihood)
            if t == batch[0].episode_length:
                break
            restart = th.zeros_like(restart)
            action = th.as_tensor(choose(belief, free, depths, moves, rng))
            steps = [env.step(int(a)) for env, a in zip(batch, action.tolist(), strict=True)]
            observations = [step[0] for step in steps]
            poses = np.stack([step[4]["pose"] for step in steps])
        correct.append((belief_argmax(belief).numpy() == poses).all(axis=1))
        played += len(batch)
    seconds = time.perf_counter() - start
    hits = np.concatenate(correct)
    return LocalizationResult(accuracy=float(hits.mean()), episodes=len(hits), seconds=seconds, correct=hits)


def markov_localization(maze_size: int, **kwargs: Any) -> LocalizationResult:
    """Markov Localization: :func:`localize` with random actions (keyword arguments as there)."""
    return localize(maze_size, RandomActions(), **kwargs)


def active_markov_localization(maze_size: int, settings: ActiveMarkovSettings | None = None, **kwargs: Any) -> LocalizationResult:
    """Generalized Active Markov Localization: :func:`localize` with :class:`ActiveMarkovActions`.

    :param settings: ``n_l``, ``n_g``, ``n_m`` (default ``n_l=5, n_g=1, n_m=10``).
    :param kwargs: as :func:`localize` (``episode_length``, ``n_episodes``, ``n_envs``, ``split``, ``seed``).
    """
    return localize(maze_size, ActiveMarkovActions(settings or ActiveMarkovSettings()), **kwargs)
