"""Actor-Learner Distillation on Ray: the processes of thesis §7.3 as Ray actors.

::

    ActorWorker x N_A --segments--> TrajectoryQueue --> LearnerRunnerWorker --batches--+--> LearnerWorker
         ^                                                   ^                            |
         |                                                   +--- learner params / K_L ---+
         |                                                                                v
         +------ actor params / K_A ------ ActorParameters <--gradients-- DistillWorker x N_D <-- ReplayWorker

The driver (:func:`learn_on_ray`, in the process that called ``learn``) moves object references
between them and keeps every process busy: an actor that returns a segment gets the next
``collect`` at once unless ``max_queue`` segments wait for the learner (IMPALA's back-pressure); the
learner takes what the queue holds as soon as it is free; the distill workers get work while their
agent steps are below ``dprl_ratio`` x the learner's (all the time with ``dprl_ratio=None``). Data
travel through Ray's object store: a batch goes to the learner and to the replay as one object.

Fault tolerance: actor workers and distill workers are created with ``max_restarts=-1`` and
``max_task_retries=-1``: a killed one is started again (its envs reset, its parameters taken from
the next call) and the call in flight is retried, so the run goes on. The learner, its runner, the
replay and the parameter owner hold the run's state and are not restarted.

``ray.init()`` is called only if Ray is not running: with ``ray_address=None`` it starts Ray on
this machine, with an address it joins that cluster.
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

try:
    import ray
except ImportError as error:  # pragma: no cover - the ray extra is missing
    raise ImportError("backend='ray' needs Ray: pip install 'sb3-memory[ray]'") from error

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory.distill.processes import (
    ActorProcess,
    ChunkedBatch,
    Distiller,
    DistillSettings,
    Learner,
    LearnerRunner,
    LearnerSettings,
    Replay,
    Segment,
    concatenate,
    cpu_parameters,
    load_parameters,
)

if TYPE_CHECKING:
    from sb3_memory.distill.ald import ActorLearnerDistillation

#: Optimizer steps per call to a distill worker (fewer calls, and the driver stays responsive).
DISTILL_STEPS_PER_CALL = 4


class _Stoppable:
    """A Ray actor that can be asked to leave (an intended exit: no restart, no abort in its logs)."""

    def stop(self) -> None:
        ray.actor.exit_actor()


def _build_policy(spec: dict[str, Any], device: str = "cpu") -> Any:
    """A policy from ``(class, spaces, kwargs, learning rate)``, with the given parameters loaded."""
    th.set_num_threads(1)  # one thread per Ray worker: the workers share the machine's cores
    policy = spec["class"](spec["observation_space"], spec["action_space"], lambda _: spec["learning_rate"], **spec["kwargs"])
    policy = policy.to(device)
    load_parameters(policy, spec["parameters"])
    return policy


@ray.remote(max_restarts=-1, max_task_retries=-1)
class ActorWorker(_Stoppable):
    """An actor process: its own envs and copy of the actor policy."""

    def __init__(
        self,
        spec: dict[str, Any],
        env_source: Any,
        env_kwargs: dict[str, Any],
        n_envs: int,
        seed: int | None,
        stream: int,
        gamma: float,
    ) -> None:
        env_seed = None if seed is None else seed + 1_000 * stream
        env = make_vec_env(env_source, n_envs=n_envs, seed=env_seed, env_kwargs=env_kwargs)
        self.process = ActorProcess(_build_policy(spec), env, stream, gamma)
        self.version = -1

    def pid(self) -> int:
        return os.getpid()

    def collect(self, published: tuple[dict[str, th.Tensor], int], n_steps: int, seq_len: int) -> tuple[Segment, dict[str, Any]]:
        """A segment, acted with the published actor parameters, and its summary for the driver."""
        parameters, version = published
        if version != self.version:
            self.process.set_parameters(parameters)
            self.version = version
        segment = self.process.collect(n_steps, seq_len)
        assert segment is not None
        return segment, {"episodes": segment.episodes, "seconds": segment.seconds, "n_steps": segment.n_steps}


@ray.remote
class TrajectoryQueue(_Stoppable):
    """Receives the actors' segments and hands them out in batches (first in, first out)."""

    def __init__(self) -> None:
        self.segments: list[Segment] = []

    def put(self, segment: Segment) -> int:
        self.segments.append(segment)
        return len(self.segments)

    def get(self, at_most: int) -> list[Segment]:
        batch, self.segments = self.segments[:at_most], self.segments[at_most:]
        return batch


