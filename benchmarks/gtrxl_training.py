"""Training throughput of MemoryPPO with a GTrXL memory against MemoryPPO-LSTM and -GRU, on CPU.

Part of the ``gtrxl`` table (raw results in ``results/raw/gtrxl/``, records of ``kind`` ``training``).
Measures, with identical hyperparameters and in one process, the frames per second of
``model.learn(total_timesteps)`` (construction excluded) for ``MemoryPPO("MlpLstmPolicy")``,
``MemoryPPO("MlpGruPolicy")`` (``lstm_hidden_size=128``) and ``MemoryPPO("MlpGTrXLPolicy")``
(2 layers, ``d_model=128``, 4 heads x 32, MLP 256, ``mem_len=64``), each with a critic memory of its
own. The setting of ``ppo_throughput.py`` otherwise: 8 envs in a ``DummyVecEnv``, ``n_steps=128``,
``batch_size=128``, ``n_epochs=10``, MemoryPPO's default ``seq_len`` (64), ``device="cpu"``,
``torch.set_num_threads(1)``, envs ``CartPole-v1`` and ``sb3_memory/CueRecall-v0``. The algorithms
alternate within each repetition; the table reports ratios within a repetition.

Run (from the repository root)::

    python benchmarks/gtrxl_training.py            # default: 3 repetitions of 2048 steps, ~2-4 min
    python benchmarks/gtrxl_training.py --quick    # 1 repetition of 1024 steps
    python benchmarks/regenerate.py --tables gtrxl
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from common import run_alternating, timing_budget, timing_parser

TABLE = "gtrxl"
DEFAULT_ENVS = ("CartPole-v1", "sb3_memory/CueRecall-v0")
ALGOS = ("MemoryPPO-LSTM", "MemoryPPO-GRU", "MemoryPPO-GTrXL")
SETTING: dict[str, Any] = dict(n_envs=8, n_steps=128, batch_size=128, n_epochs=10, hidden_size=128, device="cpu")
GTRXL_KWARGS: dict[str, Any] = dict(d_model=128, n_layers=2, n_heads=4, head_dim=32, mlp_dim=256, mem_len=64)


def _make_model(algo: str, env_id: str, seed: int) -> Any:
    """The env and the model of ``algo`` (not timed)."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_memory import MemoryPPO

    env = make_vec_env(env_id, n_envs=SETTING["n_envs"], seed=seed)
    common: dict[str, Any] = dict(
        n_steps=SETTING["n_steps"],
        batch_size=SETTING["batch_size"],
        n_epochs=SETTING["n_epochs"],
        seed=seed,
        device=SETTING["device"],
        verbose=0,
    )
    if algo == "MemoryPPO-GTrXL":
        return MemoryPPO("MlpGTrXLPolicy", env, policy_kwargs=dict(memory_kwargs=GTRXL_KWARGS), **common)
    policy = {"MemoryPPO-LSTM": "MlpLstmPolicy", "MemoryPPO-GRU": "MlpGruPolicy"}[algo]
    return MemoryPPO(policy, env, policy_kwargs=dict(lstm_hidden_size=SETTING["hidden_size"]), **common)


def measure(algo: str, env_id: str, timesteps: int, seed: int) -> dict[str, Any]:
    """fps of ``model.learn(timesteps)`` (a :data:`common.Measure`)."""
    model = _make_model(algo, env_id, seed)
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    seconds = time.perf_counter() - start
    model.get_env().close()
    return {"seconds": seconds, "fps": timesteps / seconds}


def run(
    reps: int,
    timesteps: int,
    out: Path,
    seed: int = 0,
    envs: Sequence[str] = DEFAULT_ENVS,
    algos: Sequence[str] = ALGOS,
    log: Callable[[str], None] = print,
) -> Path:
    """Run every measurement, alternating the algorithms (:func:`common.run_alternating`).

    :param reps: repetitions; repetition ``r`` uses seed ``seed + r``.
    :param timesteps: env steps per measurement.
    :param out: folder of the raw results; a new ``<UTC timestamp>.jsonl`` is created in it.
    :param seed: seed of the first repetition.
    :param envs: env ids.
    :param algos: names from :data:`ALGOS`.
    :param log: receives one progress line per measurement.
    :return: the path of the raw results file.
    """
    unknown = sorted(set(algos) - set(ALGOS))
    if unknown:
        raise ValueError(f"unknown algorithms {unknown}; choose from {list(ALGOS)}")
    config = {**SETTING, "seq_len": min(64, SETTING["n_steps"]), "gtrxl": GTRXL_KWARGS}
    return run_alternating(
        measure,
        table=TABLE,
        kind="training",
        algos=algos,
        envs=envs,
        reps=reps,
        timesteps=timesteps,
        out=out,
        config=lambda _: config,
        seed=seed,
        log=log,
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = timing_parser(__doc__, table=TABLE, algos=ALGOS, timesteps=2048, quick=(1, 1024), envs=DEFAULT_ENVS)
    args = parser.parse_args(argv)
    reps, timesteps = timing_budget(args)
    run(reps, timesteps, args.out, args.seed, args.envs, args.algos)


if __name__ == "__main__":
    main()
