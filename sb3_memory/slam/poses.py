"""Planar poses ``(x, y, theta)``: relative <-> global transforms and meta-poses (thesis §4.2).

A trajectory of T poses is held two ways, both ``[..., T, 3]``:

- **global** ``P = (p_1, ..., p_T)``: each pose in the frame of the origin (the trajectory's first
  pose is the origin, so ``p_1 = (0, 0, 0)`` for a trajectory that starts there);
- **relative** ``dP = (dp_1, ..., dp_T)``: ``dp_1`` is the transformation from the origin to pose 1
  and ``dp_t`` the one from pose ``t - 1`` to pose ``t``, written in the frame of pose ``t - 1``
  (``(dx, dy)`` in its body axes, ``dtheta`` the turn).

``relative_to_global`` (the thesis's r2g) and ``global_to_relative`` (g2r) are inverse to each
other and differentiable. Angles are *not* wrapped: a global heading is the running sum of the
turns, so a pose error in theta is a plain difference and r2g has no discontinuity to learn across.
Both are parallel over time (a cumulative sum of turns, then of rotated steps), never a Python loop.
"""

from __future__ import annotations

import torch


def _rotate(xy: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Rotate ``xy [..., 2]`` by ``theta [...]`` (counter-clockwise)."""
    cos, sin = torch.cos(theta), torch.sin(theta)
    return torch.stack((cos * xy[..., 0] - sin * xy[..., 1], sin * xy[..., 0] + cos * xy[..., 1]), dim=-1)


def _check(poses: torch.Tensor, name: str) -> None:
    if poses.ndim < 2 or poses.shape[-1] != 3:
        raise ValueError(f"{name} must have shape [..., T, 3] (x, y, theta per step), got {tuple(poses.shape)}")


def relative_to_global(relative: torch.Tensor) -> torch.Tensor:
    """r2g: compose relative poses ``[..., T, 3]`` from the origin into global poses ``[..., T, 3]``.

    ``theta_t = sum_{s <= t} dtheta_s`` and ``xy_t = sum_{s <= t} R(theta_{s-1}) dxy_s`` with
    ``theta_0 = 0``.
    """
    _check(relative, "relative poses")
    theta = torch.cumsum(relative[..., 2], dim=-1)
    before = torch.cat((torch.zeros_like(theta[..., :1]), theta[..., :-1]), dim=-1)  # heading of the pose before
    xy = torch.cumsum(_rotate(relative[..., :2], before), dim=-2)
    return torch.cat((xy, theta.unsqueeze(-1)), dim=-1)


def global_to_relative(poses: torch.Tensor) -> torch.Tensor:
    """g2r: the relative poses ``[..., T, 3]`` of global poses ``[..., T, 3]`` (the inverse of r2g)."""
    _check(poses, "global poses")
    previous = torch.cat((torch.zeros_like(poses[..., :1, :]), poses[..., :-1, :]), dim=-2)  # the origin before p_1
    step = _rotate(poses[..., :2] - previous[..., :2], -previous[..., 2])
    return torch.cat((step, (poses[..., 2] - previous[..., 2]).unsqueeze(-1)), dim=-1)


def compose(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """The pose ``first * second``: ``second [..., 3]`` written in the frame of ``first [..., 3]``."""
    xy = first[..., :2] + _rotate(second[..., :2], first[..., 2])
    return torch.cat((xy, (first[..., 2] + second[..., 2]).unsqueeze(-1)), dim=-1)


def to_start_frame(poses: torch.Tensor) -> torch.Tensor:
    """World poses ``[..., T, 3]`` re-expressed in the frame of their first pose (which becomes the origin)."""
    _check(poses, "poses")
    start = poses[..., :1, :]
    xy = _rotate(poses[..., :2] - start[..., :2], -start[..., 2])
    return torch.cat((xy, (poses[..., 2] - start[..., 2]).unsqueeze(-1)), dim=-1)


def meta_poses(poses: torch.Tensor, halvings: int) -> torch.Tensor:
    """Global poses at the end of each window of ``2**halvings`` steps: ``[..., T, 3] -> [..., T // 2**h, 3]``.

    The Pose Aggregation's meta-pose ``k`` covers steps ``k * 2**h ... (k + 1) * 2**h - 1``; its global
    pose is the composition of all local steps up to the window's last one, i.e. that step's pose.
    """
    _check(poses, "poses")
    window = 2**halvings
    if poses.shape[-2] % window:
        raise ValueError(f"the trajectory length {poses.shape[-2]} must be a multiple of 2**halvings = {window}")
    return poses[..., window - 1 :: window, :]
