"""``sb3-memory evaluate``: score a model with deterministic actions, per trial for meta-episodes.

:func:`evaluate_model` is also the final score of ``sb3-memory train``. Plain episodes are played by
SB3's ``evaluate_policy``; an episode's success is the ``info["is_success"]`` of its last step (the
envs of the suite report there whether the episode succeeded at any step), as SB3 reads it.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecTransposeImage

from sb3_memory.cli.common import EVAL_SEED_OFFSET, EnvSource, UsageError, check_device, import_gym_packages
from sb3_memory.evaluation import evaluate_meta
from sb3_memory.hyperparams import load_hparams
from sb3_memory.ppo import MemoryPPO
from sb3_memory.wrappers.meta_episode import EXPLOIT_KEY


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
        tasks = source.meta_tasks(split)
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
    env = _transposed_images(DummyVecEnv([env_fn] * n_envs))
    if env.observation_space != model.observation_space:
        env.close()
        raise UsageError(
            f"the model was trained on observations {model.observation_space}, {source.env_id} gives "
            f"{env.observation_space}: pass the env, its options and the --meta-trials the model was trained with"
        )
    env.seed(seed)  # the seeds of the reset that evaluate_policy starts with
    successes: list[float] = []

    def record_success(local: dict[str, Any], _: dict[str, Any]) -> None:
        # evaluate_policy calls back for every step of the episodes it counts; "done" ends one.
        if local["done"]:
            success = local["info"].get("is_success")
            successes.append(math.nan if success is None else float(success))

    # The envs carry no Monitor, so evaluate_policy sums the env's own rewards: nothing to warn about.
    returns, _ = evaluate_policy(
        model,
        env,
        n_eval_episodes=n_episodes,
        deterministic=True,
        return_episode_rewards=True,
        callback=record_success,
        warn=False,
    )
    env.close()
    return Score(np.asarray(returns, dtype=float), np.asarray(successes, dtype=float))


def _transposed_images(env: VecEnv) -> VecEnv:
    """``env`` with its images channels-first, as SB3 wraps a training env (so the spaces compare equal)."""
    space = env.observation_space
    subspaces = space.spaces.values() if isinstance(space, spaces.Dict) else [space]
    if any(is_image_space(sub) and not is_image_space_channels_first(sub) for sub in subspaces if isinstance(sub, spaces.Box)):
        return VecTransposeImage(env)
    return env


def run_config(model_path: Path) -> dict[str, Any]:
    """The ``config.yml`` that ``train`` wrote beside the model (or above its checkpoints folder); {} if none."""
    for folder in (model_path.parent, model_path.parent.parent):
        path = folder / "config.yml"
        if path.is_file():
            config = yaml.safe_load(path.read_text(encoding="utf-8"))
            return config if isinstance(config, dict) else {}
    return {}


def load_model(path: Path, device: str = "auto") -> BaseAlgorithm:
    """A MemoryPPO model, or the feed-forward PPO baseline that ``train --baseline`` saves.

    :raises UsageError: the file is not there, or is no model (a damaged or truncated zip: MemoryPPO's message).
    """
    if not path.is_file():
        raise UsageError(f"{path}: model file not found; pass the model.zip (or a checkpoint) that sb3-memory train wrote")
    try:
        return MemoryPPO.load(path, device=device)
    except ValueError as memory_error:
        try:
            return PPO.load(path, device=device)
        except Exception:  # not a PPO model either: MemoryPPO's message says what is wrong with the file
            raise UsageError(f"cannot load {path}: {memory_error}") from memory_error


def cmd_evaluate(args: argparse.Namespace, extra: list[str]) -> int:
    """``sb3-memory evaluate``: see :func:`sb3_memory.cli.build_parser`."""
    model_path = Path(args.model)
    model = load_model(model_path, check_device(args.device))
    config = run_config(model_path)
    env_id = args.env or config.get("env")
    if env_id is None:
        raise UsageError(f"no config.yml beside {model_path} says which env it was trained on: pass --env ID")
    import_gym_packages([*config.get("gym_packages", []), *args.gym_packages])
    # The run's own settings (env options, meta-episodes) unless the model is played on another env.
    hparams = config["hparams"] if env_id == config.get("env") and config.get("hparams") else load_hparams(env_id)
    meta_trials = (args.meta_trials or None) if args.meta_trials is not None else hparams.get("meta_trials") or None
    n_exploit = hparams.get("n_exploit")
    if meta_trials and n_exploit is None and isinstance(model.observation_space, spaces.Dict):
        # An ERL² model without its config: the exploit flag is in its observation, the thesis uses one exploit trial.
        n_exploit = 1 if EXPLOIT_KEY in model.observation_space.spaces else None
    source = EnvSource(env_id, {**(hparams.get("env_kwargs") or {}), **dict(args.env_kwargs)})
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
