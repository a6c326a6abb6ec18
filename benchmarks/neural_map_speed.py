"""Training throughput and state size of the Neural Maps against MemoryPPO-LSTM, on CPU.

Table ``neural_map_speed`` (raw results in ``results/raw/neural_map_speed/``). Measures, in one
process and with identical hyperparameters, the frames per second of ``model.learn(timesteps)``
(construction excluded) on ``sb3_memory/GoalSearch-v0`` with position signals, for the agents of
the Goal-Search table (:data:`neural_map_goal_search.AGENTS`: shared memories) with that table's
settings (:class:`neural_map_goal_search.Config`; the table header prints them), one torch thread,
at each truncated-BPTT length of ``--seq-lens`` (a run each: 32, the first round's setting, and
the Goal-Search table's, which learns). The agents (``--algos``) alternate within a repetition
(:func:`common.run_alternating`), after one unrecorded rollout and update of each (the first
``learn`` of a process pays one-time costs); the table reports ratios to the LSTM within a
repetition. Each record also holds the bytes of one env's memory state, and those bytes per env
step of a rollout (states are stored at chunk starts only).

Run (from the repository root)::

    python benchmarks/neural_map_speed.py            # 3 repetitions of 4096 steps per seq_len, ~5 min
    python benchmarks/neural_map_speed.py --quick    # 1 repetition of 2048 steps
    python benchmarks/regenerate.py --tables neural_map_speed
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Sequence
from typing import Any

from common import run_alternating, timing_budget, timing_parser
from harness import memory_ppo
from neural_map_goal_search import AGENTS, ENV_ID, Config

TABLE = "neural_map_speed"
DEFAULT_AGENTS = ("LSTM", "Neural Map + GRU (15x15)", "Neural Map + GRU (8x8)", "Ego Neural Map + GRU (15x15)")
#: The Goal-Search table's settings, shared by every agent.
SETTINGS = Config()
#: The default ``--seq-lens``: the first round's setting and the Goal-Search table's.
SEQ_LENS = tuple(sorted({32, SETTINGS.seq_len}))


def measure(agent: str, env_id: str, timesteps: int, seed: int, settings: Config = SETTINGS) -> dict[str, Any]:
    """fps of ``learn(timesteps)`` and the state's bytes for one agent (a :data:`common.Measure` once ``settings`` is bound)."""
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory.envs  # noqa: F401
    from sb3_memory.memory.base import state_leaves

    policy, policy_kwargs = AGENTS[agent]
    env = make_vec_env(env_id, n_envs=settings.n_envs, seed=seed, env_kwargs=dict(position_signals=True))
    model = memory_ppo(policy, env, settings, policy_kwargs, seed)
    start = time.perf_counter()
    model.learn(timesteps)
    seconds = time.perf_counter() - start
    states = model.policy.initial_states(1)
    state_bytes = sum(t.numel() * t.element_size() for t in state_leaves(states.pi) + state_leaves(states.vf))
    env.close()
    return {"seconds": seconds, "fps": timesteps / seconds, "state_bytes_per_env": state_bytes, "policy_kwargs": policy_kwargs}


def main(argv: Sequence[str] | None = None) -> None:
    agents = [agent for agent in AGENTS if agent != "Random"]
    parser = timing_parser(__doc__, table=TABLE, algos=agents, timesteps=4096, quick=(1, 2048), default_algos=DEFAULT_AGENTS)
    parser.add_argument(
        "--seq-lens",
        type=int,
        nargs="+",
        default=list(SEQ_LENS),
        help=f"seq_len of each run (default {' '.join(map(str, SEQ_LENS))})",
    )
    args = parser.parse_args(argv)
    reps, timesteps = timing_budget(args)
    for seq_len in args.seq_lens:
        settings = dataclasses.replace(SETTINGS, seq_len=seq_len)
        config = dataclasses.asdict(settings)
        timed = functools.partial(measure, settings=settings)
        for agent in args.algos:  # warm-up, not recorded: one rollout and one update each
            timed(agent, ENV_ID, settings.n_envs * settings.n_steps, args.seed)
        run_alternating(
            timed,
            table=TABLE,
            kind="training",
            algos=args.algos,
            envs=[ENV_ID],
            reps=reps,
            timesteps=timesteps,
            out=args.out,
            config=lambda _, config=config: config,
            seed=args.seed,
        )


if __name__ == "__main__":
    main()
