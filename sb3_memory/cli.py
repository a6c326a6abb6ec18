"""The ``sb3-memory`` command: train and evaluate memory policies, run the benchmark tables.

``sb3-memory train --env sb3_memory/CueRecall-v0 --baseline`` trains :class:`~sb3_memory.MemoryPPO`
with the env's shipped hyperparameters (:mod:`sb3_memory.hyperparams`), beside feed-forward PPO,
and writes a run folder:

* ``model.zip`` (and ``baseline_ppo.zip``) — the final models, each saved atomically;
* ``checkpoints/`` — periodic checkpoints; ``tensorboard/`` — SB3's logs and the memory scalars;
* ``learning_curve.csv`` / ``learning_curve.png`` — episode return and success against env steps;
* ``config.yml`` — the env, seed and hyperparameters, which ``evaluate`` reads back.

``sb3-memory evaluate RUN/model.zip --test-split``, ``sb3-memory bench --list`` and
``sb3-memory regenerate`` do the rest; ``sb3-memory COMMAND --help`` shows each one's options.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import csv
import difflib
import importlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_memory.envs import ENV_IDS
from sb3_memory.envs.base import TaskEnv
from sb3_memory.evaluation import evaluate_meta
from sb3_memory.hyperparams import (
    HIGHWAY_PREFIXES,
    HyperparameterError,
    feed_forward_kwargs,
    load_hparams,
    memory_ppo_kwargs,
)
from sb3_memory.ppo import MemoryPPO
from sb3_memory.tasks import HighwayTasks, MetaWorldTasks, TaskDistribution, TaskEnvTasks
from sb3_memory.wrappers.meta_episode import EXPLOIT_KEY, MetaEpisode

EVAL_SEED_OFFSET = 10_000  # evaluation episodes use seeds that training never drew


class UsageError(ValueError):
    """A command line that cannot run as given; the message says what to change."""


# --- environments ------------------------------------------------------------------------------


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


# --- learning curve ------------------------------------------------------------------------------


class LearningCurve(BaseCallback):
    """Record every finished episode (return, length, success; per trial under MetaEpisode) and log their means.

    TensorBoard gets ``memory/success_rate`` (episodes whose env reported ``info["success"]``) and,
    for meta-episodes, ``memory/trial_<k>_return`` and ``memory/trial_<k>_success``, as means over the
    last ``window`` episodes at the end of every rollout.

    :param algorithm: the name written in the ``algorithm`` column.
    :param n_trials: trials per meta-episode; None for plain episodes.
    :param window: episodes averaged in the logged scalars.
    """

    def __init__(self, algorithm: str, n_trials: int | None, window: int = 100) -> None:
        super().__init__()
        self.algorithm = algorithm
        self.n_trials = n_trials
        self.window = window
        self.rows: list[dict[str, Any]] = []
        self._success: list[bool | None] = []

    def _init_callback(self) -> None:
        self._success = [None] * self.training_env.num_envs

    def _on_step(self) -> bool:
        for index, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"], strict=True)):
            # A plain episode succeeds if the env reported success at any of its steps (the thesis's "solved").
            if info.get("success") is not None:
                self._success[index] = bool(self._success[index]) or bool(info["success"])
            if not done:
                continue
            episode = info.get("episode", {})
            row: dict[str, Any] = {
                "algorithm": self.algorithm,
                "timesteps": self.num_timesteps,
                "return": float(episode.get("r", math.nan)),
                "length": int(episode.get("l", 0)),
                "success": self._success[index],
            }
            summary = info.get("meta_episode")
            if self.n_trials is not None and summary is not None:
                # Under a meta-episode the score is the last trial's, after adapting in the earlier ones.
                row["success"] = summary["successes"][-1]
                for trial, (trial_return, success) in enumerate(zip(summary["returns"], summary["successes"], strict=True)):
                    row[f"trial_{trial + 1}_return"] = trial_return
                    row[f"trial_{trial + 1}_success"] = success
            self.rows.append(row)
            self._success[index] = None
        return True

    def _on_rollout_end(self) -> None:
        recent = self.rows[-self.window :]
        successes = [row["success"] for row in recent if row["success"] is not None]
        if successes:
            self.logger.record("memory/success_rate", float(np.mean(successes)))
        for trial in range(1, (self.n_trials or 0) + 1):
            returns = [row[f"trial_{trial}_return"] for row in recent if f"trial_{trial}_return" in row]
            trial_successes = [row[f"trial_{trial}_success"] for row in recent if row.get(f"trial_{trial}_success") is not None]
            if returns:
                self.logger.record(f"memory/trial_{trial}_return", float(np.mean(returns)))
            if trial_successes:
                self.logger.record(f"memory/trial_{trial}_success", float(np.mean(trial_successes)))


def write_curve_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """One line per finished episode: algorithm, timesteps, return, length, success (empty if none), per-trial columns."""
    columns = ["algorithm", "timesteps", "return", "length", "success"]
    columns += sorted({key for row in rows for key in row} - set(columns), key=_trial_column_order)
    with path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.DictWriter(file, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({key: "" if row.get(key) is None else _csv_value(row[key]) for key in columns})


def _trial_column_order(column: str) -> tuple[int, str]:
    _, number, what = column.split("_", 2)
    return int(number), what


def _csv_value(value: Any) -> Any:
    return int(value) if isinstance(value, bool) else value


def binned_means(steps: np.ndarray, values: np.ndarray, bins: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the episodes that end in each of ``bins`` equal windows of env steps (empty windows left out).

    Windows of steps rather than of episodes: early episodes are often long and late ones short, and
    a window of episodes would stretch over the whole early phase.

    :param steps: ``[episodes]`` env steps at each episode's end.
    :param values: ``[episodes]`` the episode's return or success.
    :return: the end of each non-empty window and its mean.
    """
    edges = np.linspace(0.0, float(steps.max()), bins + 1)
    index = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, bins - 1)
    counts = np.bincount(index, minlength=bins)
    sums = np.bincount(index, weights=values, minlength=bins)
    filled = counts > 0
    return edges[1:][filled], sums[filled] / counts[filled]


