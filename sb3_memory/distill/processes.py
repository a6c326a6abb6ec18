"""The processes of Actor-Learner Distillation (thesis §7.3), as plain objects.

One machine runs them one after the other (:class:`~sb3_memory.distill.ald.ActorLearnerDistillation`);
on Ray each is wrapped in a Ray actor (:mod:`sb3_memory.distill.ray_ald`). In the order of the data:

* :class:`ActorProcess` steps its envs with a copy of the actor policy ``pi_A`` for ``T_U = n_steps``
  steps and hands out a :class:`Segment`;
* :class:`LearnerRunner` runs the learner ``M_L`` (its target copy) over a segment in chunks, carrying
  the learner's memory across the segments of each stream, and adds its outputs: the learning
  targets of the distillation and the learner's start states (a :class:`ChunkedBatch`);
* :class:`Learner` trains ``M_L`` by RL on a batch (:func:`~sb3_memory.distill.losses.corrected_ppo_loss`);
* :class:`Replay` keeps the last batches (first in, first out) and samples chunks uniformly;
* :class:`Distiller` trains ``M_A`` on replayed chunks with eq. 7.3, as one process or as the
  parameter owner of several distill workers (:meth:`Distiller.gradients` / :meth:`Distiller.apply`).

Layout: a segment is time-major ``[T, N]`` (``N`` envs); a batch cuts it into chunks of ``L =
seq_len`` steps, ``[L, C]`` with ``C = (T / L) N`` and chunk ``k N + n`` the ``k``-th of env ``n``, as
MemoryPPO's buffer does, with the memory states of both models at every chunk start.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv
from torch.distributions import Categorical, Normal

from sb3_memory.distill.losses import (
    LearnerLoss,
    corrected_ppo_loss,
    distribution_parameters,
    kl_divergence,
    policy_distillation,
    torch_distribution,
    value_distillation,
    vtrace,
)
from sb3_memory.memory.base import cat_states, detach_state, index_state, map_state, parameters_changed
from sb3_memory.policies import MemoryActorCriticPolicy, MemoryStates


def policy_outputs(
    policy: MemoryActorCriticPolicy,
    obs: Any,
    states: MemoryStates,
    episode_starts: th.Tensor,
    return_state: bool = False,
    value_into_memory: bool = False,
) -> tuple[Distribution, th.Tensor, MemoryStates]:
    """Action distribution, values ``[T * B]`` and new states of a policy on time-major flat inputs.

    :param obs: ``[T * B, ...]`` (a dict of those for Dict spaces).
    :param states: the states at the chunk starts, batch ``B``.
    :param episode_starts: ``[T * B]``.
    :param value_into_memory: with a shared memory (``shared_lstm=True``) let the value's gradient
        into the memory, which MemoryPPO's policies cut: value distillation (eq. 7.2) is there to
        shape the actor's representation.
    """
    if value_into_memory and policy.shared_memory:
        features = cast(th.Tensor, policy.extract_features(obs))  # one extractor: shared_memory needs it
        memory_out, new_state = policy._run_memory(policy.memory_actor, features, states.pi, episode_starts, return_state, obs)
        latent_pi, latent_vf = policy.mlp_extractor(memory_out)
        distribution = policy._get_action_dist_from_latent(latent_pi)
        return distribution, policy.value_net(latent_vf).flatten(), MemoryStates(new_state, ())
    latent_pi, latent_vf, new_states = policy._latents(obs, states, episode_starts, return_state=return_state)
    return policy._get_action_dist_from_latent(latent_pi), policy.value_net(latent_vf).flatten(), new_states


def flat_actions(actions: th.Tensor, action_space: spaces.Space) -> th.Tensor:
    """Actions ``[T, B, ...]`` -> ``[T * B, ...]`` in the form the distribution's ``log_prob`` takes."""
    if isinstance(action_space, spaces.Discrete):
        return actions.reshape(-1).long()
    return actions.reshape(-1, *actions.shape[2:])


def load_parameters(target: th.nn.Module, parameters: dict[str, th.Tensor]) -> None:
    """Copy a state dict into ``target`` and drop what its memories cached from the old weights."""
    target.load_state_dict(parameters)
    parameters_changed(target)


def cpu_parameters(module: th.nn.Module) -> dict[str, th.Tensor]:
    """A copy of the state dict on the CPU (what travels between processes)."""
    return {key: value.detach().cpu().clone() for key, value in module.state_dict().items()}


