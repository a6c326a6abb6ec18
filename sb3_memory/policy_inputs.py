"""What a memory policy checks in its inputs: constructor options, spaces, ``predict``'s state and starts.

Each check raises a ``ValueError`` that says what to change, before torch sees a wrong shape.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, FlattenExtractor, NatureCNN
from torch import nn

from sb3_memory.memory.base import Memory, State, map_state

#: sb3-contrib's option names of its recurrent policies, taken by the LSTM and GRU policies only.
RNN_OPTIONS = ("lstm_hidden_size", "n_lstm_layers", "shared_lstm", "enable_critic_lstm", "lstm_kwargs")
#: The generic options that the LSTM and GRU policies spell in sb3-contrib's words instead.
MEMORY_OPTIONS = ("memory_class", "memory_kwargs", "shared_memory", "enable_critic_memory")
#: NatureCNN's smallest image side: three convolutions (8/4, 4/2, 3/1) must leave one pixel.
NATURE_CNN_MIN_SIDE = 36


def constructor_options(cls: type) -> list[str]:
    """The keyword arguments ``cls.__init__`` names (without ``self`` and ``*args`` / ``**kwargs``)."""
    parameters = inspect.signature(cls.__init__).parameters.values()  # type: ignore[misc]
    return [p.name for p in parameters if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def memory_options(memory_class: type[Memory]) -> list[str]:
    """The options a memory takes in ``memory_kwargs`` (its constructor's, less what the policy passes)."""
    return [name for name in constructor_options(memory_class) if name not in ("input_dim", "observation_space")]


def check_policy_options(policy_name: str, memory_class: type[Memory], options: dict[str, Any]) -> None:
    """Refuse options of another memory kind, or of none, with the options this policy takes.

    :param policy_name: the policy class's name, for the message.
    :param memory_class: its memory.
    :param options: the keyword arguments left for ``ActorCriticPolicy`` (after the memory's own).
    """
    takes = f"{memory_class.__name__} takes {memory_options(memory_class)} in memory_kwargs=dict(...)"
    misplaced = sorted(set(options) & set(RNN_OPTIONS))
    if misplaced:
        raise ValueError(
            f"{policy_name} does not take {misplaced}: those are the LSTM and GRU policies' options. {takes}; "
            "the critic's memory is set with enable_critic_memory=... and shared_memory=..."
        )
    generic = set(constructor_options(ActorCriticPolicy)) - {"observation_space", "action_space", "lr_schedule"}
    unknown = sorted(set(options) - generic)
    if unknown:
        raise ValueError(
            f"{policy_name} does not take the options {unknown}. {takes}, and every option of SB3's "
            f"ActorCriticPolicy: {sorted(generic)}"
        )


def check_memory_kwargs(memory_class: type[Memory], memory_kwargs: dict[str, Any], where: str = "memory_kwargs") -> None:
    """Refuse keys that the memory's constructor does not take, listing those it does.

    :param where: how the user passed them (``memory_kwargs`` or ``lstm_kwargs``), for the message.
    """
    parameters = inspect.signature(memory_class.__init__).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in parameters):
        return  # the memory forwards further options (LSTMMemory to nn.LSTM) and checks them itself
    unknown = sorted(set(memory_kwargs) - set(memory_options(memory_class)))
    if unknown:
        raise ValueError(
            f"{memory_class.__name__} does not take {unknown} in {where}; its options are {memory_options(memory_class)}"
        )


def check_observation_kind(
    policy_name: str,
    observation_space: spaces.Space,
    extractor: type[BaseFeaturesExtractor],
    sibling: Any,
    **extractor_kwargs: Any,
) -> None:
    """Refuse an observation space that the policy's default features extractor cannot embed.

    :param policy_name: the policy class's name.
    :param observation_space: the policy's observation space (images already channel-first).
    :param extractor: the default features extractor of the policy (checked only when the user
        did not pass one, and only for SB3's three standard extractors).
    :param sibling: ``sibling(kind)`` names the policy of the same memory for ``"Mlp"``, ``"Cnn"``
        or ``"MultiInput"`` observations.
    :param extractor_kwargs: the extractor's options (``normalized_image``).
    """
    if extractor not in (FlattenExtractor, NatureCNN, CombinedExtractor):
        return  # a specialised extractor (the Neural Map's) checks the space itself
    is_dict = isinstance(observation_space, spaces.Dict)
    if isinstance(observation_space, spaces.Dict) and not issubclass(extractor, CombinedExtractor):
        raise ValueError(
            f"{policy_name} embeds a single Box observation, but the observation space is a Dict "
            f"({sorted(observation_space.spaces)}): use {sibling('MultiInput')} (a MetaEpisode wrapper makes "
            "Dict observations), or flatten the observation with gymnasium.wrappers.FlattenObservation"
        )
    if not is_dict and issubclass(extractor, CombinedExtractor):
        raise ValueError(
            f"{policy_name} embeds Dict observations, but the observation space is {observation_space}: "
            f"use {sibling('Cnn') if is_image_space(observation_space, check_channels=False) else sibling('Mlp')}"
        )
    if issubclass(extractor, NatureCNN):
        normalized = bool(extractor_kwargs.get("normalized_image", False))
        if not is_image_space(observation_space, check_channels=False, normalized_image=normalized):
            raise ValueError(
                f"{policy_name} embeds images (a uint8 Box of shape [C, H, W] or [H, W, C]), but the observation "
                f"space is {observation_space}: use {sibling('Mlp')} for vector observations"
            )
        side = min(observation_space.shape[1:])  # type: ignore[index]
        if side < NATURE_CNN_MIN_SIDE:
            raise ValueError(
                f"{policy_name}'s NatureCNN needs images of at least {NATURE_CNN_MIN_SIDE}x{NATURE_CNN_MIN_SIDE} pixels, "
                f"got {list(observation_space.shape)}: enlarge the images (sb3_memory/ColorChoice-v0 and "  # type: ignore[arg-type]
                f"MetaFetch-v0 take image_scale=k), pass a smaller features_extractor_class, or use {sibling('Mlp')}"
            )


