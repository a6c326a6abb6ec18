"""Actor-critic policies that put a memory between the features extractor and the heads.

``obs -> features extractor -> memory (actor) -> mlp_extractor.pi -> action distribution``
``obs -> features extractor -> memory (critic) -> mlp_extractor.vf -> value``

The policy works on flat batches whose rows are laid out **time-major**: row ``t * B + b`` is step
``t`` of sequence ``b``. While acting ``T = 1`` and ``B`` is the number of envs; in training ``B`` is
the number of chunks in a minibatch and ``T`` the chunk length. ``B`` is read from the state.
"""

from __future__ import annotations

import sys
from typing import Any, ClassVar, NamedTuple, TypeVar, cast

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

from sb3_memory.memory.base import Memory, State, state_batch_size
from sb3_memory.memory.gru import GRUMemory
from sb3_memory.memory.gtrxl import GTrXLMemory
from sb3_memory.memory.lstm import LSTMMemory
from sb3_memory.memory.neural_map import EgoNeuralMapMemory, NeuralMapMemory
from sb3_memory.observation_keys import POSITION_SIGNAL_KEYS
from sb3_memory.policy_inputs import (
    MEMORY_OPTIONS,
    check_memory_kwargs,
    check_observation_kind,
    check_policy_options,
    episode_start_tensor,
    fused_adam_available,
    prepare_state,
)

