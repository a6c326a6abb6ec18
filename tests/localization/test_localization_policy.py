"""The Active Neural Localizer's policy under MemoryPPO: replay consistency, a short training run."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.localization.belief import BeliefFilterMemory
from sb3_memory.localization.policy import ActiveNeuralLocalizationPolicy, BeliefMapNet
from sb3_memory.testing import replay_errors


def test_memory_ppo_trains_the_localizer_with_exact_replay() -> None:
    # Episodes of 15 steps in chunks of 10: chunks start inside episodes, with a carried belief.
    env = make_vec_env("sb3_memory/LocalizationMaze-v0", n_envs=2, seed=0)
    model = MemoryPPO(
        ActiveNeuralLocalizationPolicy,
        env,
        n_steps=40,
        batch_size=40,
        n_epochs=1,
        seq_len=10,
        seed=0,
        device="cpu",
        policy_kwargs=dict(conv_channels=4, hidden_size=32),
    )
    policy = model.policy
    assert isinstance(policy.memory_actor, BeliefFilterMemory) and policy.memory_critic is None
    assert isinstance(policy.mlp_extractor, BeliefMapNet)
    assert max(replay_errors(model)) < 1e-5
    before = [p.detach().clone() for p in policy.mlp_extractor.parameters()]
    model.learn(200)
    assert any(not th.equal(a, b) for a, b in zip(before, policy.mlp_extractor.parameters(), strict=True))
    assert max(replay_errors(model)) < 1e-5
    env.close()


def test_policy_actions_on_the_filter_belief_are_the_policy_predict_actions() -> None:
    # The benchmark scores a trained localizer through PolicyActions on its own loop's belief; the
    # actions must be those model.predict takes from the observations (its memory is the same filter).
    from sb3_memory.localization.baselines import PolicyActions, localize

    env = make_vec_env("sb3_memory/LocalizationMaze-v0", n_envs=4, seed=0, env_kwargs=dict(split="test", episode_length=8))
    model = MemoryPPO(ActiveNeuralLocalizationPolicy, env, n_steps=8, seed=0, device="cpu", policy_kwargs=dict(hidden_size=32))
    taken: list[np.ndarray] = []

    class Recording(PolicyActions):
        def __call__(self, belief: th.Tensor, free: th.Tensor, depths: th.Tensor, moves: th.Tensor, rng: Any) -> np.ndarray:
            taken.append(super().__call__(belief, free, depths, moves, rng))
            return taken[-1]

    localize(7, Recording(model.policy, deterministic=True), episode_length=8, n_episodes=4, n_envs=4, seed=0)
    envs = env.envs  # type: ignore[attr-defined]  # a DummyVecEnv
    first = [inner.reset(seed=i)[0] for i, inner in enumerate(envs)]  # localize's env seeds: seed + i
    obs = {key: np.stack([o[key] for o in first]) for key in first[0]}
    state, starts = None, np.ones(4, dtype=bool)
    for step in range(8):
        actions, state = model.predict(obs, state, starts, deterministic=True)
        np.testing.assert_array_equal(actions, taken[step])
        results = [e.step(int(a)) for e, a in zip(envs, actions, strict=True)]
        obs = {key: np.stack([r[0][key] for r in results]) for key in obs}
        starts = np.zeros(4, dtype=bool)
    env.close()
