"""Learning: on a task that needs memory, MemoryPPO reaches the optimum and feed-forward PPO cannot."""

from __future__ import annotations

import time

import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_memory import MemoryPPO
from sb3_memory.envs import CueRecall

# CueRecall(n_cues=2, delay=8): optimal return 1, chance 0.5.
ENV_KWARGS = dict(n_cues=2, delay=8)
HYPERPARAMETERS = dict(n_steps=64, batch_size=256, n_epochs=4, learning_rate=1e-3, ent_coef=0.01, device="cpu")
BUDGET = 40_000


def train_and_score(algorithm: type, policy: str, seed: int, **kwargs: object) -> tuple[float, float]:
    th.set_num_threads(1)
    env = make_vec_env(CueRecall, n_envs=8, seed=seed, env_kwargs=ENV_KWARGS)
    model = algorithm(policy, env, seed=seed, **HYPERPARAMETERS, **kwargs)
    start = time.perf_counter()
    model.learn(BUDGET)
    seconds = time.perf_counter() - start
    mean_return, _ = evaluate_policy(model, make_vec_env(CueRecall, n_envs=4, seed=seed + 100, env_kwargs=ENV_KWARGS), 200)
    return float(mean_return), seconds


@pytest.mark.parametrize("policy", ["MlpGruPolicy", "MlpLstmPolicy"])
def test_memory_ppo_solves_cue_recall(policy: str) -> None:
    mean_return, seconds = train_and_score(MemoryPPO, policy, seed=0, policy_kwargs=dict(lstm_hidden_size=64))
    assert mean_return >= 0.95, f"{policy} reached {mean_return:.3f} of the optimal 1.0"
    assert seconds < 300, f"{seconds:.0f} s of training (about 11 s on an idle 2-core machine)"


def test_feed_forward_ppo_stays_at_chance() -> None:
    mean_return, _ = train_and_score(PPO, "MlpPolicy", seed=0)
    assert mean_return <= 0.62, f"feed-forward PPO reached {mean_return:.3f}: the task would not need memory"


# I-Maze 5x5 facing the indicator at the start: the agent walks down the central column and must
# turn towards the corner the indicator named; a memoryless policy can do no better than 0.5.
IMAZE_KWARGS = dict(size=5, horizon=20, start_heading=1, position_signals=True)
IMAZE_HYPERPARAMETERS = dict(n_steps=64, batch_size=256, seq_len=32, n_epochs=4, learning_rate=1e-3, ent_coef=0.01, device="cpu")
IMAZE_BUDGET = 48_000


def imaze_success(model: object, seed: int) -> float:
    """Success rate of 200 episodes with deterministic actions."""
    import numpy as np

    from sb3_memory.envs import IMaze

    env = make_vec_env(IMaze, n_envs=8, seed=seed, env_kwargs=IMAZE_KWARGS)
    obs, state, starts, success = env.reset(), None, np.ones(8, dtype=bool), []
    while len(success) < 200:
        actions, state = model.predict(obs, state, starts, deterministic=True)  # type: ignore[attr-defined]
        obs, _, starts, infos = env.step(actions)
        success += [float(info["success"]) for info, done in zip(infos, starts, strict=True) if done]
    return float(np.mean(success))


def test_neural_map_learns_the_indicator_of_a_small_i_maze() -> None:
    from sb3_memory.envs import IMaze

    th.set_num_threads(1)
    env = make_vec_env(IMaze, n_envs=8, seed=0, env_kwargs=IMAZE_KWARGS)
    memory_kwargs = dict(channels=16, state_dim=32, read_channels=8)
    model = MemoryPPO(
        "NeuralMapPolicy", env, seed=0, policy_kwargs=dict(memory_kwargs=memory_kwargs, net_arch=[64]), **IMAZE_HYPERPARAMETERS
    )
    start = time.perf_counter()
    model.learn(IMAZE_BUDGET)
    seconds = time.perf_counter() - start
    success = imaze_success(model, seed=100)
    assert success >= 0.9, f"the Neural Map reached {success:.3f} success (a memoryless policy: at most 0.5)"
    assert seconds < 480, f"{seconds:.0f} s of training (about 100 s on an idle 2-core machine)"


def test_feed_forward_ppo_guesses_the_i_maze_corner() -> None:
    from sb3_memory.envs import IMaze

    th.set_num_threads(1)
    env = make_vec_env(IMaze, n_envs=8, seed=0, env_kwargs=IMAZE_KWARGS)
    hyperparameters = {key: value for key, value in IMAZE_HYPERPARAMETERS.items() if key != "seq_len"}
    model = PPO("MultiInputPolicy", env, seed=0, **hyperparameters)
    model.learn(IMAZE_BUDGET)

    class Memoryless:
        def predict(self, obs: object, state: object, starts: object, deterministic: bool) -> tuple[object, None]:
            return model.predict(obs, deterministic=deterministic)[0], None

    success = imaze_success(Memoryless(), seed=100)
    assert success <= 0.62, f"feed-forward PPO reached {success:.3f}: the task would not need memory"
