"""RL² on Meta-World ML1 reach (and on MultiReacher): MemoryPPO + GRU + MetaEpisode, per-trial success.

One run trains MemoryPPO (``MultiInputGruPolicy``) on ``MetaEpisode(ML1 reach-v3, n_trials)`` for
``timesteps`` env steps per seed, then meta-evaluates (:func:`sb3_memory.evaluation.evaluate_meta`,
deterministic actions) on goals of the train and the test split and records the success of every
trial. Each record also carries the published RL² numbers of the Meta-World paper (ML10/ML45: a
different benchmark, context only). The same run measures raw env steps/s of ``reach-v3`` and of
highway-env's ``highway-fast-v0`` (random actions, single process).

``--env multireacher`` runs the same on the smallest continuous-state meta-task of the package,
``MultiReacher`` (3 visible targets, the good one hidden and kept across the trials): there the
first trial can only guess, so adaptation shows as success rising over the trials.

**Truncated BPTT must cross the trial boundaries.** MemoryPPO back-propagates through chunks of
``seq_len`` steps that start every ``seq_len`` steps of a rollout. Meta-World's trials always last
``max_episode_steps`` steps, so with ``seq_len = max_episode_steps`` every chunk is exactly one trial:
the memory state is carried into the next trial but no gradient ever reaches across, and what a
trial writes to memory cannot be trained for the trials after it. The budgets here use whole
meta-episodes as chunks; :func:`cut_trial_boundaries` checks a configuration.

Run (from the repository root)::

    python benchmarks/rl2_metaworld.py            # default budget (about 35 minutes a seed on 2 CPU cores)
    python benchmarks/rl2_metaworld.py --quick    # a few minutes
    python benchmarks/rl2_metaworld.py --full     # Meta-World's own horizon and all 50 goals per split: days
    python benchmarks/rl2_metaworld.py --env multireacher  # MultiReacher, about 2 minutes a seed
    python benchmarks/regenerate.py --tables rl2_metaworld

A rerun skips the seeds whose record (same config) already exists.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from common import RAW, append_record, machine, new_results_file, source, utc_now, versions
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_memory import MemoryPPO
from sb3_memory.evaluation import MetaEvaluation, evaluate_meta
from sb3_memory.tasks import MetaWorldTasks, TaskDistribution, TaskEnvTasks
from sb3_memory.wrappers import MetaEpisode

TABLE = "rl2_metaworld"

#: Meta-World paper (Yu et al., 2019), RL² meta-train / meta-test success: ML10 and ML45, not ML1.
PUBLISHED_RL2 = {"ML10": {"train": 0.869, "test": 0.358}, "ML45": {"train": 0.70, "test": 0.333}}


ENVS = ("metaworld", "multireacher")


@dataclasses.dataclass(frozen=True)
class Config:
    """One run's settings (the table header prints them).

    ``n_steps = seq_len = n_trials * max_episode_steps``: every rollout holds one meta-episode per env
    and every BPTT chunk a whole meta-episode, so gradients reach across the trial boundaries.
    """

    env_name: str = "reach-v3"
    n_trials: int = 4
    max_episode_steps: int = 100  # Meta-World's horizon is 500; shorter trials fit the CPU budget
    timesteps: int = 1_500_000
    n_envs: int = 8
    n_steps: int = 400
    batch_size: int = 800
    seq_len: int = 400
    n_epochs: int = 5
    learning_rate: float = 3e-4
    ent_coef: float = 0.0
    gamma: float = 0.99
    hidden_size: int = 128
    eval_tasks: int = 20
    device: str = "cpu"
    #: ``"metaworld"`` (ML1 of ``env_name``) or ``"multireacher"`` (``MultiReacher(**env_kwargs)``).
    env: str = "metaworld"
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)


QUICK = dataclasses.replace(Config(), timesteps=16_000, eval_tasks=8)
#: ``--full``: the thesis has no Meta-World experiment, so the benchmark's own scale: trials of Meta-World's
#: 500-step horizon, evaluation on all 50 goals of each split, and 20M env steps per seed (our choice: 10,000
#: meta-episodes, 13x the default budget; the published RL² runs are far larger).
FULL = dataclasses.replace(
    Config(), max_episode_steps=500, timesteps=20_000_000, n_steps=2000, batch_size=4000, seq_len=2000, eval_tasks=50
)
#: MultiReacher (thesis §5.3's 3-Reacher): 3 visible targets, the good one (+1) hidden and kept for the 3
#: trials of a meta-episode. The wrong targets give 0 rather than the thesis's -1, whose expected return of a
#: guess (-1/3) makes doing nothing the optimum RL² falls into (the package's ``MultiReacher.yml`` makes the
#: same choice). A trial ends at the first target reached (or after 100 steps), so its boundaries fall
#: anywhere in a chunk. The settings of ``MultiReacher.yml`` (``ent_coef=0.01``, 4 epochs, 300,000 steps),
#: with chunks of a meta-episode's longest length. The best meta-policy scores 1/3, 2/3, 1 over the trials.
MULTIREACHER = Config(
    env="multireacher",
    env_name="MultiReacher",
    env_kwargs={"n_targets": 3, "bad_reward": 0.0},
    n_trials=3,
    max_episode_steps=100,
    timesteps=300_000,
    n_steps=300,
    batch_size=1200,
    seq_len=300,
    n_epochs=4,
    ent_coef=0.01,
    eval_tasks=100,
)
MULTIREACHER_QUICK = dataclasses.replace(MULTIREACHER, timesteps=24_000, eval_tasks=20)


def cut_trial_boundaries(config: Config) -> list[int]:
    """The trial boundaries at which truncated BPTT cuts the gradient, for trials of fixed length.

    A rollout holds ``n_steps`` steps per env and MemoryPPO cuts it into chunks of ``seq_len`` steps
    from its first step; the envs' meta-episodes of ``n_trials * max_episode_steps`` steps start
    together at the first step of training (Meta-World's trials never end early). A trial boundary
    that falls on a chunk start is one no gradient crosses: the memory there is trained for nothing
    that happens after it.

    :return: the positions (env steps from the start of training, over one period of the two
        patterns) of the trial boundaries, not meta-episode ends, that are chunk starts; empty when
        every trial boundary lies inside a chunk.
    """
    meta_episode = config.n_trials * config.max_episode_steps
    period = math.lcm(config.n_steps, meta_episode)
    chunk_starts = {
        rollout + start for rollout in range(0, period, config.n_steps) for start in range(0, config.n_steps, config.seq_len)
    }
    boundaries = [step for step in range(config.max_episode_steps, period, config.max_episode_steps) if step % meta_episode]
    return [step for step in boundaries if step in chunk_starts]


def check_config(config: Config) -> None:
    """Refuse a configuration whose BPTT chunks never reach across a trial boundary (see :func:`cut_trial_boundaries`)."""
    if config.env not in ENVS:
        raise ValueError(f"env must be one of {ENVS}, got {config.env!r}")
    cut = cut_trial_boundaries(config) if config.env == "metaworld" else []
    if cut:
        raise ValueError(
            f"seq_len={config.seq_len} with n_steps={config.n_steps} starts a BPTT chunk at the trial boundaries {cut[:4]} "
            f"of {config.n_trials} trials of {config.max_episode_steps} steps: no gradient would cross them and RL² could "
            f"not learn to adapt; use seq_len = n_steps = n_trials * max_episode_steps "
            f"({config.n_trials * config.max_episode_steps})"
        )


def task_splits(config: Config) -> tuple[TaskDistribution[Any], TaskDistribution[Any], Callable[[], Any]]:
    """The train and test tasks of ``config.env`` and the factory of its inner env."""
    if config.env == "metaworld":
        train: TaskDistribution[Any] = MetaWorldTasks("ML1", config.env_name, "train", max_episode_steps=config.max_episode_steps)
        return train, train.with_split("test"), train.make_env  # type: ignore[attr-defined]
    from sb3_memory.envs import MultiReacher

    kwargs = {"horizon": config.max_episode_steps, **config.env_kwargs}
    train = TaskEnvTasks.from_class(MultiReacher, split="train", **kwargs)
    return train, train.with_split("test"), train.make_env


def train_and_evaluate(config: Config, seed: int) -> dict[str, Any]:
    check_config(config)
    th.manual_seed(seed)
    train_tasks, test_tasks, make_inner = task_splits(config)

    def make() -> MetaEpisode:
        return MetaEpisode(make_inner(), train_tasks, config.n_trials)

    env = DummyVecEnv([make] * config.n_envs)
    env.seed(seed)
    model = MemoryPPO(
        "MultiInputGruPolicy",
        env,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        seq_len=config.seq_len,
        n_epochs=config.n_epochs,
        learning_rate=config.learning_rate,
        ent_coef=config.ent_coef,
        gamma=config.gamma,
        policy_kwargs=dict(lstm_hidden_size=config.hidden_size),
        seed=seed,
        device=config.device,
    )
    start = time.perf_counter()
    model.learn(config.timesteps)
    train_seconds = time.perf_counter() - start
    metrics: dict[str, Any] = {"train_seconds": train_seconds, "fps": config.timesteps / train_seconds}
    for name, tasks in (("train", train_tasks), ("test", test_tasks)):
        # Batched over n_envs meta-episodes: the same results as one at a time, in less time.
        result = evaluate_meta(
            model, make_inner, tasks, n_tasks=config.eval_tasks, n_trials=config.n_trials, n_envs=config.n_envs, seed=seed + 1000
        )
        metrics[f"{name}_success_per_trial"] = result.success_rate.tolist()
        metrics[f"{name}_return_per_trial"] = result.mean_return.tolist()
        metrics.update({f"{name}_{key}": value for key, value in adaptation_metrics(result, config).items()})
    env.close()
    return metrics


def adaptation_metrics(result: MetaEvaluation, config: Config) -> dict[str, Any]:
    """What the per-task trials say about adaptation, beyond the success rate of each trial.

    ``identical_trials``: the share of tasks whose every trial has the first one's success (a policy
    whose memory does not change its behaviour from one trial to the next scores 1). MultiReacher only
    (its trials end at the first target reached, so a trial shorter than the horizon reached one):
    ``reached_per_trial``, the share of trials that reached any target; ``success_after_success``,
    the share of trials after a successful one that succeed (stay: 1 at best); ``success_after_miss``,
    the share of trials after one that reached a wrong target that succeed (switch: 1/2 or more at
    best with 3 targets, about a third of ``reached`` without memory).
    """
    successes = result.successes
    metrics: dict[str, Any] = {"identical_trials": float(np.mean((successes == successes[:, :1]).all(axis=1)))}
    if config.env != "multireacher":
        return metrics
    reached = result.lengths < config.max_episode_steps
    hit = successes[:, :-1] == 1
    miss = reached[:, :-1] & ~hit
    after = successes[:, 1:] == 1
    metrics["reached_per_trial"] = reached.mean(axis=0).tolist()
    metrics["success_after_success"] = float(after[hit].mean()) if hit.any() else None
    metrics["success_after_miss"] = float(after[miss].mean()) if miss.any() else None
    return metrics


def env_steps_per_second(n_steps: int, env: str = "metaworld") -> list[dict[str, Any]]:
    """Raw steps/s, random actions, resets included: reach-v3 (Meta-World) and highway-fast-v0 (highway-env),
    or MultiReacher for ``env="multireacher"``."""
    records = []
    tasks = MetaWorldTasks("ML1", "reach-v3")
    factories: list[tuple[str, Any, int]] = []
    if env == "multireacher":
        from sb3_memory.envs import MultiReacher

        factories.append(("sb3_memory/MultiReacher", MultiReacher, n_steps))
    else:
        factories.append(("metaworld/reach-v3", tasks.make_env, n_steps))
        try:
            from sb3_memory.tasks import HighwayTasks

            factories.append(("highway-fast-v0", HighwayTasks().make_env, max(n_steps // 10, 50)))
        except ImportError:
            pass
    for env_id, make, steps in factories:
        env = make()
        if env_id.startswith("metaworld"):
            env.set_task(tasks.tasks[0])
        env.reset(seed=0)
        env.action_space.seed(0)
        start = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        seconds = time.perf_counter() - start
        env.close()
        records.append({"kind": "env_speed", "env_id": env_id, "n_steps": steps, "steps_per_second": steps / seconds})
    return records


def done_seeds(folder: Path, config: dict[str, Any]) -> set[int]:
    seeds = set()
    for path in folder.glob("*.jsonl"):
        for line in path.read_text(encoding="utf-8").splitlines():
            record = json.loads(line) if line.strip() else {}
            if record.get("kind") == "rl2" and record.get("config") == config:
                seeds.add(int(record["seed"]))
    return seeds


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help=f"{QUICK.timesteps:,} steps per seed (a few minutes)")
    budget.add_argument(
        "--full",
        action="store_true",
        help=f"Meta-World's scale (the thesis has none): trials of {FULL.max_episode_steps} steps, {FULL.eval_tasks} goals "
        f"per split, {FULL.timesteps:,} steps per seed (days on 2 cores)",
    )
    parser.add_argument(
        "--env",
        choices=ENVS,
        default="metaworld",
        help="metaworld: ML1 reach-v3; multireacher: MultiReacher with 3 targets "
        f"({MULTIREACHER.timesteps:,} steps per seed, --quick {MULTIREACHER_QUICK.timesteps:,}; no --full)",
    )
    parser.add_argument("--timesteps", type=int, help="env steps per seed (overrides the budget)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--env-steps", type=int, default=1000, help="steps of the env-speed measurement")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    if args.env == "multireacher":
        if args.full:
            parser.error("--full is Meta-World's scale; MultiReacher has the default and --quick budgets")
        config = MULTIREACHER_QUICK if args.quick else MULTIREACHER
    else:
        config = QUICK if args.quick else FULL if args.full else Config()
    if args.timesteps:
        config = dataclasses.replace(config, timesteps=args.timesteps)
    config_dict = dataclasses.asdict(config)
    todo = [seed for seed in args.seeds if seed not in done_seeds(args.out, config_dict)]
    path = new_results_file(args.out)
    stamp = {"versions": versions(), "machine": machine(), "source": source(), "torch_threads": th.get_num_threads()}
    with path.open("w", encoding="utf-8") as file:
        for record in env_steps_per_second(args.env_steps, config.env):
            append_record(file, {**record, **stamp, "time": utc_now()})
            print(f"{record['env_id']}: {record['steps_per_second']:,.0f} steps/s")
        for seed in todo:
            start = time.perf_counter()
            metrics = train_and_evaluate(config, seed)
            record = {
                "kind": "rl2",
                "budget": "custom" if args.timesteps else "quick" if args.quick else "full" if args.full else "default",
                "config": config_dict,
                "seed": seed,
                "metrics": metrics,
                "wall_seconds": time.perf_counter() - start,
                "published_rl2": PUBLISHED_RL2,
                **stamp,
                "time": utc_now(),
            }
            append_record(file, record)
            train, test = (np.round(metrics[f"{split}_success_per_trial"], 2) for split in ("train", "test"))
            print(f"seed {seed}: success per trial, train {train} test {test}")
            if "test_reached_per_trial" in metrics:
                print(f"  test: reached a target per trial {np.round(metrics['test_reached_per_trial'], 2)}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
