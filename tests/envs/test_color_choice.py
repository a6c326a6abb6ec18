"""ColorChoice: hidden goal rewards, absorbing goals, turning, the local view, splits, the oracle."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from sb3_memory.envs.color_choice import (
    FORWARD,
    GOAL_COLOURS,
    LEFT,
    RIGHT,
    WALL_COLOUR,
    ColorChoice,
    ColorChoiceTask,
    oracle_action,
    placement_in_test_split,
    placement_is_open,
)
from sb3_memory.testing import check_env_contract

NORTH, EAST, SOUTH, WEST = range(4)
TASK = ColorChoiceTask(goals=((0, 3), (6, 6), (3, 0)), good=1)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"position_signals": True},
        {"split": "test"},
        {"n_goals": 5, "room_size": 9, "view_depth": 3, "view_width": 7, "max_steps": 30},
        {"resample_task": False, "position_signals": True},
    ],
)
def test_contract(kwargs: dict) -> None:
    check_env_contract(functools.partial(ColorChoice, **kwargs))


def test_good_and_bad_goals_end_the_episode() -> None:
    env = ColorChoice()
    # Two cells north of the good goal (6, 6), facing south: the second step forward enters it.
    env.reset(seed=0, options={"task": TASK, "start": (4, 6, SOUTH)})
    _, reward, terminated, truncated, info = env.step(FORWARD)
    assert (reward, terminated, truncated) == (0.0, False, False)
    assert info == {"success": False, "is_success": False, "goal_entered": -1, "goal_reward": 0.0}
    _, reward, terminated, truncated, info = env.step(FORWARD)
    assert (reward, terminated, truncated) == (1.0, True, False)
    assert info == {"success": True, "is_success": True, "goal_entered": 1, "goal_reward": 1.0}

    env.reset(options={"keep_task": True, "start": (0, 4, WEST)})
    _, reward, terminated, _, info = env.step(FORWARD)
    assert (reward, terminated) == (-1.0, True)
    assert info == {"success": False, "is_success": False, "goal_entered": 0, "goal_reward": -1.0}


def test_turning_and_walls() -> None:
    env = ColorChoice()
    env.reset(seed=0, options={"task": TASK, "start": (0, 0, NORTH)})
    env.step(FORWARD)  # into the wall: no move
    assert (env._row, env._col, env._heading) == (0, 0, NORTH)
    env.step(LEFT)
    assert env._heading == WEST
    env.step(RIGHT)
    env.step(RIGHT)
    assert env._heading == EAST
    env.step(FORWARD)
    assert (env._row, env._col) == (0, 1)
    env.step(RIGHT)
    env.step(FORWARD)
    assert (env._row, env._col, env._heading) == (1, 1, SOUTH)


def test_horizon_truncates() -> None:
    env = ColorChoice(max_steps=7)
    env.reset(seed=0, options={"task": TASK, "start": (3, 3, NORTH)})
    ends = [env.step(LEFT)[2:4] for _ in range(7)]
    assert ends == [(False, False)] * 6 + [(False, True)]


def test_view_is_the_rectangle_in_front() -> None:
    env = ColorChoice(view_depth=3, view_width=3)
    # At (3, 2) facing west: goal 2 at (3, 0) is two cells straight ahead, the wall three cells ahead.
    obs, _ = env.reset(seed=0, options={"task": TASK, "start": (3, 2, WEST)})
    assert obs.shape == (3, 3, 3) and obs.dtype == np.float32
    assert (obs[0] == WALL_COLOUR).all()  # row 0: the farthest row, past the west wall
    assert (obs[1, 1] == GOAL_COLOURS[2]).all()
    assert (obs[2] == 0).all() and (obs[1, [0, 2]] == 0).all()  # floor elsewhere
    # Facing north at (1, 2): goal 0 at (0, 3) is one ahead and one to the right; the wall beyond.
    obs, _ = env.reset(options={"keep_task": True, "start": (1, 2, NORTH)})
    assert (obs[2, 2] == GOAL_COLOURS[0]).all()
    assert (obs[:2] == WALL_COLOUR).all()


def test_position_signals() -> None:
    env = ColorChoice(position_signals=True)
    obs, _ = env.reset(seed=0, options={"task": TASK, "start": (3, 3, EAST)})
    assert obs["position"].tolist() == [3, 3] and obs["heading"].tolist() == [EAST]
    assert obs["ego_motion"].tolist() == [0, 0, 0]
    obs = env.step(FORWARD)[0]
    assert obs["position"].tolist() == [3, 4] and obs["ego_motion"].tolist() == [1, 0, 0]
    obs = env.step(LEFT)[0]
    assert obs["heading"].tolist() == [NORTH] and obs["ego_motion"].tolist() == [0, 0, -1]
    assert obs["observation"].shape == (5, 5, 3)


def test_oracle_always_reaches_the_good_goal() -> None:
    for split in ("train", "test"):
        env = ColorChoice(split=split)
        env.reset(seed=1)
        for _ in range(100):
            env.reset()
            while True:
                _, reward, terminated, truncated, info = env.step(oracle_action(env))
                if terminated or truncated:
                    break
            assert terminated and info["success"] and reward == 1.0


def test_random_policy_score() -> None:
    env = ColorChoice()
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    returns = []
    for _ in range(1000):
        env.reset()
        total = 0.0
        while True:
            _, reward, terminated, truncated, _ = env.step(int(rng.integers(3)))
            total += reward
            if terminated or truncated:
                break
        returns.append(total)
    assert np.mean(returns) == pytest.approx(-0.155, abs=0.1)


def test_tasks_are_open_and_splits_disjoint() -> None:
    rng = np.random.default_rng(0)
    for split in ("train", "test"):
        env = ColorChoice(split=split)
        goods = set()
        for _ in range(300):
            task = env.sample_task(rng)
            env.validate_task(task)
            assert placement_is_open(task.goals, 7)
            assert placement_in_test_split(task.goals, 7, 0.2) == (split == "test")
            goods.add(task.good)
        assert goods == {0, 1, 2}
    # A colour swap keeps a held-out placement held out: the split looks at the set of cells.
    assert placement_in_test_split(((1, 1), (2, 2)), 7, 0.5) == placement_in_test_split(((2, 2), (1, 1)), 7, 0.5)
    # A corner walled in by two goals is not open.
    assert not placement_is_open(((0, 1), (1, 0), (5, 5)), 7)


def test_render() -> None:
    env = ColorChoice(render_mode="rgb_array")
    env.reset(seed=0, options={"task": TASK, "start": (3, 3, NORTH)})
    frame = env.render()
    assert frame is not None and frame.shape == (144, 144, 3) and frame.dtype == np.uint8
    assert (frame[1 * 16 + 1, 4 * 16 + 1] == 255 * GOAL_COLOURS[0]).all()  # goal 0 at room cell (0, 3)
    assert ColorChoice().render() is None


def test_errors() -> None:
    cases: list[tuple[dict[str, Any], str]] = [
        ({"n_goals": 1}, "n_goals"),
        ({"n_goals": 9}, "n_goals"),
        ({"room_size": 2}, "room_size"),
        ({"view_width": 4}, "view_width"),
        ({"view_depth": 0}, "view_depth"),
        ({"max_steps": 0}, "max_steps"),
        ({"test_fraction": 1.0}, "test_fraction"),
        ({"render_mode": "human"}, "render_mode"),
    ]
    for kwargs, name in cases:
        with pytest.raises(ValueError, match=name):
            ColorChoice(**kwargs)
    env = ColorChoice()
    for task in [
        ((0, 0), (1, 1), (2, 2)),
        ColorChoiceTask(goals=((0, 0), (1, 1)), good=0),
        ColorChoiceTask(goals=((0, 0), (0, 0), (2, 2)), good=0),
        ColorChoiceTask(goals=((0, 0), (1, 7), (2, 2)), good=0),
        ColorChoiceTask(goals=((0, 0), (1, 1), (2, 2)), good=3),
    ]:
        with pytest.raises(ValueError):
            env.reset(options={"task": task})
    with pytest.raises(ValueError, match="start"):
        env.reset(seed=0, options={"task": TASK, "start": (0, 3, NORTH)})  # a goal cell
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(3)
