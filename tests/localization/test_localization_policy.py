"""The Active Neural Localizer's policy under MemoryPPO: replay consistency, a short training run."""

from __future__ import annotations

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
