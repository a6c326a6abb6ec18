"""Exactness checks that every memory module and MemoryPPO must pass.

Public so that a new memory architecture (ours or a user's) is tested the same way:

* :func:`step_vs_chunk_error` — feeding a sequence step by step equals feeding it at once;
* :func:`replay_errors` — right after a rollout, before any gradient step, the log-probabilities
  and values that training recomputes equal those recorded while acting;
* :func:`check_env_contract` — what every env of the suite promises (checkers, seeding, render, tasks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_memory.memory.base import Memory, State, state_leaves
from sb3_memory.ppo.memory_ppo import MemoryPPO


def random_episode_starts(n_steps: int, batch: int, p: float, generator: th.Generator) -> th.Tensor:
    """``[T, B]`` float tensor of episode starts drawn with probability ``p`` per step."""
    return (th.rand(n_steps, batch, generator=generator) < p).float()


def step_vs_chunk_error(
    memory: Memory,
    x: th.Tensor,
    episode_starts: th.Tensor,
    state: State | None = None,
    side_inputs: dict[str, th.Tensor] | None = None,
) -> float:
    """Largest absolute difference between one chunked call and ``T`` single-step calls.

    Compares the outputs ``[T, B, H]`` and every tensor of the final state.

    :param memory: the module under test (in eval mode if it has dropout).
    :param x: ``[T, B, D]``.
    :param episode_starts: ``[T, B]``.
    :param state: the start state; the initial state by default.
    :param side_inputs: the memory's side inputs (:attr:`Memory.side_inputs`), ``[T, B, ...]`` each.
    """
    state = memory.initial_state(x.shape[1], x.device) if state is None else state
    side = side_inputs or {}
    with th.no_grad():
        y_chunk, state_chunk = memory(x, state, episode_starts, **side)
        step_state = state
        outputs = []
        for t in range(x.shape[0]):
            step_side = {key: value[t : t + 1] for key, value in side.items()}
            y, step_state = memory(x[t : t + 1], step_state, episode_starts[t : t + 1], **step_side)
            outputs.append(y)
        y_steps = th.cat(outputs)
    errors = [float((y_chunk - y_steps).abs().max())]
    errors += [float((a - b).abs().max()) for a, b in zip(state_leaves(state_chunk), state_leaves(step_state), strict=True)]
    return max(errors)


def collect_rollout(model: MemoryPPO) -> None:
    """Fill ``model.rollout_buffer`` with one rollout of the current policy (no training)."""
    _, callback = model._setup_learn(total_timesteps=model.n_steps * model.n_envs, callback=None)
    callback.on_training_start(locals(), globals())
    assert model.env is not None
    if not model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps):
        raise RuntimeError("the rollout was stopped by a callback")


def replay_errors(model: MemoryPPO, batch_size: int | None = None) -> tuple[float, float]:
    """Collect a rollout, then recompute it as training does; return the largest differences.

    :param model: a MemoryPPO model; its policy is not changed.
    :param batch_size: transitions per minibatch (``model.batch_size`` by default).
    :return: max |log-prob difference| and max |value difference| over all real (unpadded) steps.
    """
    collect_rollout(model)
    log_prob_error = value_error = 0.0
    with th.no_grad():
        for samples in model.rollout_buffer.get(batch_size or model.batch_size):
            values, log_prob, _ = model.evaluate_samples(samples)  # the very call that training makes
            real = samples.mask > 0
            log_prob_error = max(log_prob_error, float((log_prob - samples.old_log_prob)[real].abs().max()))
            value_error = max(value_error, float((values - samples.old_values)[real].abs().max()))
    return log_prob_error, value_error


def _same_observation(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_observation(a[key], b[key]) for key in a)
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def _tasks_equal(a: Any, b: Any) -> bool:
    """Tasks compare by value, whatever they are made of (arrays, tuples, dataclasses, dicts)."""
    if hasattr(a, "__dataclass_fields__"):
        a, b = vars(a), vars(b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_tasks_equal(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return isinstance(b, (tuple, list)) and len(a) == len(b) and all(_tasks_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    return bool(a == b)


def check_env_contract(make_env: Callable[..., gym.Env], n_steps: int = 300, seed: int = 0) -> None:
    """Assert what every env of the suite promises; raises ``AssertionError`` on a breach.

    * gymnasium's and SB3's ``check_env`` pass;
    * the same seed gives the same trajectory (observations, rewards, ends) under the same actions;
    * ``render()`` of an env made with ``render_mode="rgb_array"`` returns an RGB ``uint8`` image;
    * for a :class:`~sb3_memory.envs.base.TaskEnv`: ``keep_task`` keeps the task, ``set_task`` fixes
      the next one, and a plain reset resamples.

    :param make_env: builds the env; called with ``render_mode="rgb_array"`` for the render check.
    :param n_steps: steps of the determinism check.
    :param seed: seed of the determinism check.
    """
    from gymnasium.utils.env_checker import check_env as gymnasium_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from sb3_memory.envs.base import TaskEnv

    gymnasium_check_env(make_env(), skip_render_check=True)
    sb3_check_env(make_env(), warn=False)

    def trajectory() -> list[Any]:
        env = make_env()
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        record: list[Any] = [obs]
        for _ in range(n_steps):
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            record += [obs, reward, terminated, truncated]
            if terminated or truncated:
                obs, _ = env.reset()
                record.append(obs)
        return record

    first, second = trajectory(), trajectory()
    assert len(first) == len(second) and all(_same_observation(a, b) for a, b in zip(first, second, strict=True)), (
        "the same seed gave different trajectories"
    )

    rendering = make_env(render_mode="rgb_array")
    rendering.reset(seed=seed)
    frame = rendering.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3, (
        f"render() must return an RGB uint8 image, got {type(frame).__name__} {getattr(frame, 'shape', None)}"
    )

    env = make_env()
    if isinstance(env, gym.Wrapper):
        env = env.unwrapped
    if isinstance(env, TaskEnv):
        env.reset(seed=seed)
        task = env.task
        env.reset(options={"keep_task": True})
        assert _tasks_equal(env.task, task), "reset(options={'keep_task': True}) changed the task"
        other = env.sample_task(np.random.default_rng(seed + 1))
        env.set_task(other)
        env.reset()
        assert _tasks_equal(env.task, other), "set_task(task) was not played by the next reset"
        drawn = []
        for _ in range(20):
            env.reset()
            drawn.append(env.task)
        if env.resample_task:
            assert not all(_tasks_equal(t, drawn[0]) for t in drawn[1:]), "plain resets never resampled the task"
