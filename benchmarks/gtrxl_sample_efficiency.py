"""Sample efficiency of the GTrXL variants against LSTM and GRU memories (thesis Fig. 7.1, Table 6.10).

Table ``gtrxl_sample_efficiency`` (raw results in ``results/raw/gtrxl_sample_efficiency/``). Every
cell of the grid env x memory x seed trains ``MemoryPPO`` for the env's budget with the same PPO
hyperparameters (:class:`Config`) and records the success rate of the training episodes that
ended in each window of ``window`` env steps (stochastic actions, as the learning curves of the
thesis). Memories: LSTM and GRU (128 units), and four transformers of the same size (2 layers,
``d_model=64``, 4 heads x 16, MLP 128, ``mem_len=64``, sized so that the grid fits the budget of
about an hour on two cores): GTrXL with GRU gating, GTrXL with Output gating, TrXL-I and TrXL.
Envs: ``IMaze-v0`` (9 x 9, horizon 150; the thesis's I-Maze) and ``CueRecall`` with 4 cues and a
delay of 48 steps (a longer recall than the default test task).

Run (from the repository root)::

    python benchmarks/gtrxl_sample_efficiency.py            # default budget, about an hour on 2 cores
    python benchmarks/gtrxl_sample_efficiency.py --quick    # a few minutes
    python benchmarks/gtrxl_sample_efficiency.py --full     # the thesis's I-Maze scale: days on 2 cores
    python benchmarks/regenerate.py --tables gtrxl_sample_efficiency

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, grid, memory_ppo, run_grid, success_curve

TABLE = "gtrxl_sample_efficiency"

_TRANSFORMER = dict(d_model=64, n_layers=2, n_heads=4, head_dim=16, mlp_dim=128, mem_len=64)
#: The memories of the table: MemoryPPO policy name and policy_kwargs.
POLICIES: dict[str, tuple[str, dict[str, Any]]] = {
    "LSTM": ("MlpLstmPolicy", dict(lstm_hidden_size=128)),
    "GRU": ("MlpGruPolicy", dict(lstm_hidden_size=128)),
    "GTrXL (GRU)": ("MlpGTrXLPolicy", dict(memory_kwargs=dict(_TRANSFORMER, variant="gtrxl", gating="gru"))),
    "GTrXL (Output)": ("MlpGTrXLPolicy", dict(memory_kwargs=dict(_TRANSFORMER, variant="gtrxl", gating="output"))),
    "TrXL-I": ("MlpGTrXLPolicy", dict(memory_kwargs=dict(_TRANSFORMER, variant="trxl-i"))),
    "TrXL": ("MlpGTrXLPolicy", dict(memory_kwargs=dict(_TRANSFORMER, variant="trxl"))),
}
#: Env ids and the options the table uses (gym.make kwargs).
ENVS: dict[str, dict[str, Any]] = {
    "sb3_memory/IMaze-v0": {},
    "sb3_memory/CueRecall-v0": {"n_cues": 4, "delay": 48},
}
BUDGETS = {"sb3_memory/IMaze-v0": 500_000, "sb3_memory/CueRecall-v0": 150_000}
QUICK_BUDGETS = {"sb3_memory/IMaze-v0": 20_000, "sb3_memory/CueRecall-v0": 10_000}
#: ``--full``: the thesis's I-Maze scale, 10M env steps per run (§7.5.1: "out of the 10 million total", its
#: I-Maze runs; Fig. 7.1 and 7.4 state no number for 9x9). CueRecall is not a thesis task; it gets the same.
FULL_BUDGETS = {"sb3_memory/IMaze-v0": 10_000_000, "sb3_memory/CueRecall-v0": 10_000_000}
#: The success windows of a ``--full`` run: 100 per curve, as the default's 50 and 15.
FULL_WINDOW = 100_000


@dataclasses.dataclass(frozen=True)
class Config:
    """The PPO settings every cell shares (the table header prints them)."""

    n_envs: int = 16
    n_steps: int = 128
    batch_size: int = 256
    seq_len: int = 64
    n_epochs: int = 4
    learning_rate: float = 3e-4
    ent_coef: float = 0.01
    gamma: float = 0.99
    window: int = 10_000
    device: str = "cpu"


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train one cell; return its learning curve (module level: it runs in a worker process).

    :return: ``window_end`` (env steps at the end of each window), ``success`` (success rate of the
        episodes that ended in the window, None if none did), ``episodes`` (their count) and
        ``fps``.
    """
    import time

    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory.envs  # noqa: F401  (registers the ids)

    norm_obs = bool(config.get("norm_obs", False))  # only in the configs of --setting "VecNormalize obs"
    # Only the configs of the decided grid name the env options (older records used ENVS'); being in the
    # config, they keep a record of one ending of I-Maze from counting as done for the other.
    env_kwargs = config.get("env_kwargs", ENVS[cell.env_id])
    settings = Config(**{k: v for k, v in config.items() if k not in ("norm_obs", "env_kwargs")})
    policy, policy_kwargs = POLICIES[cell.policy]
    env = make_vec_env(cell.env_id, n_envs=settings.n_envs, seed=cell.seed, env_kwargs=env_kwargs)
    if norm_obs:
        from stable_baselines3.common.vec_env import VecNormalize

        env = VecNormalize(env, norm_obs=True, norm_reward=False, gamma=settings.gamma)

    model = memory_ppo(policy, env, settings, policy_kwargs, cell.seed)
    curve = success_curve(settings.window)
    start = time.perf_counter()
    model.learn(cell.budget, callback=curve)
    seconds = time.perf_counter() - start
    env.close()
    return {
        "window_end": curve.window_end,
        "success": curve.success,
        "episodes": curve.episodes,
        "fps": model.num_timesteps / seconds,
        "env_kwargs": env_kwargs,
        "policy_name": policy,
        "policy_kwargs": policy_kwargs,
    }


