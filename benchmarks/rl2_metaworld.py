"""RL² on Meta-World ML1 reach: MemoryPPO + GRU + MetaEpisode, per-trial success on train and test goals.

One run trains MemoryPPO (``MultiInputGruPolicy``) on ``MetaEpisode(ML1 reach-v3, n_trials)`` for
``timesteps`` env steps per seed, then meta-evaluates (:func:`sb3_memory.evaluation.evaluate_meta`,
deterministic actions) on goals of the train and the test split and records the success of every
trial. Each record also carries the published RL² numbers of the Meta-World paper (ML10/ML45: a
different benchmark, context only). The same run measures raw env steps/s of ``reach-v3`` and of
highway-env's ``highway-fast-v0`` (random actions, single process).

Run (from the repository root)::

    python benchmarks/rl2_metaworld.py            # default budget (about an hour on 2 CPU cores)
    python benchmarks/rl2_metaworld.py --quick    # a few minutes
    python benchmarks/rl2_metaworld.py --full     # Meta-World's own horizon and all 50 goals per split: days
    python benchmarks/regenerate.py --tables rl2_metaworld

A rerun skips the seeds whose record (same config) already exists.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from common import RAW, append_record, machine, new_results_file, source, utc_now, versions
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_memory import MemoryPPO
from sb3_memory.evaluation import evaluate_meta
from sb3_memory.tasks import MetaWorldTasks
from sb3_memory.wrappers import MetaEpisode

TABLE = "rl2_metaworld"

#: Meta-World paper (Yu et al., 2019), RL² meta-train / meta-test success: ML10 and ML45, not ML1.
PUBLISHED_RL2 = {"ML10": {"train": 0.869, "test": 0.358}, "ML45": {"train": 0.70, "test": 0.333}}


@dataclasses.dataclass(frozen=True)
class Config:
    """One run's settings (the table header prints them)."""

    env_name: str = "reach-v3"
    n_trials: int = 4
    max_episode_steps: int = 100  # Meta-World's horizon is 500; shorter trials fit the CPU budget
    timesteps: int = 1_500_000
    n_envs: int = 8
    n_steps: int = 200
    batch_size: int = 800
    seq_len: int = 100
    n_epochs: int = 5
    learning_rate: float = 3e-4
    ent_coef: float = 0.0
    gamma: float = 0.99
    hidden_size: int = 128
    eval_tasks: int = 20
    device: str = "cpu"


QUICK = dataclasses.replace(Config(), timesteps=16_000, eval_tasks=8)
#: ``--full``: the thesis has no Meta-World experiment, so the benchmark's own scale: trials of Meta-World's
#: 500-step horizon, evaluation on all 50 goals of each split, and 20M env steps per seed (our choice: 10,000
#: meta-episodes, 13x the default budget; the published RL² runs are far larger).
FULL = dataclasses.replace(
    Config(), max_episode_steps=500, timesteps=20_000_000, n_steps=500, batch_size=2000, seq_len=250, eval_tasks=50
)


def train_and_evaluate(config: Config, seed: int) -> dict[str, Any]:
    th.manual_seed(seed)
    train_tasks = MetaWorldTasks("ML1", config.env_name, "train", max_episode_steps=config.max_episode_steps)
    test_tasks = train_tasks.with_split("test")

    def make() -> MetaEpisode:
        return MetaEpisode(train_tasks.make_env(), train_tasks, config.n_trials)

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
        result = evaluate_meta(
            model, train_tasks.make_env, tasks, n_tasks=config.eval_tasks, n_trials=config.n_trials, seed=seed + 1000
        )
        metrics[f"{name}_success_per_trial"] = result.success_rate.tolist()
        metrics[f"{name}_return_per_trial"] = result.mean_return.tolist()
    env.close()
    return metrics


def env_steps_per_second(n_steps: int) -> list[dict[str, Any]]:
    """Raw steps/s of reach-v3 (Meta-World) and highway-fast-v0 (highway-env), random actions, resets included."""
    records = []
    tasks = MetaWorldTasks("ML1", "reach-v3")
    factories: list[tuple[str, Any, int]] = [("metaworld/reach-v3", tasks.make_env, n_steps)]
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
    parser.add_argument("--timesteps", type=int, help="env steps per seed (overrides the budget)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--env-steps", type=int, default=1000, help="steps of the env-speed measurement")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    config = QUICK if args.quick else FULL if args.full else Config()
    if args.timesteps:
        config = dataclasses.replace(config, timesteps=args.timesteps)
    config_dict = dataclasses.asdict(config)
    todo = [seed for seed in args.seeds if seed not in done_seeds(args.out, config_dict)]
    path = new_results_file(args.out)
    stamp = {"versions": versions(), "machine": machine(), "source": source(), "torch_threads": th.get_num_threads()}
    with path.open("w", encoding="utf-8") as file:
        for record in env_steps_per_second(args.env_steps):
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
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
