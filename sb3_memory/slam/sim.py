"""The 2D maze world of thesis §4.3.1: an agent with acceleration dynamics, a ray sensor, tours of the corners.

**Integrator.** A documented numpy integrator, not Box2D: the agent is a disc of radius
``radius`` in a grid of square wall blocks, the only contact there is. Per step (``dt = 1``)::

    omega <- angular_damping * omega + angular_acceleration * turn     (turn = +1 left, -1 right, 0)
    theta <- theta + omega
    v     <- linear_damping * v + forward_acceleration * [action == forward]
    x, y  <- x + v cos(theta), y + v sin(theta), one axis at a time; an axis whose move would
             overlap a wall block is not moved (the agent slides along the wall), and the speed
             is zeroed when both are blocked (an inelastic contact)

So ``forward`` gives translational and ``turn-left`` / ``turn-right`` angular acceleration, as the
thesis's Box2D agent; the velocities are hidden state that a pose estimator must read off the
observations (the action alone does not say how far the agent moved). Box2D's contact solver would
add nothing a shortest-path follower needs, and this step is a few microseconds with no world object
to rebuild per maze; the ray casts are vectorised over a whole batch of trajectories at once.

**Sensor.** ``rays`` rays (241) spread uniformly over ``fov_degrees`` (300) around the heading,
cast through the block grid by a vectorised DDA (Amanatides-Woo); each returns the RGB colour of
the block it hits (in [0, 1]) and its Euclidean depth, so an observation is ``[rays, 4]``. The
``first_person`` sensor renders a ``[image_height, image_width, 3]`` uint8 view instead (108° of
rays, one per column, wall height inverse to the perpendicular depth, grey floor and ceiling): the
stand-in for the thesis's Doom frames.

**Tours.** The agent starts in a random cell facing a random direction and follows shortest block
paths (:func:`~sb3_memory.slam.mazes.shortest_path`) to the four corners in a random order
(``goals="corners"``), a new order after each round, or to random cells (``goals="random"``, for the
first-person variant, whose thesis data came from an exploring policy). A waypoint controller picks
the action; with probability ``random_action`` a uniform random action replaces it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sb3_memory.slam.mazes import corner_cells, layout_key, prim_maze, random_colours, shortest_path

#: Action indices.
FORWARD, LEFT, RIGHT = 0, 1, 2
N_ACTIONS = 3
SENSORS = ("rays", "first_person")


@dataclass(frozen=True)
class WorldConfig:
    """The world, agent, sensor and tour of a trajectory dataset.

    :param cells: maze cells per side (blocks per side ``2 * cells + 1``).
    :param steps: T, poses per trajectory.
    :param sensor: ``rays`` (the 2D sensor, ``[rays, 4]``) or ``first_person`` (an RGB image).
    :param rays: rays of the 2D sensor; :param fov_degrees: its field of view.
    :param image_height: rows of the first-person image; :param image_width: its columns (one ray each).
    :param image_fov_degrees: the first-person field of view.
    :param goals: ``corners`` (tours of the four corners) or ``random`` (random cells).
    :param forward_acceleration: speed added per forward step (blocks / step^2).
    :param linear_damping: speed kept per step.
    :param angular_acceleration: turn rate added per turn step (rad / step^2).
    :param angular_damping: turn rate kept per step.
    :param radius: the agent's radius (blocks).
    :param random_action: probability that a uniform random action replaces the controller's.
    :param max_depth: depths are divided by this in the observations (and capped there).
    """

    cells: int = 5
    steps: int = 512
    sensor: str = "rays"
    rays: int = 241
    fov_degrees: float = 300.0
    image_height: int = 16
    image_width: int = 48
    image_fov_degrees: float = 108.0
    goals: str = "corners"
    forward_acceleration: float = 0.06
    linear_damping: float = 0.8
    angular_acceleration: float = 0.08
    angular_damping: float = 0.6
    radius: float = 0.2
    random_action: float = 0.1
    max_depth: float = 16.0

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {SENSORS}, got {self.sensor!r}")
        if self.goals not in ("corners", "random"):
            raise ValueError(f"goals must be 'corners' or 'random', got {self.goals!r}")
        if self.steps < 2 or self.cells < 2:
            raise ValueError(f"need steps >= 2 and cells >= 2, got steps={self.steps}, cells={self.cells}")

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """``(rays, 4)`` for the ray sensor, ``(H, W, 3)`` for the first-person one."""
        if self.sensor == "rays":
            return (self.rays, 4)
        return (self.image_height, self.image_width, 3)

    def replace(self, **changes: object) -> WorldConfig:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def cast_rays(
    walls: np.ndarray, origins: np.ndarray, angles: np.ndarray, maze: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast rays through block grids; the first wall block each ray enters is its hit.

    :param walls: ``[M, m, m]`` bool wall grids (or one ``[m, m]``).
    :param origins: ``[N, 2]`` ray origins ``(x, y)``, inside a free block.
    :param angles: ``[N]`` ray directions (rad, counter-clockwise from +x).
    :param maze: ``[N]`` the grid of each ray (default: all grid 0).
    :return: ``(depth [N], row [N], col [N])``: the Euclidean distance to the hit and the block hit.
    """
    walls = walls[None] if walls.ndim == 2 else walls
    n = len(angles)
    maze = np.zeros(n, dtype=np.int64) if maze is None else maze
    dx, dy = np.cos(angles), np.sin(angles)
    dx = np.where(np.abs(dx) < 1e-12, 1e-12, dx)
    dy = np.where(np.abs(dy) < 1e-12, 1e-12, dy)
    col, row = np.floor(origins[:, 0]).astype(np.int64), np.floor(origins[:, 1]).astype(np.int64)
    step_col, step_row = np.where(dx > 0, 1, -1), np.where(dy > 0, 1, -1)
    delta_x, delta_y = np.abs(1.0 / dx), np.abs(1.0 / dy)
    # Distance along the ray to the first vertical / horizontal grid line it crosses.
    t_x = np.where(dx > 0, col + 1 - origins[:, 0], origins[:, 0] - col) * delta_x
    t_y = np.where(dy > 0, row + 1 - origins[:, 1], origins[:, 1] - row) * delta_y
    depth = np.zeros(n)
    hit = np.zeros(n, dtype=bool)
    for _ in range(2 * walls.shape[1] + 2):
        live = ~hit
        along_x = live & (t_x < t_y)
        along_y = live & ~(t_x < t_y)
        t = np.where(along_x, t_x, t_y)
        col = col + np.where(along_x, step_col, 0)
        row = row + np.where(along_y, step_row, 0)
        t_x = t_x + np.where(along_x, delta_x, 0.0)
        t_y = t_y + np.where(along_y, delta_y, 0.0)
        new = live & walls[maze, np.clip(row, 0, walls.shape[1] - 1), np.clip(col, 0, walls.shape[2] - 1)]
        depth = np.where(new, t, depth)
        hit |= new
        if hit.all():
            break
    if not hit.all():
        raise ValueError("a ray left the grid without hitting a wall: the grid needs a wall border")
    return depth, row, col