@dataclasses.dataclass
class Segment:
    """``T`` steps of ``N`` envs collected by one actor process.

    :param stream: which actor's envs (the Learner Runner carries the learner's memory per stream).
    :param observations: ``[T + 1, N, ...]``: the last row is the observation after the last step.
    :param actions: ``[T, N, ...]``.
    :param rewards: ``[T, N]``, truncated episodes bootstrapped with the actor's value.
    :param episode_starts: ``[T + 1, N]``, 1 where the observation is the first of an episode.
    :param behaviour_log_prob: ``log mu(a_t|x_t)`` of the actor that acted, ``[T, N]``.
    :param behaviour_parameters: its distribution's parameters, ``[T, N, K]``.
    :param actor_states: the actor's ``MemoryStates`` at every ``seq_len``-th step, batch ``N`` each.
    :param episodes: one dict per episode that ended (``r``, ``l`` and the env's ``success``).
    :param seconds: the time the actor took to collect it.
    """

    stream: int
    observations: Any
    actions: th.Tensor
    rewards: th.Tensor
    episode_starts: th.Tensor
    behaviour_log_prob: th.Tensor
    behaviour_parameters: th.Tensor
    actor_states: list[MemoryStates]
    episodes: list[dict[str, float]]
    seconds: float

    @property
    def n_steps(self) -> int:
        return int(self.rewards.shape[0] * self.rewards.shape[1])


class ActorProcess:
    """Steps a VecEnv with the actor policy (thesis §7.3, "Actor").

    :param policy: the actor policy it acts with (a copy: :meth:`set_parameters` refreshes it).
    :param env: the envs.
    :param stream: its id in the segments.
    :param gamma: discount, for the bootstrap of truncated episodes.
    """

    def __init__(self, policy: MemoryActorCriticPolicy, env: VecEnv, stream: int, gamma: float) -> None:
        self.policy, self.env, self.stream, self.gamma = policy, env, stream, gamma
        self.policy.set_training_mode(False)
        self.last_obs = env.reset()
        self.last_starts = np.ones(env.num_envs, dtype=np.float32)
        self.states = policy.initial_states(env.num_envs)
        self.returns = np.zeros(env.num_envs)
        self.lengths = np.zeros(env.num_envs, dtype=int)

    def set_parameters(self, parameters: dict[str, th.Tensor]) -> None:
        load_parameters(self.policy, parameters)

    def collect(
        self, n_steps: int, seq_len: int, on_step: Callable[[np.ndarray, list[dict[str, Any]]], bool] | None = None
    ) -> Segment | None:
        """Act ``n_steps`` steps in every env; None if ``on_step(dones, infos)`` (the callbacks) stopped training."""
        start = time.perf_counter()
        device = self.policy.device
        observations, actions, rewards, starts, log_probs, parameters, chunk_states = [], [], [], [], [], [], []
        episodes: list[dict[str, float]] = []
        for t in range(n_steps):
            if t % seq_len == 0:
                chunk_states.append(detach_state(self.states))
            with th.no_grad():
                obs = obs_as_tensor(self.last_obs, device)  # type: ignore[arg-type]
                episode_starts = th.as_tensor(self.last_starts, dtype=th.float32, device=device)
                distribution, _, new_states = policy_outputs(self.policy, obs, self.states, episode_starts, return_state=True)
                action = distribution.get_actions()
                log_prob = distribution.log_prob(action)
            env_action = action.cpu().numpy()
            if isinstance(self.policy.action_space, spaces.Box):
                env_action = np.clip(env_action, self.policy.action_space.low, self.policy.action_space.high)
            new_obs, reward, dones, infos = self.env.step(env_action)
            reward = reward.astype(np.float32)
            self._bootstrap_truncated(reward, dones, infos, new_states)
            self.returns += reward
            self.lengths += 1
            for i in np.flatnonzero(dones):
                episode = {"r": float(infos[i].get("episode", {}).get("r", self.returns[i])), "l": int(self.lengths[i])}
                for key in ("success", "is_success"):
                    if key in infos[i]:
                        episode["success"] = float(infos[i][key])
                episodes.append(episode)
                self.returns[i], self.lengths[i] = 0.0, 0
            observations.append(obs)
            actions.append(action.cpu())
            rewards.append(th.as_tensor(reward))
            starts.append(episode_starts.cpu())
            log_probs.append(log_prob.cpu())
            parameters.append(distribution_parameters(distribution).cpu())
            self.last_obs, self.last_starts, self.states = new_obs, dones.astype(np.float32), new_states
            if on_step is not None and not on_step(dones, infos):
                return None
        observations.append(obs_as_tensor(self.last_obs, device))  # type: ignore[arg-type]
        starts.append(th.as_tensor(self.last_starts))
        return Segment(
            stream=self.stream,
            observations=map_state(lambda *xs: th.stack([x.cpu() for x in xs]), observations[0], *observations[1:]),
            actions=th.stack(actions),
            rewards=th.stack(rewards),
            episode_starts=th.stack(starts),
            behaviour_log_prob=th.stack(log_probs),
            behaviour_parameters=th.stack(parameters),
            actor_states=[map_state(lambda x: x.cpu(), state) for state in chunk_states],
            episodes=episodes,
            seconds=time.perf_counter() - start,
        )

    def _bootstrap_truncated(
        self, rewards: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]], states: MemoryStates
    ) -> None:
        """Add ``gamma V_A(terminal obs)`` to the reward of a truncated episode (as MemoryPPO does)."""
        truncated = [i for i, done in enumerate(dones) if done and infos[i].get("TimeLimit.truncated", False)]
        truncated = [i for i in truncated if infos[i].get("terminal_observation") is not None]
        if not truncated:
            return
        terminal = [infos[i]["terminal_observation"] for i in truncated]
        stacked: Any = (
            {k: np.stack([o[k] for o in terminal]) for k in terminal[0]} if isinstance(terminal[0], dict) else np.stack(terminal)
        )
        obs, _ = self.policy.obs_to_tensor(stacked)
        index = th.as_tensor(truncated, device=self.policy.device)
        with th.no_grad():
            terminal_states = MemoryStates(*(index_state(part, index) for part in states))
            values = self.policy.predict_values(obs, terminal_states, th.zeros(len(truncated), device=self.policy.device))
        rewards[truncated] += self.gamma * values.reshape(-1).cpu().numpy()


