"""evaluate_meta (shapes, determinism, protocol) and RL² adaptation learned by MemoryPPO-GRU."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.envs import MontyHall
from sb3_memory.evaluation import PROTOCOLS, evaluate_meta
from sb3_memory.tasks import TaskEnvTasks
from sb3_memory.wrappers import MetaEpisode

# A 3-armed bandit in Monty-Hall form: one good door (+1), the others 0, the NOOP 0. The optimal
# meta-policy opens unexplored doors until it finds the good one: success 1/3, 2/3, 1, 1 per trial.
BANDIT: dict[str, Any] = dict(n_doors=3, good_reward=1.0, bad_reward=0.0)
N_TRIALS = 4


def bandit() -> MontyHall:
    return MontyHall(**BANDIT)


def untrained_model(**kwargs: object) -> MemoryPPO:
    env = MetaEpisode(bandit(), n_trials=N_TRIALS, **kwargs)  # type: ignore[arg-type]
    return MemoryPPO("MultiInputGruPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")


def test_evaluate_meta_shapes_and_determinism() -> None:
    model = untrained_model()
    tasks = TaskEnvTasks.from_class(MontyHall, split="test", **BANDIT)
    first = evaluate_meta(model, bandit, tasks, n_tasks=6, n_trials=N_TRIALS, seed=5)
    assert first.returns.shape == first.successes.shape == first.lengths.shape == (6, N_TRIALS)
    assert first.mean_return.shape == first.success_rate.shape == (N_TRIALS,)
    assert (first.lengths == 1).all() and len(first.tasks) == 6
    again = evaluate_meta(model, bandit, tasks, n_tasks=6, n_trials=N_TRIALS, seed=5, n_envs=3)
    assert np.array_equal(first.returns, again.returns) and np.array_equal(first.successes, again.successes)
    assert first.tasks == again.tasks


def test_evaluate_meta_protocol_and_evaluation_trials() -> None:
    model = untrained_model()
    tasks = TaskEnvTasks.from_class(MontyHall, **BANDIT)
    result = evaluate_meta(model, bandit, tasks, n_tasks=2, protocol="metaworld")
    adapt, evaluate = PROTOCOLS["metaworld"]
    assert result.returns.shape == (2, adapt + evaluate) and result.n_trials == adapt and result.n_eval_trials == evaluate
    assert result.evaluation_success_rate == pytest.approx(result.successes[:, adapt:].mean())
    with pytest.raises(ValueError, match="protocol must be one of"):
        evaluate_meta(model, bandit, tasks, n_tasks=2, protocol="nope")


def test_evaluate_meta_checks_the_observation_layout() -> None:
    model = untrained_model(n_exploit=1)
    tasks = TaskEnvTasks.from_class(MontyHall, **BANDIT)
    with pytest.raises(ValueError, match="n_exploit and flatten the model was trained with"):
        evaluate_meta(model, bandit, tasks, n_tasks=2, n_trials=N_TRIALS)
    assert evaluate_meta(model, bandit, tasks, n_tasks=2, n_trials=N_TRIALS, n_exploit=1).returns.shape == (2, N_TRIALS)


def test_rl2_gru_adapts_within_a_meta_episode() -> None:
    th.set_num_threads(1)
    env = make_vec_env(lambda: MetaEpisode(bandit(), n_trials=N_TRIALS), n_envs=8, seed=0)
    model = MemoryPPO(
        "MultiInputGruPolicy",
        env,
        n_steps=32,
        batch_size=128,
        n_epochs=4,
        learning_rate=1e-3,
        ent_coef=0.01,
        seq_len=32,
        policy_kwargs=dict(lstm_hidden_size=64),
        seed=0,
        device="cpu",
    )
    model.learn(30_000)
    tasks = TaskEnvTasks.from_class(MontyHall, split="test", **BANDIT)
    result = evaluate_meta(model, bandit, tasks, n_tasks=200, n_trials=N_TRIALS, n_envs=8, seed=1)
    first, last = result.success_rate[0], result.success_rate[-1]
    # Without memory no policy beats 1/3 in any trial; adaptation finds the good door by the last trial.
    assert first < 0.5 and last >= 0.9, f"success per trial {result.success_rate}"
