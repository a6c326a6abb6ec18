"""Planning from first-person views (thesis §3.3.2, Table 3.8), with the suite's ray caster for ViZDoom.

The thesis renders, for every cell and the four headings of a ViZDoom maze, a first-person RGB
image; a CNN featurises each image, the features of a cell's four views are concatenated and
stacked at the cell into a ``4F x m x m`` map, two 3x3 convolutions (64 channels, then 1) predict
the maze design, trained by an auxiliary binary cross-entropy against the true design, and the
predicted design with the goal map goes into the VIN or GPPN as in the 2D mazes.

Here the images are those of the suite's grid ray caster
(:func:`~sb3_memory.localization.perception.render_views`, what the first-person maze envs show):
every free cell under the four headings, walls as columns whose height falls with depth, shaded by
the face's side. The camera cannot stand on a wall, so a wall cell's four views are blank (zeros),
as in ``render_views``; the design is then easy to read from a cell's own views (%Acc near 100),
and what remains hard is the joint optimisation of the CNN, the design head and the planner through
a planner loss on a predicted (soft) design. The CNN is the perception module's
:class:`~sb3_memory.localization.perception.ViewEncoder` (two strided convolutions and a linear
layer, the shape of the thesis's 32 8x8/4, 64 4x4/2, 256 at the size of these images).

The model, :class:`FirstPersonPlanner`, takes the views ``[B, 4, H, W, 3, h, w]`` (never the
design) and returns the planner's action logits and the design logits. Its trainer is
:func:`~sb3_memory.planning.train.train` with three functions of this module (:func:`train_first_person`):
the batch's views are rendered from its mazes (the camera, not the model, sees the maze), the loss
is the planning loss plus ``aux_weight`` times the BCE, and evaluation adds **%Acc**, the
percentage of the m x m cells whose predicted design (logit > 0) is right, averaged over mazes.
%Opt and %Suc roll out the greedy policy in the true maze, as in 2D.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sb3_memory.localization.perception import ViewEncoder, render_views
from sb3_memory.planning.data import MazeSplit
from sb3_memory.planning.kernels import TransitionKernel
from sb3_memory.planning.metrics import score_policy
from sb3_memory.planning.models import PLANNERS, Planner
from sb3_memory.planning.train import TrainConfig, _batch, planning_loss, train

__all__ = ["FirstPersonConfig", "FirstPersonPlanner", "design_accuracy", "render_maze_views", "train_first_person"]

HEADINGS = 4


def render_maze_views(maps: np.ndarray, n_rays: int = 16, height: int = 12, fov: float = 90.0) -> np.ndarray:
    """The first-person views of every cell and heading of each maze (zeros on walls).

    :param maps: ``[B, H, W]`` map designs (nonzero free).
    :param n_rays: image width; :param height: image height; :param fov: field of view, degrees.
    :return: ``[B, 4, H, W, 3, height, n_rays]`` float32 in [0, 1].
    """
    maps = np.asarray(maps)
    if maps.ndim != 3:
        raise ValueError(f"maps must be [B, H, W], got shape {maps.shape}")
    return np.stack([render_views(m != 0, n_rays=n_rays, height=height, fov=fov) for m in maps])


class FirstPersonPlanner(nn.Module):
    """Views of every pose -> per-view CNN -> predicted design -> VIN or GPPN (see the module docstring).

    :param planner: the planner over the predicted design (``in_channels = 1``).
    :param image_shape: ``(3, h, w)`` of a view.
    :param view_features: F, the CNN's output per view (the thesis's 256).
    :param design_channels: channels of the first design convolution (64).
    """

    def __init__(
        self, planner: Planner, image_shape: tuple[int, int, int], view_features: int = 32, design_channels: int = 64
    ) -> None:
        super().__init__()
        if planner.in_channels != 1:
            raise ValueError(f"the planner reads the predicted design: in_channels must be 1, got {planner.in_channels}")
        self.planner = planner
        self.encoder = ViewEncoder(image_shape, view_features)
        self.image_shape = tuple(image_shape)
        self.design = nn.Sequential(
            nn.Conv2d(HEADINGS * view_features, design_channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(design_channels, 1, 3, padding=1),
        )

    def encode_views(self, views: torch.Tensor) -> torch.Tensor:
        """Per-cell features ``[B, 4F, H, W]`` of views ``[B, 4, H, W, 3, h, w]``.

        Only the views with a lit pixel go through the CNN; every blank view (a wall cell's) gets the
        CNN's output on a blank image. That is the same as encoding all of them, at about half the cost.
        """
        if views.dim() != 7 or views.shape[1] != HEADINGS or tuple(views.shape[-3:]) != self.image_shape:
            raise ValueError(
                f"views must be [B, {HEADINGS}, H, W, {', '.join(map(str, self.image_shape))}], got {tuple(views.shape)}"
            )
        batch, _, height, width = views.shape[:4]
        flat = views.reshape(-1, *self.image_shape)
        lit = flat.flatten(1).amax(dim=1) > 0
        blank = self.encoder(flat.new_zeros(1, *self.image_shape))  # [1, F]
        features = blank.expand(len(flat), -1).clone()
        features[lit] = self.encoder(flat[lit])
        return features.view(batch, HEADINGS, height, width, -1).permute(0, 1, 4, 2, 3).reshape(batch, -1, height, width)

    def forward(self, views: torch.Tensor, goal_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Action logits and design logits.

        :param views: ``[B, 4, H, W, 3, h, w]`` (:func:`render_maze_views`).
        :param goal_map: ``[B, O, H, W]`` one-hot goal state.
        :return: logits ``[B, A, O, H, W]`` of the planner on the predicted design, and the design
            logits ``[B, H, W]`` (above 0: free).
        """
        design = self.design(self.encode_views(views))  # [B, 1, H, W]
        return self.planner(torch.sigmoid(design), goal_map), design.squeeze(1)


@dataclass
class FirstPersonConfig(TrainConfig):
    """:class:`~sb3_memory.planning.train.TrainConfig` plus the camera and the perception model.

    :param n_rays: view width (one ray per column).
    :param view_height: view height in pixels.
    :param fov: the camera's field of view in degrees.
    :param view_features: the CNN's features per view.
    :param aux_weight: weight of the design BCE beside the planning loss.
    """

    n_rays: int = 16
    view_height: int = 12
    fov: float = 90.0
    view_features: int = 32
    aux_weight: float = 1.0


def build_first_person(config: FirstPersonConfig, kernel: TransitionKernel) -> FirstPersonPlanner:
    """The model that ``config`` asks for (seeded by ``config.seed``)."""
    if config.model not in PLANNERS:
        raise ValueError(f"unknown model {config.model!r}: choose one of {sorted(PLANNERS)}")
    sizes: dict[str, Any] = {} if config.hidden is None else {"hidden": config.hidden}
    if config.embedding is not None:
        sizes["embedding"] = config.embedding
    torch.manual_seed(config.seed)
    planner = PLANNERS[config.model](
        in_channels=1,
        num_actions=kernel.num_actions,
        num_orientations=kernel.num_orientations,
        iterations=config.iterations,
        kernel_size=config.kernel_size,
        **sizes,
    )
    return FirstPersonPlanner(planner, (3, config.view_height, config.n_rays), config.view_features)


def _views(model: FirstPersonPlanner, maps: torch.Tensor | np.ndarray, fov: float) -> torch.Tensor:
    """The camera: the views of mazes ``[B, (1,) H, W]``, at the model's image size, on its device."""
    design = maps.squeeze(1).cpu().numpy() if isinstance(maps, torch.Tensor) else np.asarray(maps)
    _, height, width = model.image_shape
    views = render_maze_views(design, n_rays=width, height=height, fov=fov)
    return torch.as_tensor(views, device=next(model.parameters()).device)


def first_person_loss(
    model: FirstPersonPlanner, maps: torch.Tensor, goal: torch.Tensor, actions: torch.Tensor, aux_weight: float, fov: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Planning loss plus ``aux_weight`` x design BCE on the views of ``maps`` ``[B, 1, H, W]``.

    :return: the total, the planning loss and the BCE.
    """
    logits, design = model(_views(model, maps, fov), goal)
    planning = planning_loss(logits, actions)
    bce = F.binary_cross_entropy_with_logits(design, maps.squeeze(1))
    return planning + aux_weight * bce, planning, bce


def design_accuracy(design_logits: np.ndarray, maps: np.ndarray) -> np.ndarray:
    """Per-maze %Acc: percent of cells whose predicted design (logit > 0 means free) matches ``maps``.

    :param design_logits: ``[B, H, W]``; :param maps: ``[B, H, W]`` (nonzero free).
    :return: ``[B]`` float64 in [0, 100].
    """
    design_logits, maps = np.asarray(design_logits), np.asarray(maps)
    if design_logits.shape != maps.shape or maps.ndim != 3:
        raise ValueError(f"design logits {design_logits.shape} and maps {maps.shape} must both be [B, H, W]")
    return 100.0 * ((design_logits > 0) == (maps != 0)).mean(axis=(1, 2))


@torch.no_grad()
def evaluate_first_person(
    model: FirstPersonPlanner, mazes: MazeSplit, kernel: TransitionKernel, batch_size: int = 128, fov: float = 90.0
) -> dict[str, float]:
    """Loss (planning + BCE, weight 1), %Acc, %Opt and %Suc of the greedy policy on a split (means over mazes)."""
    device = next(model.parameters()).device
    losses, accuracy, optimal, success = [], [], [], []
    for start in range(0, len(mazes), batch_size):
        index = np.arange(start, min(start + batch_size, len(mazes)))
        maps, goal, actions = _batch(mazes, index, device)
        logits, design = model(_views(model, maps, fov), goal)
        bce = F.binary_cross_entropy_with_logits(design, maps.squeeze(1))
        losses.append(float(planning_loss(logits, actions) + bce) * len(index))
        accuracy.append(design_accuracy(design.cpu().numpy(), mazes.maps[index]))
        scores = score_policy(
            mazes.maps[index], mazes.goals[index], mazes.distances[index], logits.argmax(1).cpu().numpy(), kernel
        )
        optimal.append(scores.optimal)
        success.append(scores.success)
    return {
        "loss": sum(losses) / len(mazes),
        "percent_accuracy": float(np.concatenate(accuracy).mean()),
        "percent_optimal": float(np.concatenate(optimal).mean()),
        "percent_success": float(np.concatenate(success).mean()),
    }


def train_first_person(config: FirstPersonConfig, progress_bar: bool = False, callback: Any = None) -> dict[str, Any]:
    """Train (or resume) a first-person planner with :func:`~sb3_memory.planning.train.train`.

    The best epoch is still the one of the highest validation %Opt; the history and the test scores
    carry ``percent_accuracy`` beside %Opt and %Suc.
    """
    if min(config.n_rays, config.view_height) < 8:
        raise ValueError(f"views must be at least 8 x 8 pixels for the CNN, got {config.view_height} x {config.n_rays}")

    def loss(model: FirstPersonPlanner, maps: torch.Tensor, goal: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return first_person_loss(model, maps, goal, actions, config.aux_weight, config.fov)[0]

    def evaluate(model: FirstPersonPlanner, mazes: MazeSplit, kernel: TransitionKernel, batch_size: int = 128) -> dict:
        return evaluate_first_person(model, mazes, kernel, batch_size, config.fov)

    return train(config, progress_bar, callback, build=build_first_person, loss_fn=loss, evaluate_fn=evaluate)