#: Seeds of the grid under a decided setting (issue 15, item 2: at least 10 per memory).
DECIDED_SEEDS = list(range(10))
#: The I-Maze of the decided grid ends as the thesis's does: at the horizon the episode is over, without
#: reward (``terminated``), instead of a truncation that PPO bootstraps from the value. Probes at the
#: "VecNormalize obs" setting, 300k steps: LSTM seed 1 1.00 (truncated: 0.00), GTrXL (Output) seed 0 0.48
#: (0.00), GRU seeds 0 and 1 0.00 (0.00); every failed truncated run had collapsed to 0 success after its
#: first window. The env's default stays gymnasium's convention (a time limit truncates).
DECIDED_ENV_KWARGS = {"timeout_terminates": True}


def decided_grid(args: argparse.Namespace, config: dict[str, Any]) -> list[Cell]:
    """The I-Maze grid under the exploration study's ``--setting``: ``config`` updated in place, cells seed by seed.

    Seed-major, so that a grid stopped early holds the same seeds for every memory. The budget is the
    study's I-Maze budget (the setting was judged there).
    """
    from exploration_study import BUDGETS as STUDY_BUDGETS
    from exploration_study import IMAZE, SETTINGS

    if args.setting not in SETTINGS:
        raise SystemExit(f"--setting must be one of the exploration study's settings {list(SETTINGS)}, got {args.setting!r}")
    changes = dict(SETTINGS[args.setting])
    unknown = set(changes) - set(config) - {"norm_obs"}
    if unknown:
        raise SystemExit(f"--setting {args.setting!r} changes {sorted(unknown)}, which this table's runs do not have")
    config.update(changes)
    config["seq_len"] = min(config["seq_len"], config["n_steps"])
    config["env_kwargs"] = dict(DECIDED_ENV_KWARGS)
    seeds = args.seeds or DECIDED_SEEDS
    return [Cell(IMAZE, policy, seed, STUDY_BUDGETS[IMAZE]) for seed in seeds for policy in args.policies]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help=f"budgets {QUICK_BUDGETS} (a few minutes)")
    budget.add_argument(
        "--full",
        action="store_true",
        help=f"the thesis's I-Maze scale: budgets {FULL_BUDGETS}, success windows of {FULL_WINDOW:,} steps (days on 2 cores)",
    )
    parser.add_argument(
        "--setting",
        default=None,
        help="a setting of the exploration study (its table picks one per task), applied to every memory: e.g. "
        "'n_envs 8'; with it the I-Maze grid of issue 15 runs: seeds 0-9 seed by seed, the study's I-Maze budget, "
        f"I-Maze with {DECIDED_ENV_KWARGS} (the thesis's ending at the horizon)",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="default 0 1 2 (--setting: 0-9)")
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=list(POLICIES))
    parser.add_argument("--workers", type=int, default=2, help="parallel processes (default 2, one per core)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    budgets = QUICK_BUDGETS if args.quick else FULL_BUDGETS if args.full else BUDGETS
    config = dataclasses.asdict(Config(window=2_000) if args.quick else Config(window=FULL_WINDOW) if args.full else Config())
    if args.setting is not None:
        cells = decided_grid(args, config)
    else:
        # Longest runs first, so that the two workers finish together.
        seeds = args.seeds or [0, 1, 2]
        cells = sorted(grid(args.envs, args.policies, seeds, budgets), key=lambda c: (-c.budget, c.policy in ("LSTM", "GRU")))
    run_grid(cells, train_cell, table=TABLE, kind="learning", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
