"""CEMRL against RL² and ERL² on 10-Monty-Hall, 3-Color-Choice and 3-Reacher (thesis Tables 5.1-5.2, Fig. 5.6), at a CPU budget.

Table ``cemrl`` (raw results in ``results/raw/cemrl/``). Every cell trains one agent for its
budget of env steps and records, per update, the exploit success rate, the exploit return and the
unique goals (doors, coloured goals, targets) entered during exploration of that update's batch of
meta-episodes (sampled actions, as the learning curves of Fig. 5.5), and the env steps so far.

* ``CEMRL-<scheme>``: :class:`sb3_memory.CEMRL` (Meta-LSTM, A2C) with reward scheme ``max``,
  ``stdev``, ``max+stdev`` or ``zero``; ``-nodiv`` without the divergence loss (Table 5.2).
* ``RL2`` / ``ERL2``: :class:`sb3_memory.MemoryPPO` in its A2C setting (one epoch, one minibatch of
  the whole rollout, no advantage normalisation, ``gae_lambda=1``: the clipped loss's gradient at
  ratio 1 is the actor-critic gradient, one Adam step per batch as CEMRL takes) with an LSTM
  policy on ``MetaEpisode(env, n_trials=K + 1)`` (ERL²: ``n_exploit=1``). The baselines' LSTM is
  shared by explore and exploit trials (an exploit flag is in its input); the thesis separates them.

``--task``:

* ``monty-hall`` (default): ``MontyHall(10)``, K = 9. Both sides play ``n_envs`` meta-episodes of
  ``K + 1`` one-step trials per update, so updates and env steps match.
* ``color-choice``: ``ColorChoice(n_goals=3)`` (its 5 x 5 RGB view in front of the agent, the
  "pixels" of Fig. 5.4, flattened into the memories' input: 75 numbers need no CNN), K = 2.
* ``reacher``: ``MultiReacher(n_targets=3)``, torques ``MultiDiscrete([3, 3])`` = {-1, 0, 1} per
  joint as the thesis's, K = 2.

  On these two, sub-episodes last up to the env's horizon (50 / 100 steps) and end at a goal, so an
  update's env steps vary: CEMRL's update is ``n_envs`` concurrent meta-episodes, a baseline's is a
  rollout of ``(K + 1) x horizon`` steps per env (one longest meta-episode), recording the
  meta-episodes that ended in it. Runs of one task have the same env-step budget. They also record
  the goal coverage of Fig. 5.6 over the training meta-episodes of the last ``coverage_share`` of
  the budget (sampled actions, the policy near its final one; the thesis sampled 40,000
  meta-episodes of the trained model): per goal cell (Color-Choice: the room cell; Reacher: the
  target's position on a ``coverage_bins`` x ``coverage_bins`` grid over the target square, +y
  up), how often a goal was placed there and how often the explore phase entered it.

Run (from the repository root)::

    python benchmarks/cemrl.py                        # 10-Monty-Hall, Table 5.1's rows, 3 seeds, 2,000 updates each
    python benchmarks/cemrl.py --task color-choice    # 3-Color-Choice: RL2, ERL2, CEMRL-max, 3 seeds (~40 min of one core)
    python benchmarks/cemrl.py --task reacher         # 3-Reacher: the same (~40 min of one core)
    python benchmarks/cemrl.py --quick [--task ...]   # 2 models, 1 seed, about a minute
    python benchmarks/regenerate.py --tables cemrl

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from common import RAW
from harness import Cell, grid, run_grid

TABLE = "cemrl"
MODELS = ("RL2", "ERL2", "CEMRL-max", "CEMRL-stdev", "CEMRL-max+stdev", "CEMRL-zero", "CEMRL-max-nodiv")
TASKS = ("monty-hall", "color-choice", "reacher")
#: The cell env_id of each goal task (Monty-Hall's is ``<n_doors>-MontyHall``, as its first records).
GOAL_TASK_LABELS = {"color-choice": "ColorChoice", "reacher": "Reacher"}


@dataclasses.dataclass(frozen=True)
class Settings:
    """The training settings every task shares (defaults: those of the 10-Monty-Hall runs)."""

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


@dataclasses.dataclass(frozen=True)
class Config(Settings):
    """The settings of every N-Monty-Hall cell (the table header prints them; the keys of its first records)."""

    n_doors: int = 10


@dataclasses.dataclass(frozen=True)
class GoalTaskConfig(Settings):
    """The settings of every 3-Color-Choice or 3-Reacher cell.

    :param task: ``"color-choice"`` or ``"reacher"``.
    :param n_goals: goals (ColorChoice's ``n_goals``, MultiReacher's ``n_targets``).
    :param n_explore: explore rollouts / trials K (the thesis's N - 1).
    :param coverage_share: the last share of the env-step budget whose meta-episodes the goal coverage counts.
    :param coverage_bins: Reacher's coverage grid per axis over the target square (Color-Choice uses its room cells).
    """

    task: str = "color-choice"
    n_goals: int = 3
    n_explore: int = 2
    coverage_share: float = 0.25
    coverage_bins: int = 8

    def __post_init__(self) -> None:
        if self.task not in GOAL_TASK_LABELS:
            raise ValueError(f"task must be one of {sorted(GOAL_TASK_LABELS)}, got {self.task!r}")
        if not 0 < self.coverage_share <= 1:
            raise ValueError(f"coverage_share must be in (0, 1], got {self.coverage_share!r}")
        if self.coverage_bins < 1:
            raise ValueError(f"coverage_bins must be >= 1, got {self.coverage_bins!r}")


#: Per task: the budget (env steps per run), seeds, models and config overrides of the default and of ``--quick``.
#: Goal-task budgets: a 3-seed grid of RL2, ERL2 and CEMRL-max in ~40 min of one core. Measured per update on
#: the shared 2-core machine (load 2.6 / 6; budgets are in env steps, whose cost changes less than an update's):
#: Color-Choice CEMRL 0.57 / 0.75 s per ~1,800 env steps, a baseline 0.95 / 1.33 s per 2,400; Reacher CEMRL
#: 1.6 / 1.7 s per ~2,600, a baseline 3.0 / 3.6 s per 4,800. So 560k steps: 31-43 min; 384k: 36-41 min.
DEFAULTS: dict[str, dict[str, Any]] = {
    "monty-hall": {"budget": 320_000, "seeds": [0, 1, 2], "models": list(MODELS[:4]), "config": {}},
    "color-choice": {"budget": 560_000, "seeds": [0, 1, 2], "models": list(MODELS[:3]), "config": {"task": "color-choice"}},
    "reacher": {"budget": 384_000, "seeds": [0, 1, 2], "models": list(MODELS[:3]), "config": {"task": "reacher"}},
}
QUICKS: dict[str, dict[str, Any]] = {
    "monty-hall": {"budget": 20_000, "seeds": [0], "models": ["ERL2", "CEMRL-max"], "config": dict(n_doors=3, n_explore=2)},
    "color-choice": {"budget": 40_000, "seeds": [0], "models": ["ERL2", "CEMRL-max"], "config": {"task": "color-choice"}},
    "reacher": {"budget": 30_000, "seeds": [0], "models": ["ERL2", "CEMRL-max"], "config": {"task": "reacher"}},
}
QUICK, DEFAULT = QUICKS["monty-hall"], DEFAULTS["monty-hall"]


def settings_of(config: dict[str, Any]) -> Config | GoalTaskConfig:
    """The dataclass of a record's config (Monty-Hall's configs have no ``task``)."""
    return GoalTaskConfig(**config) if "task" in config else Config(**config)


def cell_label(settings: Config | GoalTaskConfig) -> str:
    """The cell env_id: ``10-MontyHall``, ``3-ColorChoice``, ``3-Reacher``."""
    if isinstance(settings, Config):
        return f"{settings.n_doors}-MontyHall"
    return f"{settings.n_goals}-{GOAL_TASK_LABELS[settings.task]}"


def make_task_env(settings: Config | GoalTaskConfig) -> tuple[type, dict[str, Any]]:
    """The env class of the task and its constructor arguments."""
    from sb3_memory.envs import ColorChoice, MontyHall, MultiReacher

    if isinstance(settings, Config):
        return MontyHall, {"n_doors": settings.n_doors}
    if settings.task == "color-choice":
        return ColorChoice, {"n_goals": settings.n_goals}
    return MultiReacher, {"n_targets": settings.n_goals}


def horizon_of(env: Any) -> int:
    """Steps of one sub-episode at most (Monty-Hall: 1)."""
    return int(getattr(env, "max_steps", getattr(env, "horizon", 1)))


class Coverage:
    """Fig. 5.6's counts: per goal cell, goals placed there and goals there entered while exploring.

    :param settings: a goal task's config (its grid: ColorChoice's room cells, or Reacher's bins).
    :param env: an env of the task (its room size / target square).
    """

    def __init__(self, settings: GoalTaskConfig, env: Any) -> None:
        if settings.task == "color-choice":
            self.shape = (env.room_size, env.room_size)
            self.scale = 0.0
        else:
            self.shape = (settings.coverage_bins, settings.coverage_bins)
            self.scale = float(env.target_scale)
        self.task = settings.task
        self.sampled = np.zeros(self.shape, dtype=np.int64)
        self.reached = np.zeros(self.shape, dtype=np.int64)
        self.meta_episodes = 0

    def cells(self, task: Any) -> list[tuple[int, int]]:
        """The ``(row, col)`` grid cell of each goal of ``task`` (Reacher: row 0 is the top, +y)."""
        if self.task == "color-choice":
            return [(int(row), int(col)) for row, col in task.goals]
        bins = self.shape[0]
        units = (np.asarray(task.targets, dtype=float) / self.scale + 1) / 2  # [0, 1] over the target square
        index = np.clip(np.floor(units * bins), 0, bins - 1).astype(int)
        return [(bins - 1 - int(y), int(x)) for x, y in index]

    def add(self, task: Any, entered: set[int]) -> None:
        """One meta-episode: its task and the goal indices its explore phase entered."""
        for goal, (row, col) in enumerate(self.cells(task)):
            self.sampled[row, col] += 1
            self.reached[row, col] += goal in entered
        self.meta_episodes += 1

    def as_record(self) -> dict[str, Any]:
        return {
            "shape": list(self.shape),
            "sampled": self.sampled.ravel().tolist(),
            "reached": self.reached.ravel().tolist(),
            "meta_episodes": self.meta_episodes,
        }


def _train_cemrl(cell: Cell, settings: Config | GoalTaskConfig) -> dict[str, Any]:
    from sb3_memory import CEMRL
    from sb3_memory.cemrl import GeometricSchedule
    from sb3_memory.tasks import TaskEnvTasks

    scheme = cell.policy.removeprefix("CEMRL-").removesuffix("-nodiv")
    curves: dict[str, list[float]] = {"success": [], "exploit_return": [], "goals": [], "env_steps": []}
    env_class, env_kwargs = make_task_env(settings)
    tasks = TaskEnvTasks.from_class(env_class, **env_kwargs)
    coverage = Coverage(settings, tasks.sampler) if isinstance(settings, GoalTaskConfig) else None

    def record(local_vars: dict[str, Any], _: dict[str, Any]) -> bool:
        rollout, steps = local_vars["rollout"], local_vars["self"].num_timesteps
        curves["success"].append(float(rollout.exploit_success.mean()))
        curves["exploit_return"].append(float(rollout.exploit_return.mean()))
        curves["goals"].append(float(rollout.unique_goals.mean()))
        curves["env_steps"].append(float(steps))
        if coverage is not None and steps > (1 - settings.coverage_share) * cell.budget:  # type: ignore[union-attr]
            for task, entered in zip(rollout.tasks, rollout.goals_entered, strict=True):
                coverage.add(task, {int(g) for g in entered if g >= 0})
        return True

    model = CEMRL(
        "MetaLSTM",
        tasks,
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
    return {**curves, **({} if coverage is None else {"coverage": coverage.as_record()})}


def _train_baseline(cell: Cell, settings: Config | GoalTaskConfig) -> dict[str, Any]:
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_memory import MemoryPPO, MetaEpisode

    trials = settings.n_explore + 1
    n_exploit = 1 if cell.policy == "ERL2" else None
    env_class, env_kwargs = make_task_env(settings)
    probe = env_class(**env_kwargs)
    # One rollout per env holds one longest meta-episode (Monty-Hall: exactly one, its trials are one step).
    n_steps = trials * horizon_of(probe)
    coverage = Coverage(settings, probe) if isinstance(settings, GoalTaskConfig) else None
    probe.close()
    env = make_vec_env(
        lambda: MetaEpisode(env_class(**env_kwargs), n_trials=trials, n_exploit=n_exploit),
        n_envs=settings.n_envs,
        seed=cell.seed,
    )
    curves: dict[str, list[float]] = {"success": [], "exploit_return": [], "goals": [], "env_steps": []}
    threshold = (1 - settings.coverage_share) * cell.budget if isinstance(settings, GoalTaskConfig) else np.inf

    class Record(BaseCallback):
        """Per update: the meta-episodes that ended in its rollout (Monty-Hall: exactly n_envs, trials are one step)."""

        def _on_training_start(self) -> None:
            # Per env, the goals entered so far in its running meta-episode (which may span rollouts).
            self.goals: list[set[int]] = [set() for _ in range(settings.n_envs)]

        def _on_rollout_start(self) -> None:
            self.batch: dict[str, list[float]] = {key: [] for key in ("success", "exploit_return", "goals")}

        def _on_step(self) -> bool:
            for i, info in enumerate(self.locals["infos"]):
                if info.get("trial", 0) < trials - 1 and info.get("goal_entered", -1) >= 0:
                    self.goals[i].add(int(info["goal_entered"]))
                if "meta_episode" in info:
                    self.batch["success"].append(float(info["meta_episode"]["successes"][-1]))
                    self.batch["exploit_return"].append(float(info["meta_episode"]["returns"][-1]))
                    self.batch["goals"].append(float(len(self.goals[i])))
                    if coverage is not None and self.num_timesteps > threshold:
                        coverage.add(info["meta_episode"]["task"], self.goals[i])
                    self.goals[i] = set()
            return True

        def _on_rollout_end(self) -> None:
            for key, values in self.batch.items():
                curves[key].append(float(np.mean(values)) if values else float("nan"))
            curves["env_steps"].append(float(self.num_timesteps))

    model = MemoryPPO(
        "MultiInputLstmPolicy",
        env,
        n_steps=n_steps,
        batch_size=n_steps * settings.n_envs,
        seq_len=n_steps,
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
    env.close()
    return {**curves, **({} if coverage is None else {"coverage": coverage.as_record()})}


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one model for the cell's budget; the per-update curves (module level: runs in a worker)."""
    settings = settings_of(config)
    curves = _train_baseline(cell, settings) if cell.policy in ("RL2", "ERL2") else _train_cemrl(cell, settings)
    return {**curves, "updates": len(curves["success"]), "meta_episodes_per_update": settings.n_envs}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", choices=TASKS, default="monty-hall", help="the task family (default monty-hall)")
    parser.add_argument(
        "--quick", action="store_true", help="2 models, one seed, about a minute (monty-hall: 3-Monty-Hall, 20k steps)"
    )
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help="env steps per run (default monty-hall 320k: 2,000 updates; color-choice "
        f"{DEFAULTS['color-choice']['budget']:,}; reacher {DEFAULTS['reacher']['budget']:,})",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 0 1 2)")
    parser.add_argument(
        "--models", nargs="+", default=None, choices=list(MODELS), help="default RL2 ERL2 CEMRL-max (monty-hall: and CEMRL-stdev)"
    )
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1: the machine is shared)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE, help="the table's raw folder (default results/raw/cemrl)")
    args = parser.parse_args(argv)
    chosen = (QUICKS if args.quick else DEFAULTS)[args.task]
    settings = GoalTaskConfig(**chosen["config"]) if args.task != "monty-hall" else Config(**chosen["config"])
    config = dataclasses.asdict(settings)
    budget = args.budget or chosen["budget"]
    cells = grid([cell_label(settings)], args.models or chosen["models"], args.seeds or chosen["seeds"], budget)
    cells.sort(key=lambda c: (c.seed, MODELS.index(c.policy)))  # seed 0 of every model first: a table early
    run_grid(cells, train_cell, table=TABLE, kind="learning", config=config, out=args.out, workers=args.workers)
    out = args.out.resolve()
    if out == (RAW / TABLE).resolve():
        print(f"build the table: python benchmarks/regenerate.py --tables {TABLE}")
    elif out.name == TABLE:
        where = out.parent
        print(f"build a table from these runs: python benchmarks/regenerate.py --raw {where} --out {where} --tables {TABLE}")
    else:  # regenerate reads <raw>/cemrl/*.jsonl
        build = out.parent / f"{out.name}-tables"
        print(
            f"build a table from these runs: mkdir -p {build}/{TABLE} && cp {out}/*.jsonl {build}/{TABLE}/ && "
            f"python benchmarks/regenerate.py --raw {build} --out {build} --tables {TABLE}"
        )


if __name__ == "__main__":
    main()
