"""LocalizationMaze: depths, the exact filter, the held-out split, the episode's answer, the contract."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_memory.envs.base import HEADING_STEPS
from sb3_memory.envs.localization_maze import (
    FORWARD,
    THESIS_EPISODE_LENGTHS,
    TURN_LEFT,
    TURN_RIGHT,
    LocalizationMaze,
    correct_belief,
    held_out_maps,
    pose_depths,
    predict_belief,
    uniform_belief,
)
from sb3_memory.envs.maze import maze_key
from sb3_memory.testing import check_env_contract

# A hand-made map (1 free): a corridor with a dead end and a side branch; not a perfect maze.
HAND_MADE = np.array(
    [
        [0, 0, 0, 0, 0, 0, 0],
        [0, 1, 1, 1, 1, 1, 0],
        [0, 1, 0, 0, 0, 1, 0],
        [0, 1, 1, 1, 0, 1, 0],
        [0, 0, 0, 1, 0, 1, 0],
        [0, 1, 1, 1, 0, 1, 0],
        [0, 0, 0, 0, 0, 0, 0],
    ],
    dtype=bool,
)


def ray_depth(free: np.ndarray, heading: int, row: int, col: int) -> int:
    """Free cells in front, walked one cell at a time (the reference of the vectorised depths)."""
    d_row, d_col = HEADING_STEPS[heading]
    depth = 0
    while 0 <= row + d_row < free.shape[0] and 0 <= col + d_col < free.shape[1] and free[row + d_row, col + d_col]:
        row, col, depth = row + d_row, col + d_col, depth + 1
    return depth


@pytest.mark.parametrize("free", [HAND_MADE, np.ones((4, 6), dtype=bool), held_out_maps(15)[3].astype(bool)])
def test_pose_depths_equal_a_ray_walked_cell_by_cell(free: np.ndarray) -> None:
    # The ones map has no border: the edge of the map must stop a ray like a wall.
    depths = pose_depths(free)
    expected = np.zeros_like(depths)
    for heading, row, col in np.ndindex(*depths.shape):
        if free[row, col]:
            expected[heading, row, col] = ray_depth(free, heading, row, col)
    np.testing.assert_array_equal(depths, expected)
    batched = pose_depths(np.stack([free, free]))
    np.testing.assert_array_equal(batched, np.stack([expected, expected]))


def test_forward_moves_mass_where_free_and_keeps_it_at_a_wall() -> None:
    belief = np.zeros((4, 7, 7))
    belief[0, 3, 1] = 0.5  # facing north with a free cell ahead: moves to (2, 1)
    belief[1, 5, 3] = 0.25  # facing east into a wall: a collision keeps it in place
    belief[2, 1, 5] = 0.25  # facing south along the right corridor
    predicted = predict_belief(belief, HAND_MADE, FORWARD)
    assert predicted[0, 2, 1] == 0.5 and predicted[1, 5, 3] == 0.25 and predicted[2, 2, 5] == 0.25
    assert predicted.sum() == pytest.approx(1.0)


def test_turns_rotate_the_orientation_channels_and_undo_each_other() -> None:
    rng = np.random.default_rng(0)
    belief = rng.random((4, 7, 7)) * HAND_MADE
    left = predict_belief(belief, HAND_MADE, TURN_LEFT)
    np.testing.assert_array_equal(left[3], belief[0])  # north turned left faces west
    np.testing.assert_array_equal(predict_belief(left, HAND_MADE, TURN_RIGHT), belief)


def test_filter_conserves_mass_and_never_loses_the_true_pose() -> None:
    env = LocalizationMaze(15, episode_length=60)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(60):
        _, reward, *_, info = env.step(int(rng.integers(3)))
        belief = env._belief
        assert belief.sum() == pytest.approx(1.0) and (belief[~np.broadcast_to(env._free, belief.shape)] == 0).all()
        assert reward == info["belief_at_pose"] > 1e-3  # the one-hot depth model is exact


def test_correction_keeps_only_poses_with_the_observed_depth() -> None:
    depths = pose_depths(HAND_MADE)
    posterior = correct_belief(uniform_belief(HAND_MADE), depths, 4)
    np.testing.assert_array_equal(np.argwhere(posterior > 1e-3), np.argwhere(depths == 4))
    assert len(np.argwhere(depths == 4)) == 4  # both ends of the top row and of the right column
    assert posterior.sum() == pytest.approx(1.0)


def test_test_split_is_fixed_distinct_and_never_drawn_for_training() -> None:
    assert len(held_out_maps(7)) == 64 and len(held_out_maps(15)) == 1000
    keys = {maze_key(layout == 0) for layout in held_out_maps(7)}
    assert len(keys) == 64
    # 7 x 7 has only 192 layouts: a third of them held out, so 200 training draws would hit many.
    train = LocalizationMaze(7)
    train.reset(seed=0)
    assert not any(maze_key(train.sample_task(train.np_random) == 0) in keys for _ in range(200))
    test = LocalizationMaze(7, split="test")
    test.reset(seed=0)
    assert all(maze_key(test.sample_task(test.np_random) == 0) in keys for _ in range(20))


def test_mazes_are_never_symmetric_under_a_rotation() -> None:
    env = LocalizationMaze(7)
    env.reset(seed=1)
    for _ in range(100):
        layout = env.sample_task(env.np_random)
        assert not any(np.array_equal(np.rot90(layout, k), layout) for k in (1, 2, 3))


@pytest.mark.parametrize("size", sorted(THESIS_EPISODE_LENGTHS))
def test_episode_lasts_table_3_9_and_answers_at_its_last_step(size: int) -> None:
    env = LocalizationMaze(size)
    obs, info = env.reset(seed=size)
    assert obs["map"].shape == (size, size) and obs["depth"].shape == (size,) and obs["depth"].sum() == 1
    assert info["is_success"] is False and "accuracy" not in info
    for t in range(1, env.episode_length + 1):
        obs, _, terminated, truncated, info = env.step(t % 3)
        assert obs["last_action"].argmax() == t % 3 and not truncated
        assert terminated == (t == env.episode_length) and ("accuracy" in info) == terminated
    assert env.episode_length == THESIS_EPISODE_LENGTHS[size][0]
    guess = np.unravel_index(np.argmax(env._belief), env._belief.shape)
    assert info["success"] == info["is_success"] == (tuple(guess) == tuple(info["pose"]))


def test_a_known_pose_is_found_by_the_filter_of_a_long_episode() -> None:
    # A random walk of 60 steps in a 7 x 7 maze localizes almost always: the answer is not chance.
    env = LocalizationMaze(7, episode_length=60)
    rng = np.random.default_rng(0)
    accuracy = []
    for seed in range(20):
        env.reset(seed=seed)
        done = False
        while not done:
            *_, done, _, info = env.step(int(rng.integers(3)))
        accuracy.append(info["accuracy"])
    assert np.mean(accuracy) > 0.7


def test_bad_options_say_what_to_change() -> None:
    with pytest.raises(ValueError, match="odd integer >= 7"):
        LocalizationMaze(8)
    with pytest.raises(ValueError, match="episode_length must be given"):
        LocalizationMaze(9)
    with pytest.raises(ValueError, match="map design of shape"):
        LocalizationMaze(7).set_task(np.ones((5, 5)))
    env = LocalizationMaze(7)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be"):
        env.step(3)


def test_env_keeps_the_contract() -> None:
    check_env_contract(lambda **kwargs: LocalizationMaze(7, **kwargs), n_steps=100)
