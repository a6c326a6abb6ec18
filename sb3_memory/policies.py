"""Actor-critic policies that put a memory between the features extractor and the heads.

``obs -> features extractor -> memory (actor) -> mlp_extractor.pi -> action distribution``
``obs -> features extractor -> memory (critic) -> mlp_extractor.vf -> value``

The policy works on flat batches whose rows are laid out **time-major**: row ``t * B + b`` is step
``t`` of sequence ``b``. While acting ``T = 1`` and ``B`` is the number of envs; in training ``B`` is
the number of chunks in a minibatch and ``T`` the chunk length. ``B`` is read from the state.
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    MlpExtractor,
    NatureCNN,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule, TensorDict
from torch import nn

from sb3_memory.observation_keys import POSITION_SIGNAL_KEYS
from sb3_memory.memory.base import (
    Memory,
    State,
    map_state,
    state_batch_size,
    state_to_numpy,
    state_to_tensor,
)
from sb3_memory.memory.gru import GRUMemory
from sb3_memory.memory.gtrxl import GTrXLMemory
from sb3_memory.memory.lstm import LSTMMemory
from sb3_memory.memory.neural_map import EgoNeuralMapMemory, NeuralMapMemory


class MemoryStates(NamedTuple):
    """The memory states of a policy: actor and critic.

    :param pi: state of the actor's memory.
    :param vf: state of the critic's memory; ``()`` when the critic has no memory of its own
        (``shared_memory`` or ``enable_critic_memory=False``).
    """

    pi: Any  # State
    vf: Any  # State, or () without a critic memory


class MemoryActorCriticPolicy(ActorCriticPolicy):
    """Actor-critic policy with a memory module (any :class:`~sb3_memory.memory.base.Memory`).

    Takes every option of SB3's ``ActorCriticPolicy`` (``net_arch``, ``activation_fn``,
    ``features_extractor_class``, ...) as keyword arguments, plus:

    :param observation_space: observation space.
    :param action_space: action space.
    :param lr_schedule: learning-rate schedule.
    :param memory_class: the memory architecture; defaults to the class attribute of the same name.
    :param memory_kwargs: keyword arguments for ``memory_class(input_dim, **memory_kwargs)``.
    :param enable_critic_memory: give the critic a memory of its own (default), as sb3-contrib's
        ``enable_critic_lstm``.
    :param shared_memory: the critic reads the actor memory's output, detached (only the actor's
        gradient trains the memory); requires ``enable_critic_memory=False``.
    :param features_extractor_class: features extractor; defaults to
        :attr:`default_features_extractor_class`.
    :param kwargs: further options of ``ActorCriticPolicy``.
    """

    memory_class: ClassVar[type[Memory] | None] = None
    default_features_extractor_class: ClassVar[type[BaseFeaturesExtractor]] = FlattenExtractor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *,
        memory_class: type[Memory] | None = None,
        memory_kwargs: dict[str, Any] | None = None,
        enable_critic_memory: bool = True,
        shared_memory: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        share_features_extractor: bool = True,
        **kwargs: Any,
    ) -> None:
        memory_class = memory_class or type(self).memory_class
        if not (isinstance(memory_class, type) and issubclass(memory_class, Memory)):
            raise ValueError(
                f"memory_class must be a subclass of sb3_memory.memory.Memory, got {memory_class!r}; "
                "pass memory_class=... or use one of the named policies (MlpLstmPolicy, MlpGruPolicy, ...)"
            )
        if shared_memory and enable_critic_memory:
            raise ValueError(
                "Choose between a shared memory, a separate critic memory or none: set enable_critic_memory=False "
                "to use a shared memory (shared_lstm=True needs enable_critic_lstm=False)."
            )
        if shared_memory and not share_features_extractor:
            raise ValueError("A shared memory needs a shared features extractor: set share_features_extractor=True.")
        # Read by _build_mlp_extractor, which the parent constructor calls.
        self.memory_class = memory_class  # type: ignore[misc]
        self.memory_kwargs = dict(memory_kwargs or {})
        self.enable_critic_memory = enable_critic_memory
        self.shared_memory = shared_memory
        default_optimizer = (
            kwargs.get("optimizer_class", th.optim.Adam) is th.optim.Adam and kwargs.get("optimizer_kwargs") is None
        )
        if default_optimizer and _fused_adam_available():
            # SB3's default (Adam, eps=1e-5) in torch's fused implementation: the same update,
            # measured 2.7x faster per step on CPU for a 256-unit LSTM policy.
            kwargs["optimizer_kwargs"] = {"eps": 1e-5, "fused": True}
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            features_extractor_class=features_extractor_class or self.default_features_extractor_class,
            share_features_extractor=share_features_extractor,
            **kwargs,
        )

    def _make_memory(self) -> Memory:
        assert self.memory_class is not None
        try:
            # features_dim is a numpy integer for MultiDiscrete / MultiBinary spaces.
            if self.memory_class.reads_observation:
                # Memories that read observation entries (the Neural Map's position) check the space.
                factory: Any = self.memory_class
                return factory(int(self.features_dim), observation_space=self.observation_space, **self.memory_kwargs)
            return self.memory_class(int(self.features_dim), **self.memory_kwargs)
        except TypeError as error:
            raise ValueError(
                f"{self.memory_class.__name__} does not accept the options {sorted(self.memory_kwargs)}: {error}"
            ) from error

    def _build_mlp_extractor(self) -> None:
        # Built here, inside ActorCriticPolicy._build, so that the optimizer created there holds the
        # memory's parameters; orthogonal init (which follows) leaves the memory's own init alone.
        self.memory_actor = self._make_memory()
        self.memory_critic = self._make_memory() if self.enable_critic_memory else None
        output_dim = self.memory_actor.output_dim
        # Without a critic memory the critic maps features to the size of the memory's output.
        self.critic = None if self.enable_critic_memory or self.shared_memory else nn.Linear(int(self.features_dim), output_dim)
        self.mlp_extractor = MlpExtractor(
            output_dim, net_arch=self.net_arch, activation_fn=self.activation_fn, device=self.device
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            memory_class=self.memory_class,
            memory_kwargs=self.memory_kwargs,
            enable_critic_memory=self.enable_critic_memory,
            shared_memory=self.shared_memory,
            share_features_extractor=self.share_features_extractor,
        )
        return data

    # --- states --------------------------------------------------------------------------------

    def initial_states(self, n_envs: int) -> MemoryStates:
        """Episode-start states of actor and critic for ``n_envs`` envs."""
        vf = self.memory_critic.initial_state(n_envs, self.device) if self.memory_critic is not None else ()
        return MemoryStates(self.memory_actor.initial_state(n_envs, self.device), vf)

    @staticmethod
    def _run_memory(
        memory: Memory,
        features: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        return_state: bool = True,
        obs: PyTorchObs | None = None,
    ) -> tuple[th.Tensor, State | None]:
        """Run ``memory`` on time-major flat features ``[T * B, D]``; returns ``[T * B, H]``.

        :param obs: the observations, for the entries the memory reads as side inputs.
        """
        n_seq = state_batch_size(state)
        if n_seq is None or features.shape[0] % n_seq != 0:
            raise ValueError(f"{features.shape[0]} observations cannot be split into sequences for a state of batch size {n_seq}")
        x = features.reshape(-1, n_seq, features.shape[-1])
        side: dict[str, th.Tensor] = {}
        if memory.side_inputs:
            assert isinstance(obs, dict), "a memory with side inputs is built only for Dict observations"
            side = {key: obs[key].float().reshape(x.shape[0], n_seq, -1) for key in memory.side_inputs}
        y, new_state = memory(x, state, episode_starts.reshape(-1, n_seq).float(), return_state=return_state, **side)
        return y.reshape(-1, y.shape[-1]), new_state

    def _latents(
        self, obs: PyTorchObs, states: MemoryStates, episode_starts: th.Tensor, return_state: bool = True
    ) -> tuple[th.Tensor, th.Tensor, MemoryStates]:
        """Latent codes of actor and critic (after the mlp_extractor) and the new states."""
        features = self.extract_features(obs)
        pi_features, vf_features = cast(
            tuple[th.Tensor, th.Tensor], (features, features) if self.share_features_extractor else features
        )
        latent_pi, pi_state = self._run_memory(self.memory_actor, pi_features, states.pi, episode_starts, return_state, obs)
        vf_state: State | None = ()
        if self.memory_critic is not None:
            latent_vf, vf_state = self._run_memory(self.memory_critic, vf_features, states.vf, episode_starts, return_state, obs)
        elif self.shared_memory:
            latent_vf = latent_pi.detach()
        else:
            assert self.critic is not None
            latent_vf = self.critic(vf_features)
        new_states = MemoryStates(pi_state, vf_state)
        return self.mlp_extractor.forward_actor(latent_pi), self.mlp_extractor.forward_critic(latent_vf), new_states  # type: ignore[arg-type]

    # --- the calls MemoryPPO makes -------------------------------------------------------------

    def forward(  # type: ignore[override]
        self, obs: PyTorchObs, states: MemoryStates, episode_starts: th.Tensor, deterministic: bool = False
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, MemoryStates]:
        """One acting step for all envs.

        :param obs: observations of ``n_envs`` envs.
        :param states: states before this step.
        :param episode_starts: ``[n_envs]``, 1 where the observation is the first of an episode.
        :param deterministic: take the mode of the action distribution.
        :return: actions, values ``[n_envs, 1]``, log-probabilities ``[n_envs]`` and the new states.
        """
        latent_pi, latent_vf, new_states = self._latents(obs, states, episode_starts)
        values = self.value_net(latent_vf)
        distribution = self._get_action_dist_from_latent(latent_pi)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        actions = actions.reshape((-1, *self.action_space.shape))  # type: ignore[misc]
        return actions, values, log_prob, new_states

    def evaluate_actions(  # type: ignore[override]
        self, obs: PyTorchObs, actions: th.Tensor, states: MemoryStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        """Values, log-probabilities and entropies of whole chunks, in one batched memory call.

        :param obs: time-major flat observations ``[T * B, ...]``.
        :param actions: the actions taken, ``[T * B, ...]``.
        :param states: states at the chunk starts, batch size ``B``.
        :param episode_starts: ``[T * B]``.
        """
        latent_pi, latent_vf, _ = self._latents(obs, states, episode_starts, return_state=False)
        distribution = self._get_action_dist_from_latent(latent_pi)
        return self.value_net(latent_vf), distribution.log_prob(actions), distribution.entropy()

    def predict_values(  # type: ignore[override]
        self, obs: PyTorchObs, states: MemoryStates, episode_starts: th.Tensor
    ) -> th.Tensor:
        """Values ``[N, 1]`` from the critic's path only (used for bootstrapping)."""
        features = super(ActorCriticPolicy, self).extract_features(obs, self.vf_features_extractor)
        if self.memory_critic is not None:
            latent_vf, _ = self._run_memory(self.memory_critic, features, states.vf, episode_starts, False, obs)
        elif self.shared_memory:
            latent_pi, _ = self._run_memory(self.memory_actor, features, states.pi, episode_starts, False, obs)
            latent_vf = latent_pi.detach()
        else:
            assert self.critic is not None
            latent_vf = self.critic(features)
        return self.value_net(self.mlp_extractor.forward_critic(latent_vf))

    def get_distribution(  # type: ignore[override]
        self, obs: PyTorchObs, state: State, episode_starts: th.Tensor
    ) -> tuple[Distribution, State]:
        """Action distribution and new actor state, from the actor's path only."""
        features = super(ActorCriticPolicy, self).extract_features(obs, self.pi_features_extractor)
        latent_pi, new_state = self._run_memory(self.memory_actor, features, state, episode_starts, True, obs)
        return self._get_action_dist_from_latent(self.mlp_extractor.forward_actor(latent_pi)), new_state  # type: ignore[return-value]

    def _predict(  # type: ignore[override]
        self, observation: PyTorchObs, state: State, episode_starts: th.Tensor, deterministic: bool = False
    ) -> tuple[th.Tensor, State]:
        distribution, new_state = self.get_distribution(observation, state, episode_starts)
        return distribution.get_actions(deterministic=deterministic), new_state

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: State | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, State]:
        """Actions for observations, carrying the actor's memory state.

        :param observation: one observation or a batch of ``n_envs``.
        :param state: the state returned by the previous call (numpy arrays, batch first), or None
            for the initial state.
        :param episode_start: ``[n_envs]``, True where a new episode starts (the state is reset).
        :param deterministic: take the mode of the action distribution.
        :return: the actions and the new actor state (numpy arrays).
        """
        self.set_training_mode(False)
        obs_tensor, vectorized_env = self.obs_to_tensor(observation)
        first = next(iter(obs_tensor.values())) if isinstance(obs_tensor, dict) else obs_tensor
        n_envs = int(first.shape[0])
        expected = self.memory_actor.initial_state(n_envs, self.device)
        if state is None:
            state_tensor = expected
        else:
            state_tensor = state_to_tensor(state, self.device)
            _check_state_matches(state_tensor, expected, n_envs)
        if episode_start is None:
            episode_start = np.zeros(n_envs, dtype=bool)
        episode_start = np.asarray(episode_start).reshape(-1)
        if episode_start.shape[0] != n_envs:
            raise ValueError(f"episode_start has {episode_start.shape[0]} entries for {n_envs} observations")

        with th.no_grad():
            starts = th.as_tensor(episode_start, dtype=th.float32, device=self.device)
            actions_tensor, new_state = self._predict(obs_tensor, state_tensor, starts, deterministic=deterministic)
        actions = actions_tensor.cpu().numpy().reshape((-1, *self.action_space.shape))  # type: ignore[misc, arg-type]
        if isinstance(self.action_space, spaces.Box):
            if self.squash_output:
                actions = self.unscale_action(actions)
            else:
                actions = np.clip(actions, self.action_space.low, self.action_space.high)
        if not vectorized_env:
            actions = actions.squeeze(axis=0)
        return actions, state_to_numpy(new_state)


