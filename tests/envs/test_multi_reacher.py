"""MultiReacher (thesis §5.3, N-Reacher): contract, rules with hand-built tasks, splits, oracle."""

from __future__ import annotations

import copy
import pickle
import sys
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("mujoco")
pytest.importorskip("imageio")  # gymnasium's MuJoCo envs import it

from sb3_memory.envs.multi_reacher import MultiReacher, MultiReacherTask
from sb3_memory.testing import check_env_contract

NOOP = np.array([1, 1])
OPTION_SETS: list[dict[str, Any]] = [
    {},
    {"n_targets": 5, "observe_targets": False},
    {"split": "test", "horizon": 30},
    {"resample_task": False, "torque_scale": 0.5},
    {"n_targets": 2, "distance_threshold": 0.03, "min_separation": 0.08, "good_reward": 2.0, "bad_reward": -0.5},
]
# Three targets in reach, away from the start (0.21, 0) and from each other.
TARGETS = ((0.0, 0.15), (-0.15, 0.0), (0.05, -0.12))


def run_until_end(env: MultiReacher, policy: Any) -> tuple[float, bool, bool, dict[str, Any], int]:
    steps = 0
    while True:
        _, reward, terminated, truncated, info = env.step(policy())
        steps += 1
        if terminated or truncated:
            return reward, terminated, truncated, info, steps


@pytest.mark.parametrize("kwargs", OPTION_SETS)
def test_env_contract(kwargs: dict[str, Any]) -> None:
    check_env_contract(lambda **extra: MultiReacher(**kwargs, **extra), n_steps=200)


def test_spaces_and_observation_layout() -> None:
    env = MultiReacher(n_targets=3)
    assert isinstance(env.action_space, spaces.MultiDiscrete) and env.action_space.nvec.tolist() == [3, 3]
    obs, info = env.reset(seed=0)
    assert obs.shape == (14,) and obs.dtype == np.float32
    assert info == {
        "success": False,
        "is_success": False,
        "target_reached": -1,
        "target_reward": 0.0,
        "goal_entered": -1,
        "goal_reward": 0.0,
    }
    np.testing.assert_allclose(obs[8:].reshape(3, 2), np.array(env.task.targets), atol=1e-6)
    np.testing.assert_allclose(obs[:2] ** 2 + obs[2:4] ** 2, 1.0, atol=1e-5)
    assert MultiReacher(n_targets=4, observe_targets=False).observation_space.shape == (8,)


@pytest.mark.parametrize("index", [0, 1, 2])
def test_reaching_a_target_ends_with_its_reward(index: int) -> None:
    env = MultiReacher(good_reward=1.0, bad_reward=-1.0)
    task = MultiReacherTask(TARGETS, good=1)
    env.reset(seed=index, options={"task": task})
    assert env.task == task
    reward, terminated, truncated, info, _ = run_until_end(env, lambda: env.oracle_action(target=index))
    assert terminated and not truncated
    assert info["target_reached"] == info["goal_entered"] == index
    assert reward == info["target_reward"] == (1.0 if index == 1 else -1.0)
    assert info["success"] == (index == 1)
    # The task is kept for the next trial, and the episode restarts from scratch.
    obs, info = env.reset(options={"keep_task": True})
    assert env.task == task and info["target_reached"] == -1
    assert np.linalg.norm(obs[6:8] - np.array(TARGETS), axis=1).min() > env.distance_threshold


def test_episode_ends_exactly_within_the_threshold() -> None:
    env = MultiReacher(horizon=200)
    env.action_space.seed(0)
    ends = 0
    for seed in range(15):
        env.reset(seed=seed)
        while True:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            distances = np.linalg.norm(obs[8:].reshape(-1, 2) - obs[6:8], axis=1)
            assert terminated == bool(distances.min() < env.distance_threshold)
            if terminated:
                assert info["target_reached"] == int(np.argmin(distances))
                assert reward == (env.good_reward if info["success"] else env.bad_reward)
                ends += 1
            else:
                assert reward == 0.0 and info["target_reached"] == -1
            if terminated or truncated:
                break
    assert ends > 0


def test_doing_nothing_truncates_at_the_horizon() -> None:
    env = MultiReacher(horizon=25)
    env.reset(seed=0)
    reward, terminated, truncated, info, steps = run_until_end(env, lambda: NOOP)
    assert truncated and not terminated and steps == 25
    assert reward == 0.0 and not info["success"] and info["target_reached"] == -1


def test_resample_task_false_keeps_the_task() -> None:
    env = MultiReacher(resample_task=False)
    env.reset(seed=0)
    task = env.task
    for _ in range(3):
        env.reset()
        assert env.task == task


