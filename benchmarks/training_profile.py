"""Where MemoryPPO's training time goes: the phases of ``learn`` timed, per memory, at the speed tables' settings.

The speed tables (``ppo_throughput.py``, ``gtrxl_training.py``) say how fast MemoryPPO trains; this
script says why. It runs ``model.learn`` with timers around each phase; the timers read the thread's
CPU time (:data:`_clock`), so a profile taken while other processes share the cores stays whole:

- ``rollout``: ``collect_rollouts``, of which ``rollout_policy`` (the policy's forward per step,
  actor and critic) and ``env_step`` (``VecEnv.step``);
- ``train``: ``train``, of which ``forward`` (``evaluate_samples``: features, both memories, heads),
  ``memory_forward`` (the memories' share of it), ``loss`` (the PPO terms from those outputs),
  ``backward``, ``clip`` (``clip_grad_norm_``) and ``optimizer`` (``optimizer.step``).

Then, on the minibatches of the last rollout, the memories alone (actor and critic, forward and
backward as the ceiling of ``ppo_throughput.py`` times them): ``memory_ms_real_starts`` with the
rollout's episode starts, ``memory_ms_no_starts`` with none (the ceiling's condition), both
milliseconds per minibatch, best of three passes.

Algorithms: ``MemoryPPO-LSTM`` and ``MemoryPPO-GRU`` as ``ppo_throughput.py`` builds them (hidden
256), ``MemoryPPO-GTrXL`` and ``MemoryPPO-LSTM-128`` as ``gtrxl_training.py`` builds them. The first
rollout and its training are a warm-up, not timed.

Run (from the repository root)::

    python benchmarks/training_profile.py            # 2 repetitions of 4096 steps, ~5 min
    python benchmarks/training_profile.py --quick    # 1 repetition of 1024 steps
    python benchmarks/regenerate.py --tables training_profile
"""

from __future__ import annotations

import functools
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch as th
from common import run_alternating, timing_budget, timing_parser

TABLE = "training_profile"
#: CPU seconds of the calling thread: torch runs on this one thread (``torch.set_num_threads(1)``)
#: and so do the envs of a ``DummyVecEnv``, so this clock counts the work of a phase and not the
#: time other processes held the core, which wall-clock time on a shared machine would add.
_clock = time.thread_time
DEFAULT_ENVS = ("CartPole-v1", "sb3_memory/CueRecall-v0")
ALGOS = ("MemoryPPO-LSTM", "MemoryPPO-GRU", "MemoryPPO-LSTM-128", "MemoryPPO-GTrXL")
#: Phases of ``learn`` the table reports, in order; ``learn`` is the whole.
PHASES = (
    "learn",
    "rollout",
    "rollout_policy",
    "env_step",
    "train",
    "forward",
    "memory_forward",
    "loss",
    "backward",
    "clip",
    "optimizer",
)


def _make_model(algo: str, env_id: str, seed: int) -> Any:
    """The model of ``algo`` as the speed table it belongs to builds it."""
    if algo in ("MemoryPPO-LSTM", "MemoryPPO-GRU"):
        import ppo_throughput

        return ppo_throughput._make_model(algo, env_id, ppo_throughput.Setting(), seed)
    import gtrxl_training

    return gtrxl_training._make_model({"MemoryPPO-LSTM-128": "MemoryPPO-LSTM"}.get(algo, algo), env_id, seed)


class _PhaseTimer:
    """Accumulates the seconds spent inside wrapped callables, by phase name."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.active = False

    def wrap(self, phase: str, function: Callable[..., Any], when: Callable[[], bool] = lambda: True) -> Callable[..., Any]:
        """``function`` timed under ``phase`` while the timer is active and ``when()`` holds."""

        @functools.wraps(function)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if not (self.active and when()):
                return function(*args, **kwargs)
            start = _clock()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds[phase] += _clock() - start

        return timed


def _instrument(model: Any, timer: _PhaseTimer) -> None:
    """Put timers on the model's phases (instance attributes, so nothing outside this model changes
    except the two torch functions every caller shares, which only time while ``timer.active``)."""
    policy = model.policy
    model.collect_rollouts = timer.wrap("rollout", model.collect_rollouts)
    model.train = timer.wrap("train", model.train)
    model.evaluate_samples = timer.wrap("forward", model.evaluate_samples)
    policy.forward = timer.wrap("rollout_policy", policy.forward)
    model.env.step = timer.wrap("env_step", model.env.step)
    for memory in {policy.memory_actor, policy.memory_critic} - {None}:
        memory.forward = timer.wrap("memory_forward", memory.forward, when=th.is_grad_enabled)
    policy.optimizer.step = timer.wrap("optimizer", policy.optimizer.step)


def _memories_alone_ms(model: Any, zero_starts: bool) -> float:
    """Milliseconds per minibatch of the actor and critic memories' forward and backward on the last rollout."""
    policy = model.policy
    batches = list(model.rollout_buffer.get(model.batch_size))
    seq_len = model.seq_len
    best = float("inf")
    for _ in range(3):
        start = _clock()
        for samples in batches:
            features = policy.extract_features(samples.observations, policy.features_extractor).detach()
            x = features.reshape(seq_len, -1, features.shape[-1])  # samples are time-major: [T * B]
            starts = samples.episode_starts.reshape(seq_len, -1).float()
            if zero_starts:
                starts = th.zeros_like(starts)
            for parameter in policy.parameters():
                parameter.grad = None
            pairs = [(policy.memory_actor, samples.memory_states.pi), (policy.memory_critic, samples.memory_states.vf)]
            outputs = [memory(x, state, starts, return_state=False)[0] for memory, state in pairs if memory is not None]
            th.stack([output.sum() for output in outputs]).sum().backward()
        best = min(best, _clock() - start)
    return 1000 * best / len(batches)


