"""MemoryPPO: recurrent PPO over any memory, trained on whole chunks in one call per minibatch."""

from __future__ import annotations

import io
import pathlib
import warnings
import zipfile
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv

from sb3_memory.memory.base import index_state, parameters_changed, state_batch_size
from sb3_memory.policies import POLICY_ALIASES, MemoryActorCriticPolicy, MemoryStates
from sb3_memory.ppo.buffers import MemoryDictRolloutBuffer, MemoryRolloutBuffer, MemoryRolloutSamples
from sb3_memory.ppo.loss import PPOLoss, ppo_loss

SelfMemoryPPO = TypeVar("SelfMemoryPPO", bound="MemoryPPO")

_LEAF_OBSERVATION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)
_ACTION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


def check_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Raise a ``ValueError`` naming the problem if MemoryPPO cannot handle these spaces.

    :param observation_space: Box (vector or image), Discrete, MultiDiscrete, MultiBinary, or a flat
        Dict of those.
    :param action_space: Box, Discrete, MultiDiscrete or MultiBinary.
    """
    if not isinstance(action_space, _ACTION_SPACES):
        raise ValueError(
            f"MemoryPPO does not support the action space {action_space}; use Box, Discrete, MultiDiscrete "
            "or MultiBinary (wrap the env to convert, e.g. flatten a Tuple action space)"
        )
    subspaces = observation_space.spaces.items() if isinstance(observation_space, spaces.Dict) else [("", observation_space)]
    for key, space in subspaces:
        if not isinstance(space, _LEAF_OBSERVATION_SPACES):
            where = f" (key {key!r} of the Dict space)" if key else ""
            raise ValueError(
                f"MemoryPPO does not support the observation space {space}{where}; use Box, Discrete, "
                "MultiDiscrete, MultiBinary or a flat Dict of those (gymnasium.wrappers.FlattenObservation "
                "turns a Tuple or nested Dict into a Box)"
            )


def _check_integer(name: str, value: Any, minimum: int, *, none_means: str | None = None) -> None:
    """Raise a ValueError unless ``value`` is an integer >= ``minimum`` (or None where allowed)."""
    if value is None and none_means is not None:
        return
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        allowed = f" (or None: {none_means})" if none_means else ""
        raise ValueError(f"{name} must be an integer >= {minimum}{allowed}, got {value!r}")


def _check_seq_len(seq_len: Any, n_steps: int) -> None:
    if isinstance(seq_len, (bool, np.bool_)) or not isinstance(seq_len, (int, np.integer)) or not 1 <= seq_len <= n_steps:
        raise ValueError(
            f"seq_len must be an integer between 1 and n_steps={n_steps} (or None: min(64, n_steps)), got {seq_len!r}"
        )


def _check_model_file(path: Any) -> None:
    """Refuse a missing or damaged model zip with a clear message before SB3 tries to read it."""
    if isinstance(path, io.BufferedIOBase) or not isinstance(path, (str, pathlib.Path)):
        return
    path = pathlib.Path(path)
    if not path.exists() and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise FileNotFoundError(f"model file {str(path)!r} not found")
    damaged = f"{str(path)!r} is not a complete model zip (truncated or damaged?): save the model again"
    try:
        with zipfile.ZipFile(path) as archive:
            missing = {"data", "policy.pth"} - set(archive.namelist())
            bad_member = archive.testzip()
    except (zipfile.BadZipFile, EOFError, OSError) as error:
        raise ValueError(f"{damaged} ({error})") from error
    if bad_member is not None:
        raise ValueError(f"{damaged} (member {bad_member!r} is corrupt)")
    if missing:
        raise ValueError(f"{damaged} (it lacks {sorted(missing)})")


class MemoryPPO(OnPolicyAlgorithm):
    """Recurrent PPO over any memory module: a drop-in for sb3-contrib's ``RecurrentPPO``.

    Takes the same arguments as ``RecurrentPPO`` (same defaults) plus ``seq_len``. Rollouts keep the
    memory states only at chunk starts; training draws minibatches of whole chunks and runs the
    memory once per minibatch, with resets at episode starts inside the chunks. The update is
    PPO's clipped objective with every mean (and the advantage normalisation) over the real steps
    of a minibatch, not the padding of a chunk cut short by ``n_steps``.

    :param policy: a memory policy: a name from :attr:`policy_aliases` (``"MlpLstmPolicy"``,
        ``"MlpGruPolicy"``, ...) or a subclass of :class:`~sb3_memory.policies.MemoryActorCriticPolicy`.
    :param env: the environment (a gymnasium env, a VecEnv or a registered id).
    :param learning_rate: learning rate, or a schedule of the remaining progress (1 to 0).
    :param n_steps: steps per env per rollout.
    :param batch_size: transitions per minibatch, rounded down to whole chunks of ``seq_len``
        (at least one chunk); None: the whole rollout as one minibatch.
    :param n_epochs: passes over the rollout per update.
    :param gamma: discount factor.
    :param gae_lambda: GAE lambda.
    :param clip_range: PPO clipping parameter (or schedule).
    :param clip_range_vf: value clipping parameter (or schedule); None disables it.
    :param normalize_advantage: normalise advantages per minibatch, over its real steps (left as
        they are in a minibatch with a single real step).
    :param ent_coef: entropy coefficient.
    :param vf_coef: value-loss coefficient.
    :param max_grad_norm: gradient-norm clip.
    :param use_sde: generalised state-dependent exploration.
    :param sde_sample_freq: resample the gSDE noise every n steps (-1: once per rollout).
    :param target_kl: stop an update early past this KL divergence.
    :param stats_window_size: episodes averaged in the rollout logs.
    :param tensorboard_log: tensorboard log folder.
    :param policy_kwargs: keyword arguments of the policy (sb3-contrib's ``lstm_hidden_size``,
        ``n_lstm_layers``, ``shared_lstm``, ``enable_critic_lstm``, ``lstm_kwargs``, ``net_arch``, ...).
    :param verbose: 0 silent, 1 info, 2 debug.
    :param seed: random seed.
    :param device: torch device.
    :param seq_len: chunk length for truncated back-propagation through time; default
        ``min(64, n_steps)``. Must be between 1 and ``n_steps``.
    :param _init_setup_model: build the networks now.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = POLICY_ALIASES  # type: ignore[assignment]
    policy: MemoryActorCriticPolicy
    rollout_buffer: MemoryRolloutBuffer | MemoryDictRolloutBuffer  # type: ignore[assignment]

    def __init__(
        self,
        policy: str | type[MemoryActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 128,
        batch_size: int | None = 128,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        seq_len: int | None = None,
        _init_setup_model: bool = True,
    ) -> None:
        _check_integer("n_steps", n_steps, 1)
        _check_integer("batch_size", batch_size, 1, none_means="the whole rollout as one minibatch")
        _check_integer("n_epochs", n_epochs, 1)
        if seq_len is not None:
            _check_seq_len(seq_len, n_steps)
        if isinstance(clip_range, (int, float)) and clip_range <= 0:
            raise ValueError(f"clip_range must be positive, got {clip_range!r}")
        if isinstance(clip_range_vf, (int, float)) and clip_range_vf <= 0:
            raise ValueError("clip_range_vf must be positive; pass None to disable value clipping")
        if env is not None:
            # Checked here so that a bad space gets a ValueError, not the base class's assert.
            env = maybe_make_env(env, verbose)
            check_spaces(env.observation_space, env.action_space)
        super().__init__(
            policy,  # type: ignore[arg-type]
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
            supported_action_spaces=_ACTION_SPACES,
        )
        self.batch_size = batch_size
        self.n_epochs = n_epochs
        self.clip_range = clip_range
        self.clip_range_vf = clip_range_vf
        self.normalize_advantage = normalize_advantage
        self.target_kl = target_kl
        self.seq_len = seq_len
        self._last_memory_states: MemoryStates | None = None
        if _init_setup_model:
            self._setup_model()

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        """The policy class of a name in :attr:`policy_aliases`; an unknown name lists the valid ones."""
        if policy_name not in self.policy_aliases:
            raise ValueError(f"Policy {policy_name!r} unknown: MemoryPPO's policies are {sorted(self.policy_aliases)}")
        return self.policy_aliases[policy_name]

    def _resolved_seq_len(self) -> int:
        seq_len = min(64, self.n_steps) if self.seq_len is None else self.seq_len
        _check_seq_len(seq_len, self.n_steps)
        if self.batch_size is not None and self.batch_size % seq_len != 0:
            warnings.warn(
                f"batch_size={self.batch_size} is not a multiple of seq_len={seq_len}: minibatches hold "
                f"{max(1, self.batch_size // seq_len)} whole chunk(s) of {seq_len} steps",
                stacklevel=3,
            )
        return int(seq_len)

    def _setup_model(self) -> None:
        if not (isinstance(self.policy_class, type) and issubclass(self.policy_class, MemoryActorCriticPolicy)):
            raise ValueError(
                f"MemoryPPO needs a memory policy, got {self.policy_class!r}; use one of "
                f"{sorted(self.policy_aliases)} or a subclass of sb3_memory.MemoryActorCriticPolicy"
            )
        self.seq_len = seq_len = self._resolved_seq_len()
        self.rollout_buffer_class = (
            MemoryDictRolloutBuffer if isinstance(self.observation_space, spaces.Dict) else MemoryRolloutBuffer
        )
        self.rollout_buffer_kwargs = {**self.rollout_buffer_kwargs, "seq_len": seq_len}
        super()._setup_model()
        self._last_memory_states = self.policy.initial_states(self.n_envs)
        self.clip_range = FloatSchedule(self.clip_range)
        if self.clip_range_vf is not None:
            self.clip_range_vf = FloatSchedule(self.clip_range_vf)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """Fill the rollout buffer, carrying the memory states of all envs step to step.

        As ``OnPolicyAlgorithm.collect_rollouts``, plus the memory states: passed to the policy at
        every step, stored by the buffer at chunk starts, and used to bootstrap truncated episodes.

        :param env: the training VecEnv.
        :param callback: called at every step.
        :param rollout_buffer: the buffer to fill.
        :param n_rollout_steps: steps per env.
        :return: False if the callback stopped training.
        """
        assert isinstance(rollout_buffer, (MemoryRolloutBuffer, MemoryDictRolloutBuffer))
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        if self._last_memory_states is None or state_batch_size(self._last_memory_states.pi) != env.num_envs:
            self._last_memory_states = self.policy.initial_states(env.num_envs)

        n_steps = 0
        trial_starts = cut_trial_starts = 0  # new trials of a meta-episode in this rollout; those at a chunk start
        rollout_buffer.reset()
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)
        callback.on_rollout_start()

        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                self.policy.reset_noise(env.num_envs)

            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                episode_starts = th.as_tensor(self._last_episode_starts, dtype=th.float32, device=self.device)
                actions, values, log_probs, states = self.policy(obs_tensor, self._last_memory_states, episode_starts)
            actions = actions.cpu().numpy()

            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)

            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs

            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            # A trial of a MetaEpisode ended without ending the meta-episode: the next step starts a
            # trial; it is a chunk start at a multiple of seq_len, or as the next rollout's first step.
            for info, done in zip(infos, dones, strict=True):
                if "trial_length" in info and not done:
                    trial_starts += 1
                    cut_trial_starts += n_steps % rollout_buffer.seq_len == 0 or n_steps == n_rollout_steps

            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)
            self._bootstrap_timeouts(rewards, dones, infos, states)
            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                memory_states=self._last_memory_states,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            self._last_memory_states = states

        with th.no_grad():
            episode_starts = th.as_tensor(dones, dtype=th.float32, device=self.device)
            values = self.policy.predict_values(obs_as_tensor(new_obs, self.device), states, episode_starts)  # type: ignore[arg-type]
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        self._warn_if_trials_are_chunks(trial_starts, cut_trial_starts, env.num_envs)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _warn_if_trials_are_chunks(self, trial_starts: int, cut_trial_starts: int, n_envs: int) -> None:
        """Warn once when every trial of the rollout's meta-episodes started at a BPTT chunk start.

        Truncated BPTT cuts the gradient at every chunk start, so no gradient then crosses a trial
        boundary and what a trial finds out is never trained to be kept for the next one: RL² cannot
        learn to adapt (trials of a fixed length with ``seq_len`` equal to it, or dividing it).
        At least one trial start per env, so that chance alignment of varying trials does not warn.
        """
        if getattr(self, "_warned_trial_chunks", False) or trial_starts < n_envs or cut_trial_starts < trial_starts:
            return
        self._warned_trial_chunks = True
        warnings.warn(
            f"every one of the {trial_starts} trial boundaries in this rollout falls on the start of a BPTT chunk "
            f"(seq_len={self.seq_len}, n_steps={self.n_steps}): no gradient crosses from one trial to the next, so "
            "the memory cannot learn to carry what a trial found out; with trials of a fixed length, make every "
            "chunk hold whole meta-episodes (seq_len = n_steps = n_trials x trial length)",
            stacklevel=2,
        )

    def _bootstrap_timeouts(
        self, rewards: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]], states: MemoryStates
    ) -> None:
        """Add ``gamma * V(terminal obs)`` to the reward of every env whose episode was truncated.

        The value is computed from the memory state that has seen the whole episode (the state after
        this step), for all truncated envs in one call.
        """
        truncated = [
            i
            for i, done in enumerate(dones)
            if done and infos[i].get("terminal_observation") is not None and infos[i].get("TimeLimit.truncated", False)
        ]
        if not truncated:
            return
        terminal = [infos[i]["terminal_observation"] for i in truncated]
        if isinstance(terminal[0], dict):
            stacked: Any = {key: np.stack([obs[key] for obs in terminal]) for key in terminal[0]}
        else:
            stacked = np.stack(terminal)
        obs_tensor, _ = self.policy.obs_to_tensor(stacked)
        index = th.as_tensor(truncated, device=self.device)
        with th.no_grad():
            terminal_states = MemoryStates(*(index_state(part, index) for part in states))
            starts = th.zeros(len(truncated), device=self.device)
            terminal_values = self.policy.predict_values(obs_tensor, terminal_states, starts)
        rewards[truncated] += self.gamma * terminal_values.reshape(-1).cpu().numpy()

    def evaluate_samples(self, samples: MemoryRolloutSamples) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """Values ``[N]``, log-probabilities ``[N]`` and entropies of a minibatch, as training sees them.

        :param samples: a minibatch of chunks from :meth:`MemoryRolloutBuffer.get`.
        """
        actions = samples.actions
        if isinstance(self.action_space, spaces.Discrete):
            # The buffer stores actions as float [N, 1]; the categorical distribution wants indices.
            actions = actions.long().flatten()
        values, log_prob, entropy = self.policy.evaluate_actions(
            samples.observations, actions, samples.memory_states, samples.episode_starts
        )
        return values.flatten(), log_prob, entropy

    def minibatch_loss(self, samples: MemoryRolloutSamples, clip_range: float, clip_range_vf: float | None) -> PPOLoss:
        """The PPO loss of one minibatch under the current parameters (see :func:`~sb3_memory.ppo.loss.ppo_loss`).

        :param samples: a minibatch of chunks.
        :param clip_range: the current clipping parameter.
        :param clip_range_vf: the current value clipping parameter, or None.
        """
        values, log_prob, entropy = self.evaluate_samples(samples)
        return ppo_loss(
            log_prob=log_prob,
            old_log_prob=samples.old_log_prob,
            values=values,
            old_values=samples.old_values,
            entropy=entropy,
            advantages=samples.advantages,
            returns=samples.returns,
            real=samples.mask > 0,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            ent_coef=self.ent_coef,
            vf_coef=self.vf_coef,
            normalize_advantage=self.normalize_advantage,
        )

    def train(self) -> None:
        """``n_epochs`` passes of minibatch updates over the rollout buffer, then the logs SB3's PPO writes."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = float(self.clip_range(self._current_progress_remaining))  # type: ignore[operator]
        clip_range_vf = None if self.clip_range_vf is None else float(self.clip_range_vf(self._current_progress_remaining))  # type: ignore[operator]

        history: list[PPOLoss] = []  # every minibatch's terms, read out once at the end (no sync per step)
        epoch_kls: list[th.Tensor] = []
        continue_training = True
        for epoch in range(self.n_epochs):
            epoch_kls = []
            for samples in self.rollout_buffer.get(self.batch_size):
                terms = self.minibatch_loss(samples, clip_range, clip_range_vf)
                history.append(PPOLoss(*(term.detach() for term in terms)))
                epoch_kls.append(terms.approx_kl)
                if self.target_kl is not None and float(terms.approx_kl) > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {float(terms.approx_kl):.2f}")
                    break
                self.policy.optimizer.zero_grad()
                terms.loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                parameters_changed(self.policy)  # memories drop what they cached from the old weights
            self._n_updates += 1
            if not continue_training:
                break

        means = {name: float(th.stack([getattr(terms, name) for terms in history]).mean()) for name in PPOLoss._fields}
        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())
        self.logger.record("train/entropy_loss", means["entropy_loss"])
        self.logger.record("train/policy_gradient_loss", means["policy_loss"])
        self.logger.record("train/value_loss", means["value_loss"])
        self.logger.record("train/approx_kl", float(th.stack(epoch_kls).mean()))
        self.logger.record("train/clip_fraction", means["clip_fraction"])
        self.logger.record("train/loss", float(history[-1].loss))
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)

    def learn(
        self: SelfMemoryPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "MemoryPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMemoryPPO:
        """Train for ``total_timesteps`` env steps; see ``stable_baselines3.PPO.learn``.

        :param total_timesteps: env steps to train for.
        :param callback: callback(s) called at every step.
        :param log_interval: log every n updates.
        :param tb_log_name: tensorboard run name.
        :param reset_num_timesteps: restart the step counter.
        :param progress_bar: show a tqdm/rich progress bar.
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    @classmethod
    def load(cls, path: Any, *args: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        """SB3's ``load``, with a clear error for a missing or truncated zip; see ``BaseAlgorithm.load``.

        :param path: the model zip (a path, or a file-like object).
        :param args: further arguments of ``BaseAlgorithm.load`` (``env``, ``device``, ...).
        :param kwargs: further keyword arguments of ``BaseAlgorithm.load``.
        """
        _check_model_file(path)
        return super().load(path, *args, **kwargs)

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:
        """SB3's ``set_parameters``; then the optimizer implementation is chosen for this machine.

        A saved optimizer state carries the ``fused`` flag of the machine that saved it; it is
        decided again here (see :meth:`MemoryActorCriticPolicy.choose_optimizer_implementation`).
        """
        super().set_parameters(*args, **kwargs)
        self.policy.choose_optimizer_implementation()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_last_memory_states"]
