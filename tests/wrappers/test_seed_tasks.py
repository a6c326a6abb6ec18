"""MetaEpisode on any gymnasium env: without a task family, the task is the reset seed (SeedTasks)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_memory.envs import GoalSearch, MontyHall
from sb3_memory.tasks import SeedTasks, TaskEnvTasks
from sb3_memory.wrappers import MetaEpisode

pytestmark = pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")


def trial_starts(env: MetaEpisode, seed: int | None, n_meta_episodes: int, action: int = 0) -> list[list[np.ndarray]]:
    """The first inner observation of every trial, per meta-episode (a constant action)."""
    starts = []
    for episode in range(n_meta_episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        firsts = [obs["observation"].copy()]
        while True:
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
            if obs["trial_done"][0]:
                firsts.append(obs["observation"].copy())
        starts.append(firsts)
    return starts


def test_cartpole_meta_episode_no_longer_asks_for_tasks() -> None:
    env = MetaEpisode(gym.make("CartPole-v1"), n_trials=3)
    assert isinstance(env.tasks, SeedTasks) and env.tasks.split == "train"


def test_cartpole_trials_of_a_meta_episode_start_alike_and_meta_episodes_differ() -> None:
    env = MetaEpisode(gym.make("CartPole-v1"), n_trials=3)
    starts = trial_starts(env, seed=0, n_meta_episodes=4)
    for firsts in starts:
        assert len(firsts) == 3
        assert all(np.array_equal(first, firsts[0]) for first in firsts), "a trial did not reset with the meta-episode's seed"
    assert len({firsts[0].tobytes() for firsts in starts}) == 4, "meta-episodes must draw different seeds"


def test_seed_task_meta_episodes_are_reproducible_from_the_reset_seed() -> None:
    def run(seed: int) -> list[bytes]:
        env = MetaEpisode(gym.make("CartPole-v1"), n_trials=2)
        return [firsts[0].tobytes() for firsts in trial_starts(env, seed=seed, n_meta_episodes=3)]

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_cartpole_meta_episode_reports_no_success() -> None:
    env = MetaEpisode(gym.make("CartPole-v1"), n_trials=2)
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(0)
        assert "is_success" not in info, "CartPole has no success signal to report"
    assert info["meta_episode"]["successes"] == [None, None]


def maze_layouts(env: MetaEpisode, n_meta_episodes: int) -> list[list[bytes]]:
    """The wall grid of every trial, per meta-episode."""
    layouts = []
    env.reset(seed=0)
    for _ in range(n_meta_episodes):
        walls = [env.unwrapped.task.walls.tobytes()]  # type: ignore[attr-defined]
        while True:
            obs, _, terminated, truncated, _ = env.step(0)
            if terminated or truncated:
                break
            if obs["trial_done"][0]:
                walls.append(env.unwrapped.task.walls.tobytes())  # type: ignore[attr-defined]
        layouts.append(walls)
        env.reset()
    return layouts


def test_goal_search_maze_from_the_reset_seed_is_fixed_across_trials_and_changes_between_meta_episodes() -> None:
    # GoalSearch draws a new maze at every plain reset, from its seeded generator: the seed is the layout.
    env = MetaEpisode(GoalSearch(maze_sizes=(9,), max_episode_steps=4), SeedTasks(), n_trials=3)
    layouts = maze_layouts(env, n_meta_episodes=4)
    for walls in layouts:
        assert len(walls) == 3 and len(set(walls)) == 1, "the maze changed between the trials of a meta-episode"
    assert len({walls[0] for walls in layouts}) == 4, "every meta-episode should play a new maze"


def test_seed_splits_are_disjoint() -> None:
    rng = np.random.default_rng(0)
    train = {SeedTasks().sample(rng) for _ in range(200)}
    test = {SeedTasks("test").sample(rng) for _ in range(200)}
    assert max(train) < 2**31 <= min(test)
    assert SeedTasks().with_split("test").split == "test"


def test_options_task_plays_that_seed() -> None:
    env = MetaEpisode(gym.make("CartPole-v1"), n_trials=2)
    obs, _ = env.reset(options={"task": 123})
    assert env.task == 123
    assert np.array_equal(obs["observation"], gym.make("CartPole-v1").reset(seed=123)[0])


def test_task_envs_keep_their_own_family_by_default() -> None:
    assert isinstance(MetaEpisode(MontyHall(), n_trials=2).tasks, TaskEnvTasks)


def test_evaluate_meta_on_held_out_seeds_of_a_plain_gymnasium_env() -> None:
    from sb3_memory import MemoryPPO, evaluate_meta

    env = MetaEpisode(gym.make("CartPole-v1"), n_trials=2)
    model = MemoryPPO("MultiInputGruPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")
    runs = [evaluate_meta(model, lambda: gym.make("CartPole-v1"), SeedTasks("test"), n_tasks=3, n_trials=2) for _ in range(2)]
    assert runs[0].returns.shape == (3, 2) and np.array_equal(runs[0].returns, runs[1].returns)
    assert all(seed >= 2**31 for seed in runs[0].tasks) and np.isnan(runs[0].successes).all()
