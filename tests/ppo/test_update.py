"""MemoryPPO's own update: the masked PPO loss, its edge cases, the optimizer and the model file."""

from __future__ import annotations

import copy
import importlib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.policy_inputs import fused_adam_available
from sb3_memory.ppo.loss import normalize_advantages, ppo_loss


class _PerturbBeforeTraining(BaseCallback):
    """At the end of the rollout (right before ``train``) moves the policy off the one that acted,
    so that ratios, clipping and KL are not trivially 1, 0 and 0; keeps the moved parameters."""

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        generator = th.Generator().manual_seed(0)
        with th.no_grad():
            for parameter in self.model.policy.parameters():
                parameter.add_(0.1 * th.randn(parameter.shape, generator=generator))
        self.parameters = copy.deepcopy(self.model.policy.state_dict())
        # The buffer cuts its sequences at a random step; the moved LSTM's outputs depend on where.
        np.random.seed(0)


def test_our_loss_equals_recurrent_ppos_on_the_same_lstm_batch() -> None:
    # Pendulum never ends within 32 steps: the only episode start is at t = 0 of each sequence.
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    theirs = RecurrentPPO(
        "MlpLstmPolicy",
        env,
        n_steps=32,
        batch_size=64,  # the whole rollout: one minibatch, one gradient step
        n_epochs=1,
        ent_coef=0.01,
        clip_range_vf=0.2,
        seed=0,
        policy_kwargs=dict(lstm_hidden_size=16),
    )
    keep = _PerturbBeforeTraining()
    theirs.learn(64, callback=keep)
    logged = dict(theirs.logger.name_to_value)

    theirs.policy.load_state_dict(keep.parameters)
    np.random.seed(0)
    (samples,) = list(theirs.rollout_buffer.get(64))
    with th.no_grad():
        values, log_prob, entropy = theirs.policy.evaluate_actions(
            samples.observations, samples.actions, samples.lstm_states, samples.episode_starts
        )
        ours = ppo_loss(
            log_prob=log_prob,
            old_log_prob=samples.old_log_prob,
            values=values.flatten(),
            old_values=samples.old_values,
            entropy=entropy,
            advantages=samples.advantages,
            returns=samples.returns,
            real=samples.mask > 1e-8,
            clip_range=0.2,
            clip_range_vf=0.2,
            ent_coef=0.01,
            vf_coef=0.5,
            normalize_advantage=True,
        )
    expected = {
        "train/loss": ours.loss,
        "train/policy_gradient_loss": ours.policy_loss,
        "train/value_loss": ours.value_loss,
        "train/entropy_loss": ours.entropy_loss,
        "train/clip_fraction": ours.clip_fraction,
        "train/approx_kl": ours.approx_kl,
    }
    assert 0 < logged["train/clip_fraction"] < 1 and logged["train/approx_kl"] > 0
    for key, value in expected.items():
        assert float(value) == pytest.approx(logged[key], rel=1e-6, abs=1e-6), key


def test_advantages_are_normalized_over_the_real_steps_only() -> None:
    advantages = th.tensor([1.0, 2.0, 3.0, 1000.0, -1000.0])
    real = th.tensor([True, True, True, False, False])
    normalized = normalize_advantages(advantages, real)
    assert th.allclose(normalized[:3], th.tensor([-1.0, 0.0, 1.0]), atol=1e-6)


def test_a_single_real_step_is_left_unnormalized() -> None:
    advantages = th.tensor([0.5, 0.0, 0.0])
    real = th.tensor([True, False, False])
    assert th.equal(normalize_advantages(advantages, real), advantages)


@pytest.mark.parametrize("policy", ["MlpGruPolicy", "MlpLstmPolicy"])
@pytest.mark.parametrize(
    ("n_steps", "seq_len", "batch_size"),
    [(65, None, 64), (65, None, 128), (33, 32, 32), (17, 16, 1), (10, 3, 7), (5, 5, None)],
)
def test_minibatches_with_one_real_step_train_to_finite_weights(policy: str, n_steps: int, seq_len: Any, batch_size: Any) -> None:
    # n_steps = 65 with chunks of 64 leaves chunks of one real step: a minibatch of one of them
    # once normalised its single advantage to NaN (std of one value).
    env = make_vec_env("CartPole-v1", n_envs=8, seed=0)
    model = MemoryPPO(
        policy,
        env,
        n_steps=n_steps,
        seq_len=seq_len,
        batch_size=batch_size,
        n_epochs=2,
        seed=0,
        policy_kwargs=dict(lstm_hidden_size=16),
    )
    model.learn(3 * 8 * n_steps)
    assert all(bool(th.isfinite(parameter).all()) for parameter in model.policy.parameters())


