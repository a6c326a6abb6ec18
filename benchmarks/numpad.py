"""Numpad: GTrXL (GRU) against an LSTM memory on the pad of the thesis (§6.3.1, Fig. 6.9), at a CPU budget.

Table ``numpad`` (raw results in ``results/raw/numpad/``). Every cell of the grid memory x seed
trains ``MemoryPPO`` on ``sb3_memory/Numpad-v0`` (continuous actions, 500-step episodes) with the
PPO settings of :class:`Config`, records the mean return of the training episodes that ended in
each window of ``window`` env steps (sampled actions, as the thesis's learning curves), then plays
``eval_episodes`` episodes of the **test split** (sequences held out of training) with sampled
actions. The memories are the LSTM and GTrXL (GRU) of :mod:`gtrxl_sample_efficiency` (128 LSTM
units; 2 layers of ``d_model=64``, ``mem_len=64``). Two reference agents are evaluated the same way
in the same grid, without training: ``Random`` (uniform actions) and ``Oracle``
(:class:`~sb3_memory.envs.numpad.NumpadOracle`, which knows the sequence).

Run (from the repository root)::

    python benchmarks/numpad.py                 # 2x2 pad, 1.5M steps per run: 45-75 minutes of one core
    python benchmarks/numpad.py --size 3 --timesteps 1000000    # the thesis's 3x3 pad (no learning at 1M)
    python benchmarks/numpad.py --quick         # a few minutes
    python benchmarks/numpad.py --full          # the thesis's 3x3 scale, 1B steps per run: not for a CPU
    python benchmarks/regenerate.py --tables numpad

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
from gtrxl_sample_efficiency import POLICIES as MEMORY_POLICIES
from harness import Cell, evaluate_episodes, memory_ppo, return_curve, run_grid

from sb3_memory.envs.numpad import SIZES, Numpad

TABLE = "numpad"
ENV_ID = "sb3_memory/Numpad-v0"
MEMORIES = ("LSTM", "GTrXL (GRU)")
#: Agents evaluated without training, beside the memories.
REFERENCES = ("Random", "Oracle")
POLICIES: dict[str, tuple[str, dict[str, Any]]] = {name: MEMORY_POLICIES[name] for name in MEMORIES}
#: What the ``info`` of an evaluation episode's last step records besides its return.
EVAL_INFO = ("completed_sequences", "wrong_presses")

#: The default run: the 2x2 pad (the thesis's smallest, Fig. 6.9) with full sequences of 4 pads, 1.5M env steps
#: per run. Probes at 1M steps, seed 0 (their records are in the table): on the 3x3 pad neither memory rose
#: above Random (sequences of 9 pads: LSTM 0.53, GTrXL (GRU) 0.44, Random 0.38 test-split return; of 3 pads:
#: LSTM 0.46, Random 0.44), on the 2x2 pad the LSTM's return climbed all along (test 1.60, Random 0.74). 1.5M
#: steps make 3 seeds of both memories about 75 minutes of one core at the probes' speed on the loaded machine
#: (LSTM ~3,300 fps, GTrXL (GRU) ~1,600); seeds 0 and 1 then took 3-5 min (LSTM) and 9-11 min (GTrXL) per run.
BUDGET = 1_500_000
SIZE = 2
SEQUENCE_LENGTH: int | None = None
QUICK_BUDGET = 8_192
#: ``--full``: the thesis's 3x3 runs, 1.0B env steps (Fig. 6.9's caption), windows of 1M steps.
FULL_BUDGET = 1_000_000_000
FULL_WINDOW = 1_000_000


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them).

    :param size: pad side N.
    :param sequence_length: pads in the hidden sequence (None: N^2, the thesis's).
    :param window: env steps per point of the learning curve.
    :param eval_episodes: test-split episodes per cell.
    """

    size: int = SIZE
    sequence_length: int | None = SEQUENCE_LENGTH
    n_envs: int = 16
    n_steps: int = 128
    batch_size: int = 256
    seq_len: int = 64
    n_epochs: int = 4
    learning_rate: float = 3e-4
    ent_coef: float = 0.0
    gamma: float = 0.99
    norm_obs: bool = True
    window: int = 20_000
    eval_episodes: int = 128
    device: str = "cpu"


class OracleAgent:
    """:class:`~sb3_memory.envs.numpad.NumpadOracle` behind ``predict``: one oracle per env of a ``DummyVecEnv``.

    The DummyVecEnv resets an env when its episode ends, before the next ``predict``, so each oracle
    sees its env at the first step of the new episode (and plans anew).
    """

    def __init__(self, env: Any) -> None:
        from sb3_memory.envs.numpad import NumpadOracle

        self.envs = env.envs
        self.oracles = [NumpadOracle() for _ in self.envs]

    def predict(self, obs: Any, state: Any, episode_start: Any, deterministic: bool = False) -> tuple[np.ndarray, Any]:
        return np.stack([oracle(env) for oracle, env in zip(self.oracles, self.envs, strict=True)]), state


def env_kwargs(settings: Config) -> dict[str, Any]:
    """The Numpad options of the table's runs."""
    return {"size": settings.size, "sequence_length": settings.sequence_length}


