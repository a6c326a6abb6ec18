"""A planner inside an agent: the Neural Map with a GPPN head against the plain Neural Map (issue 17, item 6).

Table ``planning_agent`` (raw results in ``results/raw/planning_agent/``). One suite maze task with
position signals, the small I-Maze of ``slam_agent`` (``IMaze(size=5, horizon=20, start_heading=1)``:
the indicator seen at the start tells which bottom corner is the goal; a memoryless policy reaches
at most 50%, the plain Neural Map about 90% in 48,000 steps at most seeds). Every cell trains
``MemoryPPO`` with one agent, the same PPO settings, seeds and env steps for both:

* ``Neural Map``: ``NeuralMapPolicy`` with the settings of ``slam_agent`` (16 channels, GRU write);
* ``Neural Map + GPPN``: :class:`~sb3_memory.planning.agent.PlanningNeuralMapPolicy`, the same map plus a
  GPPN over it toward a learned goal map, its plan logits at the agent's cell joining the memory's output;

then plays ``eval_episodes`` episodes with sampled actions and records each episode's success and
length, and the training fps (the planner's cost).

Run (from the repository root)::

    python benchmarks/planning_agent.py            # 6 seeds x 2 agents x 48,000 steps: about 40 min of one shared core
    python benchmarks/planning_agent.py --quick    # 2,048 steps, 1 seed, 16 episodes: a minute
    python benchmarks/regenerate.py --tables planning_agent

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, evaluate_episodes, grid, memory_ppo, run_grid

TABLE = "planning_agent"
ENV_ID = "sb3_memory/IMaze-v0"
_MAP = dict(channels=16, state_dim=32, read_channels=8)
#: Agent name -> (policy, policy_kwargs).
AGENTS: dict[str, tuple[str, dict[str, Any]]] = {
    "Neural Map": ("NeuralMapPolicy", dict(memory_kwargs=_MAP, net_arch=[64])),
    "Neural Map + GPPN": (
        "PlanningNeuralMapPolicy",
        dict(memory_kwargs=dict(_MAP, planner_hidden=16, planner_iterations=3, planner_kernel_size=3), net_arch=[64]),
    ),
}


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    size: int = 5
    horizon: int = 20
    start_heading: int = 1
    n_envs: int = 8
    n_steps: int = 64
    batch_size: int = 256
    seq_len: int = 32
    n_epochs: int = 4
    learning_rate: float = 1e-3
    ent_coef: float = 0.01
    eval_episodes: int = 200
    device: str = "cpu"


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one agent and evaluate it (module level: it may run in a worker process)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    import sb3_memory.planning.agent  # noqa: F401  (registers PlanningNeuralMapPolicy)

    settings = Config(**config)
    env_kwargs = dict(size=settings.size, horizon=settings.horizon, start_heading=settings.start_heading, position_signals=True)
    env = make_vec_env(ENV_ID, n_envs=settings.n_envs, env_kwargs=env_kwargs, seed=cell.seed)
    policy, policy_kwargs = AGENTS[cell.policy]
    model = memory_ppo(policy, env, settings, policy_kwargs, cell.seed)
    start = time.perf_counter()
    model.learn(cell.budget)
    fps = model.num_timesteps / (time.perf_counter() - start)
    env.close()
    evaluation = make_vec_env(ENV_ID, n_envs=settings.n_envs, env_kwargs=env_kwargs, vec_env_cls=DummyVecEnv)
    episodes = evaluate_episodes(model, evaluation, settings.eval_episodes, 10_000 + cell.seed, ["success"])
    evaluation.close()
    return {"policy_name": policy, "policy_kwargs": policy_kwargs, "fps": fps, "eval": episodes}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="2,048 steps per run, 1 seed, 16 evaluation episodes")
    parser.add_argument("--timesteps", type=int, default=None, help="env steps per run (default 48,000; --quick 2,048)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="default 0-5 (--quick: 0)")
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    settings = Config(eval_episodes=16) if args.quick else Config()
    seeds = args.seeds or ([0] if args.quick else [0, 1, 2, 3, 4, 5])
    cells = grid([ENV_ID], args.agents, seeds, args.timesteps or (2_048 if args.quick else 48_000))
    cells.sort(key=lambda c: (c.seed, list(AGENTS).index(c.policy)))  # seed by seed: a partial grid has both agents
    config = dataclasses.asdict(settings)
    run_grid(cells, train_cell, table=TABLE, kind="agent", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
