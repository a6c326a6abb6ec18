"""highway-env with hidden driver behaviour (CI installs the ``highway`` extra; kept tiny: ~30 steps/s)."""

from __future__ import annotations

import pickle

import pytest

pytest.importorskip("highway_env", reason="highway-env is not installed: pip install 'sb3-memory[highway]'")

from highway_env import utils

from sb3_memory.tasks import HighwayTask, HighwayTasks, driver_class
from sb3_memory.tasks import highway as highway_tasks
from sb3_memory.wrappers import MetaEpisode


def test_driver_classes_are_importable_by_path() -> None:
    cls = driver_class(0.5, 1.2, 2.0)
    assert cls.POLITENESS == 0.5 and cls.TIME_WANTED == 1.2 and cls.COMFORT_ACC_MAX == 2.0
    assert utils.class_from_path(f"sb3_memory.tasks.highway.{cls.__name__}") is cls
    assert pickle.loads(pickle.dumps(cls)) is cls
    assert highway_tasks.Driver_p250_t2000_a1000.POLITENESS == 0.25  # created on lookup, as in a fresh worker
    with pytest.raises(AttributeError):
        highway_tasks.NotADriver  # noqa: B018


def test_splits_are_disjoint_and_fixed() -> None:
    train, test = HighwayTasks(), HighwayTasks(split="test")
    assert train.tasks and test.tasks and not set(train.tasks) & set(test.tasks)
    assert len(train.tasks) + len(test.tasks) == 3**5 and train.with_split("test").tasks == test.tasks


def test_meta_episode_applies_the_task_and_keeps_it() -> None:
    tasks = HighwayTasks()
    env = MetaEpisode(tasks.make_env(config={"duration": 4}), tasks, n_trials=2)
    task = HighwayTask(politeness=1.0, time_wanted=2.5, comfort_acc_max=1.5, vehicles_density=1.0, lanes_count=2)
    for trial_check in range(2):
        if trial_check == 0:
            env.reset(seed=0, options={"task": task})
        road = env.unwrapped.road  # type: ignore[attr-defined]
        assert len(road.network.graph["0"]["1"]) == 2, "lanes_count not applied"
        others = [v for v in road.vehicles if v is not env.unwrapped.vehicle]  # type: ignore[attr-defined]
        assert others and all(type(v).__name__ == "Driver_p1000_t2500_a1500" for v in others)
        for _ in range(4):
            _, _, terminated, truncated, info = env.step(1)  # IDLE
            assert "crashed" in info
            if "trial_return" in info:
                assert info["trial_success"] in (True, False)
                break
    assert terminated or truncated
    assert len(info["meta_episode"]["returns"]) == 2


def test_rejects_other_envs() -> None:
    from sb3_memory.envs import MontyHall

    with pytest.raises(ValueError, match="highway-env env"):
        MetaEpisode(MontyHall(), HighwayTasks(), n_trials=2)


def test_is_success_is_no_crash_so_far() -> None:
    # Dense traffic on two lanes and full throttle: the ego vehicle crashes within two steps.
    env = HighwayTasks().make_env(config={"duration": 5, "vehicles_density": 3.0, "lanes_count": 2})
    crashes = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(5):
            _, _, terminated, truncated, info = env.step(3)  # FASTER
            assert info["is_success"] is (not info["crashed"])
            if terminated or truncated:
                break
        crashes += info["crashed"]
    assert crashes, "no crash to check is_success against"


def test_meta_episode_success_is_no_crash_in_any_trial() -> None:
    tasks = HighwayTasks()
    env = MetaEpisode(tasks.make_env(config={"duration": 3}), tasks, n_trials=2)
    task = HighwayTask(politeness=0.0, time_wanted=0.8, comfort_acc_max=4.5, vehicles_density=1.5, lanes_count=2)
    env.reset(seed=0, options={"task": task})
    for _ in range(20):
        _, _, terminated, truncated, info = env.step(3)
        if terminated or truncated:
            break
    successes = info["meta_episode"]["successes"]
    assert len(successes) == 2 and info["is_success"] is all(successes)
