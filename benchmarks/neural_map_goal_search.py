"""Goal-Search with Neural Maps against LSTM and GRU memories (thesis Table 2.1), at a CPU budget.

Table ``neural_map_goal_search`` (raw results in ``results/raw/neural_map_goal_search/``). Every
cell of the grid agent x seed trains ``MemoryPPO`` on ``sb3_memory/GoalSearch-v0`` (position
signals on; mazes of sizes 7-15, or those of ``--maze-sizes``; 100-step episodes) for the budget,
then evaluates with sampled actions on the train split and on the held-out test mazes of those
sizes (1000 layouts over 7-15, 12 of size 7), at the thesis's evaluation horizon of 500 steps, and
records the success per maze size. ``Random`` is evaluated without training.

Agents (every memory with ``shared_memory=True``: the critic reads the actor's memory, as the
thesis's actor-critic shares one network; the recurrent baselines see the position signals as
inputs, as the thesis's baselines get position, velocity and orientation):

* LSTM, GRU: 128 units, ``MultiInputLstmPolicy`` / ``MultiInputGruPolicy``;
* Neural Map (15x15): plain write; Neural Map + GRU (15x15) and (8x8): the GRU write of eq. 2.3;
* Ego Neural Map + GRU (15x15): ego-centric, world-aligned, over twice the maze's extent in cells
  of 2 x 2 squares (as the thesis's).

Run (from the repository root)::

    python benchmarks/neural_map_goal_search.py            # default budget (about an hour on 2 cores)
    python benchmarks/neural_map_goal_search.py --quick    # a few minutes
    python benchmarks/neural_map_goal_search.py --full     # the thesis's evaluation, 10M steps per run: a day or more
    python benchmarks/neural_map_goal_search.py --maze-sizes 7 --timesteps 1500000 \
        --agents Random LSTM "Neural Map + GRU (8x8)"      # the smallest mazes, at a budget that learns
    python benchmarks/regenerate.py --tables neural_map_goal_search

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

from sb3_memory.envs.goal_search import MAZE_SIZES, GoalSearch

TABLE = "neural_map_goal_search"
ENV_ID = "sb3_memory/GoalSearch-v0"
_MAP = dict(channels=16, state_dim=64, read_channels=16)
#: Agent name -> (MemoryPPO policy, policy_kwargs); "Random" takes uniform actions.
AGENTS: dict[str, tuple[str, dict[str, Any]]] = {
    "Random": ("", {}),
    "LSTM": ("MultiInputLstmPolicy", dict(lstm_hidden_size=128, enable_critic_lstm=False, shared_lstm=True)),
    "GRU": ("MultiInputGruPolicy", dict(lstm_hidden_size=128, enable_critic_lstm=False, shared_lstm=True)),
    "Neural Map (15x15)": ("NeuralMapPolicy", dict(memory_kwargs=dict(_MAP, write="plain", map_size=15))),
    "Neural Map + GRU (15x15)": ("NeuralMapPolicy", dict(memory_kwargs=dict(_MAP, write="gru", map_size=15))),
    "Neural Map + GRU (8x8)": ("NeuralMapPolicy", dict(memory_kwargs=dict(_MAP, write="gru", map_size=8))),
    "Ego Neural Map + GRU (15x15)": ("EgoNeuralMapPolicy", dict(memory_kwargs=dict(_MAP, write="gru", cell_size=2))),
}
for _name, (_policy, _kwargs) in AGENTS.items():
    if _policy in ("NeuralMapPolicy", "EgoNeuralMapPolicy"):
        _kwargs.update(enable_critic_memory=False, shared_memory=True)


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    maze_sizes: tuple[int, ...] = MAZE_SIZES
    n_envs: int = 16
    n_steps: int = 128
    batch_size: int = 512
    # Back-propagation through the whole 100-step training episode: the indicator is seen at the
    # first steps and the goal is reached tens of steps later, and a shorter sequence cuts the
    # gradient from the goal's choice to the step that saw (and, for a map, wrote) the indicator.
    seq_len: int = 128
    n_epochs: int = 4
    learning_rate: float = 5e-4
    ent_coef: float = 0.01
    gamma: float = 0.99
    eval_episodes: int = 300
    eval_horizon: int = 500
    device: str = "cpu"


#: ``--full``: Table 2.1's evaluation, one episode per held-out maze on average (the test split holds 1000
#: layouts over sizes 7-15, as the thesis's), and 10M env steps per run. The thesis states no training
#: budget for Goal-Search; 10M is the scale it states for its I-Maze runs (§7.5.1).
FULL_EVAL_EPISODES = 1_000
FULL_TIMESTEPS = 10_000_000


def _evaluate(model: Any, split: str, settings: Config, seed: int) -> dict[str, list[float]]:
    """Success, maze size and return of ``eval_episodes`` episodes of ``split`` (sampled actions; None: random)."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make() -> gym.Env:
        return gym.make(
            ENV_ID,
            maze_sizes=settings.maze_sizes,
            position_signals=True,
            split=split,
            max_episode_steps=settings.eval_horizon,
        )

    env = DummyVecEnv([make] * settings.n_envs)
    result = evaluate_episodes(model, env, settings.eval_episodes, seed, ("success", "maze_size"))
    env.close()
    return result


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one cell and evaluate it on both splits (module level: it runs in a worker process)."""
    import time

    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory.envs  # noqa: F401  (registers the ids)

    settings = Config(**{**config, "maze_sizes": tuple(config["maze_sizes"])})
    policy, policy_kwargs = AGENTS[cell.policy]
    metrics: dict[str, Any] = {"policy_name": policy, "policy_kwargs": policy_kwargs}
    model = None
    if policy:
        env_kwargs = dict(maze_sizes=settings.maze_sizes, position_signals=True)
        env = make_vec_env(ENV_ID, n_envs=settings.n_envs, seed=cell.seed, env_kwargs=env_kwargs)
        model = memory_ppo(policy, env, settings, policy_kwargs, cell.seed)
        start = time.perf_counter()
        model.learn(cell.budget)
        metrics["fps"] = model.num_timesteps / (time.perf_counter() - start)
        recent = [info.get("r", 0.0) for info in model.ep_info_buffer]
        metrics["final_train_return"] = sum(recent) / max(1, len(recent))
        env.close()
    for split in ("train", "test"):
        metrics[split] = _evaluate(model, split, settings, seed=10_000 + cell.seed)
    return metrics


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="4,096 steps per run, 48 evaluation episodes (a few minutes)")
    budget.add_argument(
        "--full",
        action="store_true",
        help=f"the thesis's scale: {FULL_EVAL_EPISODES:,} evaluation episodes per split (Table 2.1's 1000 held-out mazes) "
        f"and {FULL_TIMESTEPS:,} steps per run (the thesis states no Goal-Search budget; its I-Maze runs take 10M)",
    )
    parser.add_argument("--timesteps", type=int, default=None, help="env steps per run (default 400,000; --full 10,000,000)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    parser.add_argument(
        "--maze-sizes",
        type=int,
        nargs="+",
        default=list(Config.maze_sizes),
        help="maze sizes to train and evaluate on (default 7 9 11 13 15, the thesis's; 7 alone learns at a CPU budget)",
    )
    parser.add_argument("--workers", type=int, default=2, help="parallel processes (default 2, one per core)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    sizes = tuple(args.maze_sizes)
    try:
        GoalSearch(maze_sizes=sizes)  # a bad size fails here, with the env's message, not in a worker
    except ValueError as error:
        parser.error(f"--maze-sizes: {error}")
    eval_episodes = 48 if args.quick else FULL_EVAL_EPISODES if args.full else Config.eval_episodes
    config = dataclasses.asdict(Config(maze_sizes=sizes, eval_episodes=eval_episodes))
    config["maze_sizes"] = list(sizes)  # as JSON stores it, so that done cells are found
    budget = 4_096 if args.quick else args.timesteps or (FULL_TIMESTEPS if args.full else 400_000)
    cells = [
        Cell(c.env_id, c.policy, c.seed, 0 if c.policy == "Random" else c.budget)
        for c in grid([ENV_ID], args.agents, args.seeds, budget)
    ]
    # The slowest agents first, so that the two workers finish together.
    cells.sort(key=lambda c: (not c.policy.startswith("Ego"), not c.policy.startswith("Neural"), c.policy, c.seed))
    run_grid(cells, train_cell, table=TABLE, kind="goal_search", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
