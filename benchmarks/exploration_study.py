"""Exploration and PPO settings, studied once before the memory grids (issue 15, item 1).

Table ``exploration_study`` (raw results in ``results/raw/exploration_study/``). The first round's
learning tables found I-Maze and Goal-Search outcomes bimodal: a seed either finds the goal and
solves the task or never does, whatever the memory. This study asks which PPO setting makes the
cheapest memory (the LSTM, the thesis's baseline) solve each task most reliably, so that the
memory grids that follow can all use that one setting.

The grid is setting x task x seed. Settings: a one-factor-at-a-time sweep around each task's
default (the PPO settings of its learning table, :data:`TASKS`), not the full product; each
setting changes one thing (:data:`SETTINGS`):

* the entropy coefficient: 0, 0.03 and 0.1 against the default 0.01, and a linear schedule from
  0.1 to 0 over the run (:class:`LinearEntropySchedule`);
* ``n_steps`` (rollout length per env): 64 and 256 against 128 (``batch_size`` is kept, so the
  number of minibatches per update changes with the rollout; on Goal-Search ``n_steps=64`` caps
  ``seq_len`` at 64, MemoryPPO's limit);
* the number of envs: 8 and 32 against 16;
* SB3's ``VecNormalize`` of the observations, or of the rewards (default: neither). On Goal-Search
  only the env's own observation is normalised: the position signals stay raw, because the map
  memories of the later grid write at the cell they name.

Tasks: I-Maze 9x9 (``sb3_memory/IMaze-v0``, horizon 150) and Goal-Search on mazes of size 7
(``sb3_memory/GoalSearch-v0``, position signals on, 100-step episodes), both with the LSTM. Each
cell records the success rate of the training episodes (sampled actions, as the thesis's learning
curves) that ended in each window of env steps; the table builder takes a run's final success
from its last windows and picks one setting per task.

Cells run seed by seed: every setting of both tasks for seed 0, then for seed 1, ..., so that a
grid stopped early holds the same seeds for every setting. A rerun skips what is recorded (see
:mod:`harness`); a setting's name is its identity in the raw records, so a changed definition
needs a new name.

Run (from the repository root)::

    python benchmarks/exploration_study.py --workers 1      # default budget: hours in one process
    python benchmarks/exploration_study.py --quick          # a couple of minutes
    python benchmarks/regenerate.py --tables exploration_study
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, memory_ppo, run_grid, success_curve

TABLE = "exploration_study"
KIND = "exploration"
IMAZE = "sb3_memory/IMaze-v0"
GOAL_SEARCH = "sb3_memory/GoalSearch-v0"


@dataclasses.dataclass(frozen=True)
class Task:
    """One task's env, memory and default PPO settings (those of its learning table), and its success windows."""

    env_kwargs: dict[str, Any]
    policy: str
    policy_kwargs: dict[str, Any]
    batch_size: int
    seq_len: int
    learning_rate: float
    window: int
    n_envs: int = 16
    n_steps: int = 128
    n_epochs: int = 4
    ent_coef: float = 0.01
    gamma: float = 0.99
    device: str = "cpu"


#: The tasks, with the defaults of ``gtrxl_sample_efficiency.py`` (I-Maze) and ``neural_map_goal_search.py``
#: (Goal-Search, its size-7 section that learns).
TASKS: dict[str, Task] = {
    IMAZE: Task(
        env_kwargs={},
        policy="MlpLstmPolicy",
        policy_kwargs=dict(lstm_hidden_size=128),
        batch_size=256,
        seq_len=64,
        learning_rate=3e-4,
        window=10_000,
    ),
    GOAL_SEARCH: Task(
        env_kwargs=dict(maze_sizes=[7], position_signals=True),
        policy="MultiInputLstmPolicy",
        policy_kwargs=dict(lstm_hidden_size=128, enable_critic_lstm=False, shared_lstm=True),
        batch_size=512,
        seq_len=128,
        learning_rate=5e-4,
        window=25_000,
    ),
}
#: Short names of the tasks for the table.
TASK_NAMES = {IMAZE: "I-Maze 9x9", GOAL_SEARCH: "Goal-Search 7"}
#: Env steps per run. I-Maze: the LSTM seeds of the first round that solved it passed 95% by 250k-300k;
#: Goal-Search 7: its LSTM reached 64% on test mazes at 1.5M (none of its curves were recorded). Measured
#: here (default setting, 16,384 steps, one torch thread, setup included): I-Maze 6.5 CPU seconds (about
#: 2,500 steps per CPU second), Goal-Search 4.8 (about 3,400); so a run takes 2 (I-Maze) or 4 (Goal-Search)
#: minutes of one core, and the default grid of 88 cells about 4 hours of one core.
BUDGETS = {IMAZE: 300_000, GOAL_SEARCH: 750_000}
QUICK_BUDGETS = {IMAZE: 4_096, GOAL_SEARCH: 4_096}
QUICK_WINDOW = 1_024