def ray_observation(
    config: WorldConfig, walls: np.ndarray, colours: np.ndarray, poses: np.ndarray, maze: np.ndarray | None = None
) -> np.ndarray:
    """The ray sensor at ``poses [N, 3]``: ``[N, rays, 4]`` float32 (RGB in [0, 1], depth / max_depth)."""
    offsets = np.deg2rad(np.linspace(-config.fov_degrees / 2, config.fov_degrees / 2, config.rays))
    n = len(poses)
    maze = np.zeros(n, dtype=np.int64) if maze is None else maze
    angles = (poses[:, 2:3] + offsets).reshape(-1)
    depth, row, col = cast_rays(walls, np.repeat(poses[:, :2], config.rays, axis=0), angles, np.repeat(maze, config.rays))
    colours = colours[None] if colours.ndim == 3 else colours
    rgb = colours[np.repeat(maze, config.rays), row, col].astype(np.float32) / 255.0
    depth = np.minimum(depth / config.max_depth, 1.0).astype(np.float32)
    return np.concatenate((rgb, depth[:, None]), axis=1).reshape(n, config.rays, 4)


def first_person_view(
    config: WorldConfig, walls: np.ndarray, colours: np.ndarray, poses: np.ndarray, maze: np.ndarray | None = None
) -> np.ndarray:
    """The first-person image at ``poses [N, 3]``: ``[N, H, W, 3]`` uint8 (column 0 is the leftmost)."""
    height, width = config.image_height, config.image_width
    half = math.radians(config.image_fov_degrees) / 2
    offsets = np.linspace(half, -half, width)  # left to right
    n = len(poses)
    maze = np.zeros(n, dtype=np.int64) if maze is None else maze
    angles = (poses[:, 2:3] + offsets).reshape(-1)
    depth, row, col = cast_rays(walls, np.repeat(poses[:, :2], width, axis=0), angles, np.repeat(maze, width))
    colours = colours[None] if colours.ndim == 3 else colours
    perpendicular = (depth * np.tile(np.cos(offsets), n)).reshape(n, width)
    shade = 1.0 / (1.0 + 0.15 * perpendicular)
    wall_rgb = colours[np.repeat(maze, width), row, col].reshape(n, width, 3) * shade[..., None]
    half_wall = 0.5 * height / (perpendicular * math.tan(half) + 1e-6)  # rows above the horizon a wall covers
    rows = np.arange(height) + 0.5 - height / 2
    is_wall = np.abs(rows)[None, :, None] <= half_wall[:, None, :]  # [N, H, W]
    background = np.where(rows < 0, 70.0, 140.0)[None, :, None, None]  # ceiling, floor
    image = np.where(is_wall[..., None], wall_rgb[:, None], background)
    return image.astype(np.uint8)


