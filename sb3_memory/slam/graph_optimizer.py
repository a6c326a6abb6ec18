"""Pose Aggregation and the Neural Graph Optimizer (thesis §4.2.2-4.2.3, Fig. 4.3).

**Pose Aggregation.** The local model's per-step pose features and relative poses ``[B, T, .]`` go
through temporal convolutions (kernel 3, stride 1, padding 1, ReLU) alternating with max-pooling
(kernel 2, stride 2), each halving the sequence: ``T -> T / 2**halvings`` *meta-pose features*. The
*meta-poses* are the local relative poses composed over each window of ``2**halvings`` steps
(r2g, take the window ends, g2r): the initial estimate ``dP^(0)`` the optimizer refines.

**Neural Graph Optimizer.** M Attend-Opt iterations with shared weights (the thesis's recurrent
submodule). Iteration i reads features ``F^(i-1)`` and relative poses ``dP^(i-1)``:

- *attention phase*: queries ``q_t = W f_t``; ``C_tu = <q_t, f_u>``; ``alpha_t = softmax_u(C_tu /
  sqrt(d))`` over the valid steps (padded steps masked out); ``a_t = sum_u alpha_tu f_u`` — every
  pose reads the whole trajectory, the soft analogue of a pose graph's loop-closure edges;
- *optimisation phase*: ``[f_t; a_t; dp_t]`` through ``conv_layers`` (9) temporal convolutions
  (kernel 3, ReLU), whose last layer gives the feature update, the pose update ``grad p_t`` and the
  gate ``beta_t`` (a sigmoid, per component);
- update ``dp_t^(i) = dp_t^(i-1) + beta_t * grad p_t`` and ``f_t^(i) = f_t^(i-1) + update``.

The global estimate is ``P^(M) = r2g(dP^(M))``.

Where this differs from the thesis's text, on purpose: the thesis writes the attention weight as
``C_tu / sum_v C_tv``, which divides by a sum of inner products that can be zero or negative; here it
is the softmax of the Transformer the thesis cites. The optimisation phase also reads the current
relative poses ``dp_t`` (the thesis lists only ``[f; a]``), since the update it produces is to
them, and the features are updated residually so that five iterations of nine layers still train.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from sb3_memory.slam.poses import global_to_relative, meta_poses, relative_to_global

#: Relative poses enter the networks multiplied by this (a step is about 0.1 blocks or radians).
POSE_INPUT_SCALE = 10.0


class PoseAggregation(nn.Module):
    """Temporal convolutions with max-pool halvings: per-step features -> meta-pose features.

    :param feature_dim: the local pose feature's size; :param hidden: the meta-feature's size.
    :param halvings: how many times the sequence is halved (meta-poses cover ``2**halvings`` steps).
    """

    def __init__(self, feature_dim: int, hidden: int = 64, halvings: int = 2) -> None:
        super().__init__()
        if halvings < 0:
            raise ValueError(f"halvings must be >= 0, got {halvings}")
        self.halvings = halvings
        layers: list[nn.Module] = [nn.Conv1d(feature_dim + 3, hidden, 3, padding=1), nn.ReLU()]
        for _ in range(halvings):
            layers += [nn.MaxPool1d(2, 2), nn.Conv1d(hidden, hidden, 3, padding=1), nn.ReLU()]
        self.net = nn.Sequential(*layers)

    def forward(self, features: torch.Tensor, relative: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``features [B, T, feature_dim]``, local ``relative [B, T, 3]`` -> ``(meta_features [B, T', hidden],
        meta_relative [B, T', 3])`` with ``T' = T / 2**halvings``."""
        if features.shape[:2] != relative.shape[:2]:
            raise ValueError(f"features {tuple(features.shape)} and poses {tuple(relative.shape)} need the same [B, T]")
        x = torch.cat((features, relative * POSE_INPUT_SCALE), dim=-1).transpose(1, 2)
        meta_features = self.net(x).transpose(1, 2)
        meta_relative = global_to_relative(meta_poses(relative_to_global(relative), self.halvings))
        return meta_features, meta_relative


