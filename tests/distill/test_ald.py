"""ActorLearnerDistillation on one machine: exact replay of both models, gradients, options, save/load."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_memory import ActorLearnerDistillation
from sb3_memory.distill.losses import vtrace
from sb3_memory.distill.processes import (
    ActorProcess,
    Distiller,
    Learner,
    LearnerRunner,
    Replay,
    concatenate,
    flat_actions,
    policy_outputs,
)
from sb3_memory.envs import CueRecall
from sb3_memory.memory import GTrXLMemory, LSTMMemory
from sb3_memory.memory.base import map_state
from sb3_memory.policies import MemoryStates

ACTOR = dict(lstm_hidden_size=16, enable_critic_lstm=False, shared_lstm=True, net_arch=[16])
LEARNER = dict(
    memory_kwargs=dict(d_model=16, n_layers=1, n_heads=2, head_dim=8, mlp_dim=16, mem_len=8),
    enable_critic_memory=False,
    shared_memory=True,
    net_arch=[16],
)


def make_model(**kwargs: Any) -> ActorLearnerDistillation:
    options: dict[str, Any] = dict(
        policy_kwargs=ACTOR,
        learner_policy_kwargs=LEARNER,
        n_envs=3,
        n_steps=16,
        seq_len=8,
        batch_size=32,
        distill_batch_size=32,
        seed=0,
        device="cpu",
    )
    options.update(kwargs)
    env = options.pop("env", None) or make_vec_env(CueRecall, n_envs=3, seed=0, env_kwargs=dict(delay=4))
    return ActorLearnerDistillation("MlpLstmPolicy", env, **options)


def first_batch(model: ActorLearnerDistillation) -> tuple[Any, Any]:
    """A segment acted by a copy of the actor, and the Learner Runner's batch of it (two segments: states carried)."""
    actor = ActorProcess(copy.deepcopy(model.policy), model.env, stream=0, gamma=model.gamma)
    runner = LearnerRunner(copy.deepcopy(model.learner), model.seq_len)
    runner.run(actor.collect(model.n_steps, model.seq_len))  # the learner's memory now carries over
    segment = actor.collect(model.n_steps, model.seq_len)
    return segment, runner.run(segment)


def test_the_default_models_are_an_lstm_actor_and_a_gtrxl_learner() -> None:
    model = make_model()
    assert isinstance(model.policy.memory_actor, LSTMMemory)
    assert isinstance(model.learner.memory_actor, GTrXLMemory)


def test_actor_replay_consistency() -> None:
    """The distiller recomputes, from the stored chunk-start states, what the actor computed while acting."""
    model = make_model()
    _, batch = first_batch(model)
    assert batch.episode_starts[1:].sum() > 3  # 5-step episodes: resets inside the chunks
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    distribution, _, _ = policy_outputs(
        model.policy, map_state(flat, batch.observations), batch.actor_states, flat(batch.episode_starts)
    )
    log_prob = distribution.log_prob(flat_actions(batch.actions, model.action_space))
    assert th.allclose(log_prob, flat(batch.behaviour_log_prob), atol=1e-5)


def test_learner_replay_consistency() -> None:
    """Before its first step the learner recomputes the Learner Runner's outputs: ratio 1, same values."""
    model = make_model()
    _, batch = first_batch(model)
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    distribution, values, _ = policy_outputs(
        model.learner, map_state(flat, batch.observations), batch.learner_states, flat(batch.episode_starts)
    )
    log_prob = distribution.log_prob(flat_actions(batch.actions, model.action_space))
    assert th.allclose(log_prob, flat(batch.learner_log_prob), atol=1e-5)
    assert th.allclose(values, flat(batch.learner_values), atol=1e-5)


