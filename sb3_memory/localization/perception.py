"""The perceptual model (thesis §3.4.2): the likelihood map as the cosine similarity of features.

The likelihood of an observation at a pose is the cosine similarity of the observation's feature
vector with the feature vector of what the map shows at that pose ("memory images" in 3D),
floored so that no pose is ruled out for good::

    Lik(s_t)[o, i, j] = max(cos(phi(s_t), phi(view[o, i, j])), 0) + floor      (0 on walls)

In 2D the features are the one-hot depth itself (``encoder=None``): the cosine of two one-hot
vectors is 1 when the depths agree and 0 otherwise, so the map is exactly the one-hot depth model's
(:func:`~sb3_memory.localization.belief.depth_likelihood`). For images the features come from a
trainable CNN (:class:`ViewEncoder`), trained through the filter (:func:`pose_nll`: the negative log
of the normalised likelihood at the true pose, the first belief of a uniform prior).

:func:`render_views` draws the first-person views of every pose of a maze, with landmark walls in
colours of their own, by the suite's ray caster (:mod:`sb3_memory.envs.raycast`).
"""

from __future__ import annotations

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_memory.envs.localization_maze import LIKELIHOOD_FLOOR
from sb3_memory.envs.raycast import first_person_views, ray_angles

__all__ = ["CosineLikelihood", "ViewEncoder", "pose_nll", "render_views"]

ORIENTATIONS = 4
#: The wall colour every wall shares (material 1); landmark walls (materials 2, 3, ...) get their own.
PLAIN_WALL = (0.55, 0.55, 0.55)


class ViewEncoder(nn.Module):
    """A small CNN from a first-person image ``[B, 3, H, W]`` (floats in [0, 1]) to features ``[B, features]``.

    Two strided convolutions and a linear layer, the shape of the thesis's ViZDoom perceptual model
    (32 8x8/4, 64 4x4/2, linear 256) at the size of these images.

    :param image_shape: ``(3, H, W)``. :param features: the feature size.
    """

    def __init__(self, image_shape: tuple[int, int, int], features: int = 64) -> None:
        super().__init__()
        if len(image_shape) != 3 or image_shape[0] != 3 or min(image_shape[1:]) < 8:
            raise ValueError(f"image_shape must be (3, H, W) with H, W >= 8, got {image_shape}")
        self.convs = nn.Sequential(
            nn.Conv2d(3, 16, 4, stride=2),
            nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2),
            nn.ReLU(),
            nn.Flatten(),
        )
        with th.no_grad():
            flat = self.convs(th.zeros(1, *image_shape)).shape[1]
        self.head = nn.Linear(flat, features)
        self.image_shape = tuple(image_shape)

    def forward(self, images: th.Tensor) -> th.Tensor:
        if tuple(images.shape[-3:]) != self.image_shape:
            raise ValueError(
                f"ViewEncoder expects images [..., {', '.join(map(str, self.image_shape))}], got {tuple(images.shape)}"
            )
        batch = images.shape[:-3]
        return self.head(self.convs(images.reshape(-1, *self.image_shape))).reshape(*batch, -1)


class CosineLikelihood(nn.Module):
    """The likelihood map of an observation: cosine similarity of its features with every pose's.

    :param encoder: the feature map ``phi`` (a :class:`ViewEncoder`), or None to use the
        observation itself as its feature vector (the 2D one-hot depth).
    :param floor: the likelihood at a pose whose features do not match at all.
    """

    def __init__(self, encoder: nn.Module | None = None, floor: float = LIKELIHOOD_FLOOR) -> None:
        super().__init__()
        if not 0 < floor < 1:
            raise ValueError(f"floor must be in (0, 1), got {floor}")
        self.encoder = encoder
        self.floor = float(floor)

    def features(self, x: th.Tensor) -> th.Tensor:
        return x if self.encoder is None else self.encoder(x)

    def forward(self, observation: th.Tensor, pose_features: th.Tensor, free: th.Tensor) -> th.Tensor:
        """The likelihood map.

        :param observation: ``[B, ...]`` (one-hot depths ``[B, D]`` or images ``[B, 3, H, W]``).
        :param pose_features: ``[B, 4, M, N, F]`` :meth:`features` of every pose's view (any value on walls).
        :param free: ``[B, M, N]`` bool, True on free cells.
        :return: ``[B, 4, M, N]``, 0 on walls.
        """
        seen = self.features(observation)
        if seen.shape[-1] != pose_features.shape[-1]:
            raise ValueError(f"observation features have size {seen.shape[-1]}, the poses' {pose_features.shape[-1]}")
        cosine = F.cosine_similarity(seen[:, None, None, None, :], pose_features, dim=-1, eps=1e-8)
        return th.where(free[:, None], cosine.clamp_min(0.0) + self.floor, th.zeros_like(cosine))