#: Every named memory policy, by name: the one table that ``MemoryPPO.policy_aliases``, the CLI and
#: the package's exports read. :func:`policy_family` and :func:`register_policy` fill it.
POLICY_ALIASES: dict[str, type[MemoryActorCriticPolicy]] = {}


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
    :param critic_memory_class: another memory architecture for the critic (the Asymmetric
        Actor-Critic of thesis §7.4.2: an LSTM policy with a GTrXL value); default the actor's.
        Needs ``enable_critic_memory=True``.
    :param critic_memory_kwargs: options of ``critic_memory_class``; default ``memory_kwargs`` when
        the critic's memory is the actor's class, else none.
    :param features_extractor_class: features extractor; defaults to
        :attr:`default_features_extractor_class`.
    :param kwargs: further options of ``ActorCriticPolicy``. With the default optimizer (Adam),
        torch's fused Adam is used where it runs on the policy's device (the same update, faster);
        the choice is made again on the machine that loads a saved model, never read from the file.
        ``optimizer_kwargs=dict(fused=False)`` (or ``True``) decides it instead.
    """

    memory_class: ClassVar[type[Memory] | None] = None
    default_features_extractor_class: ClassVar[type[BaseFeaturesExtractor]] = FlattenExtractor
    #: The memory's name in the policy names (``"Lstm"`` in ``MlpLstmPolicy``), set by :func:`policy_family`.
    family: ClassVar[str] = ""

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
        critic_memory_class: type[Memory] | None = None,
        critic_memory_kwargs: dict[str, Any] | None = None,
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
        name = type(self).__name__
        check_policy_options(name, memory_class, kwargs)
        check_memory_kwargs(memory_class, dict(memory_kwargs or {}))
        if features_extractor_class is None:
            features_extractor_class = self.default_features_extractor_class
            check_observation_kind(
                name,
                observation_space,
                features_extractor_class,
                self._sibling,
                **(kwargs.get("features_extractor_kwargs") or {}),
            )
        if shared_memory and enable_critic_memory:
            raise ValueError(
                "Choose between a shared memory, a separate critic memory or none: set enable_critic_memory=False "
                "to use a shared memory (shared_lstm=True needs enable_critic_lstm=False)."
            )
        if shared_memory and not share_features_extractor:
            raise ValueError("A shared memory needs a shared features extractor: set share_features_extractor=True.")
        if critic_memory_class is not None or critic_memory_kwargs is not None:
            if not enable_critic_memory:
                raise ValueError(
                    "critic_memory_class / critic_memory_kwargs need a critic memory: set enable_critic_memory=True."
                )
            critic_class = critic_memory_class or memory_class
            if not (isinstance(critic_class, type) and issubclass(critic_class, Memory)):
                raise ValueError(f"critic_memory_class must be a subclass of sb3_memory.memory.Memory, got {critic_class!r}")
            check_memory_kwargs(critic_class, dict(critic_memory_kwargs or {}), where="critic_memory_kwargs")
        self.critic_memory_class = critic_memory_class
        self.critic_memory_kwargs = None if critic_memory_kwargs is None else dict(critic_memory_kwargs)
        # Read by _build_mlp_extractor, which the parent constructor calls.
        self.memory_class = memory_class  # type: ignore[misc]
        self.memory_kwargs = dict(memory_kwargs or {})
        self.enable_critic_memory = enable_critic_memory
        self.shared_memory = shared_memory
        self._state_spec: tuple[th.device, State] | None = None
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            features_extractor_class=features_extractor_class,
            share_features_extractor=share_features_extractor,
            **kwargs,
        )
        self.choose_optimizer_implementation()

    @classmethod
    def _sibling(cls, kind: str) -> str:
        """The name of the policy with the same memory for ``kind`` (Mlp, Cnn, MultiInput) observations."""
        name = f"{kind}{cls.family}Policy"
        return name if cls.family and name in POLICY_ALIASES else f"a {kind}* policy"

    def choose_optimizer_implementation(self) -> None:
        """Use torch's fused Adam where it runs on this device, unless ``optimizer_kwargs`` decide.

        Fused Adam is the same update (measured 2.7x faster per step on CPU for a 256-unit LSTM
        policy). The flag lives in the optimizer's param groups, which a saved model restores as the
        saving machine had them; :meth:`MemoryPPO.set_parameters` calls this again after a load.
        """
        if type(self.optimizer) is not th.optim.Adam or "fused" in self.optimizer_kwargs:
            return
        fused = fused_adam_available(self.device.type)
        for group in self.optimizer.param_groups:
            group["fused"] = fused
            if fused:
                group["foreach"] = None  # torch refuses fused and foreach together

    def _make_memory(self, critic: bool = False) -> Memory:
        assert self.memory_class is not None
        memory_class, memory_kwargs = self.memory_class, self.memory_kwargs
        if critic and self.critic_memory_class is not None:
            memory_class, memory_kwargs = self.critic_memory_class, {}
        if critic and self.critic_memory_kwargs is not None:
            memory_kwargs = self.critic_memory_kwargs
        # features_dim is a numpy integer for MultiDiscrete / MultiBinary spaces.
        try:
            if memory_class.reads_observation:
                # Memories that read observation entries (the Neural Map's position) check the space.
                factory: Any = memory_class
                return factory(int(self.features_dim), observation_space=self.observation_space, **memory_kwargs)
            return memory_class(int(self.features_dim), **memory_kwargs)
        except TypeError as error:  # an option the memory forwards (lstm_kwargs to nn.LSTM) was refused
            raise ValueError(f"{memory_class.__name__} does not accept the options {sorted(memory_kwargs)}: {error}") from error

    def _build_mlp_extractor(self) -> None:
        # Built here, inside ActorCriticPolicy._build, so that the optimizer created there holds the
        # memory's parameters; orthogonal init (which follows) leaves the memory's own init alone.
        self.memory_actor = self._make_memory()
        self.memory_critic = self._make_memory(critic=True) if self.enable_critic_memory else None
        output_dim = self.memory_actor.output_dim
        # Without a critic memory the critic maps features to the size of the memory's output.
        self.critic = None if self.enable_critic_memory or self.shared_memory else nn.Linear(int(self.features_dim), output_dim)
        self.mlp_extractor = MlpExtractor(
            output_dim, net_arch=self.net_arch, activation_fn=self.activation_fn, device=self.device
        )
        if self.memory_critic is not None and self.memory_critic.output_dim != output_dim:
            # A critic memory of another width (Asymmetric Actor-Critic) gets a value net of its input size.
            critic_nets = MlpExtractor(
                self.memory_critic.output_dim, net_arch=self.net_arch, activation_fn=self.activation_fn, device=self.device
            )
            self.mlp_extractor.value_net, self.mlp_extractor.latent_dim_vf = critic_nets.value_net, critic_nets.latent_dim_vf

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            memory_class=self.memory_class,
            memory_kwargs=self.memory_kwargs,
            enable_critic_memory=self.enable_critic_memory,
            shared_memory=self.shared_memory,
            share_features_extractor=self.share_features_extractor,
        )
        if self.critic_memory_class is not None or self.critic_memory_kwargs is not None:
            data.update(critic_memory_class=self.critic_memory_class, critic_memory_kwargs=self.critic_memory_kwargs)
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
        :param state: the state returned by the previous call, or None for the initial state. It is
            the memory's own state (tensors on the policy's device, batch first, e.g. an
            :class:`~sb3_memory.memory.lstm.LSTMState` ``(h, c)`` of ``[n_envs, n_layers, H]``); numpy
            arrays of the same layout are accepted too.
        :param episode_start: ``[n_envs]`` booleans (or 0/1), True where a new episode starts (the
            state is reset there).
        :param deterministic: take the mode of the action distribution.
        :return: the actions (numpy) and the new actor state (as ``state``).
        """
        self.set_training_mode(False)
        obs_tensor, vectorized_env = self.obs_to_tensor(observation)
        first = next(iter(obs_tensor.values())) if isinstance(obs_tensor, dict) else obs_tensor
        n_envs = int(first.shape[0])
        if state is None:
            state = self.memory_actor.initial_state(n_envs, self.device)
        else:
            state = prepare_state(state, self._predict_state_spec(), n_envs, self.device)
        starts = episode_start_tensor(episode_start, n_envs, self.device)
        with th.no_grad():
            actions_tensor, new_state = self._predict(obs_tensor, state, starts, deterministic=deterministic)
        actions = actions_tensor.cpu().numpy().reshape((-1, *self.action_space.shape))  # type: ignore[misc, arg-type]
        if isinstance(self.action_space, spaces.Box):
            if self.squash_output:
                actions = self.unscale_action(actions)
            else:
                actions = np.clip(actions, self.action_space.low, self.action_space.high)
        if not vectorized_env:
            actions = actions.squeeze(axis=0)
        return actions, new_state

    def _predict_state_spec(self) -> State:
        """The actor memory's initial state for one env, built once per device: what states must look like."""
        if self._state_spec is None or self._state_spec[0] != self.device:
            self._state_spec = (self.device, self.memory_actor.initial_state(1, self.device))
        return self._state_spec[1]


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
        generic = sorted(set(kwargs) & set(MEMORY_OPTIONS))
        if generic:
            raise ValueError(
                f"{type(self).__name__} takes sb3-contrib's option names, not {generic}: lstm_hidden_size, n_lstm_layers, "
                "lstm_kwargs=dict(...) (further options of the recurrent module), shared_lstm and enable_critic_lstm"
            )
        self.lstm_hidden_size = lstm_hidden_size
        self.n_lstm_layers = n_lstm_layers
        self.lstm_kwargs = dict(lstm_kwargs or {})
        memory_class = type(self).memory_class
        if memory_class is not None:
            check_memory_kwargs(memory_class, self.lstm_kwargs, where="lstm_kwargs")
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