@functools.cache
def fused_adam_available(device_type: str) -> bool:
    """Whether torch's fused Adam runs here for tensors of ``device_type`` (one real step is tried)."""
    try:
        parameter = nn.Parameter(th.zeros(1, device=device_type))
        optimizer = th.optim.Adam([parameter], fused=True)
        parameter.grad = th.ones_like(parameter)
        optimizer.step()
    except (RuntimeError, TypeError, ValueError, NotImplementedError):
        return False
    return True


def episode_start_tensor(episode_start: Any, n_envs: int, device: th.device) -> th.Tensor:
    """``predict``'s ``episode_start`` as a float ``[n_envs]`` tensor of 0s and 1s.

    :param episode_start: None (no episode starts), or one bool / 0-1 value per env.
    """
    if episode_start is None:
        return th.zeros(n_envs, device=device)
    starts = np.asarray(episode_start).reshape(-1)
    if starts.shape[0] != n_envs:
        raise ValueError(f"episode_start has {starts.shape[0]} entries for {n_envs} observations")
    if starts.dtype != np.bool_ and not np.isin(starts, (0, 1)).all():
        raise ValueError(f"episode_start must hold booleans or 0/1 (True where an episode starts), got {starts.tolist()}")
    return th.as_tensor(starts.astype(np.float32, copy=False), device=device)


def _containers_match(given: Any, expected: Any) -> bool:
    """The same nesting of tuples / lists / dicts with the exact same container types."""
    if isinstance(expected, th.Tensor):
        return isinstance(given, (th.Tensor, np.ndarray))
    if type(given) is not type(expected) or len(given) != len(expected):
        return False
    if isinstance(expected, dict):
        return given.keys() == expected.keys() and all(_containers_match(given[k], expected[k]) for k in expected)
    return all(_containers_match(g, e) for g, e in zip(given, expected, strict=True))


def prepare_state(state: State, spec: State, n_envs: int, device: th.device) -> State:
    """``predict``'s state, checked against ``spec`` and moved to ``device`` only where needed.

    A state that :meth:`predict` returned passes through untouched (no copy, same dtypes), which
    keeps memories' in-place fast paths; numpy arrays are converted to the spec's dtype.

    :param state: the state passed by the user.
    :param spec: the memory's initial state for one env (``initial_state(1)``).
    :param n_envs: the number of observations of this call.
    """
    if not _containers_match(state, spec):
        raise ValueError(
            f"the state passed to predict does not have the structure of this policy's memory "
            f"({type(spec).__name__} of {_describe(spec)}, got {type(state).__name__} of {_describe(state)}). "
            "Pass the state returned by the previous predict call, or None to start from the initial state; "
            "note that sb3-contrib's RecurrentPPO states are (n_layers, n_envs, hidden) and not MemoryPPO's"
        )

    def convert(given: Any, wanted: th.Tensor) -> th.Tensor:
        if given.shape[0] != n_envs:
            raise ValueError(
                f"the state passed to predict is for {given.shape[0]} envs but {n_envs} observations were given; "
                "pass the state returned for the same envs, or state=None to start from the initial state"
            )
        if tuple(given.shape[1:]) != tuple(wanted.shape[1:]):
            raise ValueError(
                f"a state tensor has shape {tuple(given.shape)}, expected {(n_envs, *wanted.shape[1:])} (batch first; "
                "sb3-contrib's RecurrentPPO states are (n_layers, n_envs, hidden) and not MemoryPPO's)"
            )
        if isinstance(given, th.Tensor) and given.device == device and given.dtype == wanted.dtype:
            return given
        return th.as_tensor(given, dtype=wanted.dtype, device=device)

    return map_state(convert, state, spec)


def _describe(state: Any) -> str:
    if isinstance(state, (th.Tensor, np.ndarray)):
        return f"shape {tuple(state.shape)}"
    if isinstance(state, dict):
        return "{" + ", ".join(f"{key!r}: {_describe(value)}" for key, value in state.items()) + "}"
    if isinstance(state, (tuple, list)):
        return "(" + ", ".join(_describe(value) for value in state) + ")"
    return type(state).__name__
