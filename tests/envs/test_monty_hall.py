"""MontyHall: rewards per door, one-step episodes, the task kept across resets, the oracle."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from sb3_memory.envs.monty_hall import NOOP, MontyHall, oracle_action
from sb3_memory.testing import check_env_contract


@pytest.mark.parametrize("kwargs", [{}, {"n_doors": 3}, {"split": "test"}, {"resample_task": False}])
def test_contract(kwargs: dict) -> None:
    check_env_contract(functools.partial(MontyHall, **kwargs))


def test_rewards_per_door_and_one_step_episodes() -> None:
    env = MontyHall(n_doors=4)
    for action, reward in [(NOOP, 0.0), (1, -1.0), (2, -1.0), (3, 0.1), (4, -1.0)]:
        obs, _ = env.reset(seed=0, options={"task": 2})
        assert obs.tolist() == [0.0]
        obs, r, terminated, truncated, info = env.step(action)
        assert (r, terminated, truncated) == (reward, True, False)
        success = action == 3
        assert info == {"success": success, "is_success": success, "goal_entered": action - 1, "goal_reward": reward}
        assert obs in env.observation_space


def test_reward_values_are_options() -> None:
    env = MontyHall(n_doors=3, good_reward=1.0, bad_reward=-0.5, noop_reward=0.2)
    env.reset(seed=0, options={"task": 0})
    assert env.step(1)[1] == 1.0
    env.reset(options={"keep_task": True})
    assert env.step(2)[1] == -0.5
    env.reset(options={"keep_task": True})
    assert env.step(NOOP)[1] == 0.2


def test_good_door_stays_until_resampled() -> None:
    fixed = MontyHall(resample_task=False)
    fixed.reset(seed=3)
    door = fixed.task
    for _ in range(30):
        fixed.reset()
        assert fixed.task == door
        assert fixed.step(1 + door)[1] == pytest.approx(0.1)

    drawn = MontyHall()
    drawn.reset(seed=3)
    first = drawn.task
    drawn.reset(options={"keep_task": True})
    assert drawn.task == first
    tasks = set()
    for _ in range(200):
        drawn.reset()
        tasks.add(drawn.task)
    assert tasks == set(range(10))  # uniform over all doors


def test_test_split_is_the_train_distribution() -> None:
    # No held-out tasks: both splits draw every door.
    rng = np.random.default_rng(0)
    env = MontyHall(n_doors=5, split="test")
    assert {env.sample_task(rng) for _ in range(200)} == set(range(5))


def test_oracle_always_wins_and_random_is_worse() -> None:
    env = MontyHall()
    rng = np.random.default_rng(0)
    oracle_returns, random_returns = [], []
    env.reset(seed=0)
    for _ in range(500):
        env.reset()
        assert env.step(oracle_action(env))[4]["success"]
        env.reset(options={"keep_task": True})
        oracle_returns.append(env.step(oracle_action(env))[1])
        env.reset(options={"keep_task": True})
        random_returns.append(env.step(int(rng.integers(11)))[1])
    assert np.mean(oracle_returns) == pytest.approx(0.1)
    assert np.mean(random_returns) == pytest.approx((0.1 - 9) / 11, abs=0.1)


def test_render_shows_the_opened_door() -> None:
    env = MontyHall(n_doors=3, render_mode="rgb_array")
    env.reset(seed=0, options={"task": 1})
    closed = env.render()
    assert closed is not None and closed.shape == (32, 128, 3) and closed.dtype == np.uint8
    env.step(2)
    opened = env.render()
    assert opened is not None and (opened[16, 2 * 32 + 16] == [230, 190, 30]).all()
    assert MontyHall().render() is None


def test_errors() -> None:
    with pytest.raises(ValueError, match="n_doors"):
        MontyHall(n_doors=1)
    with pytest.raises(ValueError, match="render_mode"):
        MontyHall(render_mode="human")
    with pytest.raises(ValueError, match="split"):
        MontyHall(split="val")
    env = MontyHall(n_doors=3)
    for task in (3, -1, "a", True):
        with pytest.raises(ValueError, match="good door"):
            env.reset(options={"task": task})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(4)
    with pytest.raises(ValueError, match="reset"):
        oracle_action(MontyHall())