#: Setting name -> what it changes in a task's defaults. ``ent_coef_final``: the entropy coefficient
#: goes linearly from ``ent_coef`` to it over the run; ``norm_obs`` / ``norm_reward``: ``VecNormalize``.
SETTINGS: dict[str, dict[str, Any]] = {
    "default": {},
    "ent_coef 0": {"ent_coef": 0.0},
    "ent_coef 0.03": {"ent_coef": 0.03},
    "ent_coef 0.1": {"ent_coef": 0.1},
    "ent_coef 0.1 -> 0 (linear)": {"ent_coef": 0.1, "ent_coef_final": 0.0},
    "n_steps 64": {"n_steps": 64},
    "n_steps 256": {"n_steps": 256},
    "n_envs 8": {"n_envs": 8},
    "n_envs 32": {"n_envs": 32},
    "VecNormalize obs": {"norm_obs": True},
    "VecNormalize reward": {"norm_reward": True},
}


def resolve(task: dict[str, Any], setting: str) -> dict[str, Any]:
    """The settings one cell trains with: the task's defaults with the setting's changes.

    :param task: a :class:`Task` as a dict (as the config holds it).
    :raises ValueError: an unknown setting, or one that changes something a task does not have.
    """
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; the settings are {list(SETTINGS)}")
    resolved: dict[str, Any] = {**task, "ent_coef_final": None, "norm_obs": False, "norm_reward": False}
    unknown = set(SETTINGS[setting]) - set(resolved)
    if unknown:
        raise ValueError(f"setting {setting!r} changes {sorted(unknown)}, which no task has")
    resolved.update(SETTINGS[setting])
    resolved["seq_len"] = min(resolved["seq_len"], resolved["n_steps"])  # MemoryPPO needs seq_len <= n_steps
    return resolved


