"""What the commands share: the env an id names, the policy a name means, and :class:`UsageError`.

An id or a name that cannot work raises a :class:`UsageError` whose message says what to change: an
unknown env id (with the ids it resembles), a missing optional extra (with the ``pip install`` line),
an env without the hidden tasks that ``--meta-trials`` or ``--test-split`` need, an unknown policy.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
from gymnasium import spaces

from sb3_memory.envs import ENV_IDS
from sb3_memory.envs.base import TaskEnv
from sb3_memory.hyperparams import HIGHWAY_PREFIXES
from sb3_memory.ppo import MemoryPPO
from sb3_memory.tasks import HighwayTasks, MetaWorldTasks, TaskDistribution, TaskEnvTasks
from sb3_memory.wrappers.meta_episode import MetaEpisode

EVAL_SEED_OFFSET = 10_000  # evaluation episodes use seeds that training never drew


class UsageError(ValueError):
    """A command line that cannot run as given; the message says what to change."""


class EnvSource:
    """How to build the env of an id for either split, and its task distribution for meta-episodes.

    :param env_id: ``sb3_memory/<Name>-v0``, ``metaworld/<env>`` (ML1), ``metaworld/ML10``, a
        highway-env id or any other registered gymnasium id.
    :param env_kwargs: constructor options (for Meta-World: ``MetaWorldTasks`` options).
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any]) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.kind, self.extra = _classify(env_id)
        self._tasks: dict[str, TaskDistribution[Any] | None] = {}

    def make(self, split: str = "train") -> gym.Env:
        """A fresh env of ``split`` (``"test"``: the held-out tasks, where the env has them)."""
        with self._extra_needed():
            if self.kind == "metaworld":
                tasks = self.tasks(split)
                assert tasks is not None
                return tasks.make_env()
            kwargs = dict(self.env_kwargs)
            if self.kind == "sb3_memory" and split != "train":
                kwargs["split"] = split
            return gym.make(self.env_id, **kwargs)

    def tasks(self, split: str = "train") -> TaskDistribution[Any] | None:
        """The tasks of ``split`` that :class:`MetaEpisode` holds fixed across trials; None if the env has none."""
        if split not in self._tasks:
            with self._extra_needed():
                self._tasks[split] = self._build_tasks(split)
        return self._tasks[split]

    def _build_tasks(self, split: str) -> TaskDistribution[Any] | None:
        if self.kind == "metaworld":
            name = self.env_id.removeprefix("metaworld/")
            benchmark, env_name = (name, None) if name in ("ML10", "ML45") else ("ML1", name)
            return MetaWorldTasks(benchmark, env_name, split, **self.env_kwargs)
        if self.kind == "highway":
            return HighwayTasks(self.env_id, split)
        if self.kind == "sb3_memory" and self.env_id in task_env_ids():
            return TaskEnvTasks.from_class(self.env_id, split=split, **self.env_kwargs)
        return None

    def env_fn(self, meta_trials: int | None, n_exploit: int | None = None, split: str = "train") -> Callable[[], gym.Env]:
        """A factory of the training (or evaluation) env: plain, or wrapped in :class:`MetaEpisode`."""
        if self.kind == "metaworld" and not meta_trials:
            raise UsageError(f"{self.env_id}: Meta-World envs play one task per meta-episode; pass --meta-trials K (K >= 1)")
        if split == "test" and not self.has_test_split(bool(meta_trials)):
            raise UsageError(
                f"{self.env_id} has no held-out test split{'' if meta_trials else ' outside meta-episodes'}: only "
                f"envs with hidden tasks have one ({', '.join(task_env_ids())}; Meta-World and highway-env under "
                "--meta-trials); drop --test-split"
            )
        if not meta_trials:
            return lambda: self.make(split)
        tasks = self.tasks(split)
        if tasks is None:
            raise UsageError(
                f"--meta-trials needs an env with a hidden task that a meta-episode holds fixed across trials; "
                f"{self.env_id} has none. Use one of {', '.join(task_env_ids())}, metaworld/<env> or a highway-env id, "
                "or drop --meta-trials (--meta-trials 0 turns off the meta-episodes of a hyperparameter file)"
            )
        return lambda: MetaEpisode(self.make(split), tasks, meta_trials, n_exploit=n_exploit)

    def has_test_split(self, meta: bool = False) -> bool:
        """Whether the env has a held-out split: a TaskEnv; in meta-episodes also Meta-World and highway-env.

        :param meta: for meta-episodes (where the task distribution holds the split).
        """
        if self.kind == "sb3_memory":
            return self.tasks("train") is not None
        return meta and self.kind in ("metaworld", "highway")

    def _extra_needed(self) -> contextlib.AbstractContextManager[None]:
        return _extra_needed(self.env_id, self.extra)