def plot_curves(rows: Sequence[dict[str, Any]], path: Path, title: str) -> bool:
    """Plot return (and success, where reported) against env steps, one line per algorithm; False without matplotlib."""
    try:
        # A bare Figure renders with Agg and leaves pyplot's global backend alone.
        from matplotlib.figure import Figure
    except ImportError:
        print("matplotlib is not installed: no learning-curve PNG (the CSV has the numbers)", file=sys.stderr)
        return False
    has_success = any(row["success"] is not None for row in rows)
    figure = Figure(figsize=(11 if has_success else 6, 4))
    axes = figure.subplots(1, 2 if has_success else 1, squeeze=False)
    for algorithm in dict.fromkeys(row["algorithm"] for row in rows):
        mine = [row for row in rows if row["algorithm"] == algorithm]
        panels = [("return", "episode return")] + ([("success", "success rate")] if has_success else [])
        for axis, (key, label) in zip(axes[0], panels, strict=True):
            points = [(row["timesteps"], float(row[key])) for row in mine if row[key] is not None]
            if not points:
                continue
            steps, values = np.asarray(points, dtype=float).T
            window_end, means = binned_means(steps, values)
            axis.plot(window_end, means, label=algorithm)
            axis.set_xlabel("env steps")
            axis.set_ylabel(label)
    if any("trial_1_return" in row for row in rows):
        axes[0][0].set_ylabel("meta-episode return (training reward)")
        if has_success:
            axes[0][-1].set_ylabel("success rate of the last trial")
    for axis in axes[0]:
        axis.grid(alpha=0.3)
        axis.legend()
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    return True


# --- evaluation ------------------------------------------------------------------------------------


