"""IMaze (thesis §7.5.1): contract, rules on hand-built episodes, observation, oracle, errors."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sb3_memory.envs.base import grid_ego_motion
from sb3_memory.envs.imaze import FORWARD, GREEN, NOOP, RED, TURN_LEFT, TURN_RIGHT, IMaze, imaze_walls, oracle_action
from sb3_memory.testing import check_env_contract

NORTH, EAST, SOUTH, WEST = 0, 1, 2, 3


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"size": 15},
        {"position_signals": True},
        {"size": 15, "position_signals": True},
        {"split": "test"},
        {"start_heading": EAST, "resample_task": False},
        {"size": 7, "horizon": 60},
    ],
)
def test_env_contract(kwargs: dict[str, Any]) -> None:
    check_env_contract(lambda **extra: IMaze(**kwargs, **extra))


def play(env: IMaze, actions: list[int]) -> tuple[float, bool, bool, dict[str, Any]]:
    total, terminated, truncated = 0.0, False, False
    info: dict[str, Any] = {}
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated or truncated:
            break
    return total, terminated, truncated, info


# From the start (1, 1) facing east in the 9 x 9 maze: along the top row to the central column,
# down it, then west into the bottom-left corner.
TO_BOTTOM_LEFT_9 = [FORWARD] * 3 + [TURN_RIGHT] + [FORWARD] * 6 + [TURN_RIGHT] + [FORWARD] * 3
TO_BOTTOM_RIGHT_9 = [FORWARD] * 3 + [TURN_RIGHT] + [FORWARD] * 6 + [TURN_LEFT] + [FORWARD] * 3


def test_layout_is_an_i() -> None:
    walls = imaze_walls(9)
    assert (~walls).sum() == 7 + 7 + 5
    assert not walls[1, 1:8].any() and not walls[7, 1:8].any() and not walls[1:8, 4].any()
    assert walls[2:7, [1, 2, 3, 5, 6, 7]].all() and walls[0].all() and walls[:, 8].all()


@pytest.mark.parametrize(
    "task,actions,reward,success", [(GREEN, TO_BOTTOM_LEFT_9, 1.0, True), (RED, TO_BOTTOM_LEFT_9, 0.0, False)]
)
def test_bottom_corners_end_the_episode(task: int, actions: list[int], reward: float, success: bool) -> None:
    env = IMaze(start_heading=EAST)
    env.reset(seed=0, options={"task": task})
    total, terminated, truncated, info = play(env, actions)
    assert terminated and not truncated
    assert total == reward and info["success"] is success and info["goal_reached"]
    assert info["indicator_seen"]  # seen from the start, facing east along the top row


def test_right_corner_is_the_red_goal() -> None:
    env = IMaze(start_heading=EAST)
    env.reset(seed=0, options={"task": RED})
    assert play(env, TO_BOTTOM_RIGHT_9)[0] == 1.0
    env.reset(options={"task": GREEN})
    total, terminated, _, info = play(env, TO_BOTTOM_RIGHT_9)
    assert terminated and total == 0.0 and not info["success"]


def test_walls_noop_and_turns() -> None:
    env = IMaze(start_heading=NORTH, position_signals=True)
    obs, _ = env.reset(seed=0)
    after_wall, reward, terminated, _, _ = env.step(FORWARD)  # a wall north of the start
    assert reward == 0.0 and not terminated
    assert after_wall["position"].tolist() == [1, 1] and after_wall["ego_motion"].tolist() == [0, 0, 0]
    after_noop = env.step(NOOP)[0]
    assert all(np.array_equal(after_noop[key], obs[key]) for key in obs)
    assert env.step(TURN_LEFT)[0]["heading"].tolist() == [WEST]
    assert env.step(TURN_RIGHT)[0]["heading"].tolist() == [NORTH]


def test_horizon_truncates() -> None:
    for size, horizon in ((9, 150), (15, 350)):
        env = IMaze(size=size)
        env.reset(seed=0)
        assert env.horizon == horizon
        ends = [env.step(NOOP)[3] for _ in range(horizon)]
        assert ends[-1] and not any(ends[:-1])
    env = IMaze(horizon=5)
    env.reset(seed=0)
    assert [env.step(NOOP)[3] for _ in range(5)] == [False] * 4 + [True]


def test_timeout_terminates_ends_the_episode_at_the_horizon_without_truncation() -> None:
    """The thesis's horizon ends the episode (no bootstrap): ``terminated``, not ``truncated``, with no reward."""
    env = IMaze(horizon=5, timeout_terminates=True)
    env.reset(seed=0)
    steps = [env.step(NOOP) for _ in range(5)]
    assert [(terminated, truncated) for _, _, terminated, truncated, _ in steps] == [(False, False)] * 4 + [(True, False)]
    assert [reward for _, reward, *_ in steps] == [0.0] * 5 and not steps[-1][4]["success"]


def test_shaping_once_per_central_cell_on_15() -> None:
    env = IMaze(size=15, start_heading=EAST)
    assert env.shaping_reward == 0.01 and IMaze().shaping_reward == 0.0
    env.reset(seed=0, options={"task": GREEN})
    rewards = [env.step(FORWARD)[1] for _ in range(6)]  # (1, 2) .. (1, 7): the last is the junction
    assert rewards == [0.0] * 5 + [0.01]
    env.step(TURN_RIGHT)
    down = [env.step(FORWARD)[1] for _ in range(5)]  # (2, 7) .. (6, 7)
    assert down == [0.01] * 5
    env.step(TURN_LEFT)
    env.step(TURN_LEFT)
    back_up = [env.step(FORWARD)[1] for _ in range(5)]  # revisits: no second reward
    assert back_up == [0.0] * 5
    env.reset(options={"keep_task": True})  # a new episode pays again
    assert [env.step(FORWARD)[1] for _ in range(6)][-1] == 0.01


