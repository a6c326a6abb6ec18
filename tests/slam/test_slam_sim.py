"""The 2D world: Prim's mazes, the ray sensor's depths on a hand-made maze, tours that visit the corners."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sb3_memory.slam.mazes import corner_cells, prim_maze, shortest_path
from sb3_memory.slam.sim import WorldConfig, cast_rays, collides, first_person_view, generate_trajectories, ray_observation


def _corridor() -> np.ndarray:
    """A 5 x 7 grid: wall border, a free corridor in row 1 from column 1 to 5, and one wall block at (2, 3)."""
    walls = np.ones((5, 7), dtype=bool)
    walls[1, 1:6] = False
    walls[2, 1:3] = False
    walls[3, 1:6] = False
    return walls


def test_prim_mazes_are_spanning_trees_of_their_cells() -> None:
    walls = prim_maze(6, np.random.default_rng(0))
    assert walls.shape == (13, 13) and walls[0].all() and walls[:, -1].all()
    cells = 36
    passages = int((~walls).sum()) - cells
    assert passages == cells - 1  # a tree: every cell reachable, no loop
    for corner in corner_cells(walls)[1:]:
        path = shortest_path(walls, (1, 1), corner)
        assert path[0] == (1, 1) and path[-1] == corner
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 and not walls[b] for a, b in itertools.pairwise(path))


def test_a_rays_depth_to_a_known_wall() -> None:
    walls = _corridor()
    origin = np.array([[1.5, 1.5]])  # the centre of block (1, 1)
    # East along row 1: the first wall is column 6, at x = 6. North (-y, theta = -pi/2): row 0 ends at y = 1.
    depth, row, col = cast_rays(walls, np.repeat(origin, 3, axis=0), np.array([0.0, -math.pi / 2, math.pi / 4]))
    assert depth[0] == pytest.approx(4.5) and (row[0], col[0]) == (1, 6)
    assert depth[1] == pytest.approx(0.5) and (row[1], col[1]) == (0, 1)
    # 45 degrees towards +x +y: through (2, 2) free, it enters block (2, 3), a wall, at x = 3 (y = 3).
    assert depth[2] == pytest.approx(1.5 * math.sqrt(2)) and (row[2], col[2]) == (2, 3)


def test_the_ray_sensor_has_241_rays_over_300_degrees_with_colour_and_depth() -> None:
    config = WorldConfig()
    walls = _corridor()
    colours = np.zeros((5, 7, 3), dtype=np.uint8)
    colours[1, 6] = (255, 0, 0)
    observation = ray_observation(config, walls, colours, np.array([[1.5, 1.5, 0.0]]))
    assert observation.shape == (1, 241, 4)
    middle = observation[0, 120]  # the ray along the heading
    assert np.allclose(middle, [1.0, 0.0, 0.0, 4.5 / config.max_depth])
    # The outermost rays point 150 degrees left and right of the heading.
    back_left = cast_rays(walls, np.array([[1.5, 1.5]]), np.array([math.radians(150)]))[0]
    assert observation[0, -1, 3] == pytest.approx(back_left[0] / config.max_depth, rel=1e-6)


def test_the_first_person_view_shows_a_near_wall_taller() -> None:
    config = WorldConfig(sensor="first_person")
    walls = _corridor()
    colours = np.full((5, 7, 3), 200, dtype=np.uint8)
    far = first_person_view(config, walls, colours, np.array([[1.5, 1.5, 0.0]]))[0]
    near = first_person_view(config, walls, colours, np.array([[5.5, 1.5, 0.0]]))[0]
    assert far.shape == (16, 48, 3) and far.dtype == np.uint8
    column = config.image_width // 2
    assert (near[:, column] > 100).all(axis=-1).sum() > (far[:, column] > 100).all(axis=-1).sum()


def test_the_agent_never_enters_a_wall_and_its_tours_visit_the_four_corners() -> None:
    config = WorldConfig(cells=4, steps=900, random_action=0.05)
    data = generate_trajectories(config, 3, np.random.default_rng(0))
    for walls, poses in zip(data["walls"], data["poses"], strict=True):
        assert not any(collides(walls, x, y, config.radius * 0.99) for x, y, _ in poses)
        corners = corner_cells(walls)
        # Every corner cell's centre is passed within 0.35 blocks (the controller's waypoint radius).
        for row, col in corners:
            assert np.min(np.hypot(poses[:, 0] - col - 0.5, poses[:, 1] - row - 0.5)) < 0.36
    assert (data["goals_reached"] >= 4).all()
    assert data["observations"].shape == (3, 900, 241, 4) and (data["actions"][:, 0] == -1).all()


def test_bad_settings_raise_value_errors() -> None:
    with pytest.raises(ValueError, match="sensor"):
        WorldConfig(sensor="lidar")
    with pytest.raises(ValueError, match="cells >= 2"):
        prim_maze(1, np.random.default_rng(0))
