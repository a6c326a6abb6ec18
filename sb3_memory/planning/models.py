"""Differentiable planners: the Value Iteration Network and the Gated Path Planning Network (thesis §3.3).

Both take any spatial feature map ``[B, C, H, W]`` (a maze's map design is ``C = 1``; a Neural
Map's memory or CNN features of first-person views work too) and a goal map ``[B, O, H, W]`` (one
channel per orientation of the transition kernel), run ``iterations`` (K) recurrent planning steps
with a ``kernel_size`` (F) convolution, and return action logits for every cell and orientation,
``[B, A, O, H, W]``. H and W are free: the weights are convolutions.

- :class:`VIN`, eq. (3.1): a reward map R from the input, then K times Q = W^R * R + W^V * V and
  V = max over the Q channels of each orientation; the logits are a 1x1 convolution of the last Q.
  ``hidden`` (600) is the number of Q channels per orientation, ``embedding`` (150) the width of the
  first convolution, as in the authors' code.
- :class:`GPPN`, eq. (3.3): an LSTM at every cell whose input is the F x F convolution of the
  input features R and the hidden states h of the neighbourhood; h and c start from convolutions
  of R; the logits are a 1x1 convolution of the last h. ``hidden`` is 150.

The authors' code feeds R only into the GPPN's initial state; here R enters every iteration, as
eq. (3.3) writes it (it adds a fixed per-cell term to the LSTM input).
"""

from __future__ import annotations

import torch
from torch import nn


class Planner(nn.Module):
    """What both planners share: input checks, the encoder of features and goal, the policy head.

    :param in_channels: C, channels of the feature map.
    :param num_actions: A, actions of the transition kernel.
    :param num_orientations: O, orientations of the kernel (the goal map's channels).
    :param iterations: K, recurrent planning steps (>= 1).
    :param kernel_size: F, odd size of the planning convolution.
    :param encoder_channels: channels of the 3x3 convolution over ``[features; goal map]``.
    :param head_channels: channels of the map that the 1x1 policy convolution reads.
    """

    def __init__(
        self,
        in_channels: int,
        num_actions: int,
        num_orientations: int,
        iterations: int,
        kernel_size: int,
        encoder_channels: int,
        head_channels: int,
    ) -> None:
        super().__init__()
        if min(in_channels, num_actions, num_orientations, iterations, encoder_channels, head_channels) < 1:
            raise ValueError("in_channels, num_actions, num_orientations, iterations and the hidden sizes must be >= 1")
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd (the map keeps its size), got {kernel_size}")
        self.in_channels = in_channels
        self.num_actions = num_actions
        self.num_orientations = num_orientations
        self.iterations = iterations
        self.kernel_size = kernel_size
        self.encoder = nn.Conv2d(in_channels + num_orientations, encoder_channels, 3, padding=1)
        self.policy = nn.Conv2d(head_channels, num_actions * num_orientations, 1, bias=False)

    def encode(self, features: torch.Tensor, goal_map: torch.Tensor) -> torch.Tensor:
        """The 3x3 convolution of ``[features; goal map]``, after checking their shapes.

        :param features: ``[B, C, H, W]``; :param goal_map: ``[B, O, H, W]``.
        :return: ``[B, encoder_channels, H, W]``.
        """
        if features.dim() != 4 or features.shape[1] != self.in_channels:
            raise ValueError(f"features must be [B, {self.in_channels}, H, W], got {tuple(features.shape)}")
        expected = (features.shape[0], self.num_orientations, *features.shape[2:])
        if tuple(goal_map.shape) != expected:
            raise ValueError(f"goal_map must be [B, O, H, W] = {expected} for these features, got {tuple(goal_map.shape)}")
        return self.encoder(torch.cat([features, goal_map.to(features.dtype)], dim=1))

    def plan(self, features: torch.Tensor, goal_map: torch.Tensor) -> torch.Tensor:
        """The planner's last recurrent map ``[B, head_channels, H, W]``, which the policy head reads."""
        raise NotImplementedError

    def forward(self, features: torch.Tensor, goal_map: torch.Tensor) -> torch.Tensor:
        """Action logits of every state.

        :param features: ``[B, C, H, W]`` feature map (the map design: 1 free, 0 wall).
        :param goal_map: ``[B, O, H, W]`` one-hot goal state.
        :return: ``[B, A, O, H, W]`` logits over the A actions at each orientation and cell.
        """
        batch, _, height, width = features.shape
        logits = self.policy(self.plan(features, goal_map))
        return logits.view(batch, self.num_actions, self.num_orientations, height, width)


