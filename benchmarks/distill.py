"""Actor-Learner Distillation against its actor and learner alone and Asymm. AC (thesis Fig. 7.1, 7.3, 7.4, 7.7).

Table ``distill`` (raw results in ``results/raw/distill/``). Every cell of the grid env x method x
seed trains for the env's budget of env steps and records, per window of ``window`` env steps, the
success rate of the training episodes that ended in it (stochastic actions, as the thesis's
curves) and the wall-clock seconds at its end; and the actor's env steps per second while acting
and the share of the run the learner spent not learning (the table under Fig. 7.1).

Methods (the thesis's models scaled down to two CPU cores; the GTrXL as in ``gtrxl_sample_efficiency``):

* ``LSTM``: MemoryPPO with a 32-unit LSTM (the thesis's I-Maze actor), its critic sharing the memory;
* ``GTrXL``: MemoryPPO with a 2-layer GTrXL (``d_model=64``, 4 heads x 16, ``mem_len=64``), shared;
* ``Asymm. AC``: MemoryPPO with the LSTM policy and a GTrXL critic (``critic_memory_class``);
* ``ALD``: :class:`~sb3_memory.ActorLearnerDistillation`, the LSTM as actor and the GTrXL as learner,
  one process (``backend="local"``), DpRL ratio 1, ``alpha_V = 0.1``;
* ablations on 9x9 only: ``ALD (DpRL 4)`` (Fig. 7.3) and ``ALD (no value distill.)`` (Fig. 7.7 left).

All share the PPO settings of :class:`Config`. Wall-clock is measured in one process per run with one
torch thread, the runs one after the other (``--workers 1``), on a CPU shared with other work: the
ratios between methods are what the table reports.

Run (from the repository root)::

    python benchmarks/distill.py            # I-Maze 9x9, 3 seeds: about an hour on 2 cores
    python benchmarks/distill.py --quick    # a few minutes
    python benchmarks/distill.py --full     # the thesis's scale (10M steps, 9x9, 15x15, Meta-Fetch): days
    python benchmarks/distill.py --acting 5    # acting speed of each model, 5 rounds back to back (a minute)
    python benchmarks/distill.py --ray-address ray://head:10001   # the cells as Ray tasks on a cluster
    python benchmarks/regenerate.py --tables distill

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, add_ray_arguments, grid, memory_ppo, run_grid

TABLE = "distill"

TRANSFORMER = dict(d_model=64, n_layers=2, n_heads=4, head_dim=16, mlp_dim=128, mem_len=64)
LSTM = dict(lstm_hidden_size=32, enable_critic_lstm=False, shared_lstm=True)
GTRXL = dict(memory_kwargs=TRANSFORMER, enable_critic_memory=False, shared_memory=True)
#: Method -> (kind, options). ``ppo``: (policy, policy_kwargs); ``ald``: ActorLearnerDistillation options.
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "LSTM": ("ppo", dict(policy="MlpLstmPolicy", policy_kwargs=LSTM)),
    "GTrXL": ("ppo", dict(policy="MlpGTrXLPolicy", policy_kwargs=GTRXL)),
    "Asymm. AC": (
        "ppo",
        dict(
            policy="MlpLstmPolicy",
            policy_kwargs=dict(lstm_hidden_size=32, critic_memory_class="GTrXLMemory", critic_memory_kwargs=TRANSFORMER),
        ),
    ),
    "ALD": ("ald", dict(dprl_ratio=1.0, value_distill_coef=0.1)),
    "ALD (DpRL 4)": ("ald", dict(dprl_ratio=4.0, value_distill_coef=0.1)),
    "ALD (no value distill.)": ("ald", dict(dprl_ratio=1.0, value_distill_coef=0.0)),
}
MAIN = ["LSTM", "GTrXL", "Asymm. AC", "ALD"]
ENVS: dict[str, dict[str, Any]] = {"sb3_memory/IMaze-v0": {}, "sb3_memory/IMaze15-v0": {}, "sb3_memory/MetaFetch-v0": {}}
BUDGETS = {"sb3_memory/IMaze-v0": 150_000, "sb3_memory/IMaze15-v0": 150_000, "sb3_memory/MetaFetch-v0": 150_000}
QUICK_BUDGETS = {env: 8_192 for env in ENVS}
FULL_BUDGETS = {env: 10_000_000 for env in ENVS}


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    n_envs: int = 16
    n_steps: int = 128
    batch_size: int = 256
    seq_len: int = 64
    n_epochs: int = 4
    learning_rate: float = 3e-4
    distill_learning_rate: float = 1e-3
    ent_coef: float = 0.01
    gamma: float = 0.99
    window: int = 10_000
    device: str = "cpu"
    #: I-Maze (9x9 and 15x15) ends at its horizon as the thesis's does, without reward (``terminated``),
    #: instead of the env's default truncation, which PPO bootstraps: on the 9x9 I-Maze the LSTM then
    #: reaches 95% in 9 of 10 seeds (``gtrxl_sample_efficiency``'s decided grid). Records without the
    #: field ran the truncating I-Maze.
    imaze_timeout_terminates: bool = True


def env_kwargs(env_id: str, settings: Config) -> dict[str, Any]:
    """The options of ``env_id`` under ``settings``: :data:`ENVS`' and, for I-Maze, its ending."""
    ending = {"timeout_terminates": True} if settings.imaze_timeout_terminates and "IMaze" in env_id else {}
    return {**ENVS[env_id], **ending}


