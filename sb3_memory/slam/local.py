"""Local Pose Estimation (thesis §4.2.1, Fig. 4.2): two stacked observations -> (dx, dy, dtheta).

Two consecutive observations are stacked on the channel axis and passed through FlowNet-style
strided convolutions (FlowNetS's pattern of a wide first kernel and shrinking ones, stride 2,
leaky ReLU 0.1; 1-D over the rays of the 2D sensor, 2-D over first-person images); the flattened
output goes through a fully-connected layer to the *pose feature*, and two fully-connected heads
predict the translational ``(dx, dy)`` and the rotational ``dtheta`` change of the second frame in
the frame of the first. The action taken between the frames is an optional side input (one-hot,
concatenated to the pose feature before the heads).

The pose feature is what the global stage reads: with the local model fixed (the thesis's staged
training) a trajectory is compressed to ``[T, feature_dim]`` once, and the Pose Aggregation and the
Neural Graph Optimizer never see the raw observations.
"""

from __future__ import annotations

import torch
from torch import nn

from sb3_memory.slam.sim import N_ACTIONS

#: The heads predict pose changes in these units (a step moves about 0.15 blocks and turns up to 0.2 rad).
OUTPUT_SCALE = 0.1


def as_float_observations(observations: torch.Tensor) -> torch.Tensor:
    """Observations as the models read them: rays ``[..., R, 4]`` as float, images ``[..., H, W, 3]`` uint8 / 255."""
    if observations.dtype == torch.uint8:
        return observations.float() / 255.0
    return observations.float()


class PairEncoder(nn.Module):
    """FlowNet-style strided convolutions over two stacked observations, flattened.

    :param observation_shape: ``(rays, channels)`` (1-D convolutions) or ``(H, W, channels)`` (2-D).
    :param widths: output channels of the convolutions (kernels 7, 5, 3, 3, ... stride 2).
    """

    def __init__(self, observation_shape: tuple[int, ...], widths: tuple[int, ...] = (16, 32, 32, 64)) -> None:
        super().__init__()
        if len(observation_shape) not in (2, 3):
            raise ValueError(f"observation_shape must be (rays, C) or (H, W, C), got {observation_shape}")
        self.observation_shape = tuple(observation_shape)
        conv = nn.Conv1d if len(observation_shape) == 2 else nn.Conv2d
        layers: list[nn.Module] = []
        channels = 2 * observation_shape[-1]
        for index, width in enumerate(widths):
            kernel = (7, 5, 3)[min(index, 2)]
            layers += [conv(channels, width, kernel, stride=2, padding=kernel // 2), nn.LeakyReLU(0.1)]
            channels = width
        self.net = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            self.output_dim = int(self.net(torch.zeros(1, 2 * observation_shape[-1], *observation_shape[:-1])).shape[1])

    def forward(self, previous: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """``[N, *observation_shape]`` twice -> ``[N, output_dim]``."""
        if tuple(previous.shape[1:]) != self.observation_shape or previous.shape != current.shape:
            raise ValueError(
                f"observations must both be [N, {', '.join(map(str, self.observation_shape))}], "
                f"got {tuple(previous.shape)} and {tuple(current.shape)}"
            )
        pair = torch.cat((as_float_observations(previous), as_float_observations(current)), dim=-1)
        return self.net(pair.movedim(-1, 1))


class LocalPoseEstimator(nn.Module):
    """Relative pose of a frame in the frame of the one before.

    :param observation_shape: one observation's shape (see :class:`PairEncoder`).
    :param feature_dim: the pose feature's size.
    :param use_actions: take the action between the frames as a side input.
    """

    def __init__(self, observation_shape: tuple[int, ...], feature_dim: int = 128, use_actions: bool = True) -> None:
        super().__init__()
        self.encoder = PairEncoder(observation_shape)
        self.feature = nn.Sequential(nn.Linear(self.encoder.output_dim, feature_dim), nn.LeakyReLU(0.1))
        self.use_actions, self.feature_dim = use_actions, feature_dim
        head_in = feature_dim + (N_ACTIONS if use_actions else 0)
        self.translation = nn.Linear(head_in, 2)
        self.rotation = nn.Linear(head_in, 1)

    def forward(
        self, previous: torch.Tensor, current: torch.Tensor, actions: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``previous, current [N, *obs]``, ``actions [N]`` (long; required when ``use_actions``).

        :return: ``(delta [N, 3], features [N, feature_dim])``.
        """
        features = self.feature(self.encoder(previous, current))
        head = features
        if self.use_actions:
            if actions is None:
                raise ValueError("this LocalPoseEstimator takes actions (use_actions=True): pass actions [N]")
            head = torch.cat((features, nn.functional.one_hot(actions.long().clamp(min=0), N_ACTIONS).float()), dim=-1)
        delta = torch.cat((self.translation(head), self.rotation(head)), dim=-1) * OUTPUT_SCALE
        return delta, features

    def trajectory(self, observations: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every step of trajectories: ``observations [B, T, *obs]``, ``actions [B, T]``.

        :return: ``(relative [B, T, 3], features [B, T, feature_dim])``; ``relative[:, 0]`` is 0 (the
            first pose is the origin) and ``features[:, 0]`` is the feature of the first frame paired
            with itself.
        """
        b, t = observations.shape[:2]
        previous = torch.cat((observations[:, :1], observations[:, :-1]), dim=1).flatten(0, 1)
        delta, features = self(previous, observations.flatten(0, 1), actions.flatten(0, 1))
        delta = delta.view(b, t, 3)
        delta = torch.cat((torch.zeros_like(delta[:, :1]), delta[:, 1:]), dim=1)
        return delta, features.view(b, t, -1)
