"""Training throughput and state size of the Neural Maps against MemoryPPO-LSTM, on CPU.

Table ``neural_map_speed`` (raw results in ``results/raw/neural_map_speed/``). Measures, in one
process and with identical hyperparameters, the frames per second of ``model.learn(timesteps)``
(construction excluded) on ``sb3_memory/GoalSearch-v0`` with position signals, for the agents of
the Goal-Search table (:data:`neural_map_goal_search.AGENTS`: shared memories, 16 envs,
``n_steps=128``, ``batch_size=512``, ``seq_len=32``, 4 epochs), one torch thread. The agents
alternate within a repetition; the table reports ratios to the LSTM within a repetition. Each
record also holds the bytes of one env's memory state, and those bytes per env step of a rollout
(states are stored at chunk starts only).

Run (from the repository root)::

    python benchmarks/neural_map_speed.py            # 3 repetitions of 4096 steps, ~10 min
    python benchmarks/neural_map_speed.py --quick    # 1 repetition of 2048 steps
    python benchmarks/regenerate.py --tables neural_map_speed
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch as th
from common import RAW, append_record, machine, new_results_file, source, utc_now, versions
from harness import memory_ppo
from neural_map_goal_search import AGENTS, ENV_ID, Config

TABLE = "neural_map_speed"
DEFAULT_AGENTS = ("LSTM", "Neural Map + GRU (15x15)", "Neural Map + GRU (8x8)", "Ego Neural Map + GRU (15x15)")


def measure(agent: str, timesteps: int, seed: int, settings: Config) -> dict[str, Any]:
    """fps of ``learn(timesteps)`` and the state's bytes for one agent."""
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory.envs  # noqa: F401
    from sb3_memory.memory.base import state_leaves

    policy, policy_kwargs = AGENTS[agent]
    env = make_vec_env(ENV_ID, n_envs=settings.n_envs, seed=seed, env_kwargs=dict(position_signals=True))
    model = memory_ppo(policy, env, settings, policy_kwargs, seed)
    start = time.perf_counter()
    model.learn(timesteps)
    seconds = time.perf_counter() - start
    states = model.policy.initial_states(1)
    state_bytes = sum(t.numel() * t.element_size() for t in state_leaves(states.pi) + state_leaves(states.vf))
    env.close()
    return {"seconds": seconds, "fps": timesteps / seconds, "state_bytes_per_env": state_bytes}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=4096)
    parser.add_argument("--quick", action="store_true", help="1 repetition of 2048 steps")
    parser.add_argument("--agents", nargs="+", default=list(DEFAULT_AGENTS), choices=[a for a in AGENTS if a != "Random"])
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    reps, timesteps = (1, 2048) if args.quick else (args.reps, args.timesteps)
    th.set_num_threads(1)
    settings = Config()
    path = new_results_file(args.out)
    stamp = {"versions": versions(), "machine": machine(), "source": source(), "torch_threads": th.get_num_threads()}
    with path.open("a", encoding="utf-8") as file:
        for rep in range(reps):
            for agent in args.agents:
                result = measure(agent, timesteps, rep, settings)
                record = {"table": TABLE, "kind": "training", "agent": agent, "rep": rep, "timesteps": timesteps}
                record.update(result, config=dataclasses.asdict(settings), policy_kwargs=AGENTS[agent][1], **stamp)
                append_record(file, {**record, "time": utc_now()})
                print(f"rep {rep} {agent:<30} {result['fps']:7.1f} fps, {result['state_bytes_per_env']:,} B per env")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
