"""Asymmetric Actor-Critic (thesis §7.4.2): an LSTM policy whose critic is a GTrXL."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.envs import CueRecall
from sb3_memory.memory import GTrXLMemory, LSTMMemory
from sb3_memory.testing import replay_errors

GTRXL = dict(d_model=24, n_layers=1, n_heads=2, head_dim=12, mlp_dim=32, mem_len=8)
ASYMMETRIC = dict(
    lstm_hidden_size=16, net_arch=dict(pi=[16], vf=[16]), critic_memory_class=GTrXLMemory, critic_memory_kwargs=GTRXL
)


def model(**kwargs: object) -> MemoryPPO:
    env = make_vec_env(CueRecall, n_envs=3, seed=0, env_kwargs=dict(delay=4))
    options: dict = dict(n_steps=40, batch_size=32, n_epochs=2, seq_len=16, seed=0, device="cpu")
    options.update(kwargs)
    return MemoryPPO("MlpLstmPolicy", env, policy_kwargs=options.pop("policy_kwargs", ASYMMETRIC), **options)


def test_the_critic_is_a_gtrxl_and_the_actor_an_lstm() -> None:
    policy = model().policy
    assert isinstance(policy.memory_actor, LSTMMemory)
    assert isinstance(policy.memory_critic, GTrXLMemory)
    assert policy.value_net.in_features == 16  # the value net reads the critic's 24 units through its 16-unit MLP


def test_replay_consistency_with_a_gtrxl_critic() -> None:
    # 5-step episodes: boundaries inside the chunks, and the GTrXL's 8-step memory spans chunk starts.
    trained = model()
    log_prob_error, value_error = replay_errors(trained)
    assert log_prob_error < 1e-5
    assert value_error < 1e-5


def test_save_and_load_keep_the_critic_memory(tmp_path: Path) -> None:
    trained = model()
    trained.learn(120)
    trained.save(tmp_path / "asymmetric")
    loaded = MemoryPPO.load(tmp_path / "asymmetric", device="cpu")
    assert isinstance(loaded.policy.memory_critic, GTrXLMemory)
    for (name, a), b in zip(trained.policy.state_dict().items(), loaded.policy.state_dict().values(), strict=True):
        assert th.equal(a, b), name


def test_critic_memory_needs_a_critic_memory() -> None:
    with pytest.raises(ValueError, match="enable_critic_memory=True"):
        model(policy_kwargs=dict(ASYMMETRIC, enable_critic_lstm=False))


def test_critic_memory_class_must_be_a_memory() -> None:
    with pytest.raises(ValueError, match="critic_memory_class must be a subclass"):
        model(policy_kwargs=dict(ASYMMETRIC, critic_memory_class=th.nn.LSTM))


def test_unknown_critic_memory_options_are_named() -> None:
    with pytest.raises(ValueError, match="critic_memory_kwargs"):
        model(policy_kwargs=dict(ASYMMETRIC, critic_memory_kwargs=dict(GTRXL, hidden_size=3)))
