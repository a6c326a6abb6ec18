"""MetaFetch (thesis §7.5.2): contract, fetch/reset rules on hand-built tasks, beam, oracle, splits, errors."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sb3_memory.envs.base import HEADING_STEPS, grid_ego_motion
from sb3_memory.envs.meta_fetch import (
    FORWARD,
    TURN_LEFT,
    TURN_RIGHT,
    MetaFetch,
    MetaFetchTask,
    oracle_action,
    placement_is_held_out,
    placement_is_open,
)
from sb3_memory.testing import check_env_contract

NORTH, EAST, SOUTH, WEST = 0, 1, 2, 3
FREE, WALL, OBJECT, COLLECTED = 0, 1, 2, 3  # observation channels


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"n_objects": 3},
        {"position_signals": True},
        {"split": "test"},
        {"resample_task": False},
        {"size": 5, "n_objects": 2, "view_length": 4, "view_width": 5, "horizon": 50},
    ],
)
def test_env_contract(kwargs: dict[str, Any]) -> None:
    check_env_contract(lambda **extra: MetaFetch(**kwargs, **extra))


def steps(env: MetaFetch, actions: list[int]) -> list[float]:
    return [env.step(action)[1] for action in actions]


# Objects on the top row: A (1, 2) first, B (1, 3) second, D (1, 4) fourth, C (1, 5) third.
ROW_TASK = MetaFetchTask(((1, 2), (1, 3), (1, 5), (1, 4)))
START_WEST_OF_A = (1, 1, EAST)


def test_right_order_pays_each_object_and_completion_resets() -> None:
    env = MetaFetch()
    env.reset(seed=0, options={"task": MetaFetchTask(((1, 2), (1, 3), (1, 4), (1, 5))), "start": START_WEST_OF_A})
    assert steps(env, [FORWARD] * 4) == [1.0] * 4
    _, _, terminated, truncated, info = env.step(TURN_LEFT)
    assert info == {"objects_fetched": 4, "completions": 1, "success": True, "is_success": True, "sequence_resets": 0}
    assert not terminated and not truncated
    # The agent stays on the last object's cell; every object shows as uncollected again.
    assert (env._row, env._col) == (1, 5)
    obs = env.step(TURN_LEFT)[0]  # facing west along the row: (1, 4), (1, 3), (1, 2) objects, (1, 1) free
    assert obs[OBJECT, :3, 1].tolist() == [1, 1, 1] and obs[COLLECTED].sum() == 0 and obs[FREE, 3, 1] == 1
    # The new pass starts from A again: another object first pays nothing (and has nothing to reset).
    assert steps(env, [FORWARD]) == [0.0]  # (1, 4) is third, A is due
    assert env._progress == 0 and env.step(TURN_LEFT)[4]["sequence_resets"] == 0


def test_wrong_object_resets_and_recollection_pays_nothing() -> None:
    env = MetaFetch()
    env.reset(seed=0, options={"task": ROW_TASK, "start": START_WEST_OF_A})
    assert steps(env, [FORWARD, FORWARD]) == [1.0, 1.0]  # A, B
    obs, reward, *_, info = env.step(FORWARD)  # (1, 4) is fourth, C is due: mistake, A and B reset
    assert reward == 0.0 and info["sequence_resets"] == 1 and env._progress == 0
    obs = env.step(TURN_LEFT)[0]
    obs = env.step(TURN_LEFT)[0]  # facing west from (1, 4): B and A are objects again, not collected
    assert obs[OBJECT, :2, 1].tolist() == [1, 1] and obs[COLLECTED].sum() == 0
    # B is not due (A is), with nothing to reset; then A again, correct but already paid.
    assert steps(env, [FORWARD, FORWARD]) == [0.0, 0.0]
    assert env._progress == 1 and env.step(TURN_LEFT)[4]["sequence_resets"] == 1
    env.step(TURN_LEFT)
    assert steps(env, [FORWARD]) == [0.0]  # B again: correct, already paid
    assert env._progress == 2
    # Around D (1, 4) through row 2 to C (1, 5): C was never paid, so it pays; then D completes.
    env.step(TURN_RIGHT)
    route = [FORWARD, TURN_LEFT, FORWARD, FORWARD, TURN_LEFT, FORWARD]  # (2, 3) -> (2, 5) -> (1, 5)
    assert steps(env, route) == [0.0] * 5 + [1.0]
    env.step(TURN_LEFT)
    _, reward, *_, info = env.step(FORWARD)  # D (1, 4)
    assert reward == 1.0 and info["completions"] == 1 and info["objects_fetched"] == 4 and info["success"]
    # A new pass: rewards are available again, from A.
    assert env._progress == 0 and env._paid == 0
    assert steps(env, [FORWARD]) == [0.0]  # B (1, 3) is not due
    assert steps(env, [FORWARD]) == [1.0]  # A (1, 2)


def test_collected_objects_are_passable_and_shown_collected() -> None:
    env = MetaFetch()
    env.reset(seed=0, options={"task": MetaFetchTask(((1, 2), (5, 5), (6, 6), (7, 7))), "start": START_WEST_OF_A})
    env.step(FORWARD)  # collect A, standing on it
    env.step(FORWARD)  # leave it east
    env.step(TURN_LEFT)
    obs = env.step(TURN_LEFT)[0]  # facing west from (1, 3): A collected at depth 0
    assert obs[COLLECTED, 0, 1] == 1 and obs[OBJECT].sum() == 0
    _, reward, *_, info = env.step(FORWARD)  # back onto the collected A: nothing happens
    assert reward == 0.0 and info["sequence_resets"] == 0 and env._progress == 1


def test_never_terminates_and_truncates_at_the_horizon() -> None:
    env = MetaFetch()
    env.reset(seed=0)
    ends = [env.step(TURN_LEFT)[2:4] for _ in range(300)]
    assert ends[-1] == (False, True) and all(end == (False, False) for end in ends[:-1])


def naive_beam(env: MetaFetch) -> np.ndarray:
    """The beam cell by cell from the env's state, for comparison with the precomputed lookup."""
    obs = np.zeros((4, env.view_length, env.view_width), dtype=np.float32)
    forward, right = HEADING_STEPS[env._heading], HEADING_STEPS[(env._heading + 1) % 4]
    objects = {cell: rank for rank, cell in enumerate(env.task.cells)}
    for depth in range(env.view_length):
        for column in range(env.view_width):
            row, col = np.array([env._row, env._col]) + (depth + 1) * forward + (column - env.view_width // 2) * right
            if not (0 <= row <= env.size + 1 and 0 <= col <= env.size + 1):
                continue  # beyond the border wall: all zeros
            if row in (0, env.size + 1) or col in (0, env.size + 1):
                obs[WALL, depth, column] = 1
            elif (row, col) in objects:
                obs[COLLECTED if objects[(row, col)] < env._progress else OBJECT, depth, column] = 1
            else:
                obs[FREE, depth, column] = 1
    return obs


def test_beam_by_hand() -> None:
    env = MetaFetch()
    obs, _ = env.reset(seed=0, options={"task": MetaFetchTask(((1, 2), (1, 3), (6, 6), (7, 7))), "start": START_WEST_OF_A})
    assert obs.shape == (4, 15, 3) and obs.dtype == np.float32
    # The ray along row 1: A and B, four free cells, the east wall at depth 6, then nothing.
    ray = obs[:, :, 1]
    assert ray[OBJECT, :2].tolist() == [1, 1] and ray[FREE, 2:6].tolist() == [1] * 4 and ray[WALL, 6] == 1
    assert ray[:, 7:].sum() == 0
    # Left of the ray (north): the border row 0, wall through the corner (0, 8), then nothing.
    assert obs[WALL, :7, 0].tolist() == [1] * 7 and obs[:, 7:, 0].sum() == 0
    # Right of the ray (south): row 2 free for six cells, the wall (2, 8), then nothing.
    assert obs[FREE, :6, 2].tolist() == [1] * 6 and obs[WALL, 6, 2] == 1 and obs[:, 7:, 2].sum() == 0


@pytest.mark.parametrize("kwargs", [{}, {"size": 5, "n_objects": 3, "view_length": 4, "view_width": 5}])
def test_beam_matches_a_naive_reading_on_random_play(kwargs: dict[str, Any]) -> None:
    env = MetaFetch(**kwargs)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for t in range(1500):
        np.testing.assert_array_equal(obs, naive_beam(env), err_msg=f"step {t}")
        obs, *_, truncated, _ = env.step(int(rng.integers(3)))
        if truncated:
            obs, _ = env.reset()
    assert np.all(obs.sum(axis=0) <= 1)  # one-hot or nothing


def test_position_signals_follow_the_agent() -> None:
    env = MetaFetch(position_signals=True)
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(300):
        cell, heading = obs["position"].astype(np.int64), int(obs["heading"][0])
        obs, *_ = env.step(int(rng.integers(3)))
        expected = grid_ego_motion(cell, obs["position"].astype(np.int64), heading, int(obs["heading"][0]))
        np.testing.assert_array_equal(obs["ego_motion"], expected)
        assert (env._row, env._col) == tuple(obs["position"].astype(int))


@pytest.mark.parametrize("n_objects", [3, 4])
def test_oracle_never_errs_and_completes_sequences(n_objects: int) -> None:
    env = MetaFetch(n_objects=n_objects)
    env.reset(seed=0)
    for _ in range(40):
        env.reset()
        total, truncated = 0.0, False
        info: dict[str, Any] = {}
        while not truncated:
            _, reward, _, truncated, info = env.step(oracle_action(env))
            total += reward
        assert info["sequence_resets"] == 0 and info["completions"] >= 5 and info["success"]
        assert total == info["objects_fetched"] >= n_objects * info["completions"]


def test_oracle_goes_around_objects_not_due_once_one_is_collected() -> None:
    # A (1, 2), then (1, 4) behind (1, 3), which is due last: crossing it would reset A.
    env = MetaFetch(n_objects=3)
    env.reset(seed=0, options={"task": MetaFetchTask(((1, 2), (1, 4), (1, 3))), "start": START_WEST_OF_A})
    rewards = [env.step(oracle_action(env))[1] for _ in range(12)]
    info = env._info()
    assert rewards[0] == 1.0 and info["sequence_resets"] == 0 and info["objects_fetched"] >= 2


def test_oracle_crosses_objects_not_due_when_nothing_is_collected() -> None:
    # The first object sits behind the second; with nothing collected, walking through costs nothing.
    env = MetaFetch(n_objects=2)
    env.reset(seed=0, options={"task": MetaFetchTask(((1, 3), (1, 2))), "start": START_WEST_OF_A})
    assert [env.step(oracle_action(env))[1] for _ in range(2)] == [0.0, 1.0]


def test_placements_open_and_split_by_hash() -> None:
    assert not placement_is_open(7, ((1, 2), (2, 1), (5, 5), (6, 6)))  # a corner walled in by two objects
    assert not placement_is_open(3, ((1, 2), (2, 1), (2, 2), (3, 3)))  # (1, 1) cut off from the rest
    assert placement_is_open(7, ((1, 2), (1, 3), (1, 5), (1, 4)))
    cells = ((1, 2), (3, 4), (5, 6), (7, 7))
    assert placement_is_held_out(cells, 0.5) == placement_is_held_out(cells[::-1], 0.5)  # the set decides, not the order
    rng = np.random.default_rng(0)
    train, test = MetaFetch(), MetaFetch(split="test")
    train_tasks = [train.sample_task(rng) for _ in range(400)]
    test_tasks = [test.sample_task(rng) for _ in range(400)]
    assert not any(placement_is_held_out(task.cells, 0.1) for task in train_tasks)
    assert all(placement_is_held_out(task.cells, 0.1) for task in test_tasks)
    assert all(placement_is_open(7, task.cells) for task in train_tasks + test_tasks)
    held = [placement_is_held_out((*train_tasks[0].cells[:3], (r, c)), 0.1) for r in range(1, 8) for c in range(1, 8)]
    assert 0 < sum(held) < len(held)  # the hash splits neighbouring placements both ways


def test_orders_are_uniform() -> None:
    env = MetaFetch()
    rng = np.random.default_rng(0)
    firsts = [min(range(4), key=lambda k: env.sample_task(rng).cells[k]) for _ in range(2000)]
    counts = np.bincount(firsts, minlength=4)  # rank of the top-left object
    assert counts.min() > 400


def test_start_spot_is_free_and_random() -> None:
    env = MetaFetch()
    env.reset(seed=0)
    seen = set()
    for _ in range(50):
        env.reset()
        assert (env._row, env._col) not in env.task.cells
        seen.add((env._row, env._col, env._heading))
    assert len(seen) > 30


def test_render() -> None:
    env = MetaFetch(render_mode="rgb_array")
    env.reset(seed=0, options={"task": ROW_TASK, "start": (4, 4, NORTH)})
    frame = env.render()
    assert frame is not None and frame.shape == (9 * 16, 9 * 16, 3) and frame.dtype == np.uint8
    assert tuple(frame[16 + 12, 2 * 16 + 12]) == (140, 80, 30)  # object A at (1, 2)
    assert MetaFetch().render() is None


@pytest.mark.parametrize(
    "kwargs,argument",
    [
        ({"size": 2}, "size"),
        ({"n_objects": 0}, "n_objects"),
        ({"n_objects": 49}, "n_objects"),
        ({"horizon": 0}, "horizon"),
        ({"view_length": 0}, "view_length"),
        ({"view_width": 2}, "view_width"),
        ({"test_fraction": 1.0}, "test_fraction"),
        ({"render_mode": "human"}, "render_mode"),
        ({"split": "valid"}, "split"),
    ],
)
def test_bad_arguments_raise(kwargs: dict[str, Any], argument: str) -> None:
    with pytest.raises(ValueError, match=argument):
        MetaFetch(**kwargs)


@pytest.mark.parametrize(
    "task",
    [
        ((1, 1), (1, 2), (1, 3), (1, 4)),
        MetaFetchTask(((1, 1), (1, 2), (1, 3))),
        MetaFetchTask(((1, 1), (1, 1), (1, 3), (1, 4))),
        MetaFetchTask(((0, 1), (1, 2), (1, 3), (1, 4))),
        MetaFetchTask(((1, 8), (1, 2), (1, 3), (1, 4))),
    ],
)
def test_bad_tasks_raise(task: Any) -> None:
    with pytest.raises(ValueError, match=r"task|cells"):
        MetaFetch().reset(seed=0, options={"task": task})


def test_bad_start_and_action_raise() -> None:
    env = MetaFetch()
    with pytest.raises(ValueError, match="start"):
        env.reset(seed=0, options={"start": (0, 1, 0)})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(3)