def observe(config: WorldConfig, walls: np.ndarray, colours: np.ndarray, poses: np.ndarray, maze: np.ndarray) -> np.ndarray:
    """The configured sensor at ``poses [N, 3]``: ``[N, *config.observation_shape]``."""
    if config.sensor == "rays":
        return ray_observation(config, walls, colours, poses, maze).astype(np.float16)
    return first_person_view(config, walls, colours, poses, maze)


def collides(walls: np.ndarray, x: float, y: float, radius: float) -> bool:
    """Whether a disc at ``(x, y)`` overlaps a wall block."""
    for row in range(math.floor(y - radius), math.floor(y + radius) + 1):
        for col in range(math.floor(x - radius), math.floor(x + radius) + 1):
            if walls[row, col]:
                nearest_x, nearest_y = min(max(x, col), col + 1), min(max(y, row), row + 1)
                if (x - nearest_x) ** 2 + (y - nearest_y) ** 2 < radius * radius:
                    return True
    return False


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class _Agent:
    """One agent's state, waypoints and controller."""

    def __init__(self, config: WorldConfig, walls: np.ndarray, rng: np.random.Generator) -> None:
        self.config, self.walls, self.rng = config, walls, rng
        free = np.argwhere(~walls[1::2, 1::2]) * 2 + 1  # cell blocks
        row, col = free[rng.integers(len(free))]
        start = (int(row), int(col))
        self.block = start
        self.x, self.y = start[1] + 0.5, start[0] + 0.5
        self.theta = float(rng.uniform(-math.pi, math.pi))
        self.v = self.omega = 0.0
        self.waypoints: list[tuple[int, int]] = []
        self.visited: list[tuple[int, int]] = []  # the goals reached, in order

    def _plan(self) -> None:
        if self.config.goals == "corners":
            goals = [corner_cells(self.walls)[i] for i in self.rng.permutation(4)]
        else:
            free = np.argwhere(~self.walls[1::2, 1::2]) * 2 + 1
            row, col = free[self.rng.integers(len(free))]
            goals = [(int(row), int(col))]
        here = self.block
        for goal in goals:
            path = shortest_path(self.walls, here, goal)
            self.waypoints += [*path[1:]] if path[1:] else []
            self.waypoints.append(("goal", goal))  # type: ignore[arg-type]
            here = goal

    def act(self) -> int:
        while True:
            if not self.waypoints:
                self._plan()
            target = self.waypoints[0]
            if target[0] == "goal":
                self.visited.append(target[1])  # type: ignore[arg-type]
                self.waypoints.pop(0)
                continue
            tx, ty = target[1] + 0.5, target[0] + 0.5
            if math.hypot(tx - self.x, ty - self.y) < 0.35:
                self.block = target
                self.waypoints.pop(0)
                continue
            break
        if self.rng.random() < self.config.random_action:
            return int(self.rng.integers(N_ACTIONS))
        error = _wrap(math.atan2(ty - self.y, tx - self.x) - self.theta)
        # Where the turn rate would carry the heading if no more turns were taken.
        ahead = error - self.omega * self.config.angular_damping / (1 - self.config.angular_damping)
        if ahead > 0.2:
            return LEFT
        if ahead < -0.2:
            return RIGHT
        return FORWARD

    def step(self, action: int) -> None:
        c = self.config
        turn = 1.0 if action == LEFT else -1.0 if action == RIGHT else 0.0
        self.omega = c.angular_damping * self.omega + c.angular_acceleration * turn
        self.theta += self.omega
        self.v = c.linear_damping * self.v + c.forward_acceleration * (action == FORWARD)
        x = self.x + self.v * math.cos(self.theta)
        blocked_x = collides(self.walls, x, self.y, c.radius)
        x = self.x if blocked_x else x
        y = self.y + self.v * math.sin(self.theta)
        blocked_y = collides(self.walls, x, y, c.radius)
        y = self.y if blocked_y else y
        if blocked_x and blocked_y:
            self.v = 0.0
        self.x, self.y = x, y