@ray.remote
class LearnerRunnerWorker(_Stoppable):
    """The Learner Runner: the learner's target copy in inference over the queue's segments."""

    def __init__(self, spec: dict[str, Any], seq_len: int, device: str) -> None:
        self.runner = LearnerRunner(_build_policy(spec, device), seq_len)

    def set_parameters(self, parameters: dict[str, th.Tensor]) -> None:
        self.runner.set_parameters(parameters)

    def run(self, segments: list[Segment]) -> ChunkedBatch:
        return concatenate([self.runner.run(segment) for segment in segments])


@ray.remote
class LearnerWorker(_Stoppable):
    """The Learner: RL updates of the learner model; hands its parameters to the runner."""

    def __init__(self, spec: dict[str, Any], settings: LearnerSettings, device: str) -> None:
        self.learner = Learner(_build_policy(spec, device), settings)

    def update(self, batch: ChunkedBatch) -> dict[str, float]:
        start = time.perf_counter()
        stats = self.learner.update(batch)
        return {
            **stats,
            "seconds": time.perf_counter() - start,
            "agent_steps": self.learner.agent_steps,
            "n_updates": self.learner.n_updates,
        }

    def parameters(self) -> dict[str, th.Tensor]:
        return cpu_parameters(self.learner.learner)

    def state(self) -> dict[str, Any]:
        return {"parameters": cpu_parameters(self.learner.learner), "optimizer": self.learner.learner.optimizer.state_dict()}


@ray.remote
class ReplayWorker(_Stoppable):
    """The Replay: a FIFO of batches, sampled uniformly by the distill workers."""

    def __init__(self, capacity: int, seed: int | None) -> None:
        self.replay = Replay(capacity, seed)

    def add(self, batch: ChunkedBatch) -> int:
        self.replay.add(batch)
        return self.replay.n_steps

    def sample(self, n_chunks: int) -> ChunkedBatch:
        return self.replay.sample(n_chunks)


@ray.remote
class ActorParameters(_Stoppable):
    """The actor model's parameters and optimizer, which every distill worker's gradients update.

    The actors read the parameters :meth:`published` every ``K_A`` updates (the thesis's target
    network for the actors).
    """

    def __init__(self, spec: dict[str, Any], settings: DistillSettings, publish_every: int) -> None:
        self.distiller = Distiller(_build_policy(spec), settings)
        self.publish_every = publish_every
        self._published = (cpu_parameters(self.distiller.actor), 0)

    def latest(self) -> dict[str, th.Tensor]:
        return cpu_parameters(self.distiller.actor)

    def published(self) -> tuple[dict[str, th.Tensor], int]:
        return self._published

    def apply(self, gradients: list[th.Tensor | None], n_steps: int) -> int:
        self.distiller.apply(gradients, n_steps)
        if self.distiller.n_updates % self.publish_every == 0:
            self._published = (cpu_parameters(self.distiller.actor), self.distiller.n_updates)
        return self.distiller.agent_steps

    def state(self) -> dict[str, Any]:
        actor = self.distiller.actor
        return {
            "parameters": cpu_parameters(actor),
            "optimizer": actor.optimizer.state_dict(),
            "agent_steps": self.distiller.agent_steps,
        }


@ray.remote(max_restarts=-1, max_task_retries=-1)
class DistillWorker(_Stoppable):
    """A Distill process: gradients of eq. 7.3 on replayed chunks, from a copy of the actor."""

    def __init__(self, spec: dict[str, Any], settings: DistillSettings, replay: Any, store: Any, n_chunks: int) -> None:
        self.distiller = Distiller(_build_policy(spec), settings)
        self.replay, self.store, self.n_chunks = replay, store, n_chunks

    def pid(self) -> int:
        return os.getpid()

    def step(self, n_steps: int) -> dict[str, float]:
        """``n_steps`` optimizer steps: load the latest parameters, sample, send the gradients."""
        stats: list[dict[str, float]] = []
        for _ in range(n_steps):
            load_parameters(self.distiller.actor, ray.get(self.store.latest.remote()))
            batch = ray.get(self.replay.sample.remote(self.n_chunks))
            gradients, step_stats = self.distiller.gradients(batch)
            ray.get(self.store.apply.remote(gradients, batch.n_steps))
            stats.append(step_stats)
        return {key: float(np.mean([s[key] for s in stats])) for key in stats[0]}