@dataclass
class Score:
    """Deterministic-action results of a model: per episode, and per trial for meta-episodes.

    :param returns: ``[episodes]`` environment return (meta-episodes: summed over the trials).
    :param successes: ``[episodes]`` success (meta-episodes: of the last trial); NaN where the env reports none.
    :param trial_returns: ``[episodes, trials]`` for meta-episodes, else None.
    :param trial_successes: ``[episodes, trials]`` for meta-episodes, else None.
    """

    returns: np.ndarray
    successes: np.ndarray
    trial_returns: np.ndarray | None = None
    trial_successes: np.ndarray | None = None

    @property
    def success_rate(self) -> float | None:
        """The mean success, or None if the env reports none."""
        return None if np.isnan(self.successes).all() else float(np.nanmean(self.successes))

    def as_dict(self) -> dict[str, Any]:
        """The summary numbers, JSON-ready."""
        summary: dict[str, Any] = {
            "episodes": len(self.returns),
            "mean_return": float(self.returns.mean()),
            "std_return": float(self.returns.std()),
            "success_rate": self.success_rate,
        }
        if self.trial_returns is not None and self.trial_successes is not None:
            summary["return_per_trial"] = self.trial_returns.mean(axis=0).tolist()
            summary["success_per_trial"] = [_nanmean(column) for column in self.trial_successes.T]
        return summary

    def line(self) -> str:
        """``mean return 1.000 +/- 0.000, success 100.0% over 100 episodes`` (and per-trial success)."""
        unit = "meta-episodes" if self.trial_returns is not None else "episodes"
        text = f"mean return {self.returns.mean():.3f} +/- {self.returns.std():.3f}"
        if self.success_rate is not None:
            text += f", success {self.success_rate:.1%}" + (" (last trial)" if self.trial_returns is not None else "")
        text += f" over {len(self.returns)} {unit}"
        if self.trial_successes is not None and not np.isnan(self.trial_successes).all():
            per_trial = " ".join(f"{_nanmean(column):.2f}" for column in self.trial_successes.T)
            text += f"; success per trial {per_trial}"
        return text


def _nanmean(values: np.ndarray) -> float | None:
    return None if np.isnan(values).all() else float(np.nanmean(values))