@pytest.mark.parametrize("split", ["train", "test"])
def test_oracle_reaches_the_good_target(split: str) -> None:
    env = MultiReacher(split=split)
    episodes = 60
    successes = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        _, _, _, info, _ = run_until_end(env, env.oracle_action)
        successes += info["success"]
    assert successes >= episodes - 1


def test_sampled_tasks_respect_the_geometry() -> None:
    env = MultiReacher(n_targets=4)
    rng = np.random.default_rng(0)
    for _ in range(300):
        targets = np.array(env.sample_task(rng).targets)
        assert (np.linalg.norm(targets, axis=1) <= env.target_scale + 1e-12).all()
        gaps = np.linalg.norm(targets[:, None] - targets[None], axis=2)[np.triu_indices(4, 1)]
        assert gaps.min() >= env.min_separation
    for seed in range(100):  # no reset starts within the threshold of a target
        obs, _ = env.reset(seed=seed)
        assert np.linalg.norm(obs[8:].reshape(-1, 2) - obs[6:8], axis=1).min() > env.distance_threshold


def test_train_and_test_splits_are_disjoint() -> None:
    train, test = MultiReacher(split="train"), MultiReacher(split="test")
    rng = np.random.default_rng(0)
    train_tasks = [train.sample_task(rng) for _ in range(1500)]
    test_tasks = [test.sample_task(rng) for _ in range(400)]
    assert not any(train.is_test_task(t) for t in train_tasks)
    assert all(train.is_test_task(t) for t in test_tasks)
    assert not {train.task_key(t) for t in train_tasks} & {train.task_key(t) for t in test_tasks}
    # The key ignores the order of the bad targets but not which target is good.
    a, b, c = TARGETS
    assert train.task_key(MultiReacherTask((a, b, c), 0)) == train.task_key(MultiReacherTask((a, c, b), 0))
    assert train.task_key(MultiReacherTask((a, b, c), 0)) != train.task_key(MultiReacherTask((a, b, c), 1))
    # About test_fraction of all configurations are held out.
    raw = [MultiReacherTask.from_array(train._draw_targets(rng), int(rng.integers(3))) for _ in range(2000)]
    assert 0.15 < np.mean([train.is_test_task(t) for t in raw]) < 0.25


def test_copied_and_pickled_envs_go_on_where_they_were() -> None:
    env = MultiReacher()
    env.reset(seed=0)
    env.step(np.array([2, 0]))
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    for action in ([2, 2], [0, 1], [1, 0]):
        expected = env.step(np.array(action))
        for other in copies:
            got = other.step(np.array(action))
            assert np.array_equal(got[0], expected[0]) and got[1:4] == expected[1:4]
    assert all(other.task == env.task for other in copies)


def test_tasks_compare_by_value() -> None:
    task = MultiReacherTask.from_array(np.array(TARGETS), np.int64(2))
    assert task == MultiReacherTask(TARGETS, 2) and isinstance(task.targets[0][0], float)
    with pytest.raises(ValueError, match="targets"):
        MultiReacherTask.from_array([[0.0, 0.1, 0.2]], 0)


def test_render() -> None:
    env = MultiReacher(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame is not None and frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    env.step(np.array([2, 0]))
    moved = env.render()
    assert moved is not None and not np.array_equal(moved, frame)
    no_render = MultiReacher()
    no_render.reset(seed=0)
    assert no_render.render() is None


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"n_targets": 1}, "n_targets"),
        ({"horizon": 0}, "horizon"),
        ({"distance_threshold": 0.0}, "distance_threshold"),
        ({"target_scale": 0.5}, "target_scale"),
        ({"min_separation": -0.1}, "min_separation"),
        ({"n_targets": 10, "min_separation": 0.2}, "min_separation"),
        ({"torque_scale": 2.0}, "torque_scale"),
        ({"reset_noise_scale": -1.0}, "reset_noise_scale"),
        ({"test_fraction": 0.0}, "test_fraction"),
        ({"holdout_cell": 0.0}, "holdout_cell"),
        ({"split": "val"}, "split"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_arguments_raise(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        MultiReacher(**kwargs)


@pytest.mark.parametrize(
    "task,match",
    [
        ((TARGETS, 0), "MultiReacherTask"),
        (MultiReacherTask(TARGETS[:2], 0), "3 targets"),
        (MultiReacherTask(((0.0, 0.5), *TARGETS[1:]), 0), "lie in"),
        (MultiReacherTask(TARGETS, 3), "good"),
    ],
)
def test_bad_tasks_raise(task: Any, match: str) -> None:
    env = MultiReacher()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"task": task})


def test_missing_mujoco_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "gymnasium.envs.mujoco.reacher_v5", None)
    with pytest.raises(ImportError, match=r"pip install sb3-memory\[mujoco\]"):
        MultiReacher()
