"""Shapes, the attention's masking of padded steps, the aggregation's meta-poses, and a tiny fit."""

from __future__ import annotations

import pytest
import torch

from sb3_memory.slam.deepvo import DeepVO
from sb3_memory.slam.graph_optimizer import AttendOpt, NeuralGraphOptimizer, PoseAggregation
from sb3_memory.slam.local import LocalPoseEstimator
from sb3_memory.slam.poses import meta_poses, relative_to_global


@pytest.mark.parametrize("shape", [(241, 4), (16, 48, 3)])
def test_local_pose_estimator_shapes_and_a_clear_error(shape: tuple[int, ...]) -> None:
    model = LocalPoseEstimator(shape, feature_dim=32)
    observations = torch.rand(2, 6, *shape)
    actions = torch.randint(0, 3, (2, 6))
    relative, features = model.trajectory(observations, actions)
    assert relative.shape == (2, 6, 3) and features.shape == (2, 6, 32)
    assert torch.equal(relative[:, 0], torch.zeros(2, 3))  # the first pose is the origin
    with pytest.raises(ValueError, match="observations must both be"):
        model(torch.rand(3, 10, 4), torch.rand(3, 10, 4), actions[0, :3])
    with pytest.raises(ValueError, match="pass actions"):
        model(observations[:, 0], observations[:, 1])


def test_aggregation_halves_the_sequence_and_composes_the_local_poses() -> None:
    aggregation = PoseAggregation(feature_dim=8, hidden=16, halvings=3)
    relative = torch.randn(2, 32, 3) * 0.1
    features, meta_relative = aggregation(torch.randn(2, 32, 8), relative)
    assert features.shape == (2, 4, 16) and meta_relative.shape == (2, 4, 3)
    assert torch.allclose(relative_to_global(meta_relative), meta_poses(relative_to_global(relative), 3), atol=1e-6)


def test_with_zero_iterations_the_optimizer_returns_the_local_estimate_and_a_fresh_one_starts_there() -> None:
    relative = torch.randn(2, 16, 3) * 0.1
    features = torch.randn(2, 16, 8)
    local = meta_poses(relative_to_global(relative), 2)
    assert torch.allclose(NeuralGraphOptimizer(8, iterations=0, hidden=16)(features, relative)[-1], local, atol=1e-6)
    # The optimisation phase's last layer starts at zero, so untrained iterations change nothing.
    estimates = NeuralGraphOptimizer(8, iterations=3, hidden=16)(features, relative)
    assert len(estimates) == 4 and all(torch.allclose(e, local, atol=1e-6) for e in estimates)


def test_attention_weights_are_a_distribution_over_the_real_steps_only() -> None:
    torch.manual_seed(0)
    layer = AttendOpt(hidden=16, conv_layers=2)
    features = torch.randn(2, 10, 16)
    mask = torch.ones(2, 10, dtype=torch.bool)
    mask[1, 6:] = False  # the second trajectory is 6 meta-poses long, padded to 10
    attended, weights = layer.attend(features, mask)
    assert attended.shape == (2, 10, 16) and weights.shape == (2, 10, 10)
    assert torch.allclose(weights.sum(-1), torch.ones(2, 10))
    assert (weights[1, :, 6:] == 0).all()
    # Whatever the padding holds, the real steps read the same.
    changed = features.clone()
    changed[1, 6:] = 100.0
    assert torch.allclose(layer.attend(changed, mask)[0][1, :6], attended[1, :6], atol=1e-6)
    # and a padded step's pose is not updated.
    with torch.no_grad():
        for parameter in layer.parameters():
            parameter.normal_()
    _, updated = layer(features, torch.zeros(2, 10, 3), mask)
    assert (updated[1, 6:] == 0).all() and (updated[0] != 0).any()


def test_deepvo_shapes_and_carried_state_equal_one_pass() -> None:
    torch.manual_seed(0)
    model = DeepVO((241, 4), hidden=16)
    observations, actions = torch.rand(2, 8, 241, 4), torch.randint(0, 3, (2, 8))
    whole, _ = model(observations, actions)
    first, state = model(observations[:, :5], actions[:, :5])
    second, _ = model(observations[:, 5:], actions[:, 5:], state, observations[:, 4])
    assert whole.shape == (2, 8, 3)
    assert torch.allclose(torch.cat((first, second), dim=1), whole, atol=1e-5)


def test_a_tiny_fit_reduces_the_global_error() -> None:
    """A few hundred steps on one batch of made-up drifting trajectories: the optimizer learns to undo the drift."""
    torch.manual_seed(0)
    truth = torch.randn(4, 32, 3) * 0.1
    drifted = truth + torch.tensor([0.02, 0.0, 0.01])  # a constant bias per step: drift that grows along the path
    features = torch.randn(4, 32, 8)
    target = meta_poses(relative_to_global(truth), 2)
    model = NeuralGraphOptimizer(8, iterations=2, hidden=16, conv_layers=3)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    before = torch.nn.functional.mse_loss(model(features, drifted)[-1], target).item()
    for _ in range(150):
        optimizer.zero_grad()
        loss = torch.nn.functional.mse_loss(model(features, drifted)[-1], target)
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.2 * before