def evaluate_model(
    model: BaseAlgorithm,
    source: EnvSource,
    n_episodes: int,
    *,
    meta_trials: int | None = None,
    n_exploit: int | None = None,
    split: str = "train",
    seed: int = 0,
    n_envs: int = 8,
) -> Score:
    """Play ``n_episodes`` episodes (or meta-episodes) with deterministic actions, memory state carried.

    Meta-episodes use :func:`sb3_memory.evaluation.evaluate_meta` (one task each, drawn from ``split``).

    :param model: a MemoryPPO (or any SB3) model.
    :param source: the env.
    :param n_episodes: episodes, or meta-episodes.
    :param meta_trials: trials per meta-episode; None for plain episodes.
    :param n_exploit: the ERL² ``n_exploit`` the model was trained with.
    :param split: ``"train"`` or ``"test"``.
    :param seed: seeds the envs (and the task draws).
    :param n_envs: episodes played side by side.
    """
    env_fn = source.env_fn(meta_trials, n_exploit, split)  # checks the split and the meta-episode options
    if meta_trials:
        tasks = source.tasks(split)
        assert tasks is not None  # env_fn raised otherwise
        flatten = isinstance(model.observation_space, spaces.Box)
        try:
            result = evaluate_meta(
                model,
                lambda: source.make(split),
                tasks,
                n_tasks=n_episodes,
                n_trials=meta_trials,
                n_exploit=n_exploit,
                flatten=flatten,
                n_envs=min(n_envs, n_episodes),
                seed=seed,
            )
        except ValueError as error:
            raise UsageError(f"{error}; pass the --meta-trials the model was trained with") from error
        return Score(result.returns.sum(axis=1), result.successes[:, -1], result.returns, result.successes)
    n_envs = min(n_envs, n_episodes)
    env = DummyVecEnv([env_fn] * n_envs)
    if env.observation_space != model.observation_space:
        env.close()
        raise UsageError(
            f"the model was trained on observations {model.observation_space}, {source.env_id} gives "
            f"{env.observation_space}: pass the env, its options and the --meta-trials the model was trained with"
        )
    env.seed(seed)
    observations = env.reset()
    # As SB3's evaluate_policy: a fixed number of episodes per env, so short episodes do not crowd out long ones.
    targets = [(n_episodes + index) // n_envs for index in range(n_envs)]
    counts = [0] * n_envs
    running_return = np.zeros(n_envs)
    running_success: list[bool | None] = [None] * n_envs
    returns: list[float] = []
    successes: list[float] = []
    state: Any = None
    starts = np.ones(n_envs, dtype=bool)
    while any(count < target for count, target in zip(counts, targets, strict=True)):
        actions, state = model.predict(observations, state=state, episode_start=starts, deterministic=True)  # type: ignore[arg-type]
        observations, rewards, starts, infos = env.step(actions)
        running_return += rewards
        for index, info in enumerate(infos):
            if info.get("success") is not None:
                running_success[index] = bool(running_success[index]) or bool(info["success"])
            if starts[index]:
                success = running_success[index]
                if counts[index] < targets[index]:
                    returns.append(float(running_return[index]))
                    successes.append(math.nan if success is None else float(success))
                    counts[index] += 1
                running_return[index], running_success[index] = 0.0, None
    env.close()
    return Score(np.asarray(returns), np.asarray(successes))


# --- train -----------------------------------------------------------------------------------------


def save_atomically(model: BaseAlgorithm, path: Path) -> None:
    """Save ``model`` to ``path`` through a temporary file in the same folder, so ``path`` is never half written."""
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as file:
            model.save(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _default_run_dir(env_id: str, policy: str, seed: int) -> Path:
    name = env_id.removeprefix("sb3_memory/").replace("/", "-")
    return Path("runs") / f"{name}__{policy}__{seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def _baseline_policy(observation_space: spaces.Space, memory_policy: str) -> str:
    if isinstance(observation_space, spaces.Dict):
        return "MultiInputPolicy"
    return "CnnPolicy" if memory_policy.startswith("Cnn") else "MlpPolicy"


@dataclass
class _Trained:
    label: str
    model: BaseAlgorithm
    seconds: float
    curve: LearningCurve


def _learn(
    model: BaseAlgorithm,
    label: str,
    timesteps: int,
    log_dir: Path,
    meta_trials: int | None,
    progress_bar: bool,
    callbacks: Sequence[BaseCallback] = (),
) -> _Trained:
    model.set_logger(configure(str(log_dir), ["tensorboard"]))
    curve = LearningCurve(label, meta_trials)
    print(f"Training {label} for {timesteps:,} env steps")
    start = time.perf_counter()
    model.learn(timesteps, callback=[curve, *callbacks], progress_bar=progress_bar)
    return _Trained(label, model, time.perf_counter() - start, curve)


@dataclass
class TrainSetting:
    """What a ``train`` command line resolves to: hyperparameters, env and policy, checked before anything runs.

    :param hparams: the merged hyperparameters (``policy`` resolved for the observation space).
    :param source: the env.
    :param meta_trials: trials per meta-episode, None for plain episodes.
    :param n_exploit: ERL²'s exploit trials, or None.
    :param env_fn: builds one training env.
    :param observation_space: the (wrapped) env's observation space.
    """

    hparams: dict[str, Any]
    source: EnvSource
    meta_trials: int | None
    n_exploit: int | None
    env_fn: Callable[[], gym.Env]
    observation_space: spaces.Space


def resolve_train_setting(args: argparse.Namespace) -> TrainSetting:
    """Merge the hyperparameter files with the command line and check env, meta-episodes and policy.

    :param args: the parsed ``train`` arguments.
    :raises UsageError: naming what to change; :class:`HyperparameterError` for a bad file.
    """
    hparams = load_hparams(args.env, args.hparams)
    for key, value in (("policy", args.policy), ("n_timesteps", args.timesteps), ("n_envs", args.n_envs)):
        if value is not None:
            hparams[key] = value
    if args.meta_trials is not None:
        hparams["meta_trials"] = args.meta_trials or None
    meta_trials = hparams.get("meta_trials") or None
    n_exploit = hparams.get("n_exploit") if meta_trials else None
    source = EnvSource(args.env, hparams.get("env_kwargs") or {})
    env_fn = source.env_fn(meta_trials, n_exploit)
    probe = env_fn()
    observation_space = probe.observation_space
    probe.close()
    policy = resolve_policy(hparams["policy"], observation_space)
    if policy != hparams["policy"]:
        kind = "a Dict (a meta-episode's)" if isinstance(observation_space, spaces.Dict) else "not a Dict"
        print(f"Note: the observations are {kind}, so {policy} is used: the memory of {hparams['policy']}")
    hparams["policy"] = policy
    return TrainSetting(hparams, source, meta_trials, n_exploit, env_fn, observation_space)


def cmd_train(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory train``: see :func:`build_parser`."""
    setting = resolve_train_setting(args)
    hparams, policy, meta_trials = setting.hparams, setting.hparams["policy"], setting.meta_trials
    run_dir = Path(args.out) if args.out else _default_run_dir(args.env, policy, args.seed)
    if run_dir.is_dir() and any(run_dir.iterdir()) and not args.overwrite:
        raise UsageError(f"{run_dir} already holds files: choose another --out, or pass --overwrite")
    # Small networks on a few cores step faster on one torch thread than on several that fight the envs.
    th.set_num_threads(args.threads)
    kwargs = memory_ppo_kwargs(hparams)
    n_envs, timesteps = int(hparams["n_envs"]), int(hparams["n_timesteps"])
    env = make_vec_env(setting.env_fn, n_envs=n_envs, seed=args.seed, vec_env_cls=DummyVecEnv)
    try:
        model = MemoryPPO(policy, env, seed=args.seed, device=args.device, **kwargs)
    except (ValueError, TypeError) as error:
        raise UsageError(f"MemoryPPO rejected the hyperparameters of {args.env}: {error}") from error

    # Only now, with everything checked, is the run folder touched.
    for stale in ("checkpoints", "tensorboard"):  # so that an overwritten run does not mix with the old one
        shutil.rmtree(run_dir / stale, ignore_errors=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    config = {"env": args.env, "seed": args.seed, "device": args.device, "baseline": args.baseline, "hparams": hparams}
    (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
    print(f"Run folder: {run_dir}")
    every = args.checkpoint_freq or max(timesteps // 4, 1)
    checkpoints = CheckpointCallback(max(every // n_envs, 1), str(run_dir / "checkpoints"), name_prefix="memory_ppo")
    logs = run_dir / "tensorboard"
    trained = [_learn(model, f"MemoryPPO {policy}", timesteps, logs / "MemoryPPO", meta_trials, args.progress_bar, [checkpoints])]
    save_atomically(model, run_dir / "model.zip")
    env.close()

    if args.baseline:
        baseline_policy = _baseline_policy(setting.observation_space, policy)
        env = make_vec_env(setting.env_fn, n_envs=n_envs, seed=args.seed, vec_env_cls=DummyVecEnv)
        baseline = PPO(baseline_policy, env, seed=args.seed, device=args.device, **feed_forward_kwargs(kwargs))
        label = f"PPO {baseline_policy} (no memory)"
        trained.append(_learn(baseline, label, timesteps, logs / "PPO", meta_trials, args.progress_bar))
        save_atomically(baseline, run_dir / "baseline_ppo.zip")
        env.close()

    rows = [row for run in trained for row in run.curve.rows]
    write_curve_csv(rows, run_dir / "learning_curve.csv")
    plot_curves(rows, run_dir / "learning_curve.png", f"{args.env}, {timesteps:,} steps, seed {args.seed}")
    _report_scores(trained, setting, args.eval_episodes, args.seed + EVAL_SEED_OFFSET, run_dir)
    return 0


def _report_scores(trained: list[_Trained], setting: TrainSetting, episodes: int, seed: int, run_dir: Path) -> None:
    """Evaluate every trained model, print the scores side by side and write ``scores.json``."""
    scores = {
        run.label: evaluate_model(
            run.model, setting.source, episodes, meta_trials=setting.meta_trials, n_exploit=setting.n_exploit, seed=seed
        )
        for run in trained
    }
    width = max(len(label) for label in scores)
    print(f"Score (deterministic actions, fresh {'tasks' if setting.meta_trials else 'episodes'} of the train split):")
    for run in trained:
        print(f"  {run.label:<{width}}  {scores[run.label].line()}  [{run.seconds:.0f} s of training]")
    summary = {run.label: {**scores[run.label].as_dict(), "train_seconds": run.seconds} for run in trained}
    (run_dir / "scores.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"Wrote {run_dir}/model.zip, learning_curve.csv, learning_curve.png; tensorboard --logdir {run_dir / 'tensorboard'}")
    if setting.source.has_test_split(bool(setting.meta_trials)):
        print(f"Held-out tasks: sb3-memory evaluate {run_dir / 'model.zip'} --test-split")


# --- evaluate --------------------------------------------------------------------------------------


def _run_config(model_path: Path) -> dict[str, Any]:
    """The ``config.yml`` that ``train`` wrote beside the model (or above its checkpoints folder); {} if none."""
    for folder in (model_path.parent, model_path.parent.parent):
        path = folder / "config.yml"
        if path.is_file():
            config = yaml.safe_load(path.read_text(encoding="utf-8"))
            return config if isinstance(config, dict) else {}
    return {}


def load_model(path: Path, device: str = "cpu") -> BaseAlgorithm:
    """A MemoryPPO model, or the feed-forward PPO baseline that ``train --baseline`` saves."""
    if not path.is_file():
        raise UsageError(f"no model at {path}: pass the model.zip that sb3-memory train wrote")
    try:
        return MemoryPPO.load(path, device=device)
    except ValueError as memory_error:
        try:
            return PPO.load(path, device=device)
        except Exception as error:
            raise UsageError(f"{path} is neither a MemoryPPO nor a PPO model ({memory_error}; {error})") from error


def cmd_evaluate(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory evaluate``: see :func:`build_parser`."""
    model_path = Path(args.model)
    config = _run_config(model_path)
    env_id = args.env or config.get("env")
    if env_id is None:
        raise UsageError(f"no config.yml beside {model_path} says which env it was trained on: pass --env ID")
    # The run's own settings (env options, meta-episodes) unless the model is played on another env.
    hparams = config["hparams"] if env_id == config.get("env") and config.get("hparams") else load_hparams(env_id)
    meta_trials = (args.meta_trials or None) if args.meta_trials is not None else hparams.get("meta_trials") or None
    model = load_model(model_path, args.device)
    n_exploit = hparams.get("n_exploit")
    if meta_trials and n_exploit is None and isinstance(model.observation_space, spaces.Dict):
        # An ERL² model without its config: the exploit flag is in its observation, the thesis uses one exploit trial.
        n_exploit = 1 if EXPLOIT_KEY in model.observation_space.spaces else None
    source = EnvSource(env_id, hparams.get("env_kwargs") or {})
    split = "test" if args.test_split else "train"
    # By default the seeds of train's final score: fresh episodes, and the same score for the same model.
    seed = args.seed if args.seed is not None else int(config.get("seed", 0)) + EVAL_SEED_OFFSET
    score = evaluate_model(model, source, args.episodes, meta_trials=meta_trials, n_exploit=n_exploit, split=split, seed=seed)
    print(f"{model_path} on {env_id} ({split} split, deterministic actions): {score.line()}")
    if score.trial_returns is not None and score.trial_successes is not None:
        print("  trial  mean return  success")
        for trial, (returns, successes) in enumerate(zip(score.trial_returns.T, score.trial_successes.T, strict=True)):
            success = _nanmean(successes)
            print(f"  {trial + 1:>5}  {returns.mean():>11.3f}  {'n/a' if success is None else f'{success:.1%}':>7}")
    return 0


# --- bench / regenerate ----------------------------------------------------------------------------


def find_benchmarks(package_dir: Path | None = None) -> Path:
    """The repository's ``benchmarks`` folder, next to the package folder.

    :param package_dir: the ``sb3_memory`` folder (default: this package's).
    :raises UsageError: the folder is not there (an install from a wheel has no benchmarks).
    """
    package_dir = package_dir or Path(__file__).resolve().parent
    folder = package_dir.parent / "benchmarks"
    if not (folder / "regenerate.py").is_file():
        raise UsageError(
            f"the benchmarks are not next to the package ({folder} has no regenerate.py): bench and regenerate run "
            "from a clone of the sb3-memory repository installed in place (pip install -e . in the clone)"
        )
    return folder


def bench_tables(folder: Path) -> dict[str, tuple[list[str], str]]:
    """The tables the benchmark scripts produce: name -> (scripts, in run order; description).

    Every ``benchmarks/<script>.py`` that produces a table says so with a module-level ``TABLE = "name"``
    (``gtrxl`` has two scripts); the description is the first line of each script's docstring.

    :param folder: the benchmarks folder (:func:`find_benchmarks`).
    """
    tables: dict[str, tuple[list[str], str]] = {}
    for script in sorted(folder.glob("*.py")):
        tree = ast.parse(script.read_text(encoding="utf-8"))
        names = [
            node.value.value
            for node in tree.body
            if isinstance(node, ast.Assign)
            and any(isinstance(target, ast.Name) and target.id == "TABLE" for target in node.targets)
            and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)
        ]
        if not names:
            continue
        description = (ast.get_docstring(tree) or "").split("\n", 1)[0].rstrip(".")
        scripts, descriptions = tables.get(names[0], ([], ""))
        tables[names[0]] = ([*scripts, script.name], f"{descriptions}; {description}" if descriptions else description)
    return tables


def supports_full(script: Path) -> bool:
    """Whether a benchmark script has a ``--full`` budget (it declares the option)."""
    return re.search(r"""["']--full["']""", script.read_text(encoding="utf-8")) is not None


def _run_script(folder: Path, script: str, options: list[str]) -> int:
    command = [sys.executable, script, *options]
    print(f"$ cd {folder} && {' '.join(['python', script, *options])}", flush=True)
    return subprocess.run(command, cwd=folder, check=False).returncode


def cmd_bench(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory bench``: see :func:`build_parser`."""
    folder = find_benchmarks()
    tables = bench_tables(folder)
    if args.list:
        width = max(map(len, tables))
        for name, (scripts, description) in tables.items():
            print(f"{name:<{width}}  {description} ({', '.join(scripts)})")
        return 0
    if args.table is None:
        raise UsageError("name a table to run: sb3-memory bench TABLE [--quick]; sb3-memory bench --list shows them")
    if args.table not in tables:
        raise UsageError(f"unknown table {args.table!r}; the tables are {', '.join(tables)} (sb3-memory bench --list)")
    scripts, _ = tables[args.table]
    if args.full:
        lacking = [script for script in scripts if not supports_full(folder / script)]
        if lacking:
            raise UsageError(
                f"{', '.join(lacking)} has no --full budget: its default budget is the largest it runs "
                f"(sb3-memory bench {args.table}), and --quick takes a few minutes"
            )
    options = (["--quick"] if args.quick else []) + (["--full"] if args.full else []) + extra
    for script in scripts:
        code = _run_script(folder, script, options)
        if code != 0:
            return code
    print(f"Raw results are in {folder / 'results' / 'raw'}; rebuild the table with: sb3-memory regenerate --tables {args.table}")
    return 0


def cmd_regenerate(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory regenerate``: run ``benchmarks/regenerate.py`` with any of its options."""
    return _run_script(find_benchmarks(), "regenerate.py", extra)


# --- parser ----------------------------------------------------------------------------------------


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.RawDescriptionHelpFormatter(prog, max_help_position=32)


def build_parser() -> argparse.ArgumentParser:
    """The ``sb3-memory`` argument parser, one subcommand each for train, evaluate, bench and regenerate."""
    parser = argparse.ArgumentParser(
        prog="sb3-memory",
        description="Train and evaluate memory-based (meta-)RL policies of sb3-memory, and run its benchmark tables.",
        epilog="Start with: sb3-memory train --env sb3_memory/CueRecall-v0 --baseline\n"
        "Each command has its own help: sb3-memory train --help",
        formatter_class=_formatter,
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    train = commands.add_parser(
        "train",
        help="train MemoryPPO on an env, optionally beside feed-forward PPO",
        formatter_class=_formatter,
        description="Train MemoryPPO on an env with its shipped hyperparameters (sb3_memory/hyperparams/<Name>.yml),\n"
        "with a progress bar, TensorBoard logs, checkpoints and a learning curve, then print the score.\n\n"
        "example:\n"
        "  sb3-memory train --env sb3_memory/CueRecall-v0 --policy MlpGruPolicy --baseline\n"
        "  sb3-memory train --env sb3_memory/MontyHall-v0 --meta-trials 4 --timesteps 30000 --out runs/monty\n"
        + "\n"
        + textwrap.fill(
            f"envs: {', '.join(ENV_IDS)}, metaworld/<env> (Meta-World ML1), metaworld/ML10, highway-env ids "
            "(highway-fast-v0) or any gymnasium id (CartPole-v1)",
            width=100,
        ),
    )
    train.add_argument("--env", required=True, metavar="ID", help="env id, e.g. sb3_memory/CueRecall-v0")
    train.add_argument(
        "--policy", metavar="NAME", help="MemoryPPO policy (default: the hyperparameter file's, e.g. MlpGruPolicy)"
    )
    train.add_argument(
        "--meta-trials",
        type=_non_negative,
        metavar="K",
        help="RL² meta-episodes of K trials on one hidden task (MetaEpisode); 0 turns off the file's",
    )
    train.add_argument("--timesteps", type=_positive, metavar="N", help="training budget in env steps (default: the file's)")
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--n-envs", type=_positive, metavar="E", help="envs stepped side by side (default: the file's)")
    train.add_argument("--out", metavar="DIR", help="run folder (default runs/<env>__<policy>__<seed>__<time>)")
    train.add_argument("--hparams", metavar="FILE.yml", help="YAML mapping whose keys override the shipped hyperparameters")
    train.add_argument("--baseline", action="store_true", help="also train feed-forward PPO with the same budget and seed")
    train.add_argument("--eval-episodes", type=_positive, default=100, metavar="N", help="episodes of the final score (100)")
    train.add_argument("--checkpoint-freq", type=_positive, metavar="STEPS", help="env steps between checkpoints (budget / 4)")
    train.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda or auto")
    train.add_argument("--threads", type=_positive, default=1, help="torch threads (default 1)")
    train.add_argument("--progress-bar", action=argparse.BooleanOptionalAction, default=True, help="show a progress bar")
    train.add_argument("--overwrite", action="store_true", help="write into an --out folder that already holds files")
    train.set_defaults(handler=cmd_train)

    evaluate = commands.add_parser(
        "evaluate",
        help="score a trained model with deterministic actions",
        formatter_class=_formatter,
        description="Score a model that train saved: mean return and success rate with deterministic actions,\n"
        "per trial for meta-episodes (the thesis's adaptation tables). The env, its options and the\n"
        "meta-episode setting are read from the config.yml beside the model unless given.\n\n"
        "example:\n"
        "  sb3-memory evaluate runs/cue/model.zip --episodes 200\n"
        "  sb3-memory evaluate runs/monty/model.zip --test-split --meta-trials 4",
    )
    evaluate.add_argument("model", metavar="MODEL", help="a model.zip (or checkpoint) written by sb3-memory train")
    evaluate.add_argument("--env", metavar="ID", help="env id (default: the run's config.yml)")
    evaluate.add_argument("--episodes", type=_positive, default=100, metavar="N", help="episodes or meta-episodes (100)")
    evaluate.add_argument("--test-split", action="store_true", help="play the env's held-out tasks")
    evaluate.add_argument("--meta-trials", type=_non_negative, metavar="K", help="trials per meta-episode (default: the run's)")
    evaluate.add_argument("--seed", type=int, help="seed of the episodes and task draws (default: those of train's score)")
    evaluate.add_argument("--device", default="cpu", help="torch device (default cpu)")
    evaluate.set_defaults(handler=cmd_evaluate)

    bench = commands.add_parser(
        "bench",
        help="run the benchmark scripts of a results table",
        formatter_class=_formatter,
        description="Run the scripts of one results table (benchmarks/<script>.py, in a clone of the repository);\n"
        "they append raw results that regenerate turns into the table. Further options go to the scripts.\n\n"
        "example:\n"
        "  sb3-memory bench --list\n"
        "  sb3-memory bench env_speed --quick\n"
        "  sb3-memory bench ppo_throughput --reps 5",
    )
    bench.add_argument("table", nargs="?", metavar="TABLE", help="a table name (see --list)")
    budget = bench.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="the budget that finishes in minutes on 2 CPU cores")
    budget.add_argument("--full", action="store_true", help="the thesis's scale, where a script has one")
    bench.add_argument("--list", action="store_true", help="list the tables and exit")
    bench.set_defaults(handler=cmd_bench)

    regenerate = commands.add_parser(
        "regenerate",
        help="rebuild every results table (and the README's excerpts) from the raw results",
        formatter_class=_formatter,
        description="Run benchmarks/regenerate.py: rebuild benchmarks/results/<table>.md/.csv/.png from the raw\n"
        "results only; further options go to it.\n\n"
        "example:\n"
        "  sb3-memory regenerate\n"
        "  sb3-memory regenerate --tables env_speed",
    )
    regenerate.set_defaults(handler=cmd_regenerate)
    return parser


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``sb3-memory`` command; return its exit status (2 for a command line that cannot run).

    :param argv: the arguments (default ``sys.argv[1:]``).
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if extra and args.command not in ("bench", "regenerate"):
        parser.error(f"unrecognized arguments: {' '.join(extra)} (sb3-memory {args.command} --help lists the options)")
    try:
        return int(args.handler(args, extra))
    except (UsageError, HyperparameterError) as error:
        print(f"sb3-memory {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
