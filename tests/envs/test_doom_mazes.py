"""The Doom maze tasks (Indicator, Repeating, Minotaur) and their ray caster."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sb3_memory.envs.doom_mazes import (
    FORWARD,
    GREEN,
    PALETTE,
    RED,
    TORCH,
    TURN_LEFT,
    TURN_RIGHT,
    DoomMaze,
    DoomMazeTask,
    IndicatorMaze,
    MinotaurMaze,
    RepeatingMaze,
    oracle_action,
)
from sb3_memory.envs.maze import held_out_mazes, maze_key
from sb3_memory.envs.raycast import cast_rays, first_person_views, ray_angles
from sb3_memory.testing import check_env_contract

ENVS = (IndicatorMaze, RepeatingMaze, MinotaurMaze)
OPTION_SETS: list[dict[str, Any]] = [
    {},
    {"position_signals": True},
    {"split": "test", "maze_sizes": (4, 6)},
    {"maze_sizes": (3,), "n_rays": 7, "fov": 60.0, "horizon": 40, "resample_task": False},
]

# A hand-made 3x3-cell maze: top, middle and bottom corridors joined by the centre column. Tasks
# start in the centre cell (3, 3) facing east; the torch is the wall at (3, 6).
HAND_ROWS = (
    "#######",  # 0
    "#.....#",  # 1
    "###.###",  # 2
    "#.....#",  # 3
    "###.###",  # 4
    "#.....#",  # 5
    "#######",  # 6
)
HAND_WALLS = np.array([[char == "#" for char in row] for row in HAND_ROWS])
HAND_WALLS.setflags(write=False)


def hand_task(torch_color: int = GREEN, red: tuple[int, int] = (3, 1), green: tuple[int, int] = (5, 5)) -> DoomMazeTask:
    return DoomMazeTask(HAND_WALLS, start=(3, 3), heading=1, torch=(3, 6), torch_color=torch_color, red=red, green=green)


def play(env: DoomMaze, actions: list[int]) -> list[tuple[Any, float, bool, bool, dict[str, Any]]]:
    return [env.step(action) for action in actions]


# Action sequences from the hand task's start (centre, facing east).
TO_RED = [TURN_RIGHT, TURN_RIGHT, FORWARD, FORWARD]  # west along the middle corridor to (3, 1)
TO_GREEN = [TURN_RIGHT, FORWARD, FORWARD, TURN_LEFT, FORWARD, FORWARD]  # south, then east to (5, 5)


@pytest.mark.parametrize("options", OPTION_SETS, ids=lambda o: ",".join(o) or "defaults")
@pytest.mark.parametrize("env_class", ENVS, ids=lambda c: c.__name__)
def test_env_contract(env_class: type[DoomMaze], options: dict[str, Any]) -> None:
    check_env_contract(lambda **kw: env_class(**options, **kw))


# ----------------------------------------------------------------- ray caster


def test_cast_rays_known_distances() -> None:
    grid = np.ones((3, 6), dtype=np.int64)
    grid[1, 1:5] = 0
    grid[1, 5] = 2
    origins = np.full((4, 2), 1.5)
    diagonal = np.sqrt(0.5)
    directions = np.array([[0.0, 1.0], [0.0, -1.0], [-1.0, 0.0], [diagonal, diagonal]])
    material, distance, side = cast_rays(grid, origins, directions)
    np.testing.assert_array_equal(material, [2, 1, 1, 1])
    np.testing.assert_allclose(distance, [3.5, 0.5, 0.5, 0.5 / diagonal])
    np.testing.assert_array_equal(side, [1, 1, 0, 0])  # east/west faces across columns, north/south across rows


def test_cast_rays_sees_out_of_its_own_block_and_needs_a_border() -> None:
    grid = np.ones((3, 4), dtype=np.int64)
    grid[1, 1:3] = 0
    grid[1, 1] = 5  # the camera stands inside a solid (see-through from within) block
    material, distance, _ = cast_rays(grid, np.array([[1.5, 1.5]]), np.array([[0.0, 1.0]]))
    assert material[0] == 1 and distance[0] == pytest.approx(1.5)
    open_grid = np.zeros((3, 3), dtype=np.int64)
    with pytest.raises(ValueError, match="left the grid"):
        cast_rays(open_grid, np.array([[1.5, 1.5]]), np.array([[0.0, 1.0]]))


def test_first_person_depth_is_perpendicular() -> None:
    grid = HAND_WALLS.astype(np.int64)
    angles = ray_angles(3, 60.0)
    np.testing.assert_allclose(angles, np.deg2rad([-20.0, 0.0, 20.0]))
    material, side, depth = first_person_views(grid, np.array([[3, 3]]), angles)
    # Facing east (heading 1) from the centre: the centre ray runs down the corridor to the wall at
    # column 6; the side rays hit the corridor's walls 0.5 to the side.
    np.testing.assert_allclose(depth[0, 1], [0.5 / np.tan(np.deg2rad(20.0)), 2.5, 0.5 / np.tan(np.deg2rad(20.0))])
    np.testing.assert_array_equal(side[0, 1], [0, 1, 0])
    # Facing north: straight up the passage (2, 3) to the top corridor's north wall at row 0.
    assert depth[0, 0, 1] == pytest.approx(2.5)
    assert (material == 1).all()


def test_observation_of_the_hand_maze() -> None:
    env = IndicatorMaze(maze_sizes=(3,), n_rays=3, fov=60.0)
    obs, _ = env.reset(seed=0, options={"task": hand_task(torch_color=GREEN)})
    scale = np.sqrt(2.0) * 5  # the longest depth in a 3x3-cell maze
    np.testing.assert_allclose(obs[1], [*PALETTE[GREEN, TORCH, 1], 2.5 / scale], rtol=1e-6)
    np.testing.assert_allclose(obs[0, 3], 0.5 / np.tan(np.deg2rad(20.0)) / scale, rtol=1e-6)
    np.testing.assert_allclose(obs[0, :3], PALETTE[GREEN, 1, 0])  # a grey wall, the row-face shade
    obs, *_ = env.step(TURN_RIGHT)  # facing south: down the passage (4, 3) to the bottom corridor's wall
    np.testing.assert_allclose(obs[1, 3], 2.5 / scale, rtol=1e-6)


# ----------------------------------------------------------------- rules


def test_indicator_rewards_and_ends_at_a_tower() -> None:
    env = IndicatorMaze(maze_sizes=(3,))
    env.reset(seed=0, options={"task": hand_task(torch_color=GREEN)})
    steps = play(env, TO_RED)
    assert [s[1] for s in steps] == [0.0, 0.0, 0.0, -1.0]
    assert [s[2] for s in steps] == [False, False, False, True]
    info = steps[-1][4]
    assert info["wrong_goal"] and not info["correct_goal"] and not info["success"]
    env.reset(options={"task": hand_task(torch_color=RED)})
    _, reward, terminated, truncated, info = play(env, TO_RED)[-1]
    assert (reward, terminated, truncated) == (1.0, True, False)
    assert info["correct_goal"] and info["success"] and not info["wrong_goal"]
    assert info["maze_size"] == 3
    assert info["visited_fraction"] == pytest.approx(2 / 9)  # the start cell and the red tower's cell


def test_indicator_truncates_at_the_horizon() -> None:
    env = IndicatorMaze(maze_sizes=(3,), horizon=5)
    env.reset(seed=0, options={"task": hand_task()})
    steps = play(env, [TURN_LEFT] * 5)
    assert [s[3] for s in steps] == [False] * 4 + [True]
    assert not any(s[2] for s in steps)
    default = IndicatorMaze(maze_sizes=(3,))
    default.reset(seed=0, options={"task": hand_task()})
    assert default.horizon == 10 * 9


def test_repeating_teleports_counts_visits_and_switches_the_torch_to_red() -> None:
    env = RepeatingMaze(maze_sizes=(3,), n_rays=3, fov=60.0, position_signals=True)
    obs, info = env.reset(seed=0, options={"task": hand_task(torch_color=GREEN)})
    assert env.horizon == 20 * 9 and info["goal_visits"] == 0
    start_view = obs["observation"]
    np.testing.assert_allclose(start_view[1, :3], PALETTE[GREEN, TORCH, 1])
    obs, reward, terminated, truncated, info = play(env, TO_RED)[-1]  # the wrong tower
    assert (reward, terminated, truncated) == (-1.0, False, False)
    assert info["wrong_visits"] == 1 and info["goal_visits"] == 0 and not info["success"]
    assert env.agent_block == (3, 3) and env.agent_heading == 1  # back at the start pose
    np.testing.assert_array_equal(obs["position"], [3, 3])
    np.testing.assert_array_equal(obs["ego_motion"], [0, 0, 0])  # a teleport reads like a reset
    np.testing.assert_allclose(obs["observation"][1, :3], PALETTE[RED, TORCH, 1])  # the torch now shows red
    np.testing.assert_allclose(obs["observation"][:, 3], start_view[:, 3])
    for visit in (1, 2):
        _, reward, terminated, _, info = play(env, TO_GREEN)[-1]
        assert (reward, terminated) == (1.0, False)
        assert info["goal_visits"] == visit and info["success"]
    # The torch stays red for the rest of the episode, and the next episode shows the true colour again.
    obs, *_ = env.step(TURN_LEFT)
    obs, *_ = env.step(TURN_RIGHT)
    np.testing.assert_allclose(obs["observation"][1, :3], PALETTE[RED, TORCH, 1])
    obs, _ = env.reset(options={"keep_task": True})
    np.testing.assert_allclose(obs["observation"][1, :3], PALETTE[GREEN, TORCH, 1])


def test_repeating_runs_to_the_horizon() -> None:
    env = RepeatingMaze(maze_sizes=(3,), horizon=13)
    env.reset(seed=0, options={"task": hand_task(torch_color=RED)})
    steps = play(env, TO_RED * 3 + [TURN_LEFT])
    assert sum(s[1] for s in steps) == 3.0
    assert not any(s[2] for s in steps) and [s[3] for s in steps] == [False] * 12 + [True]
    assert steps[-1][4]["goal_visits"] == 3


def test_minotaur_bonus_only_after_red_and_ends_back_at_green() -> None:
    env = MinotaurMaze(maze_sizes=(3,))
    env.reset(seed=0, options={"task": hand_task(red=(3, 1), green=(1, 3))})
    to_green_first = [TURN_LEFT, FORWARD, FORWARD]  # north into the green tower before the red one
    steps = play(env, to_green_first)
    assert sum(s[1] for s in steps) == 0.0 and not steps[-1][2]
    back_and_west = [TURN_RIGHT, TURN_RIGHT, FORWARD, FORWARD, TURN_RIGHT, FORWARD, FORWARD]
    steps = play(env, back_and_west)
    assert steps[-1][1] == 0.5 and not steps[-1][2]
    assert steps[-1][4]["reached_red"] and not steps[-1][4]["returned"]
    steps = play(env, [TURN_RIGHT, TURN_RIGHT, FORWARD, TURN_RIGHT, TURN_RIGHT, FORWARD])  # out and back in: no new bonus
    assert sum(s[1] for s in steps) == 0.0
    home = [TURN_RIGHT, TURN_RIGHT, FORWARD, FORWARD, TURN_LEFT, FORWARD, FORWARD]
    *_, (_, reward, terminated, _, info) = play(env, home)
    assert (reward, terminated) == (1.0, True)
    assert info["returned"] and info["success"] and info["reached_red"]


def test_position_signals_follow_the_agent() -> None:
    env = IndicatorMaze(maze_sizes=(3,), position_signals=True)
    obs, _ = env.reset(seed=0, options={"task": hand_task()})
    np.testing.assert_array_equal(obs["position"], [3, 3])
    np.testing.assert_array_equal(obs["heading"], [1])
    obs, *_ = env.step(FORWARD)
    np.testing.assert_array_equal(obs["position"], [3, 4])
    np.testing.assert_array_equal(obs["ego_motion"], [1, 0, 0])
    obs, *_ = env.step(TURN_LEFT)
    np.testing.assert_array_equal(obs["heading"], [0])
    np.testing.assert_array_equal(obs["ego_motion"], [0, 0, -1])
    obs, *_ = env.step(FORWARD)  # into the wall (2, 4): no motion
    np.testing.assert_array_equal(obs["position"], [3, 4])
    np.testing.assert_array_equal(obs["ego_motion"], [0, 0, 0])
    assert env.observation_space.contains(obs)


# ----------------------------------------------------------------- tasks and splits


@pytest.mark.parametrize("env_class", ENVS, ids=lambda c: c.__name__)
def test_sampled_tasks_show_the_torch_at_the_start(env_class: type[DoomMaze]) -> None:
    env = env_class()
    for episode in range(40):
        obs, info = env.reset(seed=episode)
        task = env.task
        n = info["maze_size"]
        assert n in env.maze_sizes and task.start == (2 * (n // 2) + 1,) * 2
        torch = PALETTE[task.torch_color, TORCH]
        assert np.isclose(obs[:, None, :3], torch[None]).all(axis=2).any(), "the torch is not in view at the start"
        if env_class is MinotaurMaze:
            (row, col), (green_row, green_col) = task.start, task.green
            assert abs(row - green_row) + abs(col - green_col) == 2
            assert not task.walls[(row + green_row) // 2, (col + green_col) // 2]  # an open passage between them


def test_tasks_compare_by_value_and_accept_lists_and_arrays() -> None:
    task = hand_task()
    same = DoomMazeTask(HAND_WALLS.copy(), [3, 3], np.int64(1), np.array([3, 6]), GREEN, [3, 1], (5, 5))  # type: ignore[arg-type]
    assert same == task and hash(same) == hash(task) and same != hand_task(torch_color=RED)
    env = IndicatorMaze(maze_sizes=(3,))
    env.reset(seed=0, options={"task": same})
    assert play(env, TO_RED)[-1][1] == -1.0  # the red tower sits at (3, 1), not on rows 3 and 1


def test_train_and_test_mazes_never_overlap() -> None:
    sizes = (3, 4)
    train = IndicatorMaze(maze_sizes=sizes)
    test = IndicatorMaze(maze_sizes=sizes, split="test")
    held_out = {maze_key(walls) for n in sizes for walls in held_out_mazes(n, n, 10)}
    rng = np.random.default_rng(0)
    train_keys = {maze_key(train.sample_task(rng).walls) for _ in range(2000)}
    test_keys = {maze_key(test.sample_task(rng).walls) for _ in range(300)}
    assert not train_keys & held_out
    assert test_keys == held_out  # all 10 test mazes of each size, and nothing else


@pytest.mark.parametrize("split", ["train", "test"])
def test_indicator_oracle_always_picks_the_right_tower(split: str) -> None:
    env = IndicatorMaze(split=split)
    for seed in range(300):
        env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            _, reward, terminated, truncated, info = env.step(oracle_action(env))
        assert terminated and reward == 1.0 and info["correct_goal"], f"seed {seed}"


def test_minotaur_oracle_always_scores_one_and_a_half() -> None:
    env = MinotaurMaze()
    for seed in range(300):
        env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, info = env.step(oracle_action(env))
            total, done = total + reward, terminated or truncated
        assert total == 1.5 and info["returned"], f"seed {seed}"


def test_repeating_oracle_repeats_the_shortest_trip() -> None:
    env = RepeatingMaze()
    for seed in range(20):
        env.reset(seed=seed)
        t, trip, done = 0, 0, False  # every trip starts from the start pose, so all cost as much as the first
        while not done:
            _, reward, terminated, truncated, info = env.step(oracle_action(env))
            t += 1
            trip = trip or (t if reward == 1.0 else 0)
            done = terminated or truncated
        assert info["wrong_visits"] == 0 and not terminated
        assert info["goal_visits"] == env.horizon // trip, f"seed {seed}"


# ----------------------------------------------------------------- render and errors


def test_render_is_a_top_down_rgb_image() -> None:
    env = MinotaurMaze(maze_sizes=(3,), render_mode="rgb_array")
    env.reset(seed=0, options={"task": hand_task(green=(1, 3))})
    frame = env.render()
    assert frame is not None and frame.shape == (56, 56, 3) and frame.dtype == np.uint8
    assert (frame[3 * 8 + 2, 3 * 8 + 2] == (250, 210, 0)).all()  # the agent at block (3, 3)
    assert (frame[3 * 8 + 4, 1 * 8 + 4] == (255, 0, 0)).all()  # the red tower at (3, 1)
    assert MinotaurMaze().render() is None


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"maze_sizes": (2, 4)}, "maze_sizes"),
        ({"maze_sizes": ()}, "maze_sizes"),
        ({"n_rays": 0}, "n_rays"),
        ({"fov": 0.0}, "fov"),
        ({"fov": 180.0}, "fov"),
        ({"horizon": 0}, "horizon"),
        ({"horizon_per_cell": 0}, "horizon_per_cell"),
        ({"n_test_mazes": 0}, "n_test_mazes"),
        ({"render_mode": "human"}, "render_mode"),
        ({"split": "validation"}, "split"),
    ],
)
def test_bad_arguments_raise(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        IndicatorMaze(**kwargs)


@pytest.mark.parametrize(
    "change,match",
    [
        ({"torch": (3, 5)}, "torch"),
        ({"red": (3, 3)}, "different"),
        ({"green": (0, 0)}, "green"),
        ({"heading": 4}, "heading"),
        ({"torch_color": 2}, "torch_color"),
        ({"walls": np.zeros((7, 7), dtype=bool)}, "border"),
        ({"walls": np.ones((6, 6), dtype=bool)}, "walls"),
    ],
)
def test_bad_tasks_raise(change: dict[str, Any], match: str) -> None:
    env = IndicatorMaze(maze_sizes=(3,))
    fields = {**vars(hand_task()), **change}
    with pytest.raises(ValueError, match=match):
        env.set_task(DoomMazeTask(**fields))
    with pytest.raises(ValueError, match="DoomMazeTask"):
        env.set_task("a maze")
    with pytest.raises(ValueError, match="max"):
        env.set_task(DoomMazeTask(**{**vars(hand_task()), "walls": np.ones((11, 11), dtype=bool)}))


def test_bad_action_raises() -> None:
    env = IndicatorMaze(maze_sizes=(3,))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(3)


def test_without_towers_nothing_ends_an_episode_before_the_horizon() -> None:
    from sb3_memory.envs import IndicatorMaze

    env = IndicatorMaze(maze_sizes=(4,), towers=False, horizon=60)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(60):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == 0.0 and not terminated and not info["success"]
    assert truncated and 0.0 < info["visited_fraction"] <= 1.0
    # The same task with towers: the towers are drawn in the first-person view, without them they are not.
    with_towers = IndicatorMaze(maze_sizes=(4,), horizon=60)
    with_towers.reset(seed=0)
    assert not (env._towers != 0).any() and (with_towers._towers != 0).sum() == 2
