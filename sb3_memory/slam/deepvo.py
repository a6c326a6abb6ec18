"""A DeepVO-style baseline (Wang et al. 2017, the thesis's [211]): stacked frame pairs -> convs -> 2 LSTMs.

Each step stacks the frame before and the current one, encodes the pair with the same FlowNet-style
convolutions as the Local Pose Estimation model (:class:`~sb3_memory.slam.local.PairEncoder`), and a
two-layer LSTM over the sequence of encodings predicts each step's relative pose; the trajectory is
their composition (r2g). The LSTM can use every earlier frame, but never revises an earlier
estimate — the contrast the thesis draws with the Neural Graph Optimizer.
"""

from __future__ import annotations

import torch
from torch import nn

from sb3_memory.slam.local import OUTPUT_SCALE, PairEncoder
from sb3_memory.slam.sim import N_ACTIONS


class DeepVO(nn.Module):
    """:param observation_shape: one observation's shape; :param hidden: the LSTMs' size.

    :param use_actions: add the action one-hot to each step's encoding (as the local model may).
    """

    def __init__(self, observation_shape: tuple[int, ...], hidden: int = 128, use_actions: bool = True) -> None:
        super().__init__()
        self.encoder = PairEncoder(observation_shape)
        self.use_actions = use_actions
        self.project = nn.Sequential(nn.Linear(self.encoder.output_dim, hidden), nn.LeakyReLU(0.1))
        self.lstm = nn.LSTM(hidden + (N_ACTIONS if use_actions else 0), hidden, num_layers=2, batch_first=True)
        self.head = nn.Linear(hidden, 3)

    def forward(
        self,
        observations: torch.Tensor,
        actions: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor] | None = None,
        previous: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """``observations [B, T, *obs]``, ``actions [B, T]`` -> ``(relative [B, T, 3], LSTM state)``.

        :param state: the LSTM state after the frames before these (None: a trajectory's start).
        :param previous: the frame before ``observations[:, 0]`` ``[B, *obs]`` (None: the first frame is
            paired with itself and its relative pose is 0, the origin).
        """
        b, t = observations.shape[:2]
        first = observations[:, :1] if previous is None else previous[:, None]
        before = torch.cat((first, observations[:, :-1]), dim=1)
        x = self.project(self.encoder(before.flatten(0, 1), observations.flatten(0, 1))).view(b, t, -1)
        if self.use_actions:
            x = torch.cat((x, nn.functional.one_hot(actions.long().clamp(min=0), N_ACTIONS).float()), dim=-1)
        y, state = self.lstm(x, state)
        relative = self.head(y) * OUTPUT_SCALE
        if previous is None:
            relative = torch.cat((torch.zeros_like(relative[:, :1]), relative[:, 1:]), dim=1)
        return relative, state