def test_target_kl_stops_the_update_early() -> None:
    env = make_vec_env("CartPole-v1", n_envs=4, seed=0)
    model = MemoryPPO("MlpGruPolicy", env, n_steps=32, batch_size=32, n_epochs=10, learning_rate=0.05, target_kl=1e-6, seed=0)
    model.learn(4 * 32)
    # The first minibatch is taken at ratio 1 (KL 0); a later one passes the limit and ends the update.
    assert model._n_updates < 10


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (dict(seq_len=True), "seq_len must be an integer between 1 and n_steps=32"),
        (dict(seq_len=2.0), "seq_len must be an integer"),
        (dict(batch_size=0), "batch_size must be an integer >= 1"),
        (dict(batch_size=False), "batch_size must be an integer >= 1"),
        (dict(n_epochs=0), "n_epochs must be an integer >= 1"),
        (dict(n_steps=0), "n_steps must be an integer >= 1"),
        (dict(clip_range=0.0), "clip_range must be positive"),
    ],
)
def test_bad_arguments_are_refused(arguments: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        MemoryPPO("MlpGruPolicy", make_vec_env("CartPole-v1", n_envs=1), **{"n_steps": 32, **arguments})


def _saved_model(tmp_path: Path, **policy_kwargs: Any) -> tuple[MemoryPPO, Path]:
    model = MemoryPPO(
        "MlpGruPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=16, batch_size=16, n_epochs=1, seed=0
    )
    model.learn(32)
    path = tmp_path / "model.zip"
    model.save(path)
    return model, path


def _fused(model: MemoryPPO) -> set[Any]:
    return {group["fused"] for group in model.policy.optimizer.param_groups}


def test_the_default_optimizer_is_fused_adam_where_it_runs() -> None:
    model = MemoryPPO("MlpGruPolicy", make_vec_env("CartPole-v1", n_envs=1), n_steps=16)
    assert _fused(model) == {fused_adam_available("cpu")}


def test_optimizer_kwargs_decide_the_fused_flag() -> None:
    model = MemoryPPO(
        "MlpGruPolicy", make_vec_env("CartPole-v1", n_envs=1), n_steps=16, policy_kwargs=dict(optimizer_kwargs=dict(fused=False))
    )
    assert _fused(model) == {False}


def test_a_saved_model_loads_and_trains_where_fused_adam_is_unavailable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if not fused_adam_available("cpu"):
        pytest.skip("this torch has no fused CPU Adam to save a model with")
    _, path = _saved_model(tmp_path)

    def no_fused_adam(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("fused Adam is not available on this machine")

    # A machine without fused Adam: its kernel raises, and the probe sees it.
    monkeypatch.setattr(importlib.import_module("torch.optim.adam"), "_fused_adam", no_fused_adam)
    fused_adam_available.cache_clear()
    try:
        loaded = MemoryPPO.load(path, env=make_vec_env("CartPole-v1", n_envs=2, seed=1))
        assert _fused(loaded) == {False}
        loaded.learn(32)  # would raise if the saved fused=True were used
    finally:
        fused_adam_available.cache_clear()


def test_a_missing_model_file_says_not_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="not found"):
        MemoryPPO.load(tmp_path / "nothing.zip")


def test_a_truncated_model_zip_gets_a_clear_error(tmp_path: Path) -> None:
    _, path = _saved_model(tmp_path)
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 30):
        damaged = tmp_path / f"cut_{cut}.zip"
        damaged.write_bytes(data[:cut])
        with pytest.raises(ValueError, match="not a complete model zip"):
            MemoryPPO.load(damaged)


def test_a_zip_without_the_model_gets_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "other.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("readme.txt", "not a model")
    with pytest.raises(ValueError, match=r"lacks \['data', 'policy.pth'\]"):
        MemoryPPO.load(path)


def test_a_saved_model_predicts_as_before(tmp_path: Path) -> None:
    model, path = _saved_model(tmp_path)
    loaded = MemoryPPO.load(path)
    obs = np.zeros((2, 4), dtype=np.float32)
    ours, _ = model.predict(obs, deterministic=True)
    theirs, _ = loaded.predict(obs, deterministic=True)
    assert np.array_equal(ours, theirs)
