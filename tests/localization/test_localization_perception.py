"""The perceptual model: the 2D one-hot case is the depth model, and a CNN learns likelihood maps of rendered views."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_memory.envs.localization_maze import LocalizationMaze, pose_depths
from sb3_memory.localization.belief import depth_likelihood
from sb3_memory.localization.perception import CosineLikelihood, ViewEncoder, pose_nll, render_views


def test_cosine_of_one_hot_depths_is_the_depth_likelihood() -> None:
    env = LocalizationMaze(15)
    env.reset(seed=3)
    free = env._free
    depths = th.as_tensor(pose_depths(free))[None]  # [1, 4, M, N]
    pose_features = th.nn.functional.one_hot(depths, 15).float()  # [1, 4, M, N, D]
    model = CosineLikelihood()
    for depth in range(4):
        observed = th.nn.functional.one_hot(th.tensor([depth]), 15).float()
        ours = model(observed, pose_features, th.as_tensor(free)[None])
        expected = th.where(th.as_tensor(free)[None, None], depth_likelihood(depths, th.tensor([depth])), 0.0)
        th.testing.assert_close(ours, expected)


def test_views_differ_by_pose_and_show_landmarks() -> None:
    env = LocalizationMaze(7)
    env.reset(seed=0)
    free = env._free
    plain = render_views(free)
    assert plain.shape == (4, 7, 7, 3, 16, 24) and plain.min() >= 0 and plain.max() <= 1
    assert (plain[:, ~free] == 0).all()
    wall = tuple(np.argwhere(~free)[5])
    marked = render_views(free, {wall: (1.0, 0.0, 0.0)})
    changed = np.abs(marked - plain).sum(axis=(3, 4, 5)) > 0
    assert 0 < changed.sum() < free.sum() * 4  # the poses that see the red wall, and only those
    with pytest.raises(ValueError, match="is a free cell"):
        render_views(free, {tuple(np.argwhere(free)[0]): (1.0, 0.0, 0.0)})


def test_a_cnn_trained_through_the_filter_puts_the_likelihood_on_the_true_pose() -> None:
    # One 7x7 maze with three landmark walls; the observation is the view of the true pose.
    th.manual_seed(0)
    env = LocalizationMaze(7)
    env.reset(seed=1)
    free = env._free
    walls = np.argwhere(~free)
    rng = np.random.default_rng(0)
    landmarks = {tuple(walls[i]): tuple(rng.uniform(size=3)) for i in rng.choice(len(walls), 3, replace=False)}
    views = th.as_tensor(render_views(free, landmarks))  # [4, M, M, 3, H, W]
    poses = th.as_tensor(np.array([(o, r, c) for o in range(4) for r, c in np.argwhere(free)]))
    model = CosineLikelihood(ViewEncoder((3, 16, 24), features=32))
    optimizer = th.optim.Adam(model.parameters(), lr=3e-3)
    mask = th.as_tensor(free)[None]

    def nll_and_belief() -> tuple[th.Tensor, float]:
        observed = views[poses[:, 0], poses[:, 1], poses[:, 2]]  # [P, 3, H, W]: the view of each true pose
        seen = model.features(observed)
        pose_features = th.zeros(1, 4, 7, 7, seen.shape[-1]).index_put((th.zeros_like(poses[:, 0]), *poses.T), seen)
        likelihood = model(observed, pose_features.expand(len(poses), -1, -1, -1, -1), mask.expand(len(poses), -1, -1))
        at_pose = likelihood[th.arange(len(poses)), poses[:, 0], poses[:, 1], poses[:, 2]]
        belief = at_pose / likelihood.reshape(len(poses), -1).sum(1)  # after one observation from a uniform prior
        return pose_nll(likelihood, poses), belief.mean().item()

    before, belief_before = nll_and_belief()
    for _ in range(30):
        loss, _ = nll_and_belief()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after, belief_after = nll_and_belief()
    # 68 poses: the untrained features spread the belief nearly uniformly (NLL 4.16 nats, log 68 = 4.22);
    # 40 steps took it to 2.46.
    assert after.item() < before.item() - 1.0, (before.item(), after.item())
    assert belief_after > 3 * belief_before, (belief_before, belief_after)


def test_bad_shapes_say_what_to_change() -> None:
    with pytest.raises(ValueError, match="image_shape must be"):
        ViewEncoder((1, 16, 24))
    with pytest.raises(ValueError, match="expects images"):
        ViewEncoder((3, 16, 24))(th.zeros(2, 3, 8, 8))
    with pytest.raises(ValueError, match="observation features have size 3"):
        CosineLikelihood()(th.zeros(1, 3), th.zeros(1, 4, 7, 7, 5), th.ones(1, 7, 7, dtype=th.bool))


def test_views_of_landmark_mazes_localize_better_than_the_depth_alone() -> None:
    from sb3_memory.localization.baselines import RandomActions, localize
    from sb3_memory.localization.perception import landmark_colours
    from sb3_memory.localization.views import ViewPerception, pixel_likelihood, train_view_likelihood

    seen, unseen = landmark_colours(20, seen=True), landmark_colours(20, seen=False)
    assert not np.isclose(seen[:, None], unseen[None]).all(-1).any()  # no colour in both palettes
    # Same episodes (seed): the view of the true pose, with landmarks, tells more than one depth.
    depth = localize(7, RandomActions(), n_episodes=16, n_envs=16, seed=5)
    views = localize(
        7, RandomActions(), n_episodes=16, n_envs=16, seed=5, perception=ViewPerception(pixel_likelihood(), 5, unseen)
    )
    assert views.accuracy > depth.accuracy, (views.accuracy, depth.accuracy)
    trained = train_view_likelihood(7, 5, steps=2, poses_per_step=8)
    assert (
        not trained.training
        and localize(7, RandomActions(), n_episodes=4, perception=ViewPerception(trained, 5, seen)).episodes == 4
    )
