"""Relative <-> global pose transforms: exact inverses, composition on hand-made poses, meta-poses."""

from __future__ import annotations

import math

import pytest
import torch

from sb3_memory.slam.poses import compose, global_to_relative, meta_poses, relative_to_global, to_start_frame


def test_relative_to_global_and_back_is_the_identity_both_ways() -> None:
    generator = torch.Generator().manual_seed(0)
    relative = torch.randn(3, 50, 3, generator=generator, dtype=torch.float64)
    assert torch.allclose(global_to_relative(relative_to_global(relative)), relative, atol=1e-10)
    poses = torch.randn(2, 4, 50, 3, generator=generator, dtype=torch.float64) * 5
    assert torch.allclose(relative_to_global(global_to_relative(poses)), poses, atol=1e-10)


def test_composition_of_hand_made_relative_poses() -> None:
    # Forward 1, turn left 90 degrees, forward 1 (now along +y), turn left 90, forward 2 (along -x).
    quarter = math.pi / 2
    relative = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 0, quarter], [1, 0, 0], [0, 0, quarter], [2, 0, 0]], dtype=torch.float64)
    expected = torch.tensor(
        [[0.0, 0, 0], [1, 0, 0], [1, 0, quarter], [1, 1, quarter], [1, 1, 2 * quarter], [-1, 1, 2 * quarter]], dtype=torch.float64
    )
    assert torch.allclose(relative_to_global(relative), expected, atol=1e-12)
    # A sideways step in the body frame: facing +y, a step of (0, 1) in the body frame goes to -x.
    assert torch.allclose(
        compose(torch.tensor([2.0, 3.0, quarter]), torch.tensor([0.0, 1.0, 0.5])), torch.tensor([1.0, 3.0, quarter + 0.5])
    )


def test_relative_poses_do_not_depend_on_the_world_frame() -> None:
    generator = torch.Generator().manual_seed(1)
    world = relative_to_global(torch.randn(20, 3, generator=generator, dtype=torch.float64))
    moved = compose(torch.tensor([3.0, -2.0, 1.2], dtype=torch.float64).expand(20, 3), world)  # the same path elsewhere
    start = to_start_frame(moved)
    assert torch.allclose(start[0], torch.zeros(3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(global_to_relative(start)[1:], global_to_relative(to_start_frame(world))[1:], atol=1e-10)


def test_meta_poses_are_the_window_ends_and_check_the_length() -> None:
    poses = torch.arange(8 * 3, dtype=torch.float32).view(1, 8, 3)
    assert torch.equal(meta_poses(poses, 2), poses[:, [3, 7]])
    with pytest.raises(ValueError, match="multiple of 2\\*\\*halvings"):
        meta_poses(poses[:, :6], 2)
    with pytest.raises(ValueError, match=r"\[\.\.\., T, 3\]"):
        relative_to_global(torch.zeros(4, 2))