def make_test_env(settings: Config, seed: int, train_env: Any = None) -> Any:
    """``n_envs`` Monitor-wrapped Numpad envs of the **test split**, seeded ``seed, seed + 1, ...``.

    :param train_env: the training VecEnv: if it is a ``VecNormalize``, the test envs normalise their
        observations with its statistics, frozen (the policy was trained on normalised observations).
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    env: Any = make_vec_env(ENV_ID, n_envs=settings.n_envs, seed=seed, env_kwargs={**env_kwargs(settings), "split": "test"})
    if isinstance(train_env, VecNormalize):
        env = VecNormalize(env, training=False, norm_obs=True, norm_reward=False)
        env.obs_rms = train_env.obs_rms
    return env


def evaluate(agent: str, model: Any, train_env: Any, settings: Config, seed: int) -> dict[str, list[float]]:
    """Return and :data:`EVAL_INFO` of ``eval_episodes`` test-split episodes (sampled actions).

    :param agent: a memory, or one of :data:`REFERENCES` (``model`` None: Random's uniform actions).
    :param train_env: the training VecEnv (None for the references), see :func:`make_test_env`.
    """
    env = make_test_env(settings, seed, train_env)
    player = OracleAgent(env) if agent == "Oracle" else model
    result = evaluate_episodes(player, env, settings.eval_episodes, seed, EVAL_INFO)
    env.close()
    return result


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one memory and evaluate it on the test split, or evaluate a reference (module level: it runs in a worker).

    :return: for a memory ``window_end``, ``mean_return`` and ``episodes`` (the learning curve of
        :func:`harness.return_curve`), ``fps``, ``policy_name``, ``policy_kwargs``; for every agent
        ``test`` (:func:`evaluate`) and ``env_kwargs``.
    """
    import time

    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import sb3_memory.envs  # noqa: F401  (registers the ids)

    settings = Config(**config)
    metrics: dict[str, Any] = {"env_kwargs": env_kwargs(settings)}
    model = env = None
    if cell.policy in POLICIES:
        policy, policy_kwargs = POLICIES[cell.policy]
        env = make_vec_env(ENV_ID, n_envs=settings.n_envs, seed=cell.seed, env_kwargs=env_kwargs(settings))
        if settings.norm_obs:
            env = VecNormalize(env, norm_obs=True, norm_reward=False, gamma=settings.gamma)
        model = memory_ppo(policy, env, settings, policy_kwargs, cell.seed)
        curve = return_curve(settings.window)
        start = time.perf_counter()
        model.learn(cell.budget, callback=curve)
        metrics.update(
            window_end=curve.window_end,
            mean_return=curve.mean_return,
            episodes=curve.episodes,
            fps=model.num_timesteps / (time.perf_counter() - start),
            policy_name=policy,
            policy_kwargs=policy_kwargs,
        )
    elif cell.policy not in REFERENCES:
        raise ValueError(f"unknown agent {cell.policy!r}; the agents are {[*REFERENCES, *POLICIES]}")
    # Evaluation seeds apart from the training seeds (make_vec_env seeds env i with seed + i).
    metrics["test"] = evaluate(cell.policy, model, env, settings, seed=10_000 + cell.seed)
    if env is not None:
        env.close()
    return metrics


def cells(policies: Sequence[str], seeds: Sequence[int], budget: int) -> list[Cell]:
    """Seed by seed, the references (budget 0) then the memories, so that a grid stopped early holds whole seeds."""
    agents = [*REFERENCES, *(name for name in MEMORIES if name in policies)]
    return [Cell(ENV_ID, agent, seed, budget if agent in POLICIES else 0) for seed in seeds for agent in agents]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help=f"{QUICK_BUDGET:,} steps per run, 16 test episodes (a few minutes)")
    budget.add_argument(
        "--full",
        action="store_true",
        help=f"the thesis's 3x3 scale: {FULL_BUDGET:,} steps per run (Fig. 6.9), windows of {FULL_WINDOW:,}; years on 2 cores",
    )
    parser.add_argument("--timesteps", type=int, default=None, help=f"env steps per run (default {BUDGET:,})")
    parser.add_argument("--size", type=int, default=SIZE, help=f"pad side N, one of {SIZES} (default {SIZE})")
    parser.add_argument(
        "--sequence-length",
        type=int,
        default=SEQUENCE_LENGTH,
        help="pads in the hidden sequence (default: "
        + ("N^2, the thesis's" if SEQUENCE_LENGTH is None else str(SEQUENCE_LENGTH))
        + ")",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--policies", nargs="+", default=list(MEMORIES), choices=list(MEMORIES), help="memories to train")
    parser.add_argument("--workers", type=int, default=2, help="parallel processes (default 2, one per core)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    if args.full and (args.size, args.sequence_length) != (3, None):
        parser.error("--full is the thesis's 3x3 pad with full sequences: leave out --size and --sequence-length")
    try:
        Numpad(size=args.size, sequence_length=args.sequence_length)  # a bad pad fails here, with the env's message
    except ValueError as error:
        parser.error(f"--size / --sequence-length: {error}")
    if args.timesteps is not None and args.timesteps < 1:
        parser.error(f"--timesteps must be at least 1, got {args.timesteps}")
    base = Config(size=args.size, sequence_length=args.sequence_length)
    if args.quick:
        base = dataclasses.replace(base, window=2_048, eval_episodes=16)
    elif args.full:
        base = dataclasses.replace(base, size=3, sequence_length=None, window=FULL_WINDOW)
    steps = args.timesteps or (QUICK_BUDGET if args.quick else FULL_BUDGET if args.full else BUDGET)
    config = dataclasses.asdict(base)
    run_grid(
        cells(args.policies, args.seeds, steps),
        train_cell,
        table=TABLE,
        kind="numpad",
        config=config,
        out=args.out,
        workers=args.workers,
    )


if __name__ == "__main__":
    main()