def to_chunks(x: th.Tensor, seq_len: int) -> th.Tensor:
    """``[T, N, ...]`` -> ``[L, C, ...]``, chunk ``k N + n`` the ``k``-th of env ``n`` (``T`` a multiple of ``L``)."""
    n_time, n_envs = x.shape[:2]
    chunks = x.reshape(n_time // seq_len, seq_len, n_envs, *x.shape[2:]).transpose(0, 1)
    return chunks.reshape(seq_len, (n_time // seq_len) * n_envs, *x.shape[2:])


@dataclasses.dataclass
class ChunkedBatch:
    """A segment with the Learner Runner's outputs, cut into ``C`` chunks of ``L`` steps (``[L, C, ...]``).

    :param observations: observations.
    :param actions: actions.
    :param rewards: rewards.
    :param episode_starts: episode starts.
    :param behaviour_log_prob: ``log mu``.
    :param behaviour_parameters: the actor's distribution parameters (the learner's regulariser).
    :param learner_log_prob: ``log pi_prox`` of the Learner Runner's learner.
    :param learner_parameters: its distribution parameters (the actor's distillation target).
    :param learner_values: its values (V-trace's ``V`` and the value-distillation target).
    :param next_values: ``[L, C]`` its values at the next step (the bootstrap).
    :param next_episode_starts: ``[L, C]``, the episode starts of the next step.
    :param actor_states: the actor's states at the chunk starts (batch ``C``).
    :param learner_states: the learner's states at the chunk starts (batch ``C``).
    :param next_chunk: ``[C]`` long, the chunk of this batch that continues each chunk (the same
        env's next ``L`` steps), -1 where none does: V-trace runs along these chains, so that its
        returns are cut at the end of a segment and not at every chunk end.
    :param n_steps: the real env steps of the batch.
    """

    observations: Any
    actions: th.Tensor
    rewards: th.Tensor
    episode_starts: th.Tensor
    behaviour_log_prob: th.Tensor
    behaviour_parameters: th.Tensor
    learner_log_prob: th.Tensor
    learner_parameters: th.Tensor
    learner_values: th.Tensor
    next_values: th.Tensor
    next_episode_starts: th.Tensor
    actor_states: MemoryStates
    learner_states: MemoryStates
    next_chunk: th.Tensor
    n_steps: int

    @property
    def n_chunks(self) -> int:
        return int(self.rewards.shape[1])

    def select(self, index: th.Tensor) -> ChunkedBatch:
        """The chunks at ``index`` (a 1-d tensor of chunk numbers); a successor not selected becomes -1."""
        fields = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name in ("actor_states", "learner_states"):
                value = MemoryStates(*(index_state(part, index) for part in value))
            elif field.name == "next_chunk":
                position = th.full((self.n_chunks + 1,), -1, dtype=th.long)  # the last entry: "none" (-1)
                position[index] = th.arange(index.numel())
                value = position[value[index]]
            elif field.name != "n_steps":
                value = map_state(lambda x: x[:, index], value)
            fields[field.name] = value
        fields["n_steps"] = int(index.numel() * self.rewards.shape[0])
        return ChunkedBatch(**fields)


def concatenate(batches: list[ChunkedBatch]) -> ChunkedBatch:
    """Chunks of several batches side by side (batch ``C_1 + C_2 + ...``)."""
    fields: dict[str, Any] = {}
    for field in dataclasses.fields(ChunkedBatch):
        values = [getattr(batch, field.name) for batch in batches]
        if field.name in ("actor_states", "learner_states"):
            fields[field.name] = MemoryStates(*(cat_states([v[i] for v in values]) for i in range(2)))
        elif field.name == "next_chunk":
            offsets = np.cumsum([0] + [batch.n_chunks for batch in batches[:-1]])
            fields[field.name] = th.cat([th.where(v >= 0, v + int(o), v) for v, o in zip(values, offsets, strict=True)])
        elif field.name == "n_steps":
            fields[field.name] = sum(values)
        else:
            fields[field.name] = map_state(lambda *xs: th.cat(xs, dim=1), values[0], *values[1:])
    return ChunkedBatch(**fields)


class LearnerRunner:
    """Runs the learner model in inference mode over segments (thesis §7.3, "Learner Runner").

    It keeps the learner's memory state of every env of every stream from one segment to the next,
    so that the learner sees each env's history as one sequence, and runs each chunk of ``seq_len``
    steps in one batched call (the thesis's "batch over the time dimension").

    :param learner: its copy of the learner (the target network: refreshed every ``K_L`` updates).
    :param seq_len: chunk length.
    """

    def __init__(self, learner: MemoryActorCriticPolicy, seq_len: int) -> None:
        self.learner, self.seq_len = learner, seq_len
        self.learner.set_training_mode(False)
        self.states: dict[int, MemoryStates] = {}

    def set_parameters(self, parameters: dict[str, th.Tensor]) -> None:
        load_parameters(self.learner, parameters)

    def run(self, segment: Segment) -> ChunkedBatch:
        """The learner's outputs on a segment, as a chunked batch."""
        device, learner = self.learner.device, self.learner
        n_time, n_envs = segment.rewards.shape
        if n_time % self.seq_len:
            raise ValueError(f"a segment of {n_time} steps cannot be cut into chunks of seq_len={self.seq_len}")
        state = self.states.get(segment.stream) or learner.initial_states(n_envs)
        chunk_states, log_probs, parameters, values = [], [], [], []
        actions = flat_actions(segment.actions, learner.action_space).to(device)
        with th.no_grad():
            for k in range(n_time // self.seq_len):
                steps = slice(k * self.seq_len, (k + 1) * self.seq_len)
                chunk_states.append(state)
                obs = map_state(lambda x, steps=steps: x[steps].reshape(-1, *x.shape[2:]).to(device), segment.observations)
                starts = segment.episode_starts[steps].reshape(-1).to(device)
                distribution, value, state = policy_outputs(learner, obs, state, starts, return_state=True)
                log_probs.append(distribution.log_prob(actions[k * self.seq_len * n_envs : (k + 1) * self.seq_len * n_envs]))
                parameters.append(distribution_parameters(distribution))
                values.append(value)
            self.states[segment.stream] = state
            last_obs = map_state(lambda x: x[-1].to(device), segment.observations)
            _, last_value, _ = policy_outputs(learner, last_obs, state, segment.episode_starts[-1].to(device))
        shape = (n_time, n_envs)
        values_all = th.cat([th.cat(values).reshape(shape), last_value.reshape(1, n_envs)]).cpu()
        chunk = lambda x: to_chunks(x, self.seq_len)  # noqa: E731
        return ChunkedBatch(
            observations=map_state(lambda x: chunk(x[:-1]), segment.observations),
            actions=chunk(segment.actions),
            rewards=chunk(segment.rewards),
            episode_starts=chunk(segment.episode_starts[:-1]),
            behaviour_log_prob=chunk(segment.behaviour_log_prob),
            behaviour_parameters=chunk(segment.behaviour_parameters),
            learner_log_prob=chunk(th.cat(log_probs).reshape(shape).cpu()),
            learner_parameters=chunk(th.cat(parameters).reshape(*shape, -1).cpu()),
            learner_values=chunk(values_all[:-1]),
            next_values=chunk(values_all[1:]),
            next_episode_starts=chunk(segment.episode_starts[1:]),
            actor_states=MemoryStates(*(cat_states([s[i] for s in segment.actor_states]) for i in range(2))),
            learner_states=MemoryStates(
                *(map_state(lambda x: x.cpu(), cat_states([s[i] for s in chunk_states])) for i in range(2))
            ),
            # Chunk k N + n goes on in chunk (k + 1) N + n; the last chunks of the segment end the chains.
            next_chunk=th.cat([th.arange(n_envs, n_time // self.seq_len * n_envs), th.full((n_envs,), -1, dtype=th.long)]),
            n_steps=segment.n_steps,
        )


def chain_depths(next_chunk: th.Tensor) -> th.Tensor:
    """``[C]``: how many chunks follow each chunk along ``next_chunk`` (0 for the last of a chain)."""
    depth = th.zeros_like(next_chunk)
    for _ in range(next_chunk.numel()):
        deeper = th.where(next_chunk >= 0, depth[next_chunk.clamp(min=0)] + 1, th.zeros_like(depth))
        if th.equal(deeper, depth):
            break
        depth = deeper
    return depth


@dataclasses.dataclass(frozen=True)
class LearnerSettings:
    """The learner's RL settings (see :class:`~sb3_memory.distill.ald.ActorLearnerDistillation`)."""

    n_epochs: int = 4
    batch_size: int = 256
    gamma: float = 0.99
    vtrace_lambda: float = 0.95
    rho_bar: float = 1.0
    c_bar: float = 1.0
    clip_range: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    distill_coef: float = 0.1
    max_grad_norm: float = 0.5


class Learner:
    """Trains the learner model by RL on the actor's data (thesis §7.3, "Learner").

    V-trace over each chunk (the Learner Runner's values, bootstrapped at the chunk's end), then
    ``n_epochs`` passes of minibatches of chunks with :func:`corrected_ppo_loss`, the learner
    regularised toward the actor with eq. 7.1.

    :param learner: the learner policy trained (its optimizer is used).
    :param settings: the RL settings.
    """

    def __init__(self, learner: MemoryActorCriticPolicy, settings: LearnerSettings) -> None:
        self.learner, self.settings = learner, settings
        self.n_updates = 0
        self.agent_steps = 0

    def losses(self, batch: ChunkedBatch, targets: tuple[th.Tensor, th.Tensor, th.Tensor]) -> LearnerLoss:
        """The loss of a minibatch of chunks under the current learner; ``targets`` = V-trace (values, adv., rho)."""
        learner, s = self.learner, self.settings
        device = learner.device
        flat = lambda x: x.reshape(-1, *x.shape[2:]).to(device)  # noqa: E731
        obs = map_state(flat, batch.observations)
        states = MemoryStates(*(map_state(lambda x: x.to(device), part) for part in batch.learner_states))
        distribution, values, _ = policy_outputs(learner, obs, states, flat(batch.episode_starts))
        actions = flat_actions(batch.actions, learner.action_space).to(device)
        behaviour = torch_distribution(flat(batch.behaviour_parameters), learner.action_space)
        entropy = distribution.entropy()
        value_targets, advantages, rho = (flat(x) for x in targets)
        return corrected_ppo_loss(
            log_prob=distribution.log_prob(actions),
            proximal_log_prob=flat(batch.learner_log_prob),
            rho=rho,
            advantages=advantages,
            values=values,
            value_targets=value_targets,
            entropy=entropy if entropy is not None else -distribution.log_prob(actions),
            distill=kl_divergence(behaviour, cast(Categorical | Normal, distribution.distribution)),
            real=th.ones_like(values, dtype=th.bool),
            clip_range=s.clip_range,
            ent_coef=s.ent_coef,
            vf_coef=s.vf_coef,
            distill_coef=s.distill_coef,
        )

    def targets(self, batch: ChunkedBatch) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """V-trace values, advantages and weights ``[L, C]`` of a batch, along its chains of chunks.

        V-trace runs backward from the last chunk of each chain (``batch.next_chunk``) to the
        first, each chunk taking the correction ``v - V`` at the first step of its successor, so
        that a return is cut only where the segment ends. Cutting it at every chunk end (the value
        bootstrapped after ``seq_len`` steps) starves a sparse-reward task of its signal while the
        value knows nothing: on I-Maze the learner then learned at a fraction of MemoryPPO's speed.
        """
        s = self.settings
        values = th.cat([batch.learner_values, batch.next_values[-1:]])
        log_rho = batch.learner_log_prob - batch.behaviour_log_prob
        value_targets, advantages, rho = (th.zeros_like(batch.rewards) for _ in range(3))
        first_correction = th.zeros(batch.n_chunks)  # v - V at the first step of each chunk done
        depth = chain_depths(batch.next_chunk)
        for level in range(int(depth.max()) + 1 if batch.n_chunks else 0):
            index = th.nonzero(depth == level).flatten()
            successor = batch.next_chunk[index]
            result = vtrace(
                log_rho=log_rho[:, index],
                rewards=batch.rewards[:, index],
                values=values[:, index],
                next_episode_starts=batch.next_episode_starts[:, index],
                gamma=s.gamma,
                lam=s.vtrace_lambda,
                rho_bar=s.rho_bar,
                c_bar=s.c_bar,
                last_correction=th.where(successor >= 0, first_correction[successor.clamp(min=0)], 0.0),
            )
            value_targets[:, index], advantages[:, index], rho[:, index] = result
            first_correction[index] = result.values[0] - values[0, index]
        return value_targets, advantages, rho

    def update(self, batch: ChunkedBatch, on_step: Callable[[], None] | None = None) -> dict[str, float]:
        """``n_epochs`` passes of minibatch updates over ``batch``; the means of the loss terms.

        :param on_step: called after every optimizer step (the target-network schedule).
        """
        s, learner = self.settings, self.learner
        learner.set_training_mode(True)
        targets = self.targets(batch)
        chunks_per_batch = max(1, s.batch_size // batch.rewards.shape[0])
        history = []
        for _ in range(s.n_epochs):
            order = th.randperm(batch.n_chunks)
            for start in range(0, batch.n_chunks, chunks_per_batch):
                index = order[start : start + chunks_per_batch]
                terms = self.losses(batch.select(index), tuple(x[:, index] for x in targets))  # type: ignore[arg-type]
                learner.optimizer.zero_grad()
                terms.loss.backward()
                th.nn.utils.clip_grad_norm_(learner.parameters(), s.max_grad_norm)
                learner.optimizer.step()
                parameters_changed(learner)
                history.append([float(x.detach()) for x in terms])
                self.n_updates += 1
                self.agent_steps += int(index.numel() * batch.rewards.shape[0])
                if on_step is not None:
                    on_step()
        learner.set_training_mode(False)
        return dict(zip(LearnerLoss._fields, np.mean(history, axis=0).tolist(), strict=True))


class Replay:
    """The last ``capacity`` env steps of batches, first in first out (thesis §7.3, "Replay").

    :param capacity: env steps kept (whole batches: the oldest leaves once the rest hold enough).
    :param seed: seed of the uniform sampling.
    """

    def __init__(self, capacity: int, seed: int | None = None) -> None:
        self.capacity = capacity
        self.batches: list[ChunkedBatch] = []
        self.rng = np.random.default_rng(seed)

    @property
    def n_steps(self) -> int:
        return sum(batch.n_steps for batch in self.batches)

    def add(self, batch: ChunkedBatch) -> None:
        self.batches.append(batch)
        while len(self.batches) > 1 and self.n_steps - self.batches[0].n_steps >= self.capacity:
            self.batches.pop(0)

    def sample(self, n_chunks: int) -> ChunkedBatch:
        """``n_chunks`` chunks drawn uniformly (with replacement) from every chunk held."""
        if not self.batches:
            raise ValueError("the replay is empty: add a batch first")
        sizes = np.array([batch.n_chunks for batch in self.batches])
        picks = self.rng.integers(0, sizes.sum(), size=n_chunks)
        owner = np.searchsorted(np.cumsum(sizes), picks, side="right")
        offsets = picks - np.concatenate([[0], np.cumsum(sizes)[:-1]])[owner]
        parts = [self.batches[b].select(th.as_tensor(offsets[owner == b])) for b in np.unique(owner)]
        return parts[0] if len(parts) == 1 else concatenate(parts)


@dataclasses.dataclass(frozen=True)
class DistillSettings:
    """The actor's distillation settings (eq. 7.3): ``alpha_pi``, ``alpha_V``, batch size, clip."""

    policy_coef: float = 1.0
    value_coef: float = 0.1
    batch_size: int = 256
    max_grad_norm: float = 0.5


class Distiller:
    """Trains the actor model toward the learner on replayed chunks (thesis §7.3, "Distill").

    :meth:`step` is one distill process's optimizer step. With several distill workers (§7.3.1,
    HOGWILD!) the workers call :meth:`gradients` on their own copy of the actor, loaded with the
    parameters as they were when they started (possibly stale), and the owner of the parameters
    applies each worker's gradients as they arrive, without waiting for the others (:meth:`apply`).

    :param actor: the actor policy trained (its optimizer is used).
    :param settings: the distillation settings.
    """

    def __init__(self, actor: MemoryActorCriticPolicy, settings: DistillSettings) -> None:
        self.actor, self.settings = actor, settings
        self.n_updates = 0
        self.agent_steps = 0

    def loss(self, batch: ChunkedBatch) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """``alpha_pi L_pi + alpha_V L_V`` (eq. 7.3) on a batch of chunks, and its two terms."""
        actor, s = self.actor, self.settings
        device = actor.device
        flat = lambda x: x.reshape(-1, *x.shape[2:]).to(device)  # noqa: E731
        states = MemoryStates(*(map_state(lambda x: x.to(device), part) for part in batch.actor_states))
        obs, starts = map_state(flat, batch.observations), flat(batch.episode_starts)
        distribution, values, _ = policy_outputs(actor, obs, states, starts, value_into_memory=True)
        teacher = torch_distribution(flat(batch.learner_parameters), actor.action_space)
        real = th.ones_like(values, dtype=th.bool)
        policy_loss = policy_distillation(cast(Categorical | Normal, distribution.distribution), teacher, real)
        value_loss = value_distillation(values, flat(batch.learner_values), real)
        return s.policy_coef * policy_loss + s.value_coef * value_loss, policy_loss, value_loss

    def gradients(self, batch: ChunkedBatch) -> tuple[list[th.Tensor | None], dict[str, float]]:
        """The gradients of the distillation loss with respect to the actor's parameters (CPU tensors)."""
        self.actor.set_training_mode(True)
        loss, policy_loss, value_loss = self.loss(batch)
        parameters = list(self.actor.parameters())
        grads = th.autograd.grad(loss, parameters, allow_unused=True)
        stats = {
            "distill_loss": float(loss.detach()),
            "policy_distill_loss": float(policy_loss.detach()),
            "value_distill_loss": float(value_loss.detach()),
        }
        return [None if g is None else g.detach().cpu() for g in grads], stats

    def apply(self, gradients: list[th.Tensor | None], n_steps: int) -> None:
        """One optimizer step of the actor with ``gradients`` (from :meth:`gradients`, any copy's)."""
        parameters = list(self.actor.parameters())
        for parameter, grad in zip(parameters, gradients, strict=True):
            parameter.grad = None if grad is None else grad.to(parameter.device)
        th.nn.utils.clip_grad_norm_(parameters, self.settings.max_grad_norm)
        self.actor.optimizer.step()
        self.actor.optimizer.zero_grad(set_to_none=True)
        parameters_changed(self.actor)
        self.n_updates += 1
        self.agent_steps += n_steps

    def step(self, batch: ChunkedBatch) -> dict[str, float]:
        """One distill optimizer step on ``batch``."""
        gradients, stats = self.gradients(batch)
        self.apply(gradients, batch.n_steps)
        return stats
