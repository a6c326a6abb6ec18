"""Concurrent meta-episodes: ``K`` copies of one task explore in lockstep, then one exploit sub-episode (Algorithm 1).

:class:`ConcurrentMetaEpisodes` plays ``n_envs`` meta-episodes at once. Each draws a task from a
:class:`~sb3_memory.tasks.TaskDistribution` (any family of the package: the built-in envs,
Meta-World, highway-env, a seed), fixes it on its ``K`` explore copies and resets them all with the
same seed, so the copies start alike and differ only by their own actions. The explore copies step
in lockstep until every one has ended (a finished copy is masked, its inputs zero but for the last
action and reward, which the memory reads one step later); then copy 0 is reset on the same task
for the exploit sub-episode. All ``n_envs`` meta-episodes go through their phases together, and one
call of :meth:`ConcurrentMetaEpisodes.collect` returns whole meta-episodes (an A2C batch).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces

from sb3_memory.cemrl.policy import CEMRLPolicy
from sb3_memory.envs.base import TaskEnv
from sb3_memory.tasks.base import TaskDistribution
from sb3_memory.tasks.builtin import TaskEnvTasks
from sb3_memory.tasks.success import EpisodeSuccess


def as_task_distribution(env: Any) -> TaskDistribution[Any]:
    """The task family to meta-learn: a :class:`TaskDistribution` as it is, or the family of a TaskEnv
    (an instance, a class, or a registered id such as ``"sb3_memory/MontyHall-v0"``)."""
    if isinstance(env, TaskDistribution):
        return env
    if isinstance(env, str) or (isinstance(env, type) and issubclass(env, TaskEnv)):
        return TaskEnvTasks.from_class(env)
    if isinstance(env, gym.Env) and isinstance(env.unwrapped, TaskEnv):
        inner = env.unwrapped
        if env.spec is not None:
            return TaskEnvTasks.from_class(
                env.spec.id, split=inner.split, **{k: v for k, v in env.spec.kwargs.items() if k != "split"}
            )
        raise ValueError(
            "CEMRL builds K copies of the env, which an env instance without a registered spec cannot give; pass "
            "TaskEnvTasks.from_class(YourEnv, **kwargs), the env's class, or its registered id"
        )
    raise ValueError(
        f"CEMRL needs a TaskDistribution (or a sb3_memory TaskEnv class / id) to draw tasks from, got {type(env).__name__}"
    )


@dataclasses.dataclass
class Rollout:
    """``B`` whole concurrent meta-episodes, as acted (time-major; ``T_e`` explore steps, ``T_x`` exploit steps).

    The explore phase has ``T_e + 1`` memory steps: the last one reads the final transitions and
    takes no action; ``explore_valid`` marks the steps where a rollout acted.
    """

    explore_features: th.Tensor  #: ``[T_e + 1, B, K, d]``
    explore_actions: th.Tensor  #: ``[T_e + 1, B, K, n_dims]`` int64
    explore_valid: th.Tensor  #: ``[T_e + 1, B, K]`` bool
    explore_log_probs: th.Tensor  #: ``[T_e + 1, B, K, sum(nvec)]``: the cached rollout policies
    explore_values: th.Tensor  #: ``[T_e + 1, B, K]``
    explore_returns: th.Tensor  #: ``[B, K]`` environment return of each explore rollout
    exploit_features: th.Tensor  #: ``[T_x, B, d]``
    exploit_actions: th.Tensor  #: ``[T_x, B, n_dims]``
    exploit_valid: th.Tensor  #: ``[T_x, B]`` bool
    exploit_rewards: th.Tensor  #: ``[T_x, B]``
    exploit_log_probs: th.Tensor  #: ``[T_x, B, sum(nvec)]``
    exploit_values: th.Tensor  #: ``[T_x, B]``
    exploit_success: np.ndarray  #: ``[B]`` 0/1, NaN where the family reports no success
    goals_entered: np.ndarray  #: ``[B, K]`` ``info["goal_entered"]`` at each explore rollout's end (-1: none)
    tasks: list[Any]  #: the ``B`` tasks
    env_steps: int  #: env steps taken (explore and exploit)

    @property
    def exploit_return(self) -> th.Tensor:
        """``[B]`` undiscounted exploit return."""
        return (self.exploit_rewards * self.exploit_valid).sum(0)

    @property
    def unique_goals(self) -> np.ndarray:
        """``[B]`` distinct goals entered by the explore rollouts (the "visited goals" of Table 5.1)."""
        return np.array([len({g for g in row if g >= 0}) for row in self.goals_entered], dtype=np.float64)


class ConcurrentMetaEpisodes:
    """``n_envs`` concurrent meta-episodes of ``n_explore`` lockstep explore copies and one exploit sub-episode.

    :param tasks: the task family (its :meth:`~sb3_memory.tasks.TaskDistribution.make_env` builds the copies).
    :param n_explore: explore copies ``K`` per meta-episode.
    :param n_envs: meta-episodes per batch ``B``.
    :param max_steps: cap on the steps of a sub-episode (an env with its own time limit ends sooner).
    :param seed: seeds the task draws and resets.
    :param env_kwargs: passed to ``tasks.make_env``.
    """

    def __init__(
        self,
        tasks: TaskDistribution[Any],
        n_explore: int,
        n_envs: int = 16,
        *,
        max_steps: int = 1000,
        seed: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        for name, value in (("n_explore", n_explore), ("n_envs", n_envs), ("max_steps", max_steps)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        self.tasks = tasks
        self.n_explore, self.n_envs, self.max_steps = int(n_explore), int(n_envs), int(max_steps)
        self.envs = [[tasks.make_env(**(env_kwargs or {})) for _ in range(self.n_explore)] for _ in range(self.n_envs)]
        for row in self.envs:
            for env in row:
                tasks.check_env(env)
        self.observation_space = self.envs[0][0].observation_space
        self.action_space = self.envs[0][0].action_space
        self.rng = np.random.default_rng(seed)

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def _obs(self, obs: Any) -> np.ndarray:
        return np.asarray(spaces.flatten(self.observation_space, obs), dtype=np.float32)

    def _reset(self, env: gym.Env, task: Any, trial: int, seed: int) -> np.ndarray:
        self.tasks.set(env, task)
        task_seed = self.tasks.reset_seed(task, trial)
        obs, _ = env.reset(seed=seed if task_seed is None else task_seed, options=self.tasks.reset_options(task, trial))
        return self._obs(obs)

    @th.no_grad()
    def collect(self, policy: CEMRLPolicy, deterministic: bool = False) -> Rollout:
        """Play ``n_envs`` whole meta-episodes with ``policy`` (sampled actions unless ``deterministic``)."""
        B, K, coder = self.n_envs, self.n_explore, policy.actions
        device = next(policy.parameters()).device
        tasks = [self.tasks.sample(self.rng) for _ in range(B)]
        seeds = self.rng.integers(2**31, size=(B, 2))
        obs = np.stack([[self._reset(env, tasks[b], 0, int(seeds[b, 0])) for env in self.envs[b]] for b in range(B)])
        alive = np.ones((B, K), dtype=bool)
        prev_action = th.zeros(B, K, coder.n_logits)
        prev_reward = np.zeros((B, K), dtype=np.float32)
        returns = np.zeros((B, K))
        goals = -np.ones((B, K), dtype=np.int64)
        state = policy.explore_initial_state(B, device)
        features, actions, valid, log_probs, values = [], [], [], [], []
        env_steps = 0
        for t in range(self.max_steps + 1):
            step_features = _features(obs, prev_action, prev_reward, alive)
            starts = th.full((1, B), float(t == 0))
            logp, value, state = policy.explore_forward(step_features[None].to(device), state, starts.to(device))
            features.append(step_features)
            log_probs.append(logp[0].cpu())
            values.append(value[0].cpu())
            acting = alive & (t < self.max_steps)
            valid.append(th.as_tensor(acting))
            action = coder.sample(logp[0], deterministic).cpu()
            actions.append(action * th.as_tensor(acting)[..., None])
            if not acting.any():
                break
            prev_reward = np.zeros((B, K), dtype=np.float32)
            for b, k in zip(*np.nonzero(acting), strict=True):
                new_obs, reward, terminated, truncated, info = self.envs[b][k].step(coder.to_env(action[b, k].numpy()))
                env_steps += 1
                obs[b, k], prev_reward[b, k] = self._obs(new_obs), float(reward)
                returns[b, k] += float(reward)
                if terminated or truncated:
                    alive[b, k] = False
                    goals[b, k] = int(info.get("goal_entered", -1))
            prev_action = coder.one_hot(action) * th.as_tensor(acting)[..., None]
            alive &= t + 1 < self.max_steps  # a copy still running at the cap is cut there
        explore_state = state

        # Exploit: copy 0 replays the task from its exploit start state, the LSTM from r(h^m_T).
        exploit_obs = np.stack([self._reset(self.envs[b][0], tasks[b], 1, int(seeds[b, 1])) for b in range(B)])
        running = np.ones(B, dtype=bool)
        success = [EpisodeSuccess(self.tasks.success_mode) for _ in range(B)]
        state = policy.exploit_initial_state(explore_state)
        x_prev_action = th.zeros(B, 1, coder.n_logits)
        x_prev_reward = np.zeros((B, 1), dtype=np.float32)
        x_features, x_actions, x_valid, x_rewards, x_log_probs, x_values = [], [], [], [], [], []
        for _ in range(self.max_steps):
            step_features = _features(exploit_obs[:, None], x_prev_action, x_prev_reward, running[:, None])[:, 0]
            logp, value, state = policy.exploit_forward(step_features[None].to(device), state, th.zeros(1, B, device=device))
            action = coder.sample(logp[0], deterministic).cpu()
            rewards = np.zeros(B, dtype=np.float32)
            acted = running.copy()
            for b in np.flatnonzero(running):
                new_obs, reward, terminated, truncated, info = self.envs[b][0].step(coder.to_env(action[b].numpy()))
                env_steps += 1
                exploit_obs[b], rewards[b] = self._obs(new_obs), float(reward)
                success[b].update(self.tasks.step_success(info))
                if terminated or truncated:
                    running[b] = False
            x_features.append(step_features)
            x_log_probs.append(logp[0].cpu())
            x_values.append(value[0].cpu())
            x_valid.append(th.as_tensor(acted))
            x_actions.append(action)
            x_rewards.append(th.as_tensor(rewards))
            x_prev_action = coder.one_hot(action)[:, None]
            x_prev_reward = rewards[:, None]
            if not running.any():
                break
        return Rollout(
            explore_features=th.stack(features),
            explore_actions=th.stack(actions).long(),
            explore_valid=th.stack(valid),
            explore_log_probs=th.stack(log_probs),
            explore_values=th.stack(values),
            explore_returns=th.as_tensor(returns, dtype=th.float32),
            exploit_features=th.stack(x_features),
            exploit_actions=th.stack(x_actions).long(),
            exploit_valid=th.stack(x_valid),
            exploit_rewards=th.stack(x_rewards),
            exploit_log_probs=th.stack(x_log_probs),
            exploit_values=th.stack(x_values),
            exploit_success=np.array([np.nan if s.value is None else float(s.value) for s in success]),
            goals_entered=goals,
            tasks=tasks,
            env_steps=env_steps,
        )


def _features(obs: np.ndarray, prev_action: th.Tensor, prev_reward: np.ndarray, alive: np.ndarray) -> th.Tensor:
    """Per-rollout step features ``[B, K, d]``: observation (zero once over), previous action and reward, alive."""
    alive_t = th.as_tensor(alive, dtype=th.float32)[..., None]
    return th.cat(
        [th.as_tensor(obs) * alive_t, prev_action, th.as_tensor(prev_reward)[..., None], alive_t],
        dim=-1,
    )