def _entropy_schedule() -> type:
    """The entropy-schedule callback, defined on first use so that importing the script needs no SB3."""
    from stable_baselines3.common.callbacks import BaseCallback

    class LinearEntropySchedule(BaseCallback):
        """Set ``model.ent_coef`` from ``start`` (at step 0) linearly to ``end`` (at ``total_timesteps``).

        MemoryPPO reads ``ent_coef`` in each ``train()``, which follows the rollout; so the value set at a
        rollout's end, from the env steps taken so far, is the one its update uses.
        """

        def __init__(self, start: float, end: float, total_timesteps: int) -> None:
            super().__init__()
            self.start, self.end, self.total_timesteps = start, end, total_timesteps

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            fraction = min(1.0, self.num_timesteps / self.total_timesteps)
            self.model.ent_coef = self.start + (self.end - self.start) * fraction  # type: ignore[attr-defined]

    return LinearEntropySchedule


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one cell (module level: it may run in a worker process); return its learning curve.

    :param cell: ``env_id`` names the task (a key of :data:`TASKS`), ``policy`` the setting (a key of
        :data:`SETTINGS`).
    :param config: ``{"tasks": {env_id: Task as a dict}}``.
    :return: ``window_end`` (env steps at the end of each window), ``success`` (success rate of the
        episodes that ended in the window, None if none did), ``episodes`` (their count), ``fps``,
        ``settings`` (what the cell trained with) and ``final_ent_coef``.
    """
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import sb3_memory.envs  # noqa: F401  (registers the ids)
    from sb3_memory.observation_keys import OBSERVATION_KEY

    settings = resolve(config["tasks"][cell.env_id], cell.policy)
    env = make_vec_env(cell.env_id, n_envs=settings["n_envs"], seed=cell.seed, env_kwargs=settings["env_kwargs"])
    if settings["norm_obs"] or settings["norm_reward"]:
        # Dict observations (Goal-Search): only the env's own part; the position signals stay cell indices.
        keys = [OBSERVATION_KEY] if OBSERVATION_KEY in getattr(env.observation_space, "spaces", {}) else None
        env = VecNormalize(
            env, norm_obs=settings["norm_obs"], norm_reward=settings["norm_reward"], norm_obs_keys=keys, gamma=settings["gamma"]
        )
    linear_entropy = _entropy_schedule()
    curve = success_curve(settings["window"])
    callbacks = [curve]
    if settings["ent_coef_final"] is not None:
        callbacks.append(linear_entropy(settings["ent_coef"], settings["ent_coef_final"], cell.budget))
    model = memory_ppo(settings["policy"], env, argparse.Namespace(**settings), settings["policy_kwargs"], cell.seed)
    start = time.perf_counter()
    model.learn(cell.budget, callback=CallbackList(callbacks))
    seconds = time.perf_counter() - start
    env.close()
    return {
        "window_end": curve.window_end,
        "success": curve.success,
        "episodes": curve.episodes,
        "fps": model.num_timesteps / seconds,
        "settings": settings,
        "final_ent_coef": float(model.ent_coef),
    }


#: ``--race``: seeds from :data:`RACE_AFTER` on skip a setting whose final success was at most :data:`RACE_FLOOR`
#: in every one of the first ``RACE_AFTER`` seeds of its task (the default is always run: the rule needs it).
#: Such a setting's mean over 4 seeds is at most 0.5 with a lower bound near 0, below any setting that solves
#: every seed, so stopping it cannot change the pick while one does; it saves a third of the grid.
RACE_AFTER = 2
RACE_FLOOR = 0.05


def raced_out(records: Sequence[dict[str, Any]], task_seeds: Sequence[int] = tuple(range(RACE_AFTER))) -> set[tuple[str, str]]:
    """``(env_id, setting)`` pairs that ``--race`` stops: final success <= :data:`RACE_FLOOR` in each of ``task_seeds``.

    :param records: raw records of this grid's config (``cell`` and ``metrics["success"]``).
    """
    from result_tables.gtrxl_sample_efficiency import final_success

    finals: dict[tuple[str, str], dict[int, float]] = {}
    for record in records:
        cell = record["cell"]
        finals.setdefault((cell["env_id"], cell["policy"]), {})[cell["seed"]] = final_success(record["metrics"]["success"])
    return {
        key
        for key, by_seed in finals.items()
        if key[1] != "default" and all(seed in by_seed and by_seed[seed] <= RACE_FLOOR for seed in task_seeds)
    }


def cells_in_order(envs: Sequence[str], settings: Sequence[str], seeds: Sequence[int], budgets: dict[str, int]) -> list[Cell]:
    """Seed by seed, then task, then setting: a grid stopped early holds the same seeds for every setting."""
    return [Cell(env_id, setting, seed, budgets[env_id]) for seed in seeds for env_id in envs for setting in settings]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help=f"budgets {QUICK_BUDGETS}, windows of {QUICK_WINDOW}, seed 0 (a couple of minutes)"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="default 0 1 2 3 (--quick: 0)")
    parser.add_argument("--envs", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument(
        "--race",
        action="store_true",
        help=f"from seed {RACE_AFTER} on, skip the settings at <= {RACE_FLOOR:.0%} final success in seeds 0-{RACE_AFTER - 1}",
    )
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1: a background study)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    tasks = {env_id: dataclasses.asdict(task) for env_id, task in TASKS.items()}
    if args.quick:
        tasks = {env_id: {**task, "window": QUICK_WINDOW} for env_id, task in tasks.items()}
    budgets = QUICK_BUDGETS if args.quick else BUDGETS
    seeds = args.seeds if args.seeds is not None else [0] if args.quick else [0, 1, 2, 3]
    cells = cells_in_order(args.envs, args.settings, seeds, budgets)
    if args.race:
        from result_tables import load_records

        config = json.loads(json.dumps({"tasks": tasks}))  # as the records hold it (lists, not tuples)
        recorded = [r for _, r in load_records(args.out) if r.get("config") == config] if args.out.exists() else []
        stopped = raced_out(recorded)
        cells = [c for c in cells if c.seed < RACE_AFTER or (c.env_id, c.policy) not in stopped]
    run_grid(cells, train_cell, table=TABLE, kind=KIND, config={"tasks": tasks}, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