_OBSERVATION_KINDS: dict[str, tuple[type[BaseFeaturesExtractor], str]] = {
    "Mlp": (FlattenExtractor, "vector observations"),
    "Cnn": (NatureCNN, "image observations (``NatureCNN`` features)"),
    "MultiInput": (CombinedExtractor, "Dict observations (``CombinedExtractor`` features)"),
}


PolicyClass = TypeVar("PolicyClass", bound=type["MemoryActorCriticPolicy"])


def register_policy(policy_class: PolicyClass) -> PolicyClass:
    """Add a policy class to :data:`POLICY_ALIASES` under its class name; returns the class."""
    if policy_class.__name__ in POLICY_ALIASES:
        raise ValueError(f"a policy named {policy_class.__name__!r} is registered already")
    POLICY_ALIASES[policy_class.__name__] = policy_class
    return policy_class


def policy_family(
    family: str,
    memory_class: type[Memory],
    base: type[MemoryActorCriticPolicy] = MemoryActorCriticPolicy,
    doc: str = "",
    module: str | None = None,
) -> tuple[type[MemoryActorCriticPolicy], ...]:
    """The ``Mlp``, ``Cnn`` and ``MultiInput`` policies of one memory, registered in :data:`POLICY_ALIASES`.

    A new memory architecture is one file in ``memory/`` and one line here::

        MlpFooPolicy, CnnFooPolicy, MultiInputFooPolicy = policy_family("Foo", FooMemory)

    :param family: the memory's name inside the policy names (``"Lstm"`` gives ``MlpLstmPolicy``).
    :param memory_class: the memory.
    :param base: the policy class they subclass (:class:`RnnActorCriticPolicy` for sb3-contrib's
        option names).
    :param doc: what the policies are, the first words of their docstrings.
    :param module: the module the classes are assigned in, under their names; by default the
        caller's (as ``collections.namedtuple`` does), so that pickling finds them by name.
    :return: the three classes, in the order Mlp, Cnn, MultiInput.
    """
    module = module or sys._getframe(1).f_globals.get("__name__", "__main__")
    classes = []
    for kind, (extractor, inputs) in _OBSERVATION_KINDS.items():
        name = f"{kind}{family}Policy"
        namespace = {
            "__module__": module,
            "__qualname__": name,  # so that pickling (model.zip) finds the class by name in its module
            "__doc__": f"{doc} for {inputs}; its options: :class:`{base.__name__}`.",
            "memory_class": memory_class,
            "default_features_extractor_class": extractor,
            "family": family,
        }
        classes.append(register_policy(type(name, (base,), namespace)))
    return tuple(classes)


