"""``sb3-memory train --algo cemrl`` and ``sb3-memory evaluate`` of its models: CEMRL (thesis ch. 5) from the command line.

CEMRL plays a task family, not an env: ``--env`` names one (a ``sb3_memory`` TaskEnv id such as
``sb3_memory/MontyHall-v0``, ``metaworld/<env>`` or a highway-env id), ``--env-kwargs`` its options
and ``--algo-kwargs`` CEMRL's own (``n_explore:9 reward_scheme:max divergence_coef:1.0``). An option that
takes a schedule (``learning_rate``, ``exploit_ent_coef``) also takes ``lin_<start>`` (the RL Zoo's
linear decay to 0) or ``geometric_<start>_<end>`` (:class:`~sb3_memory.cemrl.GeometricSchedule`). The run
folder holds ``model.zip``, ``config.yml`` (with ``algo: cemrl``, which ``evaluate`` reads back),
``scores.json`` and the TensorBoard logs. The score plays fresh concurrent meta-episodes with
deterministic actions and reports the exploit sub-episode's success and return and the distinct
goals the explore rollouts entered (Table 5.1's "visited goals").
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from stable_baselines3.common.logger import configure

from sb3_memory.cemrl import CEMRL, ConcurrentMetaEpisodes, GeometricSchedule
from sb3_memory.cli.common import EVAL_SEED_OFFSET, EnvSource, UsageError, check_device, import_gym_packages
from sb3_memory.cli.train import save_atomically

#: Env steps of a run when ``--timesteps`` is not given.
DEFAULT_TIMESTEPS = 50_000
#: CEMRL's communication memories (``--policy``); the first is the default.
MEMORIES = ("MetaLSTM", "CentralLSTM")
#: CEMRL's options that take a schedule (a function of the progress remaining, 1 -> 0).
SCHEDULE_OPTIONS = ("learning_rate", "exploit_ent_coef")


class LinearSchedule:
    """``start * progress_remaining``: the RL Zoo's ``lin_<start>``, from ``start`` to 0 over the run."""

    def __init__(self, start: float) -> None:
        self.start = float(start)

    def __call__(self, progress_remaining: float) -> float:
        return self.start * float(progress_remaining)

    def __repr__(self) -> str:
        return f"LinearSchedule({self.start})"


def parse_schedule(option: str, value: object) -> object:
    """``lin_<start>`` or ``geometric_<start>_<end>`` as a schedule; any other value as it is."""
    if not isinstance(value, str) or not value.startswith(("lin_", "geometric_")):
        return value
    kind, *numbers = value.split("_")
    try:
        floats = [float(number) for number in numbers]
        if kind == "lin" and len(floats) == 1 and np.isfinite(floats[0]) and floats[0] >= 0:
            return LinearSchedule(floats[0])
        if kind == "geometric" and len(floats) == 2:
            return GeometricSchedule(*floats)
    except ValueError:
        pass
    raise UsageError(
        f"{option}:{value} is not a schedule: write lin_<start> (e.g. lin_0.001) or "
        "geometric_<start>_<end> with both > 0 (e.g. geometric_1.0_0.01)"
    )


@dataclass
class CEMRLScore:
    """Deterministic-action results of a CEMRL model over fresh meta-episodes.

    :param exploit_success: ``[meta-episodes]`` 0/1 (NaN where the family reports none).
    :param exploit_return: ``[meta-episodes]`` undiscounted return of the exploit sub-episode.
    :param visited_goals: ``[meta-episodes]`` distinct goals entered by the explore rollouts.
    """

    exploit_success: np.ndarray
    exploit_return: np.ndarray
    visited_goals: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        success = None if np.isnan(self.exploit_success).all() else float(np.nanmean(self.exploit_success))
        return {
            "meta_episodes": len(self.exploit_return),
            "exploit_success_rate": success,
            "mean_exploit_return": float(self.exploit_return.mean()),
            "mean_visited_goals": float(self.visited_goals.mean()),
        }

    def line(self) -> str:
        """``exploit success 100.0%, exploit return 1.000, visited goals 9.00 over 64 meta-episodes``."""
        summary = self.as_dict()
        success = "n/a" if summary["exploit_success_rate"] is None else f"{summary['exploit_success_rate']:.1%}"
        return (
            f"exploit success {success}, exploit return {summary['mean_exploit_return']:.3f}, visited goals "
            f"{summary['mean_visited_goals']:.2f} over {summary['meta_episodes']} meta-episodes"
        )


def evaluate_cemrl(model: CEMRL, tasks: Any, n_meta_episodes: int, seed: int) -> CEMRLScore:
    """Play ``n_meta_episodes`` fresh concurrent meta-episodes of ``tasks`` with deterministic actions.

    :param model: a trained :class:`CEMRL`. :param tasks: the task family (e.g. its test split).
    :param seed: seeds the task draws and resets (its own runner: the model's training stream is untouched).
    """
    batch = min(model.n_envs, n_meta_episodes)
    runner = ConcurrentMetaEpisodes(
        tasks, model.n_explore, batch, max_steps=model.max_steps, seed=seed, env_kwargs=model.env_kwargs
    )
    success, returns, goals = [], [], []
    with th.no_grad():
        while sum(len(r) for r in returns) < n_meta_episodes:
            rollout = runner.collect(model.policy, deterministic=True)
            success.append(rollout.exploit_success)
            returns.append(rollout.exploit_return.numpy())
            goals.append(rollout.unique_goals)
    return CEMRLScore(*(np.concatenate(parts)[:n_meta_episodes].astype(float) for parts in (success, returns, goals)))


