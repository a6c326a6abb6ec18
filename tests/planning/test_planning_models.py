"""VIN and GPPN: output shapes over K, F and kernels, receptive fields, input checks."""

from __future__ import annotations

import pytest
import torch

from sb3_memory.planning.models import GPPN, PLANNERS, VIN, Planner


def small(name: str, **kwargs: int) -> Planner:
    """A planner with small hidden sizes, so that the tests run in milliseconds.

    The VIN's value weights start at zero (no propagation yet); random ones here let values travel.
    """
    sizes = {"vin": {"hidden": 8, "embedding": 6}, "gppn": {"hidden": 6}}[name]
    model = PLANNERS[name](**sizes, **kwargs)
    if isinstance(model, VIN):
        torch.nn.init.normal_(model.q_value.weight)
    return model


@pytest.mark.parametrize("name", PLANNERS)
@pytest.mark.parametrize(("iterations", "kernel_size"), [(1, 1), (2, 3), (5, 5)])
@pytest.mark.parametrize(("num_actions", "num_orientations"), [(4, 1), (8, 1), (3, 4)])
def test_logits_cover_every_action_orientation_and_cell(
    name: str, iterations: int, kernel_size: int, num_actions: int, num_orientations: int
) -> None:
    model = small(
        name,
        in_channels=2,
        num_actions=num_actions,
        num_orientations=num_orientations,
        iterations=iterations,
        kernel_size=kernel_size,
    )
    features, goal = torch.rand(3, 2, 7, 9), torch.zeros(3, num_orientations, 7, 9)
    goal[:, -1, 2, 4] = 1
    logits = model(features, goal)
    assert logits.shape == (3, num_actions, num_orientations, 7, 9)
    logits.sum().backward()
    assert all(p.grad is not None for p in model.parameters())


def test_default_sizes_are_the_thesis() -> None:
    assert VIN().hidden == 600 and GPPN().hidden == 150
    assert VIN().encoder.out_channels == 150


@pytest.mark.parametrize("name", PLANNERS)
def test_a_cell_sees_only_its_receptive_field(name: str) -> None:
    # One iteration of F = 3 reads 3 cells away: the encoder, the GPPN's initial state or the VIN's
    # W^R, and one step.
    # A reshape that mixes up cells (or the batch) would let the far corner see the change.
    torch.manual_seed(0)
    model = small(name, iterations=1, kernel_size=3)
    features, goal = torch.rand(2, 1, 10, 12), torch.zeros(2, 1, 10, 12)
    goal[:, 0, 5, 6] = 1
    changed = features.clone()
    changed[0, 0, 0, 0] += 1.0
    difference = (model(changed, goal) - model(features, goal)).abs().amax(dim=(1, 2))  # [B, H, W]
    assert difference[0, 0, 0] > 0
    assert difference[0, 4:, :].max() == 0 and difference[0, :, 4:].max() == 0
    assert difference[1].max() == 0


@pytest.mark.parametrize("name", PLANNERS)
def test_more_iterations_reach_farther(name: str) -> None:
    torch.manual_seed(0)
    model = small(name, iterations=4, kernel_size=3)
    features, goal = torch.rand(1, 1, 12, 12), torch.zeros(1, 1, 12, 12)
    goal[0, 0, 6, 6] = 1
    changed = features.clone()
    changed[0, 0, 0, 0] += 1.0
    difference = (model(changed, goal) - model(features, goal)).abs().amax(dim=(1, 2))[0]
    assert difference[5, 5] > 0  # beyond one iteration's reach, within four


@pytest.mark.parametrize("name", PLANNERS)
def test_bad_shapes_and_options_say_what_to_change(name: str) -> None:
    model = small(name, in_channels=1, num_orientations=4, num_actions=3)
    with pytest.raises(ValueError, match=r"features must be \[B, 1, H, W\]"):
        model(torch.zeros(1, 2, 5, 5), torch.zeros(1, 4, 5, 5))
    with pytest.raises(ValueError, match="goal_map"):
        model(torch.zeros(1, 1, 5, 5), torch.zeros(1, 1, 5, 5))
    with pytest.raises(ValueError, match="odd"):
        small(name, kernel_size=4)
    with pytest.raises(ValueError, match="iterations"):
        small(name, iterations=0)