def test_shaping_total_and_goal_on_15() -> None:
    env = IMaze(size=15, start_heading=EAST)
    env.reset(seed=0, options={"task": RED})
    path = [FORWARD] * 6 + [TURN_RIGHT] + [FORWARD] * 12 + [TURN_LEFT] + [FORWARD] * 6
    total, terminated, _, info = play(env, path)
    assert terminated and info["success"] and total == pytest.approx(1.0 + 13 * 0.01)


def test_observation_row_by_hand() -> None:
    env = IMaze(start_heading=EAST)
    obs, info = env.reset(seed=0, options={"task": GREEN})
    # From (1, 1) facing east: own cell and (1, 2..6) free, the indicator at (1, 7), the wall (1, 8), then nothing.
    expected = np.zeros((3, 9), dtype=np.float32)
    expected[1, 6] = 1.0
    expected[0, 7] = 1.0
    assert obs.shape == (3, 9) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs, expected)
    assert info["indicator_seen"]
    red = env.reset(options={"task": RED})[0]
    assert red[2, 6] == 1.0 and red[1].sum() == 0.0
    # Facing south from the start: the wall right below, everything behind it occluded.
    south = env.step(TURN_RIGHT)[0]
    expected = np.zeros((3, 9), dtype=np.float32)
    expected[0, 1] = 1.0
    np.testing.assert_array_equal(south, expected)
    # From the junction (1, 4) facing south: the column (1..7, 4) free, the border wall at distance 7.
    env.step(TURN_LEFT)
    for _ in range(3):
        env.step(FORWARD)
    down = env.step(TURN_RIGHT)[0]
    expected = np.zeros((3, 9), dtype=np.float32)
    expected[0, 7] = 1.0
    np.testing.assert_array_equal(down, expected)
    # Standing on the indicator facing west: it is at distance 0, the west wall at distance 7.
    env.step(TURN_LEFT)
    for _ in range(3):
        env.step(FORWARD)
    env.step(TURN_LEFT)
    on_indicator = env.step(TURN_LEFT)[0]
    assert on_indicator[2, 0] == 1.0 and on_indicator[0].tolist() == [0] * 7 + [1, 0]


def test_indicator_unseen_when_facing_away() -> None:
    env = IMaze(start_heading=WEST)
    _, info = env.reset(seed=0)
    assert not info["indicator_seen"]
    assert not env.step(TURN_RIGHT)[4]["indicator_seen"]  # north: a wall
    assert env.step(TURN_RIGHT)[4]["indicator_seen"]  # east: down the top row


def test_position_signals_follow_the_agent() -> None:
    env = IMaze(position_signals=True)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(300):
        cell, heading = obs["position"].copy(), int(obs["heading"][0])
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        expected = grid_ego_motion(cell.astype(np.int64), obs["position"].astype(np.int64), heading, int(obs["heading"][0]))
        np.testing.assert_array_equal(obs["ego_motion"], expected)
        assert obs["observation"].shape == (3, 9)
        if terminated or truncated:
            obs, _ = env.reset()


@pytest.mark.parametrize("size,expected_return", [(9, 1.0), (15, 1.13)])
def test_oracle_always_picks_the_right_goal(size: int, expected_return: float) -> None:
    env = IMaze(size=size)
    env.reset(seed=0)
    for _ in range(100):
        env.reset()
        total, terminated = 0.0, False
        info: dict[str, Any] = {}
        while not terminated:
            _, reward, terminated, truncated, info = env.step(oracle_action(env))
            total += reward
            assert not truncated
        assert info["success"] and total == pytest.approx(expected_return)


def test_test_split_is_the_same_two_tasks() -> None:
    env = IMaze(split="test")
    env.reset(seed=0)
    drawn = {env.sample_task(np.random.default_rng(seed)) for seed in range(50)}
    assert drawn == {GREEN, RED}


def test_render() -> None:
    env = IMaze(size=15, render_mode="rgb_array")
    env.reset(seed=0, options={"task": RED})
    frame = env.render()
    assert frame is not None and frame.shape == (15 * 16, 15 * 16, 3) and frame.dtype == np.uint8
    assert tuple(frame[16 + 8, 13 * 16 + 8]) == (220, 40, 40)  # the red indicator at (1, 13)
    assert IMaze().render() is None


@pytest.mark.parametrize(
    "kwargs,argument",
    [
        ({"size": 8}, "size"),
        ({"size": 3}, "size"),
        ({"size": 11}, "horizon"),
        ({"horizon": 0}, "horizon"),
        ({"shaping_reward": -0.1}, "shaping_reward"),
        ({"start_heading": 4}, "start_heading"),
        ({"render_mode": "human"}, "render_mode"),
        ({"split": "valid"}, "split"),
    ],
)
def test_bad_arguments_raise(kwargs: dict[str, Any], argument: str) -> None:
    with pytest.raises(ValueError, match=argument):
        IMaze(**kwargs)


@pytest.mark.parametrize("task", [2, -1, "red", True, None])
def test_bad_tasks_raise(task: Any) -> None:
    env = IMaze()
    with pytest.raises(ValueError, match="indicator"):
        env.reset(seed=0, options={"task": task})


def test_bad_action_raises() -> None:
    env = IMaze()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(4)
