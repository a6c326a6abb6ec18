"""highway-env driving with a hidden task: what the other drivers are like (needs the ``highway`` extra).

A :class:`HighwayTask` is the IDM/MOBIL behaviour of every other vehicle (politeness, time headway,
comfort acceleration), the traffic density and the number of lanes. highway-env takes the vehicle
class as a dotted path (``config["other_vehicles_type"]``), so each behaviour is a subclass of
``IDMVehicle`` with its own importable name in this module: :func:`driver_class` creates it, and a
module ``__getattr__`` recreates it on import by name in any process (a ``SubprocVecEnv`` worker,
an unpickler), so the path always resolves.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import astuple, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_memory.envs.base import in_test_split
from sb3_memory.tasks.base import TaskDistribution, check_split, optional_import
from sb3_memory.tasks.success import SuccessInfo

# The default grid of driver and traffic parameters (3 x 3 x 3 x 3 x 3 = 243 tasks, ~20% held out).
POLITENESS = (0.0, 0.5, 1.0)  # MOBIL politeness (IDMVehicle: 0)
TIME_WANTED = (0.8, 1.5, 2.5)  # IDM desired time headway [s] (IDMVehicle: 1.5)
COMFORT_ACC_MAX = (1.5, 3.0, 4.5)  # IDM comfort acceleration [m/s²] (IDMVehicle: 3)
VEHICLES_DENSITY = (0.75, 1.0, 1.5)
LANES_COUNT = (2, 3, 4)
TEST_FRACTION = 0.2

_DRIVER_NAME = re.compile(r"^Driver_p(\d+)_t(\d+)_a(\d+)$")
_DRIVER_CLASSES: dict[str, type[Any]] = {}


@dataclass(frozen=True)
class HighwayTask:
    """The hidden task of a highway meta-episode.

    :param politeness: MOBIL politeness of the other drivers, in [0, 1].
    :param time_wanted: IDM desired time headway of the other drivers [s].
    :param comfort_acc_max: IDM comfort acceleration of the other drivers [m/s²].
    :param vehicles_density: highway-env's ``vehicles_density``.
    :param lanes_count: number of lanes.
    """

    politeness: float
    time_wanted: float
    comfort_acc_max: float
    vehicles_density: float
    lanes_count: int


def _milli(value: float) -> int:
    return round(float(value) * 1000)


def driver_class_name(politeness: float, time_wanted: float, comfort_acc_max: float) -> str:
    """The module-level name of the driver class with these parameters (millis, so the name is exact)."""
    if not 0.0 <= politeness <= 1.0 or time_wanted <= 0 or comfort_acc_max <= 0:
        raise ValueError(
            "need politeness in [0, 1] and positive time_wanted and comfort_acc_max, "
            f"got {politeness}, {time_wanted}, {comfort_acc_max}"
        )
    return f"Driver_p{_milli(politeness)}_t{_milli(time_wanted)}_a{_milli(comfort_acc_max)}"


def driver_class(politeness: float, time_wanted: float, comfort_acc_max: float) -> type[Any]:
    """An ``IDMVehicle`` subclass with these behaviour constants, importable as ``sb3_memory.tasks.highway.<name>``.

    :param politeness: MOBIL ``POLITENESS``.
    :param time_wanted: IDM ``TIME_WANTED`` [s].
    :param comfort_acc_max: IDM ``COMFORT_ACC_MAX`` [m/s²].
    """
    name = driver_class_name(politeness, time_wanted, comfort_acc_max)
    if name not in _DRIVER_CLASSES:
        optional_import("highway_env", "highway")
        from highway_env.vehicle.behavior import IDMVehicle

        attributes = {
            "POLITENESS": _milli(politeness) / 1000,
            "TIME_WANTED": _milli(time_wanted) / 1000,
            "COMFORT_ACC_MAX": _milli(comfort_acc_max) / 1000,
            "__module__": __name__,
            "__qualname__": name,
            "__doc__": f"IDM/MOBIL driver: politeness {politeness}, headway {time_wanted} s, comfort acc. {comfort_acc_max}.",
        }
        _DRIVER_CLASSES[name] = type(name, (IDMVehicle,), attributes)
    return _DRIVER_CLASSES[name]


def __getattr__(name: str) -> Any:
    # Module-level lookup (PEP 562): highway-env's class_from_path and pickle find driver classes here.
    match = _DRIVER_NAME.match(name)
    if match is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    p, t, a = (int(group) / 1000 for group in match.groups())
    return driver_class(p, t, a)


def task_config(task: HighwayTask) -> dict[str, Any]:
    """The highway-env config entries of ``task`` (for ``reset(options={"config": ...})``)."""
    cls = driver_class(task.politeness, task.time_wanted, task.comfort_acc_max)
    return {
        "other_vehicles_type": f"{__name__}.{cls.__name__}",
        "vehicles_density": float(task.vehicles_density),
        "lanes_count": int(task.lanes_count),
    }


class HighwayTasks(TaskDistribution[HighwayTask]):
    """Highway driving where the task is the other drivers' behaviour, the traffic density and the lanes.

    The tasks are the grid of the given parameter values; a fixed hash of each task decides whether it
    is held out (``split="test"``, about ``test_fraction`` of them), so the splits are disjoint and the
    same everywhere. The task is applied through ``reset(options={"config": ...})`` at the first trial
    of a meta-episode and stays in the env's config for its other trials. A trial is a success if the
    ego vehicle never crashes (``success_mode = "all"`` over ``not info["crashed"]``); the envs of
    :meth:`make_env` report it as ``info["is_success"]``, which SB3's ``rollout/success_rate`` and
    ``EvalCallback`` read.

    :param env_id: a highway-env id whose road is built from ``lanes_count`` and whose traffic from
        ``other_vehicles_type`` (``"highway-fast-v0"``, ``"highway-v0"``).
    :param split: ``"train"`` or ``"test"``.
    :param politeness: values of the MOBIL politeness.
    :param time_wanted: values of the IDM time headway [s].
    :param comfort_acc_max: values of the IDM comfort acceleration [m/s²].
    :param vehicles_density: values of the traffic density.
    :param lanes_count: values of the number of lanes.
    :param test_fraction: share of the grid held out for the test split.

    >>> from sb3_memory.wrappers import MetaEpisode
    >>> tasks = HighwayTasks()  # doctest: +SKIP
    >>> env = MetaEpisode(tasks.make_env(), tasks, n_trials=3)  # doctest: +SKIP
    """

    success_mode = "all"

    def __init__(
        self,
        env_id: str = "highway-fast-v0",
        split: str = "train",
        *,
        politeness: tuple[float, ...] = POLITENESS,
        time_wanted: tuple[float, ...] = TIME_WANTED,
        comfort_acc_max: tuple[float, ...] = COMFORT_ACC_MAX,
        vehicles_density: tuple[float, ...] = VEHICLES_DENSITY,
        lanes_count: tuple[int, ...] = LANES_COUNT,
        test_fraction: float = TEST_FRACTION,
    ) -> None:
        super().__init__(split)
        optional_import("highway_env", "highway")
        self.env_id = env_id
        self.grid = {
            "politeness": tuple(politeness),
            "time_wanted": tuple(time_wanted),
            "comfort_acc_max": tuple(comfort_acc_max),
            "vehicles_density": tuple(vehicles_density),
            "lanes_count": tuple(lanes_count),
        }
        self.test_fraction = float(test_fraction)
        everything = [HighwayTask(*values) for values in itertools.product(*self.grid.values())]  # type: ignore[arg-type]
        for task in everything:
            driver_class_name(task.politeness, task.time_wanted, task.comfort_acc_max)  # validates the values
        self.tasks = [task for task in everything if self.is_test_task(task) == (split == "test")]
        if not self.tasks:
            raise ValueError(f"the grid has no {split} tasks; use more values or another test_fraction")

    def is_test_task(self, task: HighwayTask) -> bool:
        """Whether ``task`` is held out (a hash of its values, so it is the same in every process)."""
        return in_test_split(("highway", *(_milli(v) for v in astuple(task))), self.test_fraction)

    def sample(self, rng: np.random.Generator) -> HighwayTask:
        return self.tasks[int(rng.integers(len(self.tasks)))]

    def check_env(self, env: gym.Env) -> None:
        config = getattr(env.unwrapped, "config", None)
        if not isinstance(config, dict) or "other_vehicles_type" not in config or "lanes_count" not in config:
            raise ValueError(
                f"HighwayTasks needs a highway-env env configured by other_vehicles_type and lanes_count "
                f"(e.g. gym.make('highway-fast-v0')), got {env.unwrapped!r}"
            )

    def set(self, env: gym.Env, task: HighwayTask) -> None:
        self.check_env(env)
        # Also configured here so that a plain reset plays the task outside a MetaEpisode.
        env.unwrapped.configure(task_config(task))  # type: ignore[attr-defined]

    def reset_options(self, task: HighwayTask, trial: int) -> dict[str, Any] | None:
        # highway-env's per-reset configuration; later trials keep the config the env stores.
        return {"config": task_config(task)} if trial == 0 else None

    def step_success(self, info: dict[str, Any]) -> bool | None:
        crashed = info.get("crashed")
        return None if crashed is None else not bool(crashed)

    def with_split(self, split: str) -> HighwayTasks:
        if check_split(split) == self.split:
            return self
        return HighwayTasks(self.env_id, split, test_fraction=self.test_fraction, **self.grid)  # type: ignore[arg-type]

    def make_env(self, **kwargs: Any) -> gym.Env:
        """``gym.make(env_id, **kwargs)`` (``config={...}`` for the rest of highway-env's configuration).

        Wrapped in :class:`~sb3_memory.tasks.success.SuccessInfo`: ``info["is_success"]`` is whether
        the ego vehicle has not crashed so far.
        """
        optional_import("highway_env", "highway")
        return SuccessInfo(gym.make(self.env_id, **kwargs), self.step_success, self.success_mode)

    def __repr__(self) -> str:
        return f"HighwayTasks({self.env_id!r}, split={self.split!r}, {len(self.tasks)} tasks)"