def task_env_ids() -> list[str]:
    """The registered sb3_memory ids whose env has hidden tasks (a :class:`~sb3_memory.envs.base.TaskEnv`)."""
    ids = []
    for env_id in ENV_IDS:
        module, _, name = str(gym.spec(env_id).entry_point).partition(":")
        if issubclass(getattr(importlib.import_module(module), name), TaskEnv):
            ids.append(env_id)
    return ids


@contextlib.contextmanager
def _extra_needed(env_id: str, extra: str | None) -> Iterator[None]:
    """Turn the ImportError of a missing optional dependency into the install line to run."""
    try:
        yield
    # gymnasium's MuJoCo envs raise DependencyNotInstalled, which is not an ImportError.
    except (ImportError, gym.error.DependencyNotInstalled) as error:
        if extra is None:
            raise
        install = f'pip install "sb3-memory[{extra}]"'
        raise UsageError(f"{env_id} needs the optional dependencies of the {extra!r} extra: {install} ({error})") from error


def _classify(env_id: str) -> tuple[str, str | None]:
    """``(kind, extra)`` of an id; an unknown id raises a :class:`UsageError` that lists the known ones."""
    if env_id.startswith("metaworld/"):
        return "metaworld", "metaworld"
    if env_id in ENV_IDS:
        return "sb3_memory", "mujoco" if env_id == "sb3_memory/MultiReacher-v0" else None
    if env_id not in gym.registry and env_id.split("-", 1)[0] in HIGHWAY_PREFIXES:
        try:
            import highway_env  # noqa: F401  (registers highway-env's ids)
        except ImportError as error:
            raise UsageError(
                f"{env_id} looks like a highway-env id, and highway-env is not installed ({error}); "
                'install it with: pip install "sb3-memory[highway]"'
            ) from error
    if env_id in gym.registry:
        is_highway = str(gym.registry[env_id].entry_point).startswith("highway_env")
        return ("highway", "highway") if is_highway else ("gymnasium", None)
    if ":" in env_id:  # gymnasium's "module:EnvName-v0", which imports the module that registers it
        return "gymnasium", None
    close = difflib.get_close_matches(env_id, list(dict.fromkeys([*ENV_IDS, *gym.registry])), n=3, cutoff=0.5)
    hint = f" Did you mean {' or '.join(close)}?" if close else ""
    raise UsageError(
        f"unknown env id {env_id!r}.{hint} The sb3_memory envs are: {', '.join(ENV_IDS)}. Any other registered "
        "gymnasium id works too (CartPole-v1), Meta-World as metaworld/<env> (metaworld/reach-v3, metaworld/ML10) "
        "and highway-env ids (highway-fast-v0)"
    )


def resolve_policy(name: str, observation_space: spaces.Space) -> str:
    """The MemoryPPO policy for ``name`` on this observation space: ``Mlp*`` and ``MultiInput*`` follow the space.

    A meta-episode turns a Box observation into a Dict, so ``MlpGruPolicy`` becomes
    ``MultiInputGruPolicy`` there (and back), with the same memory.

    :param name: a name of ``MemoryPPO.policy_aliases``.
    :param observation_space: the observation space of the (wrapped) env.
    :raises UsageError: the name is not a MemoryPPO policy.
    """
    aliases = MemoryPPO.policy_aliases
    if name not in aliases:
        raise UsageError(f"unknown policy {name!r}; MemoryPPO's policies are {', '.join(sorted(aliases))}")
    is_dict = isinstance(observation_space, spaces.Dict)
    if is_dict and name.startswith("Mlp") and f"MultiInput{name[3:]}" in aliases:
        return f"MultiInput{name[3:]}"
    if not is_dict and name.startswith("MultiInput") and f"Mlp{name[10:]}" in aliases:
        return f"Mlp{name[10:]}"
    return name