def test_the_learner_vtrace_runs_over_whole_segments_not_chunks() -> None:
    """V-trace's returns go on across chunk ends (on I-Maze, cutting them at every 64-step chunk
    left the learner, acting on-policy, at 0.06 success at 60k env steps, MemoryPPO's GTrXL at 0.40)."""
    model = make_model(n_steps=32, seq_len=8, seed=1)
    with th.no_grad():  # a learner whose values are far from its returns: the corrections matter
        for parameter in model.learner.parameters():
            parameter.add_(0.3 * th.randn_like(parameter))
    actor = ActorProcess(copy.deepcopy(model.policy), model.env, stream=0, gamma=model.gamma)
    runner = LearnerRunner(copy.deepcopy(model.learner), model.seq_len)
    segments = [actor.collect(model.n_steps, model.seq_len) for _ in range(2)]
    # Two segments side by side, as the Ray learner runner hands them on, and shuffled chunks.
    batch = concatenate([runner.run(segment) for segment in segments])
    learner = Learner(model.learner, model.learner_settings)
    shuffle = th.randperm(batch.n_chunks, generator=th.Generator().manual_seed(0))
    values, advantages, _ = (x[:, th.argsort(shuffle)] for x in learner.targets(batch.select(shuffle)))
    n_envs, n_chunks = model.n_envs, model.n_steps // model.seq_len
    settings = learner.settings
    for i, segment in enumerate(segments):
        chunks = batch.select(th.arange(i * n_chunks * n_envs, (i + 1) * n_chunks * n_envs))
        uncut = lambda x: x.reshape(model.seq_len, n_chunks, n_envs).transpose(0, 1).reshape(-1, n_envs)  # noqa: E731
        whole = vtrace(
            log_rho=uncut(chunks.learner_log_prob - chunks.behaviour_log_prob),
            rewards=segment.rewards,
            values=th.cat([uncut(chunks.learner_values), uncut(chunks.next_values)[-1:]]),
            next_episode_starts=segment.episode_starts[1:],
            gamma=settings.gamma,
            lam=settings.vtrace_lambda,
        )
        columns = slice(i * n_chunks * n_envs, (i + 1) * n_chunks * n_envs)
        assert th.allclose(uncut(values[:, columns]), whole.values, atol=1e-5)
        assert th.allclose(uncut(advantages[:, columns]), whole.advantages, atol=1e-5)


def test_select_and_concatenate_keep_the_chains_of_chunks() -> None:
    model = make_model(n_steps=24, seq_len=8)  # 3 chunks per env, 3 envs
    _, batch = first_batch(model)
    assert batch.next_chunk.tolist() == [3, 4, 5, 6, 7, 8, -1, -1, -1]
    assert concatenate([batch, batch]).next_chunk.tolist() == [3, 4, 5, 6, 7, 8, -1, -1, -1, 12, 13, 14, 15, 16, 17, -1, -1, -1]
    # 5 goes on in 8 (now at position 3), 0 in 3 (position 2); 3's successor 6 is not selected.
    assert batch.select(th.tensor([5, 0, 3, 8])).next_chunk.tolist() == [3, 2, -1, -1]


def test_the_learner_runner_carries_the_learner_memory_between_segments() -> None:
    model = make_model()
    _, batch = first_batch(model)
    # The GTrXL's memory at the first chunk start of the second segment holds steps of the first.
    assert batch.learner_states.pi["valid"][: model.n_envs].sum() > 0


def test_distillation_trains_the_actor_only_and_the_learner_loss_the_learner_only() -> None:
    model = make_model()
    _, batch = first_batch(model)
    distiller = Distiller(model.policy, model.distill_settings)
    distiller.loss(batch)[0].backward()
    assert all(p.grad is None for p in model.learner.parameters())
    assert all(p.grad is not None for p in model.policy.memory_actor.parameters())
    model.policy.optimizer.zero_grad(set_to_none=True)
    learner = Learner(model.learner, model.learner_settings)
    learner.losses(batch, learner.targets(batch)).loss.backward()
    assert all(p.grad is None for p in model.policy.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.learner.memory_actor.parameters())


def test_value_distillation_reaches_the_shared_actor_memory() -> None:
    model = make_model(policy_distill_coef=0.0, value_distill_coef=1.0)
    _, batch = first_batch(model)
    Distiller(model.policy, model.distill_settings).loss(batch)[0].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.policy.memory_actor.parameters())