MlpLstmPolicy, CnnLstmPolicy, MultiInputLstmPolicy = policy_family(
    "Lstm", LSTMMemory, RnnActorCriticPolicy, "LSTM policy (as sb3-contrib's ``MlpLstmPolicy``)"
)
MlpGruPolicy, CnnGruPolicy, MultiInputGruPolicy = policy_family(
    "Gru", GRUMemory, RnnActorCriticPolicy, "GRU policy (the LSTM policies' options)"
)
# The GTrXL's options go in memory_kwargs (see GTrXLMemory), e.g. dict(d_model=128, mem_len=64). As
# for the recurrent policies, the critic has a memory of its own by default, which doubles the
# acting cost and the stored state; enable_critic_memory=False or shared_memory=True halve both.
MlpGTrXLPolicy, CnnGTrXLPolicy, MultiInputGTrXLPolicy = policy_family(
    "GTrXL", GTrXLMemory, doc="Gated Transformer-XL policy (thesis ch. 6; options in ``memory_kwargs``)"
)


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


@register_policy
class NeuralMapPolicy(MemoryActorCriticPolicy):
    """Neural Map policy (thesis ch. 2) for Dict observations with a ``"position"`` entry.

    The memory's options go in ``memory_kwargs`` (see :class:`~sb3_memory.memory.neural_map.NeuralMapMemory`)::

        env = make_vec_env("sb3_memory/GoalSearch-v0", n_envs=8, env_kwargs=dict(position_signals=True))
        MemoryPPO("NeuralMapPolicy", env, policy_kwargs=dict(memory_kwargs=dict(map_size=8, write="gru")))

    The features leave out the position signals (:class:`MapInputExtractor`).
    """

    memory_class = NeuralMapMemory
    default_features_extractor_class = MapInputExtractor


@register_policy
class EgoNeuralMapPolicy(NeuralMapPolicy):
    """Ego-centric Neural Map policy (thesis §2.3) for Dict observations with an ``"ego_motion"`` entry.

    Options in ``memory_kwargs`` (see :class:`~sb3_memory.memory.neural_map.EgoNeuralMapMemory`).
    """

    memory_class = EgoNeuralMapMemory
