"""CEMRL: replay consistency, lockstep copies on one task, the divergence pairing, save/load, options, callbacks."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_memory.cemrl import CEMRL
from sb3_memory.cemrl.policy import FactoredCategorical
from sb3_memory.envs import ColorChoice, MontyHall, MultiReacher
from sb3_memory.tasks import TaskEnvTasks


def monty(n_doors: int = 4) -> TaskEnvTasks:
    return TaskEnvTasks.from_class(MontyHall, n_doors=n_doors)


def make(policy: str = "MetaLSTM", tasks: TaskEnvTasks | None = None, **kwargs: object) -> CEMRL:
    options = {
        "n_explore": 3,
        "n_envs": 4,
        "seed": 0,
        "policy_kwargs": {"hidden_size": 8, "meta_hidden_size": 8, "exploit_hidden_size": 8},
    }
    return CEMRL(policy, tasks or monty(), **{**options, **kwargs})  # type: ignore[arg-type]


def assert_replay_consistent(model: CEMRL) -> None:
    assert model.runner is not None
    rollout = model.runner.collect(model.policy)
    terms = model.losses(rollout)
    valid, x_valid = rollout.explore_valid, rollout.exploit_valid
    recorded = model.policy.actions.log_prob(rollout.explore_log_probs, rollout.explore_actions)
    th.testing.assert_close(terms["explore_log_prob"].detach()[valid], recorded[valid], atol=1e-5, rtol=0)
    x_recorded = model.policy.actions.log_prob(rollout.exploit_log_probs, rollout.exploit_actions)
    th.testing.assert_close(terms["exploit_log_prob"].detach()[x_valid], x_recorded[x_valid], atol=1e-5, rtol=0)


@pytest.mark.parametrize(
    ("policy", "tasks"),
    [
        ("MetaLSTM", monty()),
        ("CentralLSTM", monty()),
        ("MetaLSTM", TaskEnvTasks.from_class(ColorChoice, n_goals=3, room_size=5, max_steps=12)),
        ("CentralLSTM", TaskEnvTasks.from_class(MultiReacher, n_targets=2)),
    ],
    ids=["MetaLSTM-MontyHall", "CentralLSTM-MontyHall", "MetaLSTM-ColorChoice", "CentralLSTM-MultiReacher"],
)
def test_recomputed_log_probs_equal_the_rollouts_before_and_after_an_update(policy: str, tasks: TaskEnvTasks) -> None:
    model = make(policy, tasks, max_steps=15)
    assert_replay_consistent(model)
    model.learn(model.n_envs * 4)  # one update at least
    assert_replay_consistent(model)


def test_lockstep_copies_share_one_task_and_differ_only_by_their_actions() -> None:
    model = make(tasks=TaskEnvTasks.from_class(ColorChoice, n_goals=3, room_size=5, max_steps=12), max_steps=12)
    with th.no_grad():  # every rollout the same head: the same actions when deterministic
        model.policy.explore_pi_weight[:] = model.policy.explore_pi_weight[0]
        model.policy.explore_pi_bias[:] = model.policy.explore_pi_bias[0]
    assert model.runner is not None
    rollout = model.runner.collect(model.policy, deterministic=True)
    for b, row in enumerate(model.runner.envs):
        assert all(env.unwrapped.task == rollout.tasks[b] for env in row)  # the exploit copy (row[0]) too
    assert len({str(task) for task in rollout.tasks}) > 1  # meta-episodes draw their own tasks
    features = rollout.explore_features
    for k in range(1, model.n_explore):  # same start, same actions: same trajectory in every copy
        th.testing.assert_close(features[:, :, k], features[:, :, 0])
    # Sampled actions: the copies part ways, starting from the same observation.
    rollout = model.runner.collect(model.policy)
    th.testing.assert_close(rollout.explore_features[0, :, 1], rollout.explore_features[0, :, 0])
    assert not th.equal(rollout.explore_actions[:, :, 1], rollout.explore_actions[:, :, 0])


def test_divergence_pairs_rollout_i_on_trajectory_rho_i_with_the_cached_policy_of_rho_i() -> None:
    model = make(n_explore=3)
    assert model.runner is not None
    rollout = model.runner.collect(model.policy)
    rho = np.array([2, 0, 1])
    term = model.divergence_term(rollout.explore_features, rollout.explore_log_probs, rollout.explore_valid, rho)
    starts = th.zeros(rollout.explore_features.shape[:2])
    starts[0] = 1
    permuted = rollout.explore_features[:, :, rho]
    logp, _, _ = model.policy.explore_forward(permuted, model.policy.explore_initial_state(model.n_envs), starts)
    total, count = 0.0, 0.0
    for i, j in enumerate(rho):
        mask = rollout.explore_valid[:, :, j].float()
        total += float(
            (model.policy.actions.divergence(logp[:, :, i], rollout.explore_log_probs[:, :, j], "js") * mask).sum().detach()
        )
        count += float(mask.sum())
    assert float(term) == pytest.approx(total / count, abs=1e-6)
    assert float(term) > 0
    with pytest.raises(ValueError, match="derangement"):
        model.losses(rollout, rho=np.array([0, 2, 1]))  # rollout 0 compared with itself


def test_identical_rollout_policies_on_identical_trajectories_have_zero_divergence() -> None:
    model = make(policy="CentralLSTM")
    with th.no_grad():
        model.policy.explore_pi_weight[:] = model.policy.explore_pi_weight[0]
        model.policy.explore_pi_bias[:] = model.policy.explore_pi_bias[0]
    assert model.runner is not None
    rollout = model.runner.collect(model.policy, deterministic=True)
    term = model.divergence_term(rollout.explore_features, rollout.explore_log_probs, rollout.explore_valid, np.array([1, 2, 0]))
    assert float(term) == pytest.approx(0.0, abs=1e-6)


def test_save_load_round_trip_is_exact(tmp_path: Path) -> None:
    model = make()
    model.learn(model.n_envs * 8)
    model.save(tmp_path / "cemrl.zip")
    loaded = CEMRL.load(tmp_path / "cemrl.zip", env=monty())
    for (name, a), (_, b) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name
    assert loaded.reward_scheme == model.reward_scheme and loaded.n_explore == model.n_explore
    assert model.runner is not None
    rollout = model.runner.collect(model.policy)
    rho = np.array([1, 2, 0])
    assert float(model.losses(rollout, rho)["loss"]) == float(loaded.losses(rollout, rho)["loss"])
    features = rollout.explore_features[0].numpy()
    actions, _ = model.predict({"features": features}, deterministic=True)
    loaded_actions, _ = loaded.predict({"features": features}, deterministic=True)
    np.testing.assert_array_equal(actions, loaded_actions)
    loaded.learn(loaded.n_envs * 4)  # it trains on the family it was given
    without_tasks = CEMRL.load(tmp_path / "cemrl.zip")
    with pytest.raises(ValueError, match="no task family"):
        without_tasks.learn(10)


def test_predict_plays_the_explore_then_the_exploit_phase() -> None:
    model = make()
    assert model.runner is not None
    rollout = model.runner.collect(model.policy)
    actions, state = model.predict({"features": rollout.explore_features[0].numpy()}, episode_start=np.ones(4))
    assert actions.shape == (4, 3, 1)
    exploit = {
        "features": np.repeat(rollout.exploit_features[0].numpy()[:, None], 3, axis=1),
        "exploit": np.ones(4),
        "final_features": rollout.explore_features[-1].numpy(),
    }
    actions, state = model.predict(exploit, state, episode_start=np.zeros(4))
    assert state["exploit_started"].all() and actions.shape == (4, 3, 1)
    with pytest.raises(ValueError, match="must have shape"):
        model.predict({"features": np.zeros((4, 2, 3))})


def test_callbacks_logger_and_progress_bar() -> None:
    calls: list[int] = []

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            calls.append(self.num_timesteps)
            return len(calls) < 3

    model = make()
    model.learn(10_000, callback=Stop(), progress_bar=True, log_interval=1)
    assert len(calls) == 3 and model._n_updates == 2  # the third on_step stopped training before its update


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"policy": "GRU"}, "policy must be one of"),
        ({"reward_scheme": "mean"}, "reward_scheme must be one of"),
        ({"divergence": "l2"}, "divergence must be one of"),
        ({"n_explore": 1}, "n_explore >= 2"),
        ({"n_envs": 0}, "n_envs must be an integer"),
        ({"ent_coef": -0.1}, "ent_coef must be"),
        ({"gamma": 1.5}, "gamma must be"),
        ({"policy_kwargs": {"exploit_pi_gain": 0.0}}, "exploit_pi_gain must be"),
    ],
)
def test_bad_options_raise_value_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make(**kwargs)  # type: ignore[arg-type]


def test_bad_env_raises_a_value_error() -> None:
    with pytest.raises(ValueError, match="TaskDistribution"):
        CEMRL("MetaLSTM", 42)
    with pytest.raises(ValueError, match="Discrete or MultiDiscrete"):
        FactoredCategorical(gym.spaces.Box(-1, 1, (2,)))
