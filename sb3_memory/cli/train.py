"""``sb3-memory train``: MemoryPPO (and optionally feed-forward PPO) on an env, into a run folder.

:func:`resolve_train_setting` checks the whole command line before the run folder is touched;
:func:`cmd_train` then trains, saves each model atomically, writes ``config.yml``, the learning curve
(:mod:`sb3_memory.cli.curve`) and ``scores.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_memory.cli.common import (
    EVAL_SEED_OFFSET,
    EnvSource,
    UsageError,
    check_device,
    import_gym_packages,
    input_kind,
    resolve_policy,
)
from sb3_memory.cli.curve import LearningCurve, plot_curves, write_curve_csv
from sb3_memory.cli.evaluate import evaluate_model
from sb3_memory.hyperparams import feed_forward_kwargs, load_hparams, memory_ppo_kwargs
from sb3_memory.ppo import MemoryPPO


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
    name = env_id.removeprefix("sb3_memory/").replace("/", "-").replace(":", "-")
    return Path("runs") / f"{name}__{policy}__{seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def _baseline_policy(observation_space: spaces.Space, memory_policy: str) -> str:
    if isinstance(observation_space, spaces.Dict):
        return "MultiInputPolicy"
    return "CnnPolicy" if input_kind(memory_policy) == "image" else "MlpPolicy"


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
    check_device(args.device)
    import_gym_packages(args.gym_packages)
    hparams = load_hparams(args.env, args.hparams, policy=args.policy)
    for key, value in (("n_timesteps", args.timesteps), ("n_envs", args.n_envs)):
        if value is not None:
            hparams[key] = value
    if args.meta_trials is not None:
        hparams["meta_trials"] = args.meta_trials or None
    if args.env_kwargs:
        hparams["env_kwargs"] = {**(hparams.get("env_kwargs") or {}), **dict(args.env_kwargs)}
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
    """``sb3-memory train``: see :func:`sb3_memory.cli.build_parser`."""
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
        raise UsageError(f"MemoryPPO rejected the hyperparameters of {args.env} ({policy}): {error}") from error

    # Only now, with everything checked, is the run folder touched.
    for stale in ("checkpoints", "tensorboard"):  # so that an overwritten run does not mix with the old one
        shutil.rmtree(run_dir / stale, ignore_errors=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    config = {
        "env": args.env,
        "gym_packages": list(args.gym_packages),
        "seed": args.seed,
        "device": args.device,
        "baseline": args.baseline,
        "hparams": hparams,
    }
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
