"""Meta-World ML1 / ML10 / ML45 as task distributions (needs the ``metaworld`` extra).

The envs are built from ``metaworld.ML1(name)`` / ``ML10()`` / ``ML45()`` and their ``set_task``, not
from Meta-World's gymnasium vector registrations (which build the wrong split for ML1-train and only
exist as vector envs). A task of ML10/ML45 can be of any of the benchmark's classes, so the env is a
:class:`MetaWorldEnv` that holds one Meta-World env per class (built on first use) and plays the
class of the task last set.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from sb3_memory.tasks.base import TaskDistribution, check_split, optional_import
from sb3_memory.tasks.success import IS_SUCCESS_KEY, EpisodeSuccess

BENCHMARKS = ("ML1", "ML10", "ML45")
#: Meta-World's horizon: its envs truncate at this step and raise if stepped past it.
MAX_PATH_LENGTH = 500

# Benchmarks are slow to build (ML10: ~8 s, ML45: ~40 s, each goal drawn by resetting an env), and
# both splits and every worker of one process can share one.
_BENCHMARK_CACHE: dict[tuple[str, str | None, int | None], Any] = {}


def load_benchmark(benchmark: str, env_name: str | None = None, seed: int | None = 0) -> Any:
    """The ``metaworld.ML1(env_name, seed)`` / ``ML10(seed)`` / ``ML45(seed)`` object, cached per process.

    :param benchmark: ``"ML1"``, ``"ML10"`` or ``"ML45"``.
    :param env_name: the env of ML1 (``"reach-v3"``, any of ``metaworld.ML1.ENV_NAMES``); None otherwise.
    :param seed: seed of the goal draws (Meta-World draws them from numpy's global generator; None is
        not reproducible).
    """
    metaworld = optional_import("metaworld", "metaworld")
    if benchmark not in BENCHMARKS:
        raise ValueError(f"benchmark must be one of {BENCHMARKS}, got {benchmark!r}")
    if benchmark == "ML1":
        if env_name not in metaworld.ML1.ENV_NAMES:
            raise ValueError(f"ML1 needs env_name, one of Meta-World's v3 envs (e.g. 'reach-v3'), got {env_name!r}")
    elif env_name is not None:
        raise ValueError(f"{benchmark} has a fixed set of envs; env_name is only for ML1, got {env_name!r}")
    key = (benchmark, env_name, seed)
    if key not in _BENCHMARK_CACHE:
        maker = getattr(metaworld, benchmark)
        _BENCHMARK_CACHE[key] = maker(env_name, seed=seed) if benchmark == "ML1" else maker(seed=seed)
    return _BENCHMARK_CACHE[key]


class MetaWorldEnv(gym.Env[np.ndarray, np.ndarray]):
    """One gymnasium env over several Meta-World env classes; :meth:`set_task` picks the class.

    Observation ``Box(39,)`` float64 (goal entries zeroed: Meta-World's meta-learning tasks are
    partially observable), action ``Box(-1, 1, (4,))``. An episode truncates after
    ``max_episode_steps`` steps (Meta-World's own limit, 500 by default); stepping past it raises, as
    Meta-World does, so a wrapper must reset at truncation (:class:`~sb3_memory.wrappers.MetaEpisode` does).
    ``info["success"]`` is Meta-World's 0/1 success of the step; ``info["is_success"]`` is whether the
    episode has succeeded at any step so far (Meta-World's criterion, so the last step's is the
    episode's, as SB3's ``rollout/success_rate`` and ``EvalCallback`` read it).

    :param classes: env name -> Meta-World env class (``benchmark.train_classes`` and/or ``test_classes``).
    :param max_episode_steps: the horizon of an episode, at most 500 (shorter trials for small budgets).
    :param render_mode: passed to the Meta-World envs (``"rgb_array"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}  # noqa: RUF012

    def __init__(
        self, classes: dict[str, type], max_episode_steps: int = MAX_PATH_LENGTH, render_mode: str | None = None
    ) -> None:
        if not classes:
            raise ValueError("MetaWorldEnv needs at least one env class")
        if int(max_episode_steps) != max_episode_steps or not 1 <= max_episode_steps <= MAX_PATH_LENGTH:
            raise ValueError(f"max_episode_steps must be an integer in [1, {MAX_PATH_LENGTH}], got {max_episode_steps!r}")
        self.classes = dict(classes)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        self._envs: dict[str, Any] = {}
        self._active: Any = None
        self.task: Any = None
        self._success = EpisodeSuccess("any")
        first = self._env(next(iter(self.classes)))
        self.observation_space = first.observation_space
        self.action_space = first.action_space

    def _env(self, name: str) -> Any:
        if name not in self._envs:
            if name not in self.classes:
                raise ValueError(f"this MetaWorldEnv has no class {name!r}; it has {sorted(self.classes)}")
            env = self.classes[name](render_mode=self.render_mode)
            # The instance attribute moves Meta-World's own truncation (and its step-past-limit error).
            env.max_path_length = self.max_episode_steps
            self._envs[name] = env
        return self._envs[name]

    def set_task(self, task: Any) -> None:
        """Play the Meta-World ``Task`` (class and goal) from the next reset on."""
        env = self._env(task.env_name)
        env.set_task(task)
        self._active = env
        self.task = task

    @property
    def env_name(self) -> str | None:
        """The Meta-World env name of the current task."""
        return None if self.task is None else str(self.task.env_name)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self._active is None:
            raise ValueError("set a task before reset: MetaWorldTasks.set(env, task) or env.unwrapped.set_task(task)")
        if seed is not None:
            # Meta-World ignores reset(seed=...); its seed() seeds the generator of the random resets.
            self._active.seed(seed)
        self._success.reset()
        return self._active.reset()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._active is None:
            raise ValueError("set a task and reset before step")
        obs, reward, terminated, truncated, info = self._active.step(action)
        # Meta-World's success is per step (the arm may leave the goal again); the episode's is sticky.
        info = {**info, IS_SUCCESS_KEY: self._success.update(info["success"])}
        return obs, reward, terminated, truncated, info

    def render(self) -> Any:
        return None if self._active is None else self._active.render()

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()
        self._active = None


class MetaWorldTasks(TaskDistribution[Any]):
    """The goals (and, for ML10/ML45, the env classes) of a Meta-World meta-learning benchmark.

    ``split="train"`` draws from ``benchmark.train_tasks``, ``"test"`` from ``benchmark.test_tasks``
    (ML1: 50 held-out goals of the same env; ML10: 5 held-out classes, ML45: 5). A trial is solved if
    ``info["success"]`` is 1 at any of its steps (Meta-World's criterion; the env's ``info["is_success"]``).

    :param benchmark: ``"ML1"``, ``"ML10"`` or ``"ML45"``.
    :param env_name: the env of ML1 (e.g. ``"reach-v3"``).
    :param split: ``"train"`` or ``"test"``.
    :param seed: seed of Meta-World's goal draws (fixed by default so the goal sets are reproducible).
    :param max_episode_steps: horizon of the envs :meth:`make_env` builds (500, Meta-World's).

    >>> from sb3_memory.wrappers import MetaEpisode
    >>> tasks = MetaWorldTasks("ML1", "reach-v3")  # doctest: +SKIP
    >>> env = MetaEpisode(tasks.make_env(), tasks, n_trials=10)  # doctest: +SKIP
    """

    success_mode = "any"

    def __init__(
        self,
        benchmark: str = "ML1",
        env_name: str | None = None,
        split: str = "train",
        *,
        seed: int | None = 0,
        max_episode_steps: int = MAX_PATH_LENGTH,
    ) -> None:
        super().__init__(split)
        self.benchmark = benchmark
        self.env_name = env_name
        self.seed = seed
        self.max_episode_steps = int(max_episode_steps)
        loaded = load_benchmark(benchmark, env_name, seed)
        self.tasks = list(loaded.train_tasks if split == "train" else loaded.test_tasks)
        self.classes = dict(loaded.train_classes if split == "train" else loaded.test_classes)
        # Both splits' classes, so that one env serves either split (ML10's test classes differ).
        self.all_classes = {**dict(loaded.train_classes), **dict(loaded.test_classes)}

    @property
    def env_names(self) -> list[str]:
        """The Meta-World env names of this split."""
        return list(self.classes)

    def sample(self, rng: np.random.Generator) -> Any:
        return self.tasks[int(rng.integers(len(self.tasks)))]

    def check_env(self, env: gym.Env) -> None:
        if not isinstance(env.unwrapped, MetaWorldEnv):
            raise ValueError(
                f"MetaWorldTasks sets tasks on a MetaWorldEnv, got {env.unwrapped!r}; build the env with tasks.make_env()"
            )
        missing = set(self.classes) - set(env.unwrapped.classes)
        if missing:
            raise ValueError(f"the env lacks the Meta-World classes {sorted(missing)}; build it with tasks.make_env()")

    def set(self, env: gym.Env, task: Any) -> None:
        self.check_env(env)
        env.unwrapped.set_task(task)  # type: ignore[attr-defined]

    def with_split(self, split: str) -> MetaWorldTasks:
        if check_split(split) == self.split:
            return self
        return MetaWorldTasks(self.benchmark, self.env_name, split, seed=self.seed, max_episode_steps=self.max_episode_steps)

    def make_env(self, **kwargs: Any) -> MetaWorldEnv:
        """A :class:`MetaWorldEnv` over both splits' classes; ``kwargs``: ``max_episode_steps``, ``render_mode``."""
        kwargs.setdefault("max_episode_steps", self.max_episode_steps)
        return MetaWorldEnv(self.all_classes, **kwargs)

    def __repr__(self) -> str:
        name = f", {self.env_name!r}" if self.env_name else ""
        return f"MetaWorldTasks({self.benchmark!r}{name}, split={self.split!r}, {len(self.tasks)} tasks)"
