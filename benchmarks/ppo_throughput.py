"""Training throughput of PPO, sb3-contrib's RecurrentPPO and MemoryPPO (LSTM and GRU), on CPU.

Measures, with identical hyperparameters and in one process, the frames per second of
``model.learn(total_timesteps)`` (construction excluded) for:

- ``PPO-MlpPolicy``: Stable-Baselines3 ``PPO("MlpPolicy")``, the feed-forward baseline;
- ``RecurrentPPO-LSTM``: sb3-contrib ``RecurrentPPO("MlpLstmPolicy")``;
- ``MemoryPPO-LSTM``: ``sb3_memory.MemoryPPO("MlpLstmPolicy")``;
- ``MemoryPPO-GRU``: ``sb3_memory.MemoryPPO("MlpGruPolicy")``;
- ``ceiling-LSTM`` / ``ceiling-GRU``: the bare memory modules alone (an actor and a critic
  instance, no env, no PPO) doing the forward and backward passes of one rollout's training
  (``n_epochs * n_steps * n_envs / batch_size`` minibatches of chunks ``[seq_len, batch_size /
  seq_len, obs_dim]``), once per rollout of the budget. Roughly the fastest MemoryPPO
  could train (it also collects rollouts, steps an optimizer, and its chunks hold episode starts).
- ``predict-LSTM`` / ``predict-GRU`` / ``predict-GTrXL``: not a training run but the acting hot path
  (:mod:`predict_latency`): seconds per call of ``model.predict`` on the ``n_envs`` envs against the
  policy's share of a rollout step (``policy(obs, states, episode_starts)`` as ``collect_rollouts``
  calls it), measured in the same process, blocks taking turns; the table shows their ratio
  (target <= 1.1). The GTrXL is that of ``gtrxl_training.py``.

Setting: 8 envs in a ``DummyVecEnv``, ``n_steps=128``, ``batch_size=128``, ``n_epochs=10``,
recurrent size 256 with a critic memory of its own (sb3-contrib's defaults), MemoryPPO's default
``seq_len`` (64), ``device="cpu"``, ``torch.set_num_threads(1)``; envs ``CartPole-v1`` and
``sb3_memory/CueRecall-v0``. The algorithms alternate (PPO, RecurrentPPO, MemoryPPO-LSTM,
MemoryPPO-GRU, the ceilings, then again) so that a change of machine load hits all of them alike;
the tables report ratios within a repetition, not lone absolutes.

Each measurement is appended (and flushed) as one JSON line to a new file
``<out>/<UTC timestamp>.jsonl``, so a killed run loses only the measurement in flight.

Run (from the repository root)::

    python benchmarks/ppo_throughput.py            # default: 3 repetitions of 2048 steps, ~2-3 min
    python benchmarks/ppo_throughput.py --quick    # smoke test: 1 repetition of 1024 steps
    python benchmarks/ppo_throughput.py --algos predict-LSTM predict-GRU predict-GTrXL   # predict only, ~1 min
    python benchmarks/regenerate.py                # rebuild benchmarks/results/ppo_throughput.md

Options: ``--reps N``, ``--timesteps N``, ``--seed N``, ``--envs ID [ID ...]``, ``--algos NAME
[NAME ...]``, ``--out DIR``.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch as th
from common import run_alternating, timing_budget, timing_parser
from gtrxl_training import GTRXL_KWARGS

TABLE = "ppo_throughput"
DEFAULT_ENVS = ("CartPole-v1", "sb3_memory/CueRecall-v0")
ALGOS = (
    "PPO-MlpPolicy",
    "RecurrentPPO-LSTM",
    "MemoryPPO-LSTM",
    "MemoryPPO-GRU",
    "ceiling-LSTM",
    "ceiling-GRU",
    "predict-LSTM",
    "predict-GRU",
    "predict-GTrXL",
)


@dataclasses.dataclass(frozen=True)
class Setting:
    """Hyperparameters shared by every algorithm of the table.

    :param n_envs: envs in the ``DummyVecEnv``.
    :param n_steps: steps per env per rollout.
    :param batch_size: transitions per minibatch.
    :param n_epochs: passes over each rollout.
    :param hidden_size: units of every recurrent memory (``lstm_hidden_size``).
    :param enable_critic_lstm: the critic has a memory of its own (sb3-contrib's default).
    :param seq_len: MemoryPPO's chunk length; None is its default, ``min(64, n_steps)``.
    :param device: torch device.
    """

    n_envs: int = 8
    n_steps: int = 128
    batch_size: int = 128
    n_epochs: int = 10
    hidden_size: int = 256
    enable_critic_lstm: bool = True
    seq_len: int | None = None
    device: str = "cpu"

    @property
    def resolved_seq_len(self) -> int:
        """The chunk length MemoryPPO uses (and the ceiling's chunk length)."""
        return min(64, self.n_steps) if self.seq_len is None else self.seq_len

    @property
    def rollout_size(self) -> int:
        """Transitions per rollout."""
        return self.n_steps * self.n_envs

    @property
    def minibatches_per_rollout(self) -> int:
        """Gradient steps of one rollout's training (all epochs)."""
        return self.n_epochs * (self.rollout_size // self.batch_size)

    def as_config(self) -> dict[str, Any]:
        """The hyperparameters as written in every raw record."""
        return {**dataclasses.asdict(self), "seq_len": self.resolved_seq_len}


def _make_model(algo: str, env_id: str, setting: Setting, seed: int) -> Any:
    """Build the env and the model of ``algo`` (not timed)."""
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_memory  # registers sb3_memory/CueRecall-v0

    env = make_vec_env(env_id, n_envs=setting.n_envs, seed=seed)
    common: dict[str, Any] = dict(
        n_steps=setting.n_steps,
        batch_size=setting.batch_size,
        n_epochs=setting.n_epochs,
        seed=seed,
        device=setting.device,
        verbose=0,
    )
    recurrent_kwargs = dict(lstm_hidden_size=setting.hidden_size, enable_critic_lstm=setting.enable_critic_lstm)
    if algo == "PPO-MlpPolicy":
        return PPO("MlpPolicy", env, **common)
    if algo == "RecurrentPPO-LSTM":
        return RecurrentPPO("MlpLstmPolicy", env, policy_kwargs=recurrent_kwargs, **common)
    if algo in ("MemoryPPO-LSTM", "MemoryPPO-GRU"):
        policy = "MlpLstmPolicy" if algo == "MemoryPPO-LSTM" else "MlpGruPolicy"
        return sb3_memory.MemoryPPO(policy, env, policy_kwargs=recurrent_kwargs, seq_len=setting.seq_len, **common)
    raise ValueError(f"unknown algorithm {algo!r}; choose from {ALGOS}")


def _obs_dim(env_id: str) -> int:
    """Size of the flattened observation (the memory's input with SB3's FlattenExtractor)."""
    import gymnasium as gym
    from gymnasium.spaces.utils import flatdim

    import sb3_memory  # noqa: F401  (registers sb3_memory/CueRecall-v0)

    env = gym.make(env_id)
    try:
        return int(flatdim(env.observation_space))
    finally:
        env.close()


def _time_ceiling(memory_name: str, env_id: str, setting: Setting, timesteps: int, seed: int) -> tuple[float, int]:
    """Seconds the bare actor and critic memories take for the training passes of ``timesteps``, and those passes.

    Chunks shaped as in a MemoryPPO minibatch; forward and backward only (no optimizer step: it is
    not the memory's cost), ``return_state=False``, and no episode start inside the chunks (the
    memory's fastest path).

    :return: ``(seconds, minibatches)``: one minibatch per gradient step of MemoryPPO's training.
    """
    from sb3_memory.memory import GRUMemory, LSTMMemory

    memory_class = {"LSTM": LSTMMemory, "GRU": GRUMemory}[memory_name]
    th.manual_seed(seed)
    input_dim = _obs_dim(env_id)
    modules = [memory_class(input_dim, hidden_size=setting.hidden_size, num_layers=1) for _ in range(2)]
    seq_len = setting.resolved_seq_len
    n_chunks = max(1, setting.batch_size // seq_len)
    x = th.randn(seq_len, n_chunks, input_dim)
    episode_starts = th.zeros(seq_len, n_chunks)
    states = [module.initial_state(n_chunks) for module in modules]
    minibatches = timesteps // setting.rollout_size * setting.minibatches_per_rollout
    parameters = [p for module in modules for p in module.parameters()]

    start = time.perf_counter()
    for _ in range(minibatches):
        # Gradients freed like optimizer.zero_grad() does in PPO, so backward allocates them alike.
        for parameter in parameters:
            parameter.grad = None
        outputs = [module(x, state, episode_starts, return_state=False)[0] for module, state in zip(modules, states, strict=True)]
        th.stack([output.sum() for output in outputs]).sum().backward()
    return time.perf_counter() - start, minibatches


def _time_learn(algo: str, env_id: str, setting: Setting, timesteps: int, seed: int) -> float:
    """Seconds of ``model.learn(timesteps)`` (construction not timed)."""
    model = _make_model(algo, env_id, setting, seed)
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    seconds = time.perf_counter() - start
    model.get_env().close()
    if model.num_timesteps != timesteps:  # learn() runs whole rollouts; fps must count the steps taken
        raise RuntimeError(f"{algo} trained {model.num_timesteps} env steps for a budget of {timesteps}")
    return seconds


def measure(algo: str, env_id: str, timesteps: int, seed: int, setting: Setting | None = None) -> dict[str, Any]:
    """Time one measurement of ``algo`` on ``env_id`` (a :data:`common.Measure`).

    :param algo: one of :data:`ALGOS`.
    :param env_id: a registered gymnasium id.
    :param timesteps: env steps of the budget (``total_timesteps`` of ``learn``), a multiple of
        the rollout size ``n_steps * n_envs``; for ``predict-*``, ``timesteps / n_envs`` steps of each call.
    :param seed: seed of the env and the model.
    :param setting: the shared hyperparameters (default :class:`Setting`).
    :return: learners: ``{"seconds", "fps"}``, only ``learn`` timed; ceilings: also the
        ``minibatches`` of forward and backward passes; ``predict-*``: those of
        :func:`predict_latency.measure_predict`.
    :raises ValueError: ``timesteps`` is not a whole number of rollouts.
    """
    setting = setting or Setting()
    if timesteps <= 0 or timesteps % setting.rollout_size:
        raise ValueError(
            f"timesteps must be a positive multiple of the rollout size n_steps * n_envs = {setting.rollout_size}, "
            f"got {timesteps}: learn() would train whole rollouts, more steps than the budget says"
        )
    if algo.startswith("predict-"):
        from predict_latency import measure_predict

        return measure_predict(algo.removeprefix("predict-"), env_id, setting, timesteps // setting.n_envs, seed)
    if algo.startswith("ceiling-"):
        seconds, minibatches = _time_ceiling(algo.removeprefix("ceiling-"), env_id, setting, timesteps, seed)
        return {"seconds": seconds, "fps": timesteps / seconds, "minibatches": minibatches}
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from {list(ALGOS)}")
    seconds = _time_learn(algo, env_id, setting, timesteps, seed)
    return {"seconds": seconds, "fps": timesteps / seconds}


def run(
    reps: int,
    timesteps: int,
    out: Path,
    seed: int = 0,
    envs: Sequence[str] = DEFAULT_ENVS,
    algos: Sequence[str] = ALGOS,
    setting: Setting | None = None,
    log: Callable[[str], None] = print,
) -> Path:
    """Run every measurement, alternating the algorithms (:func:`common.run_alternating`).

    :param reps: repetitions; repetition ``r`` uses seed ``seed + r`` for every algorithm.
    :param timesteps: env steps per measurement.
    :param out: folder of the raw results; a new ``<UTC timestamp>.jsonl`` is created in it.
    :param seed: seed of the first repetition.
    :param envs: env ids.
    :param algos: algorithm names, from :data:`ALGOS`.
    :param setting: hyperparameters (default :class:`Setting`).
    :param log: receives one progress line per measurement.
    :return: the path of the raw results file.
    """
    setting = setting or Setting()
    unknown = sorted(set(algos) - set(ALGOS))
    if unknown:
        raise ValueError(f"unknown algorithms {unknown}; choose from {list(ALGOS)}")

    def config(algo: str) -> dict[str, Any]:
        extra = {"gtrxl": GTRXL_KWARGS} if algo == "predict-GTrXL" else {}
        return {**setting.as_config(), "total_timesteps": timesteps, **extra}

    def timed(algo: str, env_id: str, budget: int, run_seed: int) -> dict[str, Any]:
        return measure(algo, env_id, budget, run_seed, setting)

    return run_alternating(
        timed, table=TABLE, algos=algos, envs=envs, reps=reps, timesteps=timesteps, out=out, config=config, seed=seed, log=log
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = timing_parser(__doc__, table=TABLE, algos=ALGOS, timesteps=2048, quick=(1, 1024), envs=DEFAULT_ENVS)
    args = parser.parse_args(argv)
    reps, timesteps = timing_budget(args)
    run(reps, timesteps, args.out, seed=args.seed, envs=args.envs, algos=args.algos)


if __name__ == "__main__":
    sys.exit(main())
