"""Planning from first-person views: the views feed the model, %Acc, the design loss, a tiny training run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from sb3_memory.planning.data import MazeDataset, generate_dataset
from sb3_memory.planning.first_person import (
    FirstPersonConfig,
    FirstPersonPlanner,
    build_first_person,
    design_accuracy,
    first_person_loss,
    render_maze_views,
    train_first_person,
)
from sb3_memory.planning.kernels import get_kernel
from sb3_memory.planning.metrics import score_policy
from sb3_memory.planning.models import GPPN
from sb3_memory.planning.solver import goal_maps
from sb3_memory.planning.train import _batch

#: A hand-made 5x5 maze: a ring of free cells around a wall pillar, walls at the border.
RING = np.array(
    [
        [0, 0, 0, 0, 0],
        [0, 1, 1, 1, 0],
        [0, 1, 0, 1, 0],
        [0, 1, 1, 1, 0],
        [0, 0, 0, 0, 0],
    ],
    dtype=np.uint8,
)


@pytest.fixture(autouse=True)
def one_thread() -> None:
    torch.set_num_threads(1)


def small_model(kernel: str = "news", image: tuple[int, int] = (8, 8)) -> FirstPersonPlanner:
    config = FirstPersonConfig(data="", out="", model="gppn", iterations=3, hidden=8, view_height=image[0], n_rays=image[1])
    config.view_features = 8
    return build_first_person(config, get_kernel(kernel))


def test_the_views_of_a_hand_made_maze_feed_the_model_with_the_right_shapes() -> None:
    views = render_maze_views(RING[None], n_rays=8, height=8)
    assert views.shape == (1, 4, 5, 5, 3, 8, 8)
    lit = views.reshape(1, 4, 5, 5, -1).max(axis=-1) > 0
    assert (lit == (RING[None, None] != 0)).all()  # every free pose sees a wall; wall cells are blank
    # Facing north from (3, 1) the wall is 2 cells away; facing east from (1, 1) it is 3 away: a shorter column.
    assert views[0, 0, 3, 1].sum() > views[0, 1, 1, 1].sum()
    goal = torch.as_tensor(goal_maps(np.array([[0, 1, 3]]), 1, 5, 5))
    logits, design = small_model()(torch.as_tensor(views), goal)
    assert logits.shape == (1, 4, 1, 5, 5) and design.shape == (1, 5, 5)
    differential = small_model("diffdrive")(torch.as_tensor(views), torch.as_tensor(goal_maps(np.array([[2, 1, 3]]), 4, 5, 5)))
    assert differential[0].shape == (1, 3, 4, 5, 5)


def test_blank_views_skip_the_cnn_but_encode_as_if_they_went_through_it() -> None:
    model = small_model()
    views = torch.as_tensor(render_maze_views(RING[None], n_rays=8, height=8))
    flat = views.reshape(-1, 3, 8, 8)
    every_view = model.encoder(flat).view(1, 4, 5, 5, -1).permute(0, 1, 4, 2, 3).reshape(1, -1, 5, 5)
    torch.testing.assert_close(model.encode_views(views), every_view)


def test_a_wrong_input_shape_says_what_the_views_must_be() -> None:
    with pytest.raises(ValueError, match=r"views must be \[B, 4, H, W, 3, 8, 8\]"):
        small_model()(torch.zeros(1, 4, 5, 5, 3, 12, 16), torch.zeros(1, 1, 5, 5))
    with pytest.raises(ValueError, match="in_channels must be 1"):
        FirstPersonPlanner(GPPN(in_channels=2), (3, 8, 8))


def test_percent_accuracy_of_a_perfect_design_prediction_is_100() -> None:
    perfect = np.where(RING != 0, 3.0, -3.0)[None]
    assert design_accuracy(perfect, RING[None]).tolist() == [100.0]
    one_wrong = perfect.copy()
    one_wrong[0, 2, 2] = 1.0  # the pillar predicted free
    assert design_accuracy(one_wrong, RING[None])[0] == pytest.approx(100.0 * 24 / 25)
    with pytest.raises(ValueError, match="must both be"):
        design_accuracy(perfect[0], RING[None])


def test_the_design_loss_falls_on_a_tiny_fit() -> None:
    mazes = generate_dataset(7, "news", n_train=8, n_validation=0, n_test=0, seed=0).splits["train"]
    model = small_model()
    optimizer = torch.optim.RMSprop(model.parameters(), lr=1e-3, eps=1e-6)
    maps, goal, actions = _batch(mazes, np.arange(len(mazes)), torch.device("cpu"))
    bce = []
    for _ in range(15):
        loss, _, design_loss = first_person_loss(model, maps, goal, actions, aux_weight=1.0, fov=90.0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        bce.append(design_loss.item())
    assert bce[-1] < 0.3 * bce[0], bce


@pytest.fixture(scope="module")
def mazes(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("first_person") / "mazes.npz"
    generate_dataset(7, "news", n_train=96, n_validation=16, n_test=32, seed=0).save(path)
    return str(path)


def test_a_tiny_training_run_plans_better_than_a_random_policy(mazes: str, tmp_path: Path) -> None:
    config = FirstPersonConfig(
        data=mazes, out=str(tmp_path), model="gppn", iterations=6, hidden=16, epochs=4, batch_size=16, n_rays=8, view_height=8,
        view_features=8, train_eval_mazes=16, lr=3e-3,
    )  # fmt: skip
    metrics = train_first_person(config)
    test = MazeDataset.load(mazes).splits["test"]
    random_actions = np.random.default_rng(0).integers(4, size=test.distances.shape)
    random = score_policy(test.maps, test.goals, test.distances, random_actions, get_kernel("news"))
    assert metrics["test"]["percent_accuracy"] > 95.0  # the design is easy to read off a cell's own views
    assert metrics["test"]["percent_optimal"] > random.percent_optimal + 10.0, (metrics["test"], random.percent_optimal)
    assert {"train_percent_accuracy", "validation_percent_accuracy"} <= set(metrics["history"][-1])
    # A resumed run with the same options is done already; another camera is another run.
    with pytest.raises(ValueError, match="n_rays"):
        train_first_person(FirstPersonConfig(**{**config.__dict__, "n_rays": 12}))