def _resolve(policy_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Memory classes named by string (so that records stay JSON) -> the classes."""
    import sb3_memory.memory as memories

    return {k: getattr(memories, v) if k == "critic_memory_class" else v for k, v in policy_kwargs.items()}


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one cell; return its curve and timings (module level: it runs in a worker process)."""
    import time

    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory.envs  # noqa: F401  (registers the ids)
    from sb3_memory import ActorLearnerDistillation

    settings = Config(**config)
    kind, options = METHODS[cell.policy]

    class Curve(BaseCallback):
        """Success of the episodes ending in each window, the wall time at its end, acting time."""

        def __init__(self) -> None:
            super().__init__()
            self.window_end: list[int] = []
            self.seconds: list[float] = []
            self.success: list[float | None] = []
            self._current: list[float] = []
            self.acting = 0.0

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()

        def _on_rollout_start(self) -> None:
            self._rollout_start = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.acting += time.perf_counter() - self._rollout_start

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self._current.append(float(info["success"]))
            if self.num_timesteps >= (len(self.window_end) + 1) * settings.window:
                self.window_end.append(self.num_timesteps)
                self.seconds.append(time.perf_counter() - self.start)
                self.success.append(float(np.mean(self._current)) if self._current else None)
                self._current = []
            return True

    curve = Curve()
    cell_env_kwargs = env_kwargs(cell.env_id, settings)
    env = make_vec_env(cell.env_id, n_envs=settings.n_envs, seed=cell.seed, env_kwargs=cell_env_kwargs)
    start = time.perf_counter()
    if kind == "ppo":
        model = memory_ppo(options["policy"], env, settings, _resolve(options["policy_kwargs"]), cell.seed)
        model.learn(cell.budget, callback=curve)
        seconds = time.perf_counter() - start
        actor_sps = model.num_timesteps / curve.acting
        learner_idle = curve.acting / seconds  # MemoryPPO learns only between rollouts
    else:
        model = ActorLearnerDistillation(
            "MlpLstmPolicy",
            env,
            learner_policy="MlpGTrXLPolicy",
            policy_kwargs=LSTM,
            learner_policy_kwargs=GTRXL,
            n_steps=settings.n_steps,
            seq_len=settings.seq_len,
            learning_rate=settings.learning_rate,
            distill_learning_rate=settings.distill_learning_rate,
            n_epochs=settings.n_epochs,
            batch_size=settings.batch_size,
            distill_batch_size=settings.batch_size,
            ent_coef=settings.ent_coef,
            gamma=settings.gamma,
            seed=cell.seed,
            device=settings.device,
            **options,
        )
        model.learn(cell.budget, callback=curve)
        seconds = time.perf_counter() - start
        actor_sps = model.timings["actor_steps_per_second"]
        learner_idle = model.timings["learner_idle_fraction"]
    env.close()
    return {
        "window_end": curve.window_end,
        "window_seconds": curve.seconds,
        "success": curve.success,
        "seconds": seconds,
        "fps": model.num_timesteps / seconds,
        "actor_steps_per_second": actor_sps,
        "learner_idle_fraction": learner_idle,
        "dprl_ratio": model.timings.get("dprl_ratio") if kind == "ald" else None,
        "method": {"kind": kind, **options},
        "env_kwargs": cell_env_kwargs,
    }


#: ``--acting``: the models whose acting speed is timed back to back in one process (the table under Fig. 7.1).
ACTING = ("LSTM", "GTrXL", "Asymm. AC", "ALD actor")


def time_acting(env_id: str, repetitions: int, config: dict[str, Any]) -> dict[str, Any]:
    """Env steps per second of acting only, each model in turn, ``repetitions`` rounds, in this process.

    MemoryPPO's ``collect_rollouts`` for the baselines (the GTrXL critic of Asymm. AC acts too: it
    gives the values of GAE), ALD's actor process for ALD; one rollout of ``n_envs x n_steps`` steps each.
    """
    import time

    import torch as th
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory.envs  # noqa: F401  (registers the ids)
    from sb3_memory import ActorLearnerDistillation
    from sb3_memory.distill.processes import ActorProcess

    th.set_num_threads(1)
    settings = Config(**config)
    models: dict[str, Any] = {}
    for name in ACTING:
        env = make_vec_env(env_id, n_envs=settings.n_envs, seed=0, env_kwargs=ENVS[env_id])
        if name == "ALD actor":
            ald = ActorLearnerDistillation(
                "MlpLstmPolicy", env, policy_kwargs=LSTM, learner_policy_kwargs=GTRXL, seed=0, device="cpu"
            )
            models[name] = ActorProcess(ald.policy, env, stream=0, gamma=settings.gamma)
        else:
            _, options = METHODS[name]
            model = memory_ppo(options["policy"], env, settings, _resolve(options["policy_kwargs"]), 0)
            model._setup_learn(settings.n_steps * settings.n_envs, None)
            models[name] = model
    rounds: list[dict[str, float]] = []
    for _ in range(repetitions):
        speeds = {}
        for name, model in models.items():
            start = time.perf_counter()
            if name == "ALD actor":
                model.collect(settings.n_steps, settings.seq_len)
            else:
                callback = CallbackList([])
                callback.init_callback(model)
                model.collect_rollouts(model.env, callback, model.rollout_buffer, settings.n_steps)
            speeds[name] = settings.n_steps * settings.n_envs / (time.perf_counter() - start)
        rounds.append(speeds)
    return {"rounds": rounds}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help=f"budgets {QUICK_BUDGETS} (a few minutes)")
    budget.add_argument("--full", action="store_true", help=f"the thesis's scale: budgets {FULL_BUDGETS} (days on 2 cores)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--envs", nargs="+", default=["sb3_memory/IMaze-v0"], choices=list(ENVS))
    parser.add_argument("--methods", nargs="+", default=MAIN, choices=list(METHODS))
    parser.add_argument("--budget", type=int, default=None, help="env steps per run (default: the env's budget)")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1: wall-clock is compared)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    add_ray_arguments(parser)
    parser.add_argument("--acting", type=int, default=0, metavar="N", help="instead: time acting only, N rounds of each model")
    args = parser.parse_args(argv)
    if args.acting:
        from common import append_record, machine, new_results_file, source, utc_now, versions

        config = dataclasses.asdict(Config())
        for env_id in args.envs:
            metrics = time_acting(env_id, args.acting, config)
            record = {"table": TABLE, "kind": "acting", "env_id": env_id, "config": config, "metrics": metrics}
            with new_results_file(args.out).open("a", encoding="utf-8") as file:
                stamp = {"versions": versions(), "machine": machine(), "source": source(), "time": utc_now()}
                append_record(file, {**record, **stamp})
            print(env_id, metrics)
        return
    budgets = QUICK_BUDGETS if args.quick else FULL_BUDGETS if args.full else BUDGETS
    if args.budget is not None:
        budgets = {env: args.budget for env in ENVS}
    config = dataclasses.asdict(
        Config(window=2_048, n_envs=8, n_steps=64) if args.quick else Config(window=100_000) if args.full else Config()
    )
    # Seed-major order: an interrupted run has whole seeds of every method.
    cells = sorted(
        grid(args.envs, args.methods, args.seeds, budgets), key=lambda c: (c.env_id, c.seed, args.methods.index(c.policy))
    )
    run_grid(
        cells,
        train_cell,
        table=TABLE,
        kind="learning",
        config=config,
        out=args.out,
        workers=args.workers,
        ray=args.ray,
        ray_address=args.ray_address,
    )


if __name__ == "__main__":
    main()
