"""Actor-Learner Distillation (thesis ch. 7): a large learner trained by RL, a small actor that acts.

The actor model ``M_A = (pi_A, V_A)`` (default an LSTM policy) is the only model run in the
environment; the learner model ``M_L = (pi_L, V_L)`` (default a GTrXL policy) is trained by RL on
the actor's data (:mod:`sb3_memory.distill.losses`: importance-clipped PPO with V-trace targets)
and regularised toward the actor; the actor is distilled toward the learner from a replay buffer
(eq. 7.1 - 7.3). Both are MemoryPPO policies, so any memory can be either.

``backend="local"`` runs the processes of §7.3 in turn in this process (:meth:`_learn_local`),
``backend="ray"`` runs each as a Ray actor (:mod:`sb3_memory.distill.ray_ald`). ``predict``,
``save`` and ``load`` are SB3's, with the actor as ``policy``; the saved file holds both models.
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar, cast

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import safe_mean

from sb3_memory.distill.losses import check_action_space
from sb3_memory.distill.processes import (
    ActorProcess,
    Distiller,
    DistillSettings,
    Learner,
    LearnerRunner,
    LearnerSettings,
    Replay,
    cpu_parameters,
)
from sb3_memory.policies import POLICY_ALIASES, MemoryActorCriticPolicy

SelfALD = TypeVar("SelfALD", bound="ActorLearnerDistillation")
BACKENDS = ("local", "ray")


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


class ActorLearnerDistillation(BaseAlgorithm):
    """Actor-Learner Distillation (thesis ch. 7) with SB3's interface; ``policy`` is the actor.

    :param policy: the actor model: a MemoryPPO policy name (``"MlpLstmPolicy"``) or class.
    :param env: an env id or a callable making one gymnasium env (both needed for ``backend="ray"``),
        or, for ``backend="local"``, a VecEnv.
    :param learner_policy: the learner model, a MemoryPPO policy name or class (``"MlpGTrXLPolicy"``).
    :param policy_kwargs: options of the actor policy.
    :param learner_policy_kwargs: options of the learner policy.
    :param n_envs: envs per actor process, when ``env`` is an id or a callable.
    :param env_kwargs: ``gym.make`` options of an env id.
    :param n_steps: ``T_U``, steps per env in one trajectory of an actor; a multiple of ``seq_len``.
    :param seq_len: chunk length of the memories in training (truncated BPTT and V-trace).
    :param learning_rate: the learner's learning rate.
    :param distill_learning_rate: the actor's learning rate.
    :param n_epochs: the learner's passes over each batch.
    :param batch_size: transitions per learner minibatch (whole chunks).
    :param distill_batch_size: transitions per distill minibatch (whole chunks) drawn from the replay.
    :param dprl_ratio: distill agent steps per learner agent step (thesis §7.3.1, the DpRL ratio):
        after every batch the distill workers train until ``dprl_ratio`` times the learner's agent
        steps so far; None with ``backend="ray"`` lets them run freely.
    :param n_distill_workers: distill workers (HOGWILD!, §7.3.1): threads on one machine, Ray
        actors on Ray; each computes gradients on a copy of the actor loaded when it starts, and
        its gradients are applied as they arrive.
    :param replay_size: env steps kept in the replay buffer.
    :param gamma: discount.
    :param vtrace_lambda: the ``lambda`` of V-trace's traces (MemoryPPO's ``gae_lambda``).
    :param clip_range: PPO clip of the learner's ratio to the Learner Runner's policy.
    :param ent_coef: the learner's entropy bonus.
    :param vf_coef: the learner's value-loss coefficient.
    :param max_grad_norm: gradient-norm clip of both models.
    :param policy_distill_coef: ``alpha_pi`` of eq. 7.3.
    :param value_distill_coef: ``alpha_V`` of eq. 7.3 (0 disables value distillation; the thesis
        sweeps 0, 0.1 and 1).
    :param learner_distill_coef: weight of eq. 7.1 regularising the learner toward the actor.
    :param learner_target_update: ``K_L``: the Learner Runner takes the learner's parameters every
        ``K_L`` learner optimizer steps.
    :param actor_target_update: ``K_A``: the actors take the distilled parameters every ``K_A``
        distill optimizer steps.
    :param backend: ``"local"`` (one process) or ``"ray"``.
    :param ray_address: the Ray cluster to join; None starts Ray on this machine if it is not running.
    :param n_actors: actor processes (``N_A``) with ``backend="ray"``.
    :param ray_init_kwargs: further options of ``ray.init`` (``num_cpus``, ...).
    :param max_queue: trajectories waiting for the learner before the actors pause (Ray).
    :param stats_window_size: episodes averaged in the logs.
    :param tensorboard_log: tensorboard folder.
    :param verbose: 0 silent, 1 info.
    :param seed: seed of envs, models and sampling.
    :param device: torch device of the learner (the actor acts on the CPU in Ray actors).
    :param _init_setup_model: build the models now.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = POLICY_ALIASES  # type: ignore[assignment]
    policy: MemoryActorCriticPolicy
    learner: MemoryActorCriticPolicy

    def __init__(
        self,
        policy: str | type[MemoryActorCriticPolicy],
        env: GymEnv | str | Callable[[], gym.Env] | None,
        learner_policy: str | type[MemoryActorCriticPolicy] = "MlpGTrXLPolicy",
        policy_kwargs: dict[str, Any] | None = None,
        learner_policy_kwargs: dict[str, Any] | None = None,
        n_envs: int = 8,
        env_kwargs: dict[str, Any] | None = None,
        n_steps: int = 64,
        seq_len: int = 32,
        learning_rate: float = 3e-4,
        distill_learning_rate: float = 1e-3,
        n_epochs: int = 4,
        batch_size: int = 256,
        distill_batch_size: int = 256,
        dprl_ratio: float | None = 1.0,
        n_distill_workers: int = 1,
        replay_size: int = 20_000,
        gamma: float = 0.99,
        vtrace_lambda: float = 0.95,
        clip_range: float = 0.2,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        policy_distill_coef: float = 1.0,
        value_distill_coef: float = 0.1,
        learner_distill_coef: float = 0.1,
        learner_target_update: int = 1,
        actor_target_update: int = 1,
        backend: str = "local",
        ray_address: str | None = None,
        n_actors: int = 2,
        ray_init_kwargs: dict[str, Any] | None = None,
        max_queue: int = 4,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        for name, value in [
            ("n_envs", n_envs),
            ("n_steps", n_steps),
            ("seq_len", seq_len),
            ("n_epochs", n_epochs),
            ("batch_size", batch_size),
            ("distill_batch_size", distill_batch_size),
            ("n_distill_workers", n_distill_workers),
            ("replay_size", replay_size),
            ("learner_target_update", learner_target_update),
            ("actor_target_update", actor_target_update),
            ("n_actors", n_actors),
            ("max_queue", max_queue),
        ]:
            _positive_int(name, value)
        if n_steps % seq_len:
            raise ValueError(
                f"n_steps={n_steps} must be a multiple of seq_len={seq_len} (trajectories are cut into whole chunks)"
            )
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if dprl_ratio is None and backend == "local":
            raise ValueError("dprl_ratio=None (free-running distill workers) needs backend='ray'; give a number")
        if dprl_ratio is not None and not dprl_ratio > 0:
            raise ValueError(f"dprl_ratio must be positive (or None on Ray), got {dprl_ratio!r}")
        self.env_source = env if isinstance(env, str) or (callable(env) and not isinstance(env, gym.Env)) else None
        if backend == "ray" and self.env_source is None and env is not None:
            raise ValueError("backend='ray' builds the envs inside its actors: pass an env id or a callable that makes one env")
        self.env_kwargs = dict(env_kwargs or {})
        self.n_envs = n_envs
        if self.env_source is not None:
            env = make_vec_env(self.env_source, n_envs=n_envs, seed=seed, env_kwargs=self.env_kwargs)
        super().__init__(
            policy,  # type: ignore[arg-type]
            cast(Any, env),
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
        )
        self.learner_policy = learner_policy
        self.learner_policy_kwargs = dict(learner_policy_kwargs or {})
        self.n_steps, self.seq_len = n_steps, seq_len
        self.distill_learning_rate = distill_learning_rate
        self.dprl_ratio, self.n_distill_workers, self.replay_size = dprl_ratio, n_distill_workers, replay_size
        self.learner_settings = LearnerSettings(
            n_epochs=n_epochs,
            batch_size=batch_size,
            gamma=gamma,
            vtrace_lambda=vtrace_lambda,
            clip_range=clip_range,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            distill_coef=learner_distill_coef,
            max_grad_norm=max_grad_norm,
        )
        self.distill_settings = DistillSettings(
            policy_coef=policy_distill_coef,
            value_coef=value_distill_coef,
            batch_size=distill_batch_size,
            max_grad_norm=max_grad_norm,
        )
        self.gamma = gamma
        self.learner_target_update, self.actor_target_update = learner_target_update, actor_target_update
        self.backend, self.ray_address, self.n_actors = backend, ray_address, n_actors
        self.ray_init_kwargs, self.max_queue = dict(ray_init_kwargs or {}), max_queue
        #: Per learn(): time the learner waited for data and the actors' env steps per second.
        self.timings: dict[str, float] = {}
        self._actor_process: ActorProcess | None = None
        #: The Ray actors of the last ``learn`` with ``backend="ray"`` (:class:`~sb3_memory.distill.ray_ald.RayProcesses`).
        self.ray_processes: Any = None
        if _init_setup_model:
            self._setup_model()

    def _policy_class(self, policy: str | type[MemoryActorCriticPolicy], role: str) -> type[MemoryActorCriticPolicy]:
        if isinstance(policy, str):
            if policy not in POLICY_ALIASES:
                raise ValueError(f"{role} {policy!r} unknown: the memory policies are {sorted(POLICY_ALIASES)}")
            policy = POLICY_ALIASES[policy]
        if not (isinstance(policy, type) and issubclass(policy, MemoryActorCriticPolicy)):
            raise ValueError(f"{role} must be a memory policy (a MemoryActorCriticPolicy subclass), got {policy!r}")
        return policy

    def _setup_model(self) -> None:
        assert self.observation_space is not None and self.action_space is not None
        check_action_space(self.action_space)
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        actor_class = self._policy_class(cast(Any, self.policy_class), "policy")
        learner_class = self._policy_class(self.learner_policy, "learner_policy")
        distill_lr = self.distill_learning_rate
        self.policy = actor_class(self.observation_space, self.action_space, lambda _: distill_lr, **self.policy_kwargs)
        self.policy = self.policy.to(self.device)
        self.learner = learner_class(self.observation_space, self.action_space, self.lr_schedule, **self.learner_policy_kwargs)
        self.learner = self.learner.to(self.device)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "learner", "policy.optimizer", "learner.optimizer"], []

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "learner", "_actor_process", "ray_processes"]

    # --- training -------------------------------------------------------------------------------

    def learn(
        self: SelfALD,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "ALD",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfALD:
        """Train for ``total_timesteps`` env steps of the actors.

        :param total_timesteps: env steps.
        :param callback: SB3 callback(s): called at every env step on one machine, once per
            trajectory (``n_envs x n_steps`` steps) arriving from a Ray actor.
        :param log_interval: log every n learner batches.
        :param tb_log_name: tensorboard run name.
        :param reset_num_timesteps: restart the step counter.
        :param progress_bar: show a progress bar.
        """
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        callback.on_training_start(locals(), globals())
        if self.backend == "ray":
            from sb3_memory.distill.ray_ald import learn_on_ray

            learn_on_ray(self, total_timesteps, callback, log_interval)
        else:
            self._learn_local(total_timesteps, callback, log_interval)
        callback.on_training_end()
        return self

    def _record_episodes(self, episodes: list[dict[str, float]]) -> None:
        for episode in episodes:
            self.ep_info_buffer.append(episode)  # type: ignore[union-attr]
            if "success" in episode:
                self.ep_success_buffer.append(episode["success"])  # type: ignore[union-attr]

    def _log(self, stats: dict[str, float]) -> None:
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([e["r"] for e in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([e["l"] for e in self.ep_info_buffer]))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", safe_mean(list(self.ep_success_buffer)))
        for key, value in {**stats, **self.timings}.items():
            self.logger.record(f"train/{key}", value)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    def _learn_local(self, total_timesteps: int, callback: BaseCallback, log_interval: int) -> None:
        """The processes of §7.3 one after the other: act, run the learner, learn, replay, distil."""
        assert self.env is not None
        if self._actor_process is None or self._actor_process.env is not self.env:
            self._actor_process = ActorProcess(copy.deepcopy(self.policy), self.env, stream=0, gamma=self.gamma)
        actor = self._actor_process
        runner = LearnerRunner(copy.deepcopy(self.learner), self.seq_len)
        learner = Learner(self.learner, self.learner_settings)
        replay = Replay(self.replay_size, seed=self.seed)
        distiller = Distiller(self.policy, self.distill_settings)
        acting = {"steps": 0, "seconds": 0.0, "learner_seconds": 0.0}
        wall = time.perf_counter()

        def on_learner_step() -> None:
            if learner.n_updates % self.learner_target_update == 0:
                runner.set_parameters(cpu_parameters(self.learner))

        def on_env_step(dones: np.ndarray, infos: list[dict[str, Any]]) -> bool:
            self.num_timesteps += self.env.num_envs  # type: ignore[union-attr]
            callback.update_locals({"dones": dones, "infos": infos})
            return callback.on_step()

        iteration = 0
        while self.num_timesteps < total_timesteps:
            segment = actor.collect(self.n_steps, self.seq_len, on_env_step)
            if segment is None:
                break
            acting["steps"] += segment.n_steps
            acting["seconds"] += segment.seconds
            self._record_episodes(segment.episodes)
            batch = runner.run(segment)
            replay.add(batch)
            started = time.perf_counter()
            stats = learner.update(batch, on_learner_step)
            acting["learner_seconds"] += time.perf_counter() - started
            assert self.dprl_ratio is not None
            stats.update(self._distill_local(distiller, replay, learner.agent_steps * self.dprl_ratio, actor))
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            iteration += 1
            self.timings = {
                "actor_steps_per_second": acting["steps"] / max(acting["seconds"], 1e-9),
                # One process: the learner waits while the actor acts and the distiller distils.
                "learner_idle_fraction": 1.0 - acting["learner_seconds"] / max(time.perf_counter() - wall, 1e-9),
                "dprl_ratio": distiller.agent_steps / max(learner.agent_steps, 1),
            }
            if log_interval and iteration % log_interval == 0:
                self._log(stats)
        actor.set_parameters(cpu_parameters(self.policy))

    def _distill_local(self, distiller: Distiller, replay: Replay, target_steps: float, actor: ActorProcess) -> dict[str, float]:
        """Distill steps until the distiller's agent steps reach ``target_steps``; HOGWILD! threads if asked."""
        chunks = max(1, self.distill_settings.batch_size // self.seq_len)
        lock = threading.Lock()
        stats: list[dict[str, float]] = []

        def after_step() -> None:
            if distiller.n_updates % self.actor_target_update == 0:
                actor.set_parameters(cpu_parameters(self.policy))

        def work(worker: Distiller) -> None:
            while True:
                with lock:
                    if distiller.agent_steps >= target_steps:
                        return
                    batch = replay.sample(chunks)
                    if worker is not distiller:  # a worker's copy takes the parameters as they are now
                        worker.actor.load_state_dict(self.policy.state_dict())
                gradients, step_stats = worker.gradients(batch)
                with lock:
                    distiller.apply(gradients, batch.n_steps)
                    stats.append(step_stats)
                    after_step()

        start = time.perf_counter()
        if self.n_distill_workers == 1:
            work(distiller)
        else:
            workers = [Distiller(copy.deepcopy(self.policy), self.distill_settings) for _ in range(self.n_distill_workers)]
            threads = [threading.Thread(target=work, args=(worker,)) for worker in workers]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join()
        means = {key: float(np.mean([s[key] for s in stats])) for key in stats[0]} if stats else {}
        return {**means, "distill_seconds": time.perf_counter() - start}
