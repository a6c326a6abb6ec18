"""The grid analogues of the Doom tasks with controller Neural Maps (thesis Tables 2.2 and 2.3).

Table ``neural_map_doom`` (raw results in ``results/raw/neural_map_doom/``). Every cell of the grid
task x agent x seed trains ``MemoryPPO`` on ``IndicatorMaze``, ``RepeatingMaze`` or
``MinotaurMaze`` (position signals on, maze sizes 4-6, the ray-cast RGB-D row of
:mod:`sb3_memory.envs.doom_mazes` instead of ViZDoom frames), then evaluates with sampled actions on
the held-out test mazes and records per episode the maze size, the success and the return. The
Indicator agents also play the test mazes without towers, for the backtracking score of Table 2.4
(the share of the maze's cells visited by the horizon).

Agents (shared memories, as the thesis's actor-critic shares one network):

* LSTM: ``MultiInputLstmPolicy``, 128 units, the position signals among its inputs;
* Controller NMap: allocentric Neural Map with the LSTM controller of eq. 2.8 and GRU writes;
* Controller Ego-NMap: the ego-centric one (cells of 2 x 2 squares), ego-motion only;
* Controller NMap, sigma = 0.01: the allocentric one under :class:`~sb3_memory.wrappers.OdometryNoise`
  (Table 2.3).

Run (from the repository root)::

    python benchmarks/neural_map_doom.py            # default budget
    python benchmarks/neural_map_doom.py --quick    # a few minutes
    python benchmarks/neural_map_doom.py --full     # the thesis's 150,000 training episodes per run: weeks on 2 cores
    python benchmarks/regenerate.py --tables neural_map_doom

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, evaluate_episodes, grid, memory_ppo, run_grid

TABLE = "neural_map_doom"
TASKS = ("sb3_memory/IndicatorMaze-v0", "sb3_memory/RepeatingMaze-v0", "sb3_memory/MinotaurMaze-v0")
_MAP = dict(channels=16, state_dim=64, read_channels=16, controller=True, controller_size=128, write="gru")
_SHARED = dict(enable_critic_memory=False, shared_memory=True)
#: Agent name -> (MemoryPPO policy, policy_kwargs, odometry noise sigma or None).
AGENTS: dict[str, tuple[str, dict[str, Any], float | None]] = {
    "LSTM": ("MultiInputLstmPolicy", dict(lstm_hidden_size=128, enable_critic_lstm=False, shared_lstm=True), None),
    "Controller NMap": ("NeuralMapPolicy", dict(memory_kwargs=dict(_MAP), **_SHARED), None),
    "Controller Ego-NMap": ("EgoNeuralMapPolicy", dict(memory_kwargs=dict(_MAP, cell_size=2), **_SHARED), None),
    "Controller NMap, sigma = 0.01": ("NeuralMapPolicy", dict(memory_kwargs=dict(_MAP), **_SHARED), 0.01),
}


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    maze_sizes: tuple[int, ...] = (4, 5, 6)
    n_envs: int = 16
    n_steps: int = 128
    batch_size: int = 512
    seq_len: int = 32
    n_epochs: int = 4
    learning_rate: float = 5e-4
    ent_coef: float = 0.01
    gamma: float = 0.99
    eval_episodes: int = 150
    device: str = "cpu"


#: ``--full``: the thesis's training, 1500 updates of 100 episodes (§2.5.3, Table 2.3), and its evaluation,
#: 100 episodes in each of 10 test mazes per size (Table 2.2), here over the sizes 4-6.
FULL_EPISODES = 1_500 * 100
FULL_EVAL_EPISODES = 100 * 10 * 3


def full_budgets(maze_sizes: tuple[int, ...]) -> dict[str, int]:
    """``--full``'s env steps per run of each task: :data:`FULL_EPISODES` episodes at the task's horizon.

    The horizon is averaged over the maze sizes; Indicator and Minotaur episodes can end before it, so
    this bounds the thesis's env steps from above (a Repeating episode always lasts its horizon).
    """
    import numpy as np

    from sb3_memory.envs import IndicatorMaze, MinotaurMaze, RepeatingMaze

    classes = dict(zip(TASKS, (IndicatorMaze, RepeatingMaze, MinotaurMaze), strict=True))
    mean_cells = float(np.mean([size * size for size in maze_sizes]))
    return {task: round(FULL_EPISODES * cls.default_horizon_per_cell * mean_cells) for task, cls in classes.items()}


def _make_env(env_id: str, settings: Config, split: str, sigma: float | None, towers: bool = True) -> Any:
    import gymnasium as gym

    from sb3_memory.wrappers import OdometryNoise

    env = gym.make(env_id, maze_sizes=settings.maze_sizes, position_signals=True, split=split, towers=towers)
    return env if sigma is None else OdometryNoise(env, sigma)


def _evaluate(
    model: Any, env_id: str, settings: Config, sigma: float | None, seed: int, towers: bool = True
) -> dict[str, list[float]]:
    """Maze size, success, return and visited fraction of ``eval_episodes`` test-split episodes (sampled actions).

    :param towers: False plays the mazes without towers (the backtracking experiment, Table 2.4).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = DummyVecEnv([lambda: _make_env(env_id, settings, "test", sigma, towers)] * settings.n_envs)
    result = evaluate_episodes(model, env, settings.eval_episodes, seed, ("maze_size", "success", "visited_fraction"))
    env.close()
    return result


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one cell, evaluate it on the test mazes (module level: it runs in a worker process)."""
    import time

    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    import sb3_memory.envs  # noqa: F401  (registers the ids)

    settings = Config(**{**config, "maze_sizes": tuple(config["maze_sizes"])})
    policy, policy_kwargs, sigma = AGENTS[cell.policy]
    env = VecMonitor(DummyVecEnv([lambda: _make_env(cell.env_id, settings, "train", sigma)] * settings.n_envs))
    env.seed(cell.seed)
    model = memory_ppo(policy, env, settings, policy_kwargs, cell.seed)
    start = time.perf_counter()
    model.learn(cell.budget)
    fps = model.num_timesteps / (time.perf_counter() - start)
    env.close()
    metrics = {"policy_name": policy, "policy_kwargs": policy_kwargs, "sigma": sigma, "fps": fps}
    metrics["test"] = _evaluate(model, cell.env_id, settings, sigma, seed=10_000 + cell.seed)
    if "IndicatorMaze" in cell.env_id:
        # Backtracking (thesis §2.5.6): the Indicator agent in the test mazes without towers.
        metrics["no_towers"] = _evaluate(model, cell.env_id, settings, sigma, seed=20_000 + cell.seed, towers=False)
    return metrics


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    full = ", ".join(f"{task.removeprefix('sb3_memory/')} {steps:,}" for task, steps in full_budgets(Config.maze_sizes).items())
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="4,096 steps per run, 32 evaluation episodes")
    budget.add_argument(
        "--full",
        action="store_true",
        help=f"the thesis's scale: {FULL_EPISODES:,} training episodes per run (1500 updates of 100, Table 2.3) as env "
        f"steps at the task's mean horizon ({full}), "
        f"and {FULL_EVAL_EPISODES:,} test episodes (100 in each of 10 mazes per size)",
    )
    parser.add_argument("--timesteps", type=int, default=200_000, help="env steps per run (default 200,000; not with --full)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    parser.add_argument("--workers", type=int, default=2, help="parallel processes (default 2, one per core)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    eval_episodes = 32 if args.quick else FULL_EVAL_EPISODES if args.full else Config.eval_episodes
    config = dataclasses.asdict(Config(eval_episodes=eval_episodes))
    config["maze_sizes"] = list(config["maze_sizes"])  # as JSON stores it, so that done cells are found
    budget = 4_096 if args.quick else full_budgets(Config.maze_sizes) if args.full else args.timesteps
    cells = grid(args.tasks, args.agents, args.seeds, budget)
    cells.sort(key=lambda c: (c.policy == "LSTM", c.env_id, c.policy, c.seed))  # the slow map agents first
    run_grid(cells, train_cell, table=TABLE, kind="doom", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