def test_distillation_moves_the_actor_toward_the_learner() -> None:
    model = make_model(distill_learning_rate=3e-3)
    _, batch = first_batch(model)
    replay = Replay(10_000, seed=0)
    replay.add(batch)
    distiller = Distiller(model.policy, model.distill_settings)
    before = float(distiller.loss(batch)[1].detach())
    for _ in range(30):
        distiller.step(replay.sample(4))
    assert float(distiller.loss(batch)[1].detach()) < 0.5 * before


@pytest.mark.parametrize("workers", [1, 2])
def test_learn_reaches_the_dprl_ratio(workers: int) -> None:
    model = make_model(dprl_ratio=2.0, n_distill_workers=workers)
    model.learn(240)
    assert model.num_timesteps >= 240
    assert 2.0 <= model.timings["dprl_ratio"] < 2.6
    assert 0.0 < model.timings["learner_idle_fraction"] < 1.0
    assert model.timings["actor_steps_per_second"] > 0


def test_the_replay_keeps_the_last_steps() -> None:
    model = make_model()
    _, batch = first_batch(model)
    replay = Replay(2 * batch.n_steps, seed=0)
    for _ in range(5):
        replay.add(batch)
    assert replay.n_steps == 2 * batch.n_steps
    assert replay.sample(7).n_chunks == 7


def test_save_load_predict(tmp_path: Path) -> None:
    model = make_model()
    model.learn(96)
    model.save(tmp_path / "ald")
    loaded = ActorLearnerDistillation.load(tmp_path / "ald", device="cpu")
    for original, restored in ((model.policy, loaded.policy), (model.learner, loaded.learner)):
        for (name, a), b in zip(original.state_dict().items(), restored.state_dict().values(), strict=True):
            assert th.equal(a, b), name
    env = make_vec_env(CueRecall, n_envs=2, seed=1, env_kwargs=dict(delay=4))
    obs = env.reset()
    actions, _ = loaded.predict(obs, None, np.ones(2, dtype=bool), deterministic=True)
    again, _ = model.predict(obs, None, np.ones(2, dtype=bool), deterministic=True)
    assert actions.shape == (2,) and np.array_equal(actions, again)
    mean_reward, _ = evaluate_policy(loaded, env, n_eval_episodes=4)
    assert np.isfinite(mean_reward)


def test_any_memory_can_be_either_model() -> None:
    model = ActorLearnerDistillation(
        "MlpGTrXLPolicy",
        make_vec_env(CueRecall, n_envs=2, seed=0, env_kwargs=dict(delay=4)),
        learner_policy="MlpGruPolicy",
        policy_kwargs=LEARNER,
        learner_policy_kwargs=dict(lstm_hidden_size=8),
        n_steps=8,
        seq_len=8,
        device="cpu",
    )
    model.learn(32)
    assert isinstance(model.policy.memory_actor, GTrXLMemory)


def test_continuous_actions_are_distilled() -> None:
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = make_model(env=env, n_envs=2)
    model.learn(64)
    assert model.num_timesteps >= 64


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (dict(n_steps=12, seq_len=8), "multiple of seq_len"),
        (dict(dprl_ratio=None), "needs backend='ray'"),
        (dict(dprl_ratio=0.0), "dprl_ratio must be positive"),
        (dict(backend="spark"), "backend must be one of"),
        (dict(n_distill_workers=0), "n_distill_workers must be an integer"),
        (dict(learner_policy="MlpFooPolicy"), "learner_policy 'MlpFooPolicy' unknown"),
    ],
)
def test_bad_options_get_clear_errors(options: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_model(**options)


def test_ray_needs_an_env_id_or_factory() -> None:
    with pytest.raises(ValueError, match="env id or a callable"):
        make_model(backend="ray")


def test_unsupported_action_space() -> None:
    from stable_baselines3.common.envs import IdentityEnvMultiDiscrete

    with pytest.raises(ValueError, match="Discrete and Box"):
        make_model(env=make_vec_env(lambda: IdentityEnvMultiDiscrete(dim=2), n_envs=1))


def test_states_are_memory_states() -> None:
    model = make_model()
    segment, _ = first_batch(model)
    assert isinstance(segment.actor_states[0], MemoryStates)