@functools.cache
def _fused_adam_available() -> bool:
    """Whether this torch has a fused Adam for CPU tensors (torch >= 2.4)."""
    try:
        th.optim.Adam([nn.Parameter(th.zeros(1))], fused=True)
    except (RuntimeError, TypeError, ValueError):
        return False
    return True


def _check_state_matches(state: State, expected: State, n_envs: int) -> None:
    """Raise a ValueError that says what is wrong when ``state`` does not fit ``expected``."""

    def compare(given: th.Tensor, wanted: th.Tensor) -> th.Tensor:
        if given.shape[0] != n_envs:
            raise ValueError(
                f"the state passed to predict is for {given.shape[0]} envs but {n_envs} observations were given; "
                "pass the state returned for the same envs, or state=None to start from the initial state"
            )
        if given.shape != wanted.shape:
            raise ValueError(f"a state tensor has shape {tuple(given.shape)}, expected {tuple(wanted.shape)}")
        return given

    try:
        map_state(compare, state, expected)
    except (KeyError, IndexError, TypeError) as error:
        raise ValueError(f"the state passed to predict does not have the structure of this policy's memory: {error}") from error


class RnnActorCriticPolicy(MemoryActorCriticPolicy):
    """A recurrent policy with sb3-contrib's option names, so ``RecurrentPPO`` kwargs run unchanged.

    :param observation_space: observation space.
    :param action_space: action space.
    :param lr_schedule: learning-rate schedule.
    :param lstm_hidden_size: units per recurrent layer (also for the GRU).
    :param n_lstm_layers: number of recurrent layers.
    :param shared_lstm: the critic reuses the actor's memory output, detached; needs
        ``enable_critic_lstm=False``.
    :param enable_critic_lstm: the critic has a recurrent memory of its own.
    :param lstm_kwargs: further keyword arguments of the recurrent module (``nn.LSTM``'s for the
        LSTM; ``bias`` and ``dropout`` for the GRU).
    :param kwargs: further options of ``ActorCriticPolicy``.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *,
        lstm_hidden_size: int = 256,
        n_lstm_layers: int = 1,
        shared_lstm: bool = False,
        enable_critic_lstm: bool = True,
        lstm_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        self.lstm_hidden_size = lstm_hidden_size
        self.n_lstm_layers = n_lstm_layers
        self.lstm_kwargs = dict(lstm_kwargs or {})
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            memory_kwargs=dict(hidden_size=lstm_hidden_size, num_layers=n_lstm_layers, **self.lstm_kwargs),
            shared_memory=shared_lstm,
            enable_critic_memory=enable_critic_lstm,
            **kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in ("memory_class", "memory_kwargs", "enable_critic_memory", "shared_memory"):
            data.pop(key)
        data.update(
            lstm_hidden_size=self.lstm_hidden_size,
            n_lstm_layers=self.n_lstm_layers,
            shared_lstm=self.shared_memory,
            enable_critic_lstm=self.enable_critic_memory,
            lstm_kwargs=self.lstm_kwargs,
        )
        return data


class MlpLstmPolicy(RnnActorCriticPolicy):
    """LSTM policy for vector observations (as sb3-contrib's ``MlpLstmPolicy``)."""

    memory_class = LSTMMemory


class CnnLstmPolicy(MlpLstmPolicy):
    """LSTM policy for image observations (``NatureCNN`` features)."""

    default_features_extractor_class = NatureCNN


class MultiInputLstmPolicy(MlpLstmPolicy):
    """LSTM policy for Dict observations (``CombinedExtractor`` features)."""

    default_features_extractor_class = CombinedExtractor


class MlpGruPolicy(RnnActorCriticPolicy):
    """GRU policy for vector observations; takes the same options as :class:`MlpLstmPolicy`."""

    memory_class = GRUMemory


class CnnGruPolicy(MlpGruPolicy):
    """GRU policy for image observations (``NatureCNN`` features)."""

    default_features_extractor_class = NatureCNN


class MultiInputGruPolicy(MlpGruPolicy):
    """GRU policy for Dict observations (``CombinedExtractor`` features)."""

    default_features_extractor_class = CombinedExtractor


class MlpGTrXLPolicy(MemoryActorCriticPolicy):
    """Gated Transformer-XL policy for vector observations (thesis ch. 6).

    The memory's options go in ``memory_kwargs`` (see :class:`~sb3_memory.memory.gtrxl.GTrXLMemory`)::

        MemoryPPO("MlpGTrXLPolicy", env, policy_kwargs=dict(memory_kwargs=dict(d_model=128, mem_len=64)))

    As for the recurrent policies, the critic has a memory of its own by default
    (``enable_critic_memory=True``), which doubles the acting cost and the stored state;
    ``enable_critic_memory=False`` (a feed-forward critic) or ``shared_memory=True`` halve both.
    """

    memory_class = GTrXLMemory


class CnnGTrXLPolicy(MlpGTrXLPolicy):
    """Gated Transformer-XL policy for image observations (``NatureCNN`` features)."""

    default_features_extractor_class = NatureCNN


class MultiInputGTrXLPolicy(MlpGTrXLPolicy):
    """Gated Transformer-XL policy for Dict observations (``CombinedExtractor`` features)."""

    default_features_extractor_class = CombinedExtractor


class MapInputExtractor(CombinedExtractor):
    """SB3's ``CombinedExtractor`` over a Dict observation minus the entries a map memory reads itself.

    The Neural Map is told where the agent is through its write address, not through its input
    (the thesis's "Neural Map" rows; its "+ Pos" rows also feed the position: ``exclude=()``).

    :param observation_space: a Dict space.
    :param exclude: keys left out of the features (default the position signals of the env suite).
    :param kwargs: further options of ``CombinedExtractor`` (``cnn_output_dim``, ``normalized_image``).
    """

    def __init__(self, observation_space: spaces.Dict, exclude: tuple[str, ...] = POSITION_SIGNAL_KEYS, **kwargs: Any) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(
                f"the Neural Map policies need Dict observations with the position signals, got {observation_space}: "
                "build the env with position_signals=True (e.g. gym.make('sb3_memory/GoalSearch-v0', position_signals=True))"
            )
        kept = spaces.Dict({key: space for key, space in observation_space.spaces.items() if key not in exclude})
        if not kept.spaces:
            raise ValueError(f"the observation has no entry besides {sorted(exclude)}: nothing is left to embed")
        super().__init__(kept, **kwargs)

    def forward(self, observations: TensorDict) -> th.Tensor:  # type: ignore[override]
        return super().forward({key: observations[key] for key in self.extractors})


class NeuralMapPolicy(MemoryActorCriticPolicy):
    """Neural Map policy (thesis ch. 2) for Dict observations with a ``"position"`` entry.

    The memory's options go in ``memory_kwargs`` (see :class:`~sb3_memory.memory.neural_map.NeuralMapMemory`)::

        env = make_vec_env("sb3_memory/GoalSearch-v0", n_envs=8, env_kwargs=dict(position_signals=True))
        MemoryPPO("NeuralMapPolicy", env, policy_kwargs=dict(memory_kwargs=dict(map_size=8, write="gru")))

    The features leave out the position signals (:class:`MapInputExtractor`).
    """

    memory_class = NeuralMapMemory
    default_features_extractor_class = MapInputExtractor


class EgoNeuralMapPolicy(NeuralMapPolicy):
    """Ego-centric Neural Map policy (thesis §2.3) for Dict observations with an ``"ego_motion"`` entry.

    Options in ``memory_kwargs`` (see :class:`~sb3_memory.memory.neural_map.EgoNeuralMapMemory`).
    """

    memory_class = EgoNeuralMapMemory
