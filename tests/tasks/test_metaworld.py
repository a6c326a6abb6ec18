"""Meta-World ML1 / ML10 through MetaWorldTasks and MetaEpisode (CI installs the ``metaworld`` extra)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

pytest.importorskip("metaworld", reason="Meta-World is not installed: pip install 'sb3-memory[metaworld]'")

from sb3_memory.tasks import MetaWorldEnv, MetaWorldTasks
from sb3_memory.tasks.metaworld import MAX_PATH_LENGTH
from sb3_memory.wrappers import MetaEpisode


@pytest.fixture(scope="module")
def reach() -> MetaWorldTasks:
    return MetaWorldTasks("ML1", "reach-v3")


def goal(task: object) -> bytes:
    return pickle.loads(task.data)["rand_vec"].tobytes()  # type: ignore[attr-defined]


def test_ml1_splits_are_disjoint_goals(reach: MetaWorldTasks) -> None:
    test = reach.with_split("test")
    assert len(reach.tasks) == len(test.tasks) == 50 and reach.env_names == test.env_names == ["reach-v3"]
    assert not {goal(t) for t in reach.tasks} & {goal(t) for t in test.tasks}
    assert MetaWorldTasks("ML1", "reach-v3").tasks[0] == reach.tasks[0], "a fixed seed gives the same goals"


def test_trials_end_at_the_horizon_and_the_inner_env_is_reset(reach: MetaWorldTasks) -> None:
    env = MetaEpisode(reach.make_env(), reach, n_trials=2)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (39,) and not obs["observation"][36:].any(), "the goal must be hidden"
    ends = []
    for step in range(1, 2 * MAX_PATH_LENGTH + 1):  # Meta-World raises if a trial is stepped past 500
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert "success" in info and np.isfinite(reward)
        if "trial_return" in info:
            ends.append(step)
            assert info["trial_success"] in (True, False)
    assert ends == [MAX_PATH_LENGTH, 2 * MAX_PATH_LENGTH] and truncated and not terminated
    assert info["meta_episode"]["lengths"] == [MAX_PATH_LENGTH, MAX_PATH_LENGTH]


def test_shorter_horizon_and_task_fixed(reach: MetaWorldTasks) -> None:
    env = MetaEpisode(reach.make_env(max_episode_steps=50), reach, n_trials=3)
    env.reset(seed=1)
    task = env.task
    for _ in range(150):
        _, _, _, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        assert env.unwrapped.task is task  # type: ignore[attr-defined]
    assert truncated and info["meta_episode"]["lengths"] == [50, 50, 50]


def test_errors(reach: MetaWorldTasks) -> None:
    with pytest.raises(ValueError, match="set a task before reset"):
        reach.make_env().reset()
    with pytest.raises(ValueError, match="env_name"):
        MetaWorldTasks("ML1", "not-an-env-v3")
    with pytest.raises(ValueError, match=r"build the env with tasks\.make_env"):
        from sb3_memory.envs import MontyHall

        MetaEpisode(MontyHall(), reach, n_trials=2)
    with pytest.raises(ValueError, match="max_episode_steps"):
        MetaWorldEnv(reach.classes, max_episode_steps=501)


def test_ml10_test_split_plays_held_out_classes() -> None:
    test = MetaWorldTasks("ML10", split="test")
    assert sorted(test.env_names) == ["door-close-v3", "drawer-open-v3", "lever-pull-v3", "shelf-place-v3", "sweep-into-v3"]
    env = MetaEpisode(test.make_env(max_episode_steps=20), test, n_trials=2)
    names = set()
    for seed in range(3):
        env.reset(seed=seed)
        names.add(env.unwrapped.env_name)  # type: ignore[attr-defined]
        for _ in range(40):
            env.step(env.action_space.sample())
    assert names <= set(test.env_names)


def reach_goal_action(env: MetaWorldEnv, obs: np.ndarray) -> np.ndarray:
    """Move the hand straight at the (hidden) goal: a reach that succeeds within ~40 steps."""
    goal = env._active._target_pos  # the goal the observation hides
    return np.append(np.clip((goal - obs[:3]) * 10, -1, 1), 0.0).astype(np.float32)


def test_is_success_stays_once_the_goal_was_reached(reach: MetaWorldTasks) -> None:
    env = reach.make_env(max_episode_steps=100)
    reach.set(env, reach.tasks[0])
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, _, _, _, info = env.step(reach_goal_action(env, obs))
        assert info["is_success"] == bool(info["success"]), "not solved yet: both flags agree"
        if info["success"]:
            break
    assert info["is_success"] is True
    for _ in range(10):  # move away: Meta-World's per-step success drops, the episode's stays
        _, _, _, _, info = env.step(np.array([0.0, 0.0, -1.0, 0.0], dtype=np.float32))
    assert info["success"] == 0.0 and info["is_success"] is True
    env.reset()
    assert env.step(np.zeros(4, dtype=np.float32))[4]["is_success"] is False, "a reset starts an unsolved episode"


def test_meta_episode_success_from_meta_world(reach: MetaWorldTasks) -> None:
    env = MetaEpisode(reach.make_env(max_episode_steps=60), reach, n_trials=2)
    obs, _ = env.reset(seed=0)
    inner = env.unwrapped
    for _ in range(60):  # trial 0 reaches the goal, trial 1 idles
        obs, _, _, _, info = env.step(reach_goal_action(inner, obs["observation"]))  # type: ignore[arg-type]
    assert info["trial_success"] is True and info["is_success"] is True
    for _ in range(60):
        _, _, _, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    # The meta-episode's outcome is its last trial's, which idled.
    assert truncated and info["meta_episode"]["successes"] == [True, False] and info["is_success"] is False


def test_sb3_success_rate_and_eval_callback_read_meta_world(reach: MetaWorldTasks) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.env_util import make_vec_env

    def make() -> MetaWorldEnv:
        env = reach.make_env(max_episode_steps=4)
        reach.set(env, reach.tasks[0])
        return env

    callback = EvalCallback(make_vec_env(make, n_envs=1), n_eval_episodes=2, eval_freq=8, verbose=0)
    model = PPO("MlpPolicy", make_vec_env(make, n_envs=1), n_steps=8, batch_size=8, n_epochs=1, seed=0, device="cpu")
    model.learn(8, callback=callback)
    assert len(model.ep_success_buffer) == 2, "rollout/success_rate found no info['is_success']"
    assert len(callback._is_success_buffer) == 2, "EvalCallback found no info['is_success']"
