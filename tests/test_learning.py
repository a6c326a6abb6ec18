"""Learning: on a task that needs memory, MemoryPPO reaches the optimum and feed-forward PPO cannot.

Each threshold holds at several seeds, not at one lucky one: the default run trains seed 0 of the
fast tests, ``make test-slow`` the other seeds and the long Neural Map runs. Speed is measured in
the benchmarks, not here.
"""

from __future__ import annotations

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
#: Seed 0 in the default run, the others with ``-m slow``.
SEEDS = [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)]


def train_and_score(algorithm: type, policy: str, seed: int, **kwargs: object) -> float:
    """Mean return of 200 fresh episodes after :data:`BUDGET` steps of training."""
    th.set_num_threads(1)
    env = make_vec_env(CueRecall, n_envs=8, seed=seed, env_kwargs=ENV_KWARGS)
    model = algorithm(policy, env, seed=seed, **HYPERPARAMETERS, **kwargs)
    model.learn(BUDGET)
    mean_return, _ = evaluate_policy(model, make_vec_env(CueRecall, n_envs=4, seed=seed + 100, env_kwargs=ENV_KWARGS), 200)
    return float(mean_return)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("policy", ["MlpGruPolicy", "MlpLstmPolicy"])
def test_memory_ppo_solves_cue_recall(policy: str, seed: int) -> None:
    mean_return = train_and_score(MemoryPPO, policy, seed=seed, policy_kwargs=dict(lstm_hidden_size=64))
    assert mean_return >= 0.95, f"{policy} reached {mean_return:.3f} of the optimal 1.0 at seed {seed}"


@pytest.mark.parametrize("seed", SEEDS)
def test_feed_forward_ppo_stays_at_chance(seed: int) -> None:
    mean_return = train_and_score(PPO, "MlpPolicy", seed=seed)
    assert mean_return <= 0.62, f"feed-forward PPO reached {mean_return:.3f} at seed {seed}: the task would not need memory"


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


def neural_map_imaze_success(seed: int) -> float:
    """Success rate of a Neural Map policy after :data:`IMAZE_BUDGET` steps on the small I-Maze (about a minute)."""
    from sb3_memory.envs import IMaze

    th.set_num_threads(1)
    env = make_vec_env(IMaze, n_envs=8, seed=seed, env_kwargs=IMAZE_KWARGS)
    memory_kwargs = dict(channels=16, state_dim=32, read_channels=8)
    policy_kwargs = dict(memory_kwargs=memory_kwargs, net_arch=[64])
    model = MemoryPPO("NeuralMapPolicy", env, seed=seed, policy_kwargs=policy_kwargs, **IMAZE_HYPERPARAMETERS)
    model.learn(IMAZE_BUDGET)
    return imaze_success(model, seed=100 + seed)


@pytest.mark.slow
def test_neural_map_learns_the_indicator_of_a_small_i_maze() -> None:
    # A seed can stay in the 0.5 optimum of reaching a corner without the indicator (the thesis's
    # Fig. 7.7 shows it too): over seeds 0-5 this setting solved the maze in 3 of 6 with the fused
    # recurrence (5 of 6 with the step loop, equal to it to 1e-5 per update; rounding decides the
    # bimodal outcome). A memoryless policy cannot pass 0.5, so two solved seeds of five say it learns.
    successes = [neural_map_imaze_success(seed) for seed in range(5)]
    solved = sum(success >= 0.9 for success in successes)
    assert solved >= 2, f"the Neural Map's success per seed: {successes} (memoryless: at most 0.5)"


@pytest.mark.parametrize("seed", SEEDS)
def test_feed_forward_ppo_guesses_the_i_maze_corner(seed: int) -> None:
    from sb3_memory.envs import IMaze

    th.set_num_threads(1)
    env = make_vec_env(IMaze, n_envs=8, seed=seed, env_kwargs=IMAZE_KWARGS)
    hyperparameters = {key: value for key, value in IMAZE_HYPERPARAMETERS.items() if key != "seq_len"}
    model = PPO("MultiInputPolicy", env, seed=seed, **hyperparameters)
    model.learn(IMAZE_BUDGET)

    class Memoryless:
        def predict(self, obs: object, state: object, starts: object, deterministic: bool) -> tuple[object, None]:
            return model.predict(obs, deterministic=deterministic)[0], None

    success = imaze_success(Memoryless(), seed=100 + seed)
    assert success <= 0.62, f"feed-forward PPO reached {success:.3f} at seed {seed}: the task would not need memory"