def ensure_ray(address: str | None, init_kwargs: dict[str, Any]) -> None:
    """Start (``address=None``) or join Ray unless it runs already in this process."""
    if not ray.is_initialized():
        ray.init(address=address, **{"include_dashboard": False, **init_kwargs})


def _spec(model: ActorLearnerDistillation, role: str) -> dict[str, Any]:
    policy = model.policy if role == "actor" else model.learner
    kwargs = model.policy_kwargs if role == "actor" else model.learner_policy_kwargs
    learning_rate = model.distill_learning_rate if role == "actor" else model.lr_schedule(1.0)
    return {
        "class": type(policy),
        "observation_space": model.observation_space,
        "action_space": model.action_space,
        "kwargs": kwargs,
        "learning_rate": learning_rate,
        "parameters": cpu_parameters(policy),
    }


class RayProcesses:
    """Handles of one run's Ray actors (``model.ray_processes`` after ``learn``: tests kill some)."""

    def __init__(self, model: ActorLearnerDistillation) -> None:
        if model.env_source is None:
            raise ValueError("backend='ray' builds the envs inside its actors: the model needs an env id or an env factory")
        learner_device = str(model.device)
        gpu = {"num_gpus": 0.5} if model.device.type == "cuda" else {}
        actor_spec, learner_spec = _spec(model, "actor"), _spec(model, "learner")
        n_chunks = max(1, model.distill_settings.batch_size // model.seq_len)
        self.queue = TrajectoryQueue.remote()  # type: ignore[attr-defined]
        self.runner = LearnerRunnerWorker.options(**gpu).remote(learner_spec, model.seq_len, learner_device)  # type: ignore[attr-defined]
        self.learner = LearnerWorker.options(**gpu).remote(learner_spec, model.learner_settings, learner_device)  # type: ignore[attr-defined]
        self.replay = ReplayWorker.remote(model.replay_size, model.seed)  # type: ignore[attr-defined]
        self.store = ActorParameters.remote(actor_spec, model.distill_settings, model.actor_target_update)  # type: ignore[attr-defined]
        self.actors = [
            ActorWorker.remote(actor_spec, model.env_source, model.env_kwargs, model.n_envs, model.seed, stream, model.gamma)  # type: ignore[attr-defined]
            for stream in range(model.n_actors)
        ]
        self.distillers = [
            DistillWorker.remote(actor_spec, model.distill_settings, self.replay, self.store, n_chunks)  # type: ignore[attr-defined]
            for _ in range(model.n_distill_workers)
        ]

    def shutdown(self) -> None:
        """Ask every process to leave; the handles stay (a later call on them fails)."""
        for handle in [self.queue, self.runner, self.learner, self.replay, self.store, *self.actors, *self.distillers]:
            handle.stop.remote()


def learn_on_ray(model: ActorLearnerDistillation, total_timesteps: int, callback: BaseCallback, log_interval: int) -> None:
    """Train ``model`` with its processes as Ray actors until the actors have taken ``total_timesteps`` steps."""
    ensure_ray(model.ray_address, model.ray_init_kwargs)
    processes = model.ray_processes = RayProcesses(model)
    n_steps, seq_len = model.n_steps, model.seq_len
    collecting: dict[Any, tuple[int, Any]] = {}  # summary ref -> (actor index, segment ref)
    parked: list[int] = []
    distilling: dict[Any, int] = {}
    learning: Any = None
    queued = 0
    learner_steps, learner_seconds, batches, distill_steps_sent, pushed_update = 0, 0.0, 0, 0, 0
    first_add: Any = None
    acted = {"steps": 0, "seconds": 0.0}
    stats: dict[str, float] = {}
    wall = time.perf_counter()

    def collect(index: int) -> None:
        segment, summary = (
            processes.actors[index].collect.options(num_returns=2).remote(processes.store.published.remote(), n_steps, seq_len)
        )
        collecting[summary] = (index, segment)

    for index in range(len(processes.actors)):
        collect(index)
    running = True
    while running and model.num_timesteps < total_timesteps:
        pending = [*collecting, *distilling, *([learning] if learning is not None else [])]
        ready, _ = ray.wait(pending, num_returns=1)
        done = ready[0]
        if done in collecting:
            index, segment = collecting.pop(done)
            summary = ray.get(done)
            processes.queue.put.remote(segment)
            queued += 1
            model.num_timesteps += summary["n_steps"]
            acted["steps"] += summary["n_steps"]
            acted["seconds"] += summary["seconds"]
            model._record_episodes(summary["episodes"])
            callback.update_locals({"summary": summary})
            running = callback.on_step()
            if queued < model.max_queue:
                collect(index)
            else:
                parked.append(index)
        elif done in distilling:
            distilling.pop(done)
            stats.update(ray.get(done))
        else:
            result = ray.get(done)
            learning = None
            learner_steps, learner_seconds, batches = (
                int(result.pop("agent_steps")),
                learner_seconds + result.pop("seconds"),
                batches + 1,
            )
            n_updates = int(result.pop("n_updates"))
            stats.update(result)
            if n_updates - pushed_update >= model.learner_target_update:
                # K_L: the runner's target copy takes the learner's parameters at the first batch end after K_L updates.
                processes.runner.set_parameters.remote(processes.learner.parameters.remote())
                pushed_update = n_updates
            distill_steps = _sync(model, processes)
            model._update_current_progress_remaining(model.num_timesteps, total_timesteps)
            model.timings = {
                "actor_steps_per_second": acted["steps"] / max(acted["seconds"], 1e-9),
                "learner_idle_fraction": 1.0 - learner_seconds / max(time.perf_counter() - wall, 1e-9),
                "dprl_ratio": distill_steps / max(learner_steps, 1),
            }
            if log_interval and batches % log_interval == 0:
                model._log(stats)
        if learning is None and queued > 0:
            batch = processes.runner.run.remote(processes.queue.get.remote(len(processes.actors)))
            queued = max(0, queued - len(processes.actors))
            learning = processes.learner.update.remote(batch)
            added = processes.replay.add.remote(batch)
            first_add = added if batches == 0 else None
            while parked and queued < model.max_queue:
                collect(parked.pop(0))
        if batches > 0:
            if first_add is not None:
                ray.get(first_add)  # the replay holds a batch before the first distill step samples it
                first_add = None
            # Distill work in calls of a few steps, while the distill steps lag the ratio's target.
            per_call = DISTILL_STEPS_PER_CALL * max(1, model.distill_settings.batch_size // seq_len) * seq_len
            for index, worker in enumerate(processes.distillers):
                target = None if model.dprl_ratio is None else model.dprl_ratio * learner_steps
                if index in distilling.values() or (target is not None and distill_steps_sent >= target):
                    continue
                distilling[worker.step.remote(DISTILL_STEPS_PER_CALL)] = index
                distill_steps_sent += per_call
    # Let the work in flight finish, so that the models saved next are the run's last.
    ray.get([*distilling, *([learning] if learning is not None else [])])
    distill_steps = _sync(model, processes)
    model.timings["dprl_ratio"] = distill_steps / max(learner_steps, 1)
    model.timings["learner_idle_fraction"] = 1.0 - learner_seconds / max(time.perf_counter() - wall, 1e-9)
    processes.shutdown()


def _sync(model: ActorLearnerDistillation, processes: RayProcesses) -> int:
    """Copy both models (and their optimizers) from the Ray actors into ``model`` (for save / predict).

    :return: the distill agent steps so far.
    """
    learner_state, actor_state = ray.get([processes.learner.state.remote(), processes.store.state.remote()])
    for policy, state in ((model.learner, learner_state), (model.policy, actor_state)):
        load_parameters(policy, {k: v.to(model.device) for k, v in state["parameters"].items()})
        policy.optimizer.load_state_dict(state["optimizer"])
    return int(actor_state["agent_steps"])
