"""CEMRL against RL² and ERL² on 10-Monty-Hall, with the ablations (thesis Tables 5.1-5.2), at a CPU budget.

Table ``cemrl`` (raw results in ``results/raw/cemrl/``). Every cell trains one agent for its
budget of env steps and records, per update, the exploit success rate, the exploit return and the
unique goals (doors) entered during exploration of that update's batch of meta-episodes (sampled
actions, as the learning curves of Fig. 5.5).

* ``CEMRL-<scheme>``: :class:`sb3_memory.CEMRL` (Meta-LSTM, A2C) with reward scheme ``max``,
  ``stdev``, ``max+stdev`` or ``zero``; ``-nodiv`` without the divergence loss (Table 5.2).
* ``RL2`` / ``ERL2``: :class:`sb3_memory.MemoryPPO` in its A2C setting (one epoch, one minibatch of
  the whole rollout, no advantage normalisation, ``gae_lambda=1``: the clipped loss's gradient at
  ratio 1 is the actor-critic gradient, one Adam step per batch as CEMRL takes) with an LSTM
  policy on ``MetaEpisode(MontyHall(10), n_trials=K + 1)`` (ERL²: ``n_exploit=1``). Both sides
  play ``n_envs`` meta-episodes of ``K + 1`` one-step trials per update, so updates and env steps
  match. The baselines' LSTM is shared by explore and exploit trials (an exploit flag is in its
  input); the thesis separates them.

Run (from the repository root)::

    python benchmarks/cemrl.py             # 10-Monty-Hall, Table 5.1's rows, 3 seeds, 2,000 updates each
    python benchmarks/cemrl.py --quick     # 3-Monty-Hall, 2 models, 1 seed, a minute
    python benchmarks/regenerate.py --tables cemrl

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, grid, run_grid

TABLE = "cemrl"
MODELS = ("RL2", "ERL2", "CEMRL-max", "CEMRL-stdev", "CEMRL-max+stdev", "CEMRL-zero", "CEMRL-max-nodiv")


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    n_doors: int = 10
    n_explore: int = 9
    n_envs: int = 16
    learning_rate: float = 1e-3
    ent_coef: float = 0.05
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    gamma: float = 0.99
    divergence: str = "js"
    divergence_coef: float = 1.0
    hidden_size: int = 64
    meta_hidden_size: int = 128
    baseline_hidden_size: int = 128
    #: CEMRL's exploit entropy coefficient, decayed geometrically from start to end over the run
    #: (``sb3_memory.cemrl.GeometricSchedule``: at a fixed 0.05 the exploit collapsed to the NOOP).
    exploit_ent_start: float = 1.0
    exploit_ent_end: float = 0.01
    #: CEMRL's exploit policy head gain and the layer-normalised head inputs (``CEMRLPolicy``'s
    #: ``normalize_slots`` / ``normalize_exploit``): without them the channel lost the explore rewards.
    exploit_pi_gain: float = 1.0
    normalize: bool = True


QUICK = {"budget": 20_000, "seeds": [0], "models": ["ERL2", "CEMRL-max"], "config": dict(n_doors=3, n_explore=2)}
DEFAULT = {"budget": 320_000, "seeds": [0, 1, 2], "models": list(MODELS[:4]), "config": {}}


def _train_cemrl(cell: Cell, settings: Config) -> dict[str, list[float]]:
    from sb3_memory import CEMRL
    from sb3_memory.cemrl import GeometricSchedule
    from sb3_memory.envs import MontyHall
    from sb3_memory.tasks import TaskEnvTasks

    scheme = cell.policy.removeprefix("CEMRL-").removesuffix("-nodiv")
    curves: dict[str, list[float]] = {"success": [], "exploit_return": [], "goals": []}

    def record(local_vars: dict[str, Any], _: dict[str, Any]) -> bool:
        rollout = local_vars["rollout"]
        curves["success"].append(float(rollout.exploit_success.mean()))
        curves["exploit_return"].append(float(rollout.exploit_return.mean()))
        curves["goals"].append(float(rollout.unique_goals.mean()))
        return True

    model = CEMRL(
        "MetaLSTM",
        TaskEnvTasks.from_class(MontyHall, n_doors=settings.n_doors),
        n_explore=settings.n_explore,
        n_envs=settings.n_envs,
        learning_rate=settings.learning_rate,
        gamma=settings.gamma,
        ent_coef=settings.ent_coef,
        exploit_ent_coef=GeometricSchedule(settings.exploit_ent_start, settings.exploit_ent_end),
        vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm,
        reward_scheme=scheme,
        divergence=settings.divergence,
        divergence_coef=0.0 if cell.policy.endswith("-nodiv") else settings.divergence_coef,
        policy_kwargs={
            "hidden_size": settings.hidden_size,
            "meta_hidden_size": settings.meta_hidden_size,
            "exploit_pi_gain": settings.exploit_pi_gain,
            "normalize_slots": settings.normalize,
            "normalize_exploit": settings.normalize,
        },
        seed=cell.seed,
    )
    model.learn(cell.budget, callback=record, log_interval=None)
    return curves


def _train_baseline(cell: Cell, settings: Config) -> dict[str, list[float]]:
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_memory import MemoryPPO, MetaEpisode
    from sb3_memory.envs import MontyHall

    trials = settings.n_explore + 1
    n_exploit = 1 if cell.policy == "ERL2" else None
    env = make_vec_env(
        lambda: MetaEpisode(MontyHall(n_doors=settings.n_doors), n_trials=trials, n_exploit=n_exploit),
        n_envs=settings.n_envs,
        seed=cell.seed,
    )
    curves: dict[str, list[float]] = {"success": [], "exploit_return": [], "goals": []}

    class Record(BaseCallback):
        """Per update: the meta-episodes that ended in its rollout (exactly n_envs: trials are one step)."""

        def _on_rollout_start(self) -> None:
            self.batch: dict[str, list[float]] = {key: [] for key in curves}
            self.goals: list[set[int]] = [set() for _ in range(settings.n_envs)]

        def _on_step(self) -> bool:
            for i, info in enumerate(self.locals["infos"]):
                if info.get("trial", 0) < trials - 1 and info.get("goal_entered", -1) >= 0:
                    self.goals[i].add(int(info["goal_entered"]))
                if "meta_episode" in info:
                    self.batch["success"].append(float(info["meta_episode"]["successes"][-1]))
                    self.batch["exploit_return"].append(float(info["meta_episode"]["returns"][-1]))
                    self.batch["goals"].append(float(len(self.goals[i])))
                    self.goals[i] = set()
            return True

        def _on_rollout_end(self) -> None:
            for key, values in self.batch.items():
                curves[key].append(float(np.mean(values)) if values else float("nan"))

    model = MemoryPPO(
        "MultiInputLstmPolicy",
        env,
        n_steps=trials,
        batch_size=trials * settings.n_envs,
        seq_len=trials,
        n_epochs=1,
        learning_rate=settings.learning_rate,
        ent_coef=settings.ent_coef,
        vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm,
        gamma=settings.gamma,
        gae_lambda=1.0,
        normalize_advantage=False,
        policy_kwargs={"lstm_hidden_size": settings.baseline_hidden_size},
        seed=cell.seed,
        device="cpu",
    )
    model.learn(cell.budget, callback=Record())
    return curves


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one model for the cell's budget; the per-update curves (module level: runs in a worker)."""
    settings = Config(**config)
    curves = _train_baseline(cell, settings) if cell.policy in ("RL2", "ERL2") else _train_cemrl(cell, settings)
    return {**curves, "updates": len(curves["success"]), "meta_episodes_per_update": settings.n_envs}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3-Monty-Hall, 2 models, one seed, 20k steps")
    parser.add_argument("--budget", type=int, default=None, help="env steps per run (default 320k: 2,000 updates)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 0 1 2)")
    parser.add_argument("--models", nargs="+", default=None, choices=list(MODELS))
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1: the machine is shared)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    chosen = QUICK if args.quick else DEFAULT
    config = dataclasses.asdict(Config(**chosen["config"]))
    label = f"{config['n_doors']}-MontyHall"
    cells = grid([label], args.models or chosen["models"], args.seeds or chosen["seeds"], args.budget or chosen["budget"])
    cells.sort(key=lambda c: (c.seed, MODELS.index(c.policy)))  # seed 0 of every model first: a table early
    run_grid(cells, train_cell, table=TABLE, kind="learning", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