def pose_nll(likelihood: th.Tensor, poses: th.Tensor) -> th.Tensor:
    """Mean negative log of the normalised likelihood at the true poses (the belief after one step from a uniform prior).

    :param likelihood: ``[B, 4, M, N]``. :param poses: ``[B, 3]`` int64 ``(orientation, row, col)``.
    """
    flat = likelihood.reshape(len(likelihood), -1)
    index = (poses[:, 0] * likelihood.shape[2] + poses[:, 1]) * likelihood.shape[3] + poses[:, 2]
    at_pose = flat.gather(1, index[:, None]).squeeze(1)
    return -(th.log(at_pose) - th.log(flat.sum(1))).mean()


def render_views(
    free: np.ndarray,
    landmarks: dict[tuple[int, int], tuple[float, float, float]] | None = None,
    *,
    n_rays: int = 24,
    height: int = 16,
    fov: float = 90.0,
) -> np.ndarray:
    """The first-person image of every pose of a maze: walls as columns whose height falls with depth.

    :param free: ``[M, N]`` bool map (True free); outside it counts as wall.
    :param landmarks: wall cell ``(row, col)`` -> its RGB colour in [0, 1]; other walls are :data:`PLAIN_WALL`.
    :param n_rays: image width (one ray per column). :param height: image height. :param fov: degrees.
    :return: ``[4, M, N, 3, height, n_rays]`` float32 in [0, 1] (zeros on walls), shaded by the
        face's side so that corners show.
    """
    free = np.asarray(free, dtype=bool)
    rows, cols = free.shape
    grid = np.ones((rows + 2, cols + 2), dtype=np.int64)  # a solid border: every ray ends on a wall
    grid[1:-1, 1:-1] = np.where(free, 0, 1)
    palette: list[tuple[float, ...]] = [(0.0, 0.0, 0.0), PLAIN_WALL]
    for index, ((row, col), colour) in enumerate((landmarks or {}).items()):
        if free[row, col]:
            raise ValueError(f"landmark {(row, col)} is a free cell, not a wall")
        grid[row + 1, col + 1] = index + 2
        palette.append(tuple(colour))
    cells = np.argwhere(free)
    material, side, depth = first_person_views(grid, cells + 1, ray_angles(n_rays, fov))  # [S, 4, n_rays]
    colour = np.asarray(palette, dtype=np.float32)[material] * np.where(side == 1, 1.0, 0.75)[..., None]
    wall_height = np.clip(height / np.maximum(depth, 1e-3), 0, height)  # [S, 4, n_rays]
    offset = np.abs(np.arange(height) + 0.5 - height / 2)  # [height], from the horizon
    lit = offset[None, None, :, None] < wall_height[:, :, None, :] / 2  # [S, 4, height, n_rays]
    image = np.where(lit[..., None], colour[:, :, None, :, :], 0.0).transpose(0, 1, 4, 2, 3)  # [S, 4, 3, height, n_rays]
    views = np.zeros((ORIENTATIONS, rows, cols, 3, height, n_rays), dtype=np.float32)
    views[:, cells[:, 0], cells[:, 1]] = image.transpose(1, 0, 2, 3, 4)
    return views


def landmark_colours(count: int, seen: bool, seed: int = 0) -> np.ndarray:
    """A palette of ``count`` landmark colours ``[count, 3]``: hues in [0, 0.5) if ``seen``, else in [0.5, 1).

    Training draws landmark colours from the seen palette only; "unseen" test mazes use the other half
    of the colour wheel (thesis Table 3.10's unseen textures).
    """
    rng = np.random.default_rng([seed, int(seen)])
    hue = rng.uniform(0.0, 0.5, count) + (0.0 if seen else 0.5)
    phase = 2 * np.pi * (hue[:, None] - np.array([0.0, 1 / 3, 2 / 3]))
    return (0.5 + 0.45 * np.cos(phase)).astype(np.float32)  # bright, saturated, none of them the plain grey


def place_landmarks(free: np.ndarray, count: int, palette: np.ndarray, rng: np.random.Generator) -> dict:
    """``count`` wall cells next to a free cell (seen from somewhere), each with a colour drawn from ``palette``."""
    free = np.asarray(free, dtype=bool)
    padded = np.pad(free, 1)
    near = padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    walls = np.argwhere(~free & near)
    chosen = rng.choice(len(walls), min(count, len(walls)), replace=False) if count else np.zeros(0, dtype=np.int64)
    return {tuple(int(v) for v in walls[i]): tuple(palette[rng.integers(len(palette))].tolist()) for i in chosen}