class VIN(Planner):
    """Value Iteration Network, eq. (3.1) (see the module docstring).

    :param hidden: Q channels per orientation (600, thesis §3.3.1).
    :param embedding: channels of the first convolution (150).
    Other parameters as :class:`Planner`.
    """

    def __init__(
        self,
        in_channels: int = 1,
        num_actions: int = 4,
        num_orientations: int = 1,
        iterations: int = 10,
        kernel_size: int = 3,
        hidden: int = 600,
        embedding: int = 150,
    ) -> None:
        super().__init__(
            in_channels, num_actions, num_orientations, iterations, kernel_size, embedding, hidden * num_orientations
        )
        self.hidden = hidden
        self.reward = nn.Conv2d(embedding, num_orientations, 1, bias=False)
        padding = kernel_size // 2
        self.q_reward = nn.Conv2d(num_orientations, hidden * num_orientations, kernel_size, padding=padding, bias=False)
        self.q_value = nn.Conv2d(num_orientations, hidden * num_orientations, kernel_size, padding=padding, bias=False)
        nn.init.zeros_(self.q_value.weight)  # no value propagation at the start, as the authors

    def plan(self, features: torch.Tensor, goal_map: torch.Tensor) -> torch.Tensor:
        """The last Q map ``[B, hidden * O, H, W]`` (orientation-major channels)."""
        reward = self.reward(self.encode(features, goal_map))  # [B, O, H, W]
        batch, _, height, width = reward.shape
        q_reward = self.q_reward(reward)  # W^R * R does not change across iterations
        value = reward.new_zeros(reward.shape)
        for _ in range(self.iterations):
            q = q_reward + self.q_value(value)
            # max (one winner per cell) rather than amax: amax's backward splits over ties and is 1.5x slower
            value = q.view(batch, self.num_orientations, self.hidden, height, width).max(dim=2).values
        return q_reward + self.q_value(value)


class GPPN(Planner):
    """Gated Path Planning Network, eq. (3.3) (see the module docstring).

    :param hidden: LSTM hidden size and width of the input features R (150, thesis §3.3.1).
    Other parameters as :class:`Planner`.
    """

    def __init__(
        self,
        in_channels: int = 1,
        num_actions: int = 4,
        num_orientations: int = 1,
        iterations: int = 10,
        kernel_size: int = 3,
        hidden: int = 150,
    ) -> None:
        super().__init__(in_channels, num_actions, num_orientations, iterations, kernel_size, hidden, hidden)
        self.hidden = hidden
        self.h0 = nn.Conv2d(hidden, hidden, 3, padding=1)
        self.c0 = nn.Conv2d(hidden, hidden, 3, padding=1)
        padding = kernel_size // 2
        self.input_reward = nn.Conv2d(hidden, 1, kernel_size, padding=padding)
        self.input_hidden = nn.Conv2d(hidden, 1, kernel_size, padding=padding, bias=False)
        self.lstm = nn.LSTMCell(1, hidden)

    def plan(self, features: torch.Tensor, goal_map: torch.Tensor) -> torch.Tensor:
        """The last hidden map ``[B, hidden, H, W]``."""
        reward = self.encode(features, goal_map)  # [B, hidden, H, W]
        batch, _, height, width = reward.shape

        def cells(x: torch.Tensor) -> torch.Tensor:  # [B, D, H, W] -> [B * H * W, D]
            return x.permute(0, 2, 3, 1).reshape(batch * height * width, -1)

        def grid(x: torch.Tensor) -> torch.Tensor:  # [B * H * W, D] -> [B, D, H, W] (a channels-last view)
            return x.view(batch, height, width, -1).permute(0, 3, 1, 2)

        h, c = cells(self.h0(reward)), cells(self.c0(reward))
        input_reward = self.input_reward(reward)  # the R half of the input convolution is fixed
        for _ in range(self.iterations):
            step_input = cells(input_reward + self.input_hidden(grid(h)))  # [B * H * W, 1]
            h, c = self.lstm(step_input, (h, c))
        return grid(h)


#: The planners by name, for the trainer and the command line.
PLANNERS: dict[str, type[Planner]] = {"vin": VIN, "gppn": GPPN}
