"""Localization from first-person views with a learned perceptual model (a 2D analogue of thesis Table 3.10).

The suite's ray caster draws what a camera sees from every pose of a maze (:func:`render_views`),
with ``n_landmarks`` walls in colours of their own (thesis: ViZDoom mazes with 10, 5 or 0 landmark
walls) and every other wall grey. The agent's observation is the view of its true pose under a
random brightness and pixel noise (the memory images are clean, as the thesis's differ from the
agent's observations); the likelihood map is the cosine similarity of features
(:class:`~sb3_memory.localization.perception.CosineLikelihood`), from a CNN trained on training
mazes whose landmarks take the "seen" colours (:func:`train_view_likelihood`), or from the raw
pixels (the untrained reference). Test mazes are held out; their landmarks take seen or unseen
colours (:func:`~sb3_memory.localization.perception.landmark_colours`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from torch import nn

from sb3_memory.envs.localization_maze import LocalizationMaze
from sb3_memory.localization.perception import (
    CosineLikelihood,
    ViewEncoder,
    landmark_colours,
    place_landmarks,
    pose_nll,
    render_views,
)

__all__ = ["ViewPerception", "noisy", "pixel_likelihood", "train_view_likelihood"]

#: Brightness range and pixel noise of an observation against its memory image.
BRIGHTNESS = (0.7, 1.3)
PIXEL_NOISE = 0.2
#: The camera: 12 rays over 60 degrees, 12 pixels high (a narrow, coarse view, so that one view rarely
#: settles the pose).
CAMERA: dict[str, Any] = dict(n_rays=12, height=12, fov=60.0)


def noisy(views: th.Tensor, generator: th.Generator) -> th.Tensor:
    """Observations of ``views`` ``[P, 3, H, W]``: each scaled by a random brightness, plus Gaussian pixel noise."""
    low, high = BRIGHTNESS
    gain = low + (high - low) * th.rand(len(views), 1, 1, 1, generator=generator)
    return (views * gain + PIXEL_NOISE * th.randn(views.shape, generator=generator)).clamp(0.0, 1.0)


class ViewPerception:
    """The likelihood maps of one batch of episodes from first-person views (a ``localize`` perception).

    :param model: the perceptual model (a :class:`CosineLikelihood`).
    :param n_landmarks: landmark walls per maze. :param palette: their colours ``[K, 3]``.
    :param seed: seeds the landmarks and the observation noise.
    """

    def __init__(self, model: CosineLikelihood, n_landmarks: int, palette: np.ndarray, seed: int = 0) -> None:
        self.model = model
        self.n_landmarks = n_landmarks
        self.palette = palette
        self.rng = np.random.default_rng(seed)
        self.generator = th.Generator().manual_seed(seed)
        self.views: th.Tensor | None = None
        self.features: th.Tensor | None = None
        self.free: th.Tensor | None = None

    @th.no_grad()
    def reset(self, free: th.Tensor) -> None:
        """New mazes ``[B, M, N]`` (bool): landmarks, memory images and their features, once per episode."""
        maps = free.numpy()
        views = [render_views(m, place_landmarks(m, self.n_landmarks, self.palette, self.rng), **CAMERA) for m in maps]
        self.views = th.as_tensor(np.stack(views))  # [B, 4, M, N, 3, H, W]
        self.features = self.model.features(self.views)
        self.free = free

    @th.no_grad()
    def __call__(self, poses: np.ndarray) -> th.Tensor:
        """The likelihood maps ``[B, 4, M, N]`` of the observations at the true ``poses`` ``[B, 3]``."""
        assert self.views is not None and self.features is not None and self.free is not None, "reset first"
        index = th.as_tensor(poses)
        seen = self.views[th.arange(len(index)), index[:, 0], index[:, 1], index[:, 2]]
        return self.model(noisy(seen, self.generator), self.features, self.free)


def train_view_likelihood(
    maze_size: int,
    n_landmarks: int,
    *,
    steps: int = 300,
    poses_per_step: int = 64,
    features: int = 32,
    lr: float = 1e-3,
    seed: int = 0,
) -> CosineLikelihood:
    """A CNN perceptual model trained through the filter on training mazes with seen-colour landmarks.

    Each step draws a training maze and its landmarks, encodes the memory images of all its poses,
    and lowers :func:`pose_nll` (the belief at the true pose after one noisy observation from a
    uniform prior) for ``poses_per_step`` random poses.

    :return: the trained :class:`CosineLikelihood` (in eval mode).
    """
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    generator = th.Generator().manual_seed(seed)
    palette = landmark_colours(20, seen=True)
    env = LocalizationMaze(maze_size, split="train")
    height, width = render_views(np.ones((3, 3), dtype=bool), **CAMERA).shape[-2:]
    model = CosineLikelihood(ViewEncoder((3, height, width), features))
    optimizer = th.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        free = env.sample_task(rng) == 1
        views = th.as_tensor(render_views(free, place_landmarks(free, n_landmarks, palette, rng), **CAMERA))
        cells = np.argwhere(free)
        pick = rng.integers(len(cells), size=poses_per_step)
        poses = th.as_tensor(np.column_stack([rng.integers(4, size=poses_per_step), cells[pick]]))
        pose_features = model.features(views)[None].expand(poses_per_step, -1, -1, -1, -1)
        observed = noisy(views[poses[:, 0], poses[:, 1], poses[:, 2]], generator)
        mask = th.as_tensor(free)[None].expand(poses_per_step, -1, -1)
        loss = pose_nll(model(observed, pose_features, mask), poses)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval()


def pixel_likelihood() -> CosineLikelihood:
    """The untrained reference: the cosine similarity of the raw pixels."""
    return CosineLikelihood(nn.Flatten(start_dim=-3))
