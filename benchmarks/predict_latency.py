"""The acting hot path: ``model.predict`` against the policy's share of a rollout step, in one process.

Part of the ``ppo_throughput`` table (its ``predict-LSTM``, ``predict-GRU`` and ``predict-GTrXL``
records; ``ppo_throughput.py`` runs it). ``predict`` is what ``evaluate_policy``, ``EvalCallback`` and
every deployment call once per step; ``collect_rollouts`` does the same work for training through
``policy(obs, states, episode_starts)``. Both act on the same ``n_envs`` envs, so ``predict`` should
cost no more than the policy's share of a rollout step: the observations to tensors, the forward of
actor and critic, the actions back to numpy. ``predict`` runs the actor only; what it adds is its
handling of the state (checks, conversions).

Both replay one recorded trajectory of the envs (random actions, episode starts included), each
carrying its own memory state from step to step; they take turns in :data:`BLOCKS` blocks (the first
of each pair alternating), so that a change of machine load hits both alike. Per call the median
over the blocks is recorded, and their ratio.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch as th

#: Timed blocks of each call; each block replays ``steps / BLOCKS`` steps of the trajectory.
BLOCKS = 8
#: Untimed steps of each call first (allocations, caches).
WARMUP = 8
POLICIES = {"LSTM": "MlpLstmPolicy", "GRU": "MlpGruPolicy", "GTrXL": "MlpGTrXLPolicy"}


def _model(memory: str, env_id: str, setting: Any, seed: int) -> Any:
    """A fresh MemoryPPO model of ``memory`` on ``setting.n_envs`` envs (not trained: acting costs the same)."""
    from gtrxl_training import GTRXL_KWARGS
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory

    if memory == "GTrXL":
        policy_kwargs: dict[str, Any] = dict(memory_kwargs=GTRXL_KWARGS)
    else:
        policy_kwargs = dict(lstm_hidden_size=setting.hidden_size, enable_critic_lstm=setting.enable_critic_lstm)
    env = make_vec_env(env_id, n_envs=setting.n_envs, seed=seed)
    return sb3_memory.MemoryPPO(POLICIES[memory], env, policy_kwargs=policy_kwargs, seed=seed, device=setting.device)


def _trajectory(env: Any, steps: int, seed: int) -> tuple[list[Any], list[np.ndarray]]:
    """``steps`` observations of the VecEnv under random actions, and the episode starts they come with."""
    env.seed(seed)
    env.action_space.seed(seed)
    observations, starts = [env.reset()], [np.ones(env.num_envs, dtype=bool)]
    for _ in range(steps - 1):
        obs, _, dones, _ = env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))
        observations.append(obs)
        starts.append(dones)
    return observations, starts


def measure_predict(memory: str, env_id: str, setting: Any, steps: int, seed: int) -> dict[str, Any]:
    """Seconds per call of ``model.predict`` and of the policy's share of a rollout step, on ``setting.n_envs`` envs.

    :param memory: ``"LSTM"``, ``"GRU"`` or ``"GTrXL"``.
    :param env_id: the env whose observations both replay.
    :param setting: the table's hyperparameters (``n_envs``, ``hidden_size``, ``enable_critic_lstm``, ``device``).
    :param steps: steps of the trajectory each call replays (at least :data:`BLOCKS`).
    :param seed: seed of the envs, the trajectory and the model.
    :return: ``seconds_predict`` and ``seconds_rollout_policy`` (medians over the blocks, per call),
        ``ratio`` (their quotient), ``seconds`` (all timed time) and ``steps``.
    """
    from stable_baselines3.common.utils import obs_as_tensor

    if steps < BLOCKS:
        raise ValueError(f"steps must be at least {BLOCKS} (one per block), got {steps}")
    model = _model(memory, env_id, setting, seed)
    observations, starts = _trajectory(model.get_env(), steps, seed)
    model.get_env().close()
    policy = model.policy
    policy.set_training_mode(False)
    device = policy.device

    def rollout_policy(t: int, states: Any) -> Any:
        # collect_rollouts' lines for the policy: inputs to tensors, the forward, the actions back.
        with th.no_grad():
            obs_tensor = obs_as_tensor(observations[t], device)  # type: ignore[arg-type]
            episode_starts = th.as_tensor(starts[t], dtype=th.float32, device=device)
            actions, _, _, states = policy(obs_tensor, states, episode_starts)
        actions.cpu().numpy()
        return states

    def predict(t: int, state: Any) -> Any:
        return model.predict(observations[t], state, starts[t], deterministic=False)[1]

    calls = {"predict": (predict, None), "rollout_policy": (rollout_policy, policy.initial_states(setting.n_envs))}
    carried = {name: initial for name, (_, initial) in calls.items()}
    for name, (call, _) in calls.items():
        for t in range(WARMUP):
            call(t % steps, carried[name])
    carried = {name: initial for name, (_, initial) in calls.items()}
    per_step: dict[str, list[float]] = {name: [] for name in calls}
    block = steps // BLOCKS
    for index in range(BLOCKS):
        order = list(calls) if index % 2 == 0 else list(reversed(calls))
        for name in order:
            call, state = calls[name][0], carried[name]
            begin = time.perf_counter()
            for t in range(index * block, (index + 1) * block):
                state = call(t, state)
            per_step[name].append((time.perf_counter() - begin) / block)
            carried[name] = state
    seconds = {name: statistics.median(values) for name, values in per_step.items()}
    return {
        "seconds_predict": seconds["predict"],
        "seconds_rollout_policy": seconds["rollout_policy"],
        "ratio": seconds["predict"] / seconds["rollout_policy"],
        "seconds": float(sum(sum(values) * block for values in per_step.values())),
        "steps": block * BLOCKS,
    }
