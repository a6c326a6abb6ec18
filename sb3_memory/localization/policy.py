"""The Active Neural Localizer's policy (thesis §3.4.2): 2 convolutions and a fully-connected layer over
the belief stacked with the map design, on top of the exact belief filter as its memory.

``obs -> BeliefFilterMemory -> [belief (4 channels), map (1 channel)] -> conv, conv, FC -> policy and value``

Use it with MemoryPPO on :class:`~sb3_memory.envs.localization_maze.LocalizationMaze` (the thesis
trains it with A3C)::

    env = make_vec_env("sb3_memory/LocalizationMaze-v0", n_envs=8)
    model = MemoryPPO(ActiveNeuralLocalizationPolicy, env, n_steps=60, seq_len=15)

The filter has no parameters, so the critic reads the actor's belief (``shared_memory=True``) and
the two heads share the network, as in the thesis.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_memory.localization.belief import ORIENTATIONS, BeliefFilterMemory
from sb3_memory.policies import MemoryActorCriticPolicy

__all__ = ["ActiveNeuralLocalizationPolicy", "BeliefMapNet", "NoFeatures"]


class NoFeatures(BaseFeaturesExtractor):
    """A features extractor that embeds nothing: the belief filter reads its inputs from the observation itself.

    :param observation_space: the policy's observation space. Features: zeros ``[B, 1]``.
    """

    def __init__(self, observation_space: spaces.Space) -> None:
        super().__init__(observation_space, features_dim=1)

    def forward(self, observations: Any) -> th.Tensor:  # type: ignore[override]
        first = next(iter(observations.values())) if isinstance(observations, dict) else observations
        return th.zeros(len(first), 1, device=first.device)


class BeliefMapNet(nn.Module):
    """2 convolutions (3 x 3, same size, ReLU) and a fully-connected layer over ``[5, M, N]``.

    Stands where an SB3 policy has its ``mlp_extractor``: actor and critic share it.

    :param map_shape: ``(M, N)``. :param channels: channels of both convolutions.
    :param hidden_size: width of the fully-connected layer (the latent size of both heads).
    :param normalize_belief: divide the belief by its largest value first, so that its scale does
        not shrink as ``1 / poses`` with the maze (the thesis feeds it raw: False). On 7x7 mazes,
        MemoryPPO with it (and lr 1e-3) localized 0.735 of 400 test episodes after 40k steps,
        without it (lr 3e-4) 0.61 after 100k (one seed each).
    """

    def __init__(
        self, map_shape: tuple[int, int], channels: int = 16, hidden_size: int = 256, normalize_belief: bool = True
    ) -> None:
        super().__init__()
        self.normalize_belief = bool(normalize_belief)
        if channels < 1 or hidden_size < 1:
            raise ValueError(f"channels and hidden_size must be positive, got {channels} and {hidden_size}")
        self.map_shape = map_shape
        rows, cols = map_shape
        self.net = nn.Sequential(
            nn.Conv2d(ORIENTATIONS + 1, channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(channels * rows * cols, hidden_size),
            nn.ReLU(),
        )
        self.latent_dim_pi = self.latent_dim_vf = hidden_size

    def forward(self, x: th.Tensor) -> th.Tensor:
        """``[B, 5 M N]`` (belief channels then the map, flattened) -> ``[B, hidden_size]``."""
        x = x.reshape(len(x), ORIENTATIONS + 1, *self.map_shape)
        if self.normalize_belief:
            belief = x[:, :ORIENTATIONS]
            belief = belief / belief.amax(dim=(1, 2, 3), keepdim=True).clamp_min(1e-12)
            x = th.cat([belief, x[:, ORIENTATIONS:]], dim=1)
        return self.net(x)

    def forward_actor(self, x: th.Tensor) -> th.Tensor:
        return self(x)

    def forward_critic(self, x: th.Tensor) -> th.Tensor:
        return self(x)


class ActiveNeuralLocalizationPolicy(MemoryActorCriticPolicy):
    """Active Neural Localization policy for :class:`~sb3_memory.envs.localization_maze.LocalizationMaze` observations.

    Its memory is :class:`~sb3_memory.localization.belief.BeliefFilterMemory` (options in
    ``memory_kwargs``; ``output_map`` is always on), its network :class:`BeliefMapNet`.

    :param conv_channels: channels of the two convolutions. :param hidden_size: the FC layer's width.
    :param normalize_belief: scale the belief by its maximum before the network (:class:`BeliefMapNet`).
    :param kwargs: the options of :class:`~sb3_memory.policies.MemoryActorCriticPolicy`; by default
        the critic shares the actor's belief (``enable_critic_memory=False, shared_memory=True``).
    """

    memory_class = BeliefFilterMemory
    default_features_extractor_class = NoFeatures

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *,
        conv_channels: int = 16,
        hidden_size: int = 256,
        normalize_belief: bool = True,
        **kwargs: Any,
    ) -> None:
        self.conv_channels = int(conv_channels)
        self.hidden_size = int(hidden_size)
        self.normalize_belief = bool(normalize_belief)
        kwargs["memory_kwargs"] = {**(kwargs.get("memory_kwargs") or {}), "output_map": True}
        kwargs.setdefault("enable_critic_memory", False)
        kwargs.setdefault("shared_memory", not kwargs["enable_critic_memory"])
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build_mlp_extractor(self) -> None:
        super()._build_mlp_extractor()
        assert isinstance(self.memory_actor, BeliefFilterMemory)
        self.mlp_extractor = BeliefMapNet(
            self.memory_actor.map_shape, self.conv_channels, self.hidden_size, self.normalize_belief
        )  # type: ignore[assignment]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(conv_channels=self.conv_channels, hidden_size=self.hidden_size, normalize_belief=self.normalize_belief)
        return data