class AttendOpt(nn.Module):
    """One Attend-Opt iteration (its weights are shared by all iterations).

    :param hidden: the feature size; :param conv_layers: temporal convolutions of the optimisation phase.
    """

    def __init__(self, hidden: int = 64, conv_layers: int = 9) -> None:
        super().__init__()
        if conv_layers < 1:
            raise ValueError(f"conv_layers must be >= 1, got {conv_layers}")
        self.query = nn.Linear(hidden, hidden)
        layers: list[nn.Module] = []
        channels = 2 * hidden + 3
        for _ in range(conv_layers - 1):
            layers += [nn.Conv1d(channels, hidden, 3, padding=1), nn.ReLU()]
            channels = hidden
        layers.append(nn.Conv1d(channels, hidden + 3 + 3, 3, padding=1))
        self.optimise = nn.Sequential(*layers)
        last = layers[-1]
        assert isinstance(last, nn.Conv1d) and last.bias is not None
        nn.init.zeros_(last.weight)  # the first iterations start as the identity: the local estimate
        nn.init.zeros_(last.bias)
        self.hidden = hidden

    def attend(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Attention phase: ``features [B, T, hidden]``, ``mask [B, T]`` (True = a real step).

        :return: ``(attention vectors a [B, T, hidden], weights alpha [B, T, T])``.
        """
        scores = self.query(features) @ features.transpose(1, 2) / math.sqrt(self.hidden)  # C [B, T(query), T(key)]
        if mask is not None:
            scores = scores.masked_fill(~mask[:, None, :], float("-inf"))
        weights = scores.softmax(dim=-1)
        return weights @ features, weights

    def forward(
        self, features: torch.Tensor, relative: torch.Tensor, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``features [B, T, hidden]``, ``relative [B, T, 3]`` -> the next ``(features, relative)``."""
        attended, _ = self.attend(features, mask)
        x = torch.cat((features, attended, relative * POSE_INPUT_SCALE), dim=-1).transpose(1, 2)
        out = self.optimise(x).transpose(1, 2)
        feature_update, step, gate = out.split((self.hidden, 3, 3), dim=-1)
        update = torch.sigmoid(gate) * step / POSE_INPUT_SCALE
        if mask is not None:  # padded steps keep their poses (and add nothing to a real pose's composition)
            update = update * mask[..., None]
        return features + feature_update, relative + update


class NeuralGraphOptimizer(nn.Module):
    """Pose Aggregation followed by M Attend-Opt iterations, over a trajectory's local estimates.

    :param feature_dim: the local pose feature's size.
    :param iterations: M, the Attend-Opt iterations (0: the aggregated local estimate unchanged).
    :param hidden: the meta-feature size; :param halvings: the aggregation's halvings.
    :param conv_layers: the optimisation phase's temporal convolutions.
    """

    def __init__(self, feature_dim: int, iterations: int = 5, hidden: int = 64, halvings: int = 2, conv_layers: int = 9) -> None:
        super().__init__()
        if iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations}")
        self.aggregation = PoseAggregation(feature_dim, hidden, halvings)
        self.iteration = AttendOpt(hidden, conv_layers)
        self.iterations = iterations

    @property
    def halvings(self) -> int:
        return self.aggregation.halvings

    def forward(self, features: torch.Tensor, relative: torch.Tensor, mask: torch.Tensor | None = None) -> list[torch.Tensor]:
        """Refine local estimates.

        :param features: local pose features ``[B, T, feature_dim]``.
        :param relative: local relative poses ``[B, T, 3]`` (``relative[:, 0]`` the first pose from the origin).
        :param mask: ``[B, T']`` bool over the meta-poses, True at real ones (padding after a shorter trajectory).
        :return: the global meta-poses ``[B, T', 3]`` of every iteration, ``[P^(0), ..., P^(M)]``.
        """
        meta_features, meta_relative = self.aggregation(features, relative)
        if mask is not None and mask.shape != meta_relative.shape[:2]:
            raise ValueError(f"mask must be [B, T'] = {tuple(meta_relative.shape[:2])}, got {tuple(mask.shape)}")
        estimates = [relative_to_global(meta_relative)]
        for _ in range(self.iterations):
            meta_features, meta_relative = self.iteration(meta_features, meta_relative, mask)
            estimates.append(relative_to_global(meta_relative))
        return estimates
