"""What the commands share: the env an id names, the policy a name means, and :class:`UsageError`.

An id or a name that cannot work raises a :class:`UsageError` whose message says what to change: an
unknown env id (with the ids it resembles, ``--gym-packages`` and the ``module:EnvId`` form), a
missing optional extra (with the ``pip install`` line), env options the env does not take, an env
without the hidden tasks that ``--meta-trials`` or ``--test-split`` need, an unknown policy, a
``--device`` that is not there.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import gymnasium as gym
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import CombinedExtractor, FlattenExtractor, NatureCNN

from sb3_memory.envs import ENV_IDS
from sb3_memory.envs.base import TaskEnv
from sb3_memory.hyperparams import HIGHWAY_PREFIXES, policy_class
from sb3_memory.ppo import MemoryPPO
from sb3_memory.tasks import HighwayTasks, MetaWorldTasks, SeedTasks, TaskDistribution, TaskEnvTasks
from sb3_memory.wrappers.meta_episode import MetaEpisode

EVAL_SEED_OFFSET = 10_000  # evaluation episodes use seeds that training never drew
#: How an env that another package registers is found, for ``--help`` and the unknown-id error.
FOREIGN_ENVS_HINT = (
    "An env that another package registers when imported needs that import: pass --gym-packages PACKAGE "
    "(as in the RL Zoo), or write the id as PACKAGE:EnvId (gymnasium imports PACKAGE first)"
)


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
        """A fresh env of ``split`` (``"test"``: the held-out tasks, where the env has them).

        :raises UsageError: the env does not take its ``env_kwargs``, or gymnasium cannot build it.
        """
        with self._extra_needed():
            if self.kind == "metaworld":
                tasks = self.tasks(split)
                assert tasks is not None
                return tasks.make_env()
            kwargs = dict(self.env_kwargs)
            if self.kind == "sb3_memory" and split != "train":
                kwargs["split"] = split
            try:
                if self.kind == "highway":  # wrapped so that info["is_success"] says whether it crashed
                    highway = self.tasks(split)
                    assert highway is not None
                    return highway.make_env(**kwargs)
                return gym.make(self.env_id, **kwargs)
            except TypeError as error:  # an option the constructor does not have
                raise UsageError(
                    f"{self.env_id} does not take the env options {self.env_kwargs} ({error}): "
                    "change --env-kwargs or the env_kwargs of the hyperparameter files"
                ) from error
            except (gym.error.Error, ImportError) as error:
                if isinstance(error, ImportError) and (self.extra is not None or ":" not in self.env_id):
                    raise  # a missing optional extra: _extra_needed names its install line
                # The module of "module:EnvId" that is not there, or an id that the module did not register.
                raise UsageError(f"gymnasium cannot make {self.env_id}: {str(error).rstrip('.')}. {FOREIGN_ENVS_HINT}") from error

    def tasks(self, split: str = "train") -> TaskDistribution[Any] | None:
        """The tasks of ``split`` that :class:`MetaEpisode` holds fixed across trials; None if the env has none."""
        if split not in self._tasks:
            with self._extra_needed():
                self._tasks[split] = self._build_tasks(split)
        return self._tasks[split]

    def meta_tasks(self, split: str = "train") -> TaskDistribution[Any]:
        """The tasks of a meta-episode: the env's own, or for an env without a task family its reset
        seed (:class:`~sb3_memory.tasks.SeedTasks`), so that every trial plays the same episode start."""
        return self.tasks(split) or SeedTasks(split)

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
                f"envs with hidden tasks have one ({', '.join(task_env_ids())}), and every env under --meta-trials "
                "(held-out tasks, or held-out reset seeds); drop --test-split or add --meta-trials K"
            )
        if not meta_trials:
            return lambda: self.make(split)
        tasks = self.meta_tasks(split)
        return lambda: MetaEpisode(self.make(split), tasks, meta_trials, n_exploit=n_exploit)

    def has_test_split(self, meta: bool = False) -> bool:
        """Whether the env has a held-out split: a TaskEnv; in meta-episodes every env (an env without
        a task family has held-out reset seeds, :class:`~sb3_memory.tasks.SeedTasks`).

        :param meta: for meta-episodes (where the task distribution holds the split).
        """
        if self.kind == "sb3_memory" and not meta:
            return self.tasks("train") is not None
        return meta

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
        f"and highway-env ids (highway-fast-v0). {FOREIGN_ENVS_HINT}"
    )


def import_gym_packages(names: Sequence[str]) -> None:
    """Import the modules of ``--gym-packages``, which register their envs with gymnasium when imported.

    :param names: module names (``"my_package"``, ``"my_package.envs"``).
    :raises UsageError: a module cannot be imported.
    """
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as error:
            raise UsageError(
                f"--gym-packages {name}: cannot import it ({error}); install the package that registers the env "
                "(pip install ...) or correct the module name"
            ) from error


def check_device(device: str) -> str:
    """The ``--device`` as given, once checked: ``auto`` (CUDA where there is one, as in SB3), ``cpu``, ``cuda``, ``cuda:N``.

    :raises UsageError: another name, or CUDA asked for where torch sees none.
    """
    name = device.strip().lower()
    kind, _, index = name.partition(":")
    if name not in ("auto", "cpu", "cuda") and not (kind == "cuda" and index.isdigit()):
        raise UsageError(f"--device {device!r} unknown: use auto (the default: CUDA if there is one), cpu, cuda or cuda:N")
    if kind == "cuda":
        if not th.cuda.is_available():
            built = f"torch {th.__version__} " + ("was built without CUDA" if th.version.cuda is None else "finds no CUDA device")
            raise UsageError(f"--device {device}: no CUDA device is available here ({built}); use --device cpu or auto")
        if index and int(index) >= th.cuda.device_count():
            raise UsageError(f"--device {device}: there are only {th.cuda.device_count()} CUDA devices (cuda:0 ...)")
    return name


def input_kind(policy: str | type) -> str:
    """What a policy's features extractor reads: ``"image"`` (NatureCNN), ``"dict"`` (CombinedExtractor) or ``"vector"``.

    :param policy: a name of ``MemoryPPO.policy_aliases`` or a policy class.
    """
    extractor = getattr(policy_class(policy), "default_features_extractor_class", FlattenExtractor)
    if issubclass(extractor, NatureCNN):
        return "image"
    return "dict" if issubclass(extractor, CombinedExtractor) else "vector"


def _alias_for(policy: str | type, kind: str) -> str | None:
    """The alias with the memory of ``policy`` whose features extractor reads ``kind``; None if there is none."""
    memory = getattr(policy_class(policy), "memory_class", None)
    for name, cls in MemoryPPO.policy_aliases.items():
        if getattr(cls, "memory_class", None) is memory and input_kind(cls) == kind:
            return name
    return None


def resolve_policy(name: str, observation_space: spaces.Space) -> str:
    """The MemoryPPO policy for ``name`` on this observation space: the Mlp/MultiInput variants follow the space.

    A meta-episode turns a Box observation into a Dict, so ``MlpGruPolicy`` becomes
    ``MultiInputGruPolicy`` there (and back), with the same memory; so does ``CnnGruPolicy`` on a
    Dict (its extractor reads the image entries with a NatureCNN). The variant is the alias with the
    same ``memory_class`` whose features extractor reads the space. Whether a ``Cnn*`` policy can
    read a Box (images of at least 36 x 36 pixels) the policy itself checks.

    :param name: a name of ``MemoryPPO.policy_aliases``.
    :param observation_space: the observation space of the (wrapped) env.
    :raises UsageError: the name is not a MemoryPPO policy.
    """
    aliases = MemoryPPO.policy_aliases
    if name not in aliases:
        raise UsageError(f"unknown policy {name!r}; MemoryPPO's policies are {', '.join(sorted(aliases))}")
    kind, wanted = input_kind(name), "dict" if isinstance(observation_space, spaces.Dict) else "vector"
    if kind == wanted or (kind == "image" and wanted == "vector"):
        return name
    return _alias_for(name, wanted) or name
