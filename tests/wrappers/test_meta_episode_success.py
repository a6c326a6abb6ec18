"""MetaEpisode's info["is_success"]: the current trial's success so far, so that SB3 reads the last trial's."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.envs import MontyHall
from sb3_memory.tasks import TaskEnvTasks
from sb3_memory.wrappers import MetaEpisode

pytestmark = pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")


def play(env: MetaEpisode, actions: list[int], task: int) -> list[dict]:
    env.reset(seed=0, options={"task": task})
    return [env.step(action)[4] for action in actions]


def test_is_success_is_the_trials_success_so_far_and_the_last_trials_at_the_end() -> None:
    env = MetaEpisode(MontyHall(n_doors=3), n_trials=3)
    good = 1 + 2
    infos = play(env, [1, good, 1], task=2)
    # A success in an earlier trial does not make the meta-episode a success: its outcome is the last trial's.
    assert [info["is_success"] for info in infos] == [False, True, False]
    assert [info["trial_success"] for info in infos] == [False, True, False]
    assert infos[-1]["meta_episode"]["successes"] == [False, True, False]
    assert [info["success"] for info in infos] == [False, True, False], "the inner env's own key passes through"
    assert play(env, [1, 1, good], task=2)[-1]["is_success"] is True, "solved in the last trial"


class NoFailureTasks(TaskEnvTasks):
    """MontyHall where a meta-episode succeeds only if every step did."""

    success_mode = "all"


def test_success_mode_all_needs_every_step() -> None:
    env = MetaEpisode(MontyHall(n_doors=3), NoFailureTasks.from_class(MontyHall, n_doors=3), n_trials=3)
    infos = play(env, [3, 1, 3], task=2)
    assert [info["is_success"] for info in infos] == [True, False, True]
    assert infos[-1]["meta_episode"]["successes"] == [True, False, True]


def test_bad_success_mode_is_refused() -> None:
    class Bad(TaskEnvTasks):
        success_mode = "most"

    with pytest.raises(ValueError, match="success_mode must be one of"):
        MetaEpisode(MontyHall(n_doors=3), Bad.from_class(MontyHall, n_doors=3), n_trials=2)


def make_meta() -> MetaEpisode:
    return MetaEpisode(MontyHall(n_doors=3), n_trials=2)


def test_sb3_success_rate_and_eval_callback_read_the_meta_episode_success() -> None:
    env = make_vec_env(make_meta, n_envs=2, seed=0)
    eval_env = make_vec_env(make_meta, n_envs=1, seed=1)
    callback = EvalCallback(eval_env, n_eval_episodes=4, eval_freq=16, verbose=0)
    model = MemoryPPO("MultiInputGruPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(32, callback=callback)
    # rollout/success_rate: SB3 keeps info["is_success"] of each finished (meta-)episode.
    assert len(model.ep_success_buffer) == 32 // 2  # 2-step meta-episodes
    assert set(np.unique(model.ep_success_buffer)) <= {0.0, 1.0}
    assert len(callback._is_success_buffer) == 4, "EvalCallback found no info['is_success'] at the episode ends"
    env.close()
    eval_env.close()