def measure(algo: str, env_id: str, timesteps: int, seed: int) -> dict[str, Any]:
    """Seconds of every phase of ``model.learn(timesteps)`` after a one-rollout warm-up (a :data:`common.Measure`)."""
    model = _make_model(algo, env_id, seed)
    rollout_size = model.n_steps * model.n_envs
    model.learn(total_timesteps=rollout_size)  # warm-up: first calls allocate and pick kernels
    timer = _PhaseTimer()
    _instrument(model, timer)
    backward, clip = th.Tensor.backward, th.nn.utils.clip_grad_norm_
    th.Tensor.backward = timer.wrap("backward", backward)  # type: ignore[method-assign]
    th.nn.utils.clip_grad_norm_ = timer.wrap("clip", clip)
    timer.active = True
    start = _clock()
    try:
        model.learn(total_timesteps=timesteps, reset_num_timesteps=False)
    finally:
        timer.active = False
        th.Tensor.backward, th.nn.utils.clip_grad_norm_ = backward, clip  # type: ignore[method-assign]
    timer.seconds["learn"] = _clock() - start
    batches_per_epoch = rollout_size // model.batch_size
    minibatches = (model._n_updates - model.n_epochs) * batches_per_epoch  # _n_updates counts epochs; less the warm-up's
    # evaluate_samples runs inside minibatch_loss; the loss terms are the rest of it, timed apart.
    timer.seconds["loss"] = _loss_seconds(model) * minibatches
    metrics: dict[str, Any] = {f"{phase}_seconds": timer.seconds[phase] for phase in PHASES}
    metrics["seconds"] = timer.seconds["learn"]
    metrics["fps"] = timesteps / timer.seconds["learn"]
    metrics["minibatches"] = minibatches
    metrics["memory_ms_real_starts"] = _memories_alone_ms(model, zero_starts=False)
    metrics["memory_ms_no_starts"] = _memories_alone_ms(model, zero_starts=True)
    model.get_env().close()
    return metrics


def _loss_seconds(model: Any) -> float:
    """Seconds per minibatch of the PPO terms (``ppo_loss``, ``minibatch_loss`` less ``evaluate_samples``),
    timed on the last rollout's minibatches."""
    from sb3_memory.ppo import loss as loss_module

    batches = list(model.rollout_buffer.get(model.batch_size))
    outputs = [model.evaluate_samples(samples) for samples in batches]
    start = _clock()
    for samples, (values, log_prob, entropy) in zip(batches, outputs, strict=True):
        loss_module.ppo_loss(
            log_prob=log_prob,
            old_log_prob=samples.old_log_prob,
            values=values,
            old_values=samples.old_values,
            entropy=entropy,
            advantages=samples.advantages,
            returns=samples.returns,
            real=samples.mask > 0,
            clip_range=0.2,
            clip_range_vf=None,
            ent_coef=model.ent_coef,
            vf_coef=model.vf_coef,
            normalize_advantage=model.normalize_advantage,
        )
    return (_clock() - start) / len(batches)


def main(argv: list[str] | None = None) -> Path:
    """Run the profile and write its raw records."""
    parser = timing_parser(__doc__ or "", table=TABLE, algos=ALGOS, timesteps=4096, quick=(1, 1024), envs=DEFAULT_ENVS, reps=2)
    args = parser.parse_args(argv)
    reps, timesteps = timing_budget(args)
    return run_alternating(
        measure,
        table=TABLE,
        algos=args.algos,
        envs=args.envs,
        reps=reps,
        timesteps=timesteps,
        out=args.out,
        config=lambda algo: {"algo": algo},
        seed=args.seed,
    )


if __name__ == "__main__":
    main(sys.argv[1:])