def _family(source: EnvSource, split: str) -> Any:
    tasks = source.tasks(split)
    if tasks is None:
        raise UsageError(
            f"{source.env_id} has no task family for CEMRL to draw from: pass a sb3_memory TaskEnv id "
            "(e.g. sb3_memory/MontyHall-v0, sb3_memory/ColorChoice-v0, sb3_memory/MultiReacher-v0), "
            "metaworld/<env> or a highway-env id"
        )
    return tasks


def cmd_train_cemrl(args: argparse.Namespace) -> int:
    """``sb3-memory train --algo cemrl``: check the command line, train, save, score."""
    ignored = [
        flag
        for flag, given in (
            ("--baseline", args.baseline),
            ("--meta-trials", args.meta_trials is not None),
            ("--hparams", args.hparams),
            ("--checkpoint-freq", args.checkpoint_freq),
        )
        if given
    ]
    if ignored:
        raise UsageError(f"{', '.join(ignored)} do not apply to --algo cemrl; its options go in --algo-kwargs KEY:VALUE")
    device = check_device(args.device)
    import_gym_packages(args.gym_packages)
    policy = args.policy or MEMORIES[0]
    if policy not in MEMORIES:
        raise UsageError(f"--algo cemrl takes --policy {' or '.join(MEMORIES)} (its communication memory), got {policy!r}")
    source = EnvSource(args.env, dict(args.env_kwargs))
    tasks = _family(source, "train")
    algo_kwargs = dict(args.algo_kwargs)
    if args.n_envs is not None:
        algo_kwargs["n_envs"] = args.n_envs
    th.set_num_threads(args.threads)
    options = {key: parse_schedule(key, value) if key in SCHEDULE_OPTIONS else value for key, value in algo_kwargs.items()}
    try:
        model = CEMRL(policy, tasks, seed=args.seed, device=device, **options)
    except (ValueError, TypeError) as error:
        raise UsageError(f"CEMRL rejected the options {algo_kwargs}: {error}") from error
    timesteps = args.timesteps or DEFAULT_TIMESTEPS
    name = args.env.removeprefix("sb3_memory/").replace("/", "-").replace(":", "-")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.out) if args.out else Path("runs") / f"{name}__cemrl-{policy}__{args.seed}__{stamp}"
    if run_dir.is_dir() and any(run_dir.iterdir()) and not args.overwrite:
        raise UsageError(f"{run_dir} already holds files: choose another --out, or pass --overwrite")

    shutil.rmtree(run_dir / "tensorboard", ignore_errors=True)  # an overwritten run does not mix with the old one
    run_dir.mkdir(parents=True, exist_ok=True)
    config = {
        "algo": "cemrl",
        "env": args.env,
        "env_kwargs": dict(args.env_kwargs),
        "gym_packages": list(args.gym_packages),
        "seed": args.seed,
        "device": args.device,
        "policy": policy,
        "algo_kwargs": algo_kwargs,
        "n_timesteps": timesteps,
    }
    (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
    print(f"Run folder: {run_dir}")
    model.set_logger(configure(str(run_dir / "tensorboard" / "CEMRL"), ["tensorboard"]))
    print(f"Training CEMRL {policy} on {args.env} for {timesteps:,} env steps")
    start = time.perf_counter()
    model.learn(timesteps, progress_bar=args.progress_bar)
    seconds = time.perf_counter() - start
    save_atomically(model, run_dir / "model.zip")
    score = evaluate_cemrl(model, tasks, args.eval_episodes, args.seed + EVAL_SEED_OFFSET)
    print("Score (deterministic actions, fresh meta-episodes of the train split):")
    print(f"  CEMRL {policy}  {score.line()}  [{seconds:.0f} s of training]")
    summary = {f"CEMRL {policy}": {**score.as_dict(), "train_seconds": seconds}}
    (run_dir / "scores.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"Wrote {run_dir}/model.zip; held-out tasks: sb3-memory evaluate {run_dir / 'model.zip'} --test-split")
    return 0


def evaluate_cemrl_run(args: argparse.Namespace, model_path: Path, config: dict[str, Any]) -> int:
    """``sb3-memory evaluate`` of a model that ``train --algo cemrl`` saved (its ``config.yml`` says so)."""
    ignored = [flag for flag, given in (("--meta-trials", args.meta_trials is not None),) if given]
    if ignored:
        raise UsageError(f"{', '.join(ignored)} does not apply to a CEMRL model (its meta-episodes are concurrent)")
    try:
        model = CEMRL.load(model_path, device=check_device(args.device))
    except Exception as error:  # a damaged or foreign zip: say which file and why
        raise UsageError(f"cannot load {model_path} as a CEMRL model: {error}") from error
    env_id = args.env or config["env"]
    import_gym_packages([*config.get("gym_packages", []), *args.gym_packages])
    env_kwargs = {**((config.get("env_kwargs") or {}) if env_id == config["env"] else {}), **dict(args.env_kwargs)}
    split = "test" if args.test_split else "train"
    tasks = _family(EnvSource(env_id, env_kwargs), split)
    seed = args.seed if args.seed is not None else int(config.get("seed", 0)) + EVAL_SEED_OFFSET
    try:
        score = evaluate_cemrl(model, tasks, args.episodes, seed)
    except ValueError as error:  # e.g. a split the family does not have
        raise UsageError(f"{env_id}: {error}") from error
    print(f"{model_path} on {env_id} ({split} split, deterministic actions): {score.line()}")
    return 0