def generate_trajectories(
    config: WorldConfig,
    n: int,
    rng: np.random.Generator,
    layouts: tuple[np.ndarray, np.ndarray] | None = None,
    exclude: frozenset[bytes] = frozenset(),
) -> dict[str, np.ndarray]:
    """``n`` trajectories of ``config.steps`` poses, simulated in lock-step (one batched ray cast per step).

    :param rng: the only source of randomness (mazes, colours, starts, tours, random actions).
    :param layouts: ``(walls [K, m, m], colours [K, m, m, 3])`` to draw the mazes from (a seen pool);
        default: a new Prim's maze and colours per trajectory.
    :param exclude: layout keys a new maze must not have (the test layouts); redrawn until it has not.
    :return: the arrays of the ``.npz`` schema (:mod:`~sb3_memory.slam.data`): ``walls``, ``colours``,
        ``layout_keys``, ``poses [n, T, 3]`` float32 (world frame), ``actions [n, T]`` int8 (the action
        before each pose; ``-1`` before the first), ``observations [n, T, *observation_shape]``,
        ``corners_visited [n]`` int16 (goals reached within the T steps).
    """
    size = 2 * config.cells + 1
    walls = np.empty((n, size, size), dtype=bool)
    colours = np.empty((n, size, size, 3), dtype=np.uint8)
    for i in range(n):
        if layouts is not None:
            k = int(rng.integers(len(layouts[0])))
            walls[i], colours[i] = layouts[0][k], layouts[1][k]
            continue
        while True:
            walls[i] = prim_maze(config.cells, rng)
            if layout_key(walls[i]) not in exclude:
                break
        colours[i] = random_colours(size, rng)
    agents = [_Agent(config, walls[i], rng) for i in range(n)]
    poses = np.empty((n, config.steps, 3), dtype=np.float64)
    actions = np.full((n, config.steps), -1, dtype=np.int8)
    observations = np.empty(
        (n, config.steps, *config.observation_shape), dtype=np.float16 if config.sensor == "rays" else np.uint8
    )
    maze = np.arange(n)
    for t in range(config.steps):
        if t:
            for i, agent in enumerate(agents):
                actions[i, t] = agent.act()
                agent.step(int(actions[i, t]))
        poses[:, t] = [(a.x, a.y, a.theta) for a in agents]
        observations[:, t] = observe(config, walls, colours, poses[:, t], maze)
    return {
        "walls": walls,
        "colours": colours,
        "layout_keys": np.array([layout_key(w) for w in walls], dtype="S16"),
        "poses": poses.astype(np.float32),
        "actions": actions,
        "observations": observations,
        "goals_reached": np.array([len(a.visited) for a in agents], dtype=np.int16),
    }
