"""MemoryPPO: sb3-contrib's RecurrentPPO for any memory, trained on whole chunks in one call."""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv

from sb3_memory.memory.base import index_state, state_batch_size
from sb3_memory.policies import (
    CnnGruPolicy,
    CnnGTrXLPolicy,
    CnnLstmPolicy,
    EgoNeuralMapPolicy,
    MemoryActorCriticPolicy,
    MemoryStates,
    MlpGruPolicy,
    MlpGTrXLPolicy,
    MlpLstmPolicy,
    MultiInputGruPolicy,
    MultiInputGTrXLPolicy,
    MultiInputLstmPolicy,
    NeuralMapPolicy,
)
from sb3_memory.ppo.buffers import MemoryDictRolloutBuffer, MemoryRolloutBuffer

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


class MemoryPPO(RecurrentPPO):
    """Recurrent PPO over any memory module: a drop-in for sb3-contrib's ``RecurrentPPO``.

    Takes the same arguments as ``RecurrentPPO`` (same defaults) plus ``seq_len``. Rollouts keep the
    memory states only at chunk starts; training draws minibatches of whole chunks and runs the
    memory once per minibatch, with resets at episode starts inside the chunks.

    :param policy: a memory policy: a name from :attr:`policy_aliases` (``"MlpLstmPolicy"``,
        ``"MlpGruPolicy"``, ...) or a subclass of :class:`~sb3_memory.policies.MemoryActorCriticPolicy`.
    :param env: the environment (a gymnasium env, a VecEnv or a registered id).
    :param learning_rate: learning rate, or a schedule of the remaining progress (1 to 0).
    :param n_steps: steps per env per rollout.
    :param batch_size: transitions per minibatch, rounded down to whole chunks of ``seq_len``.
    :param n_epochs: passes over the rollout per update.
    :param gamma: discount factor.
    :param gae_lambda: GAE lambda.
    :param clip_range: PPO clipping parameter (or schedule).
    :param clip_range_vf: value clipping parameter (or schedule); None disables it.
    :param normalize_advantage: normalise advantages per minibatch.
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

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {  # type: ignore[assignment]
        "MlpLstmPolicy": MlpLstmPolicy,
        "CnnLstmPolicy": CnnLstmPolicy,
        "MultiInputLstmPolicy": MultiInputLstmPolicy,
        "MlpGruPolicy": MlpGruPolicy,
        "CnnGruPolicy": CnnGruPolicy,
        "MultiInputGruPolicy": MultiInputGruPolicy,
        "MlpGTrXLPolicy": MlpGTrXLPolicy,
        "CnnGTrXLPolicy": CnnGTrXLPolicy,
        "MultiInputGTrXLPolicy": MultiInputGTrXLPolicy,
        "NeuralMapPolicy": NeuralMapPolicy,
        "EgoNeuralMapPolicy": EgoNeuralMapPolicy,
    }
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
        if env is not None:
            # Checked here so that a bad space gets a ValueError, not the base class's assert.
            env = maybe_make_env(env, verbose)
            check_spaces(env.observation_space, env.action_space)
        super().__init__(
            policy,  # type: ignore[arg-type]
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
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
        if not isinstance(seq_len, (int, np.integer)) or not 1 <= seq_len <= self.n_steps:
            raise ValueError(f"seq_len must be an integer between 1 and n_steps={self.n_steps}, got {seq_len!r}")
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
        # RecurrentPPO._setup_model sizes LSTM (h, c) states; the on-policy base builds buffer and
        # policy from the classes set above.
        OnPolicyAlgorithm._setup_model(self)
        self._last_memory_states = self.policy.initial_states(self.n_envs)
        self.clip_range = FloatSchedule(self.clip_range)
        if self.clip_range_vf is not None:
            if isinstance(self.clip_range_vf, (float, int)) and self.clip_range_vf <= 0:
                raise ValueError("clip_range_vf must be positive; pass None to disable value clipping")
            self.clip_range_vf = FloatSchedule(self.clip_range_vf)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """Fill the rollout buffer, carrying the memory states of all envs step to step.

        Overrides RecurrentPPO's, which assumes LSTM ``(h, c)`` tuples to store and to bootstrap
        timeouts with.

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
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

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

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_last_memory_states"]
