"""Visual-odometry positions for the Neural Map (thesis issue: Neural Graph Optimizer into an agent, §2.5.4, ch. 4).

:class:`EstimatedPosition` replaces the oracle ``"position"`` of a suite grid env (built with
``position_signals=True``) by the position that a Local Pose Estimation model
(:class:`~sb3_memory.slam.local.LocalPoseEstimator`, thesis §4.2.1) integrates from what a ray
sensor sees, so that a Neural Map writes where visual odometry believes the agent is.

**The sensor.** The 2D ray sensor of :mod:`sb3_memory.slam.sim` (241 rays over 300 degrees, the
RGB colour and depth of the block each ray hits) is cast through the env's own wall grid, one sim
block per grid cell. Every wall block gets a random colour, drawn afresh at each reset from the
wrapper's generator (the estimator must read geometry and texture, not remember one maze's
colours). The grid agent jumps one cell or turns a quarter turn per step, so the sensor is posed at
the **cell centre with the grid heading**, plus a small Gaussian offset drawn afresh at every step
(``jitter`` cells in x and y, clipped to 0.4, and ``heading_jitter`` rad): a robot does not stop
exactly at cell centres, and without the offset every motion would be one of a handful of exact
values that a regression could learn by heart. Grid ``(row, col)`` with heading ``h`` (0 north, 1
east, ...) is the sim pose ``x = col + 0.5 + e_x``, ``y = row + 0.5 + e_y``,
``theta = (h - 1) pi / 2 + e_theta`` (the sim's y axis runs along the rows).

**The estimate.** At reset the estimate is the true start: the cell centre and heading (the thesis's
poses are relative to the start, whose pose is known). At every step the model reads the last two
sensor frames and predicts the relative pose ``(dx, dy, dtheta)`` of the new frame in the old one;
the estimate is composed with it (:func:`~sb3_memory.slam.poses.compose`), heading included, so a
heading error turns every later step (drift as integrated odometry has it). The observed position
is the estimate's ``(y - 0.5, x - 0.5)``, clipped to the position space like
:class:`~sb3_memory.wrappers.OdometryNoise`; the truth stays in ``info["true_position"]``.

**Limits.** The model gets no action: the grid env's actions (and its ``"ego_motion"`` entry) make
dead reckoning exact except for bumps into walls, which would leave nothing to estimate. Only
``"position"`` is replaced; ``"heading"`` and ``"ego_motion"`` stay the env's (the allocentric Neural
Map reads neither). There is no loop closure: the error only grows (a Neural Graph Optimizer over the
episode is not run online here). A model trained in one geometry (:func:`fit_local_estimator` on the
env itself) is what the estimate is worth there; in another geometry it is an untested transfer.
The Neural Map floors positions to cells (as the thesis's eq. in §2.5.4 does), so on a grid env, whose
true positions are integers, an estimate a hair below the truth lands in the previous cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from sb3_memory.observation_keys import HEADING_KEY, POSITION_KEY
from sb3_memory.slam.local import LocalPoseEstimator
from sb3_memory.slam.poses import compose
from sb3_memory.slam.sim import WorldConfig, ray_observation

#: The sensor: the 2D variant of thesis §4.3.1 (241 rays over 300 degrees, colour and depth).
SENSOR = WorldConfig(sensor="rays")
#: A sensor offset is clipped to this many cells, so the sensor stays inside its free cell.
MAX_OFFSET = 0.4


def _position_box(env: gym.Env, key: str) -> spaces.Box:
    space = env.observation_space
    found = space.spaces.get(key) if isinstance(space, spaces.Dict) else None
    if not isinstance(found, spaces.Box) or found.shape != (2,) or not np.isfinite(found.high).all():
        raise ValueError(
            f"EstimatedPosition needs a Dict observation with a bounded Box(2,) entry {key!r} and a "
            f"{HEADING_KEY!r} entry; got {space}. Build the env with position_signals=True."
        )
    if not isinstance(space, spaces.Dict) or HEADING_KEY not in space.spaces:
        raise ValueError(f"EstimatedPosition needs the {HEADING_KEY!r} entry of position_signals=True; got {space}")
    return found


def grid_walls(env: gym.Env) -> np.ndarray:
    """The wall grid ``[rows, cols]`` bool of a suite grid env (its ``_walls``, the one positions index).

    :raises ValueError: the env has no such grid.
    """
    walls = getattr(env.unwrapped, "_walls", None)
    if not isinstance(walls, np.ndarray) or walls.ndim != 2 or walls.dtype != bool:
        raise ValueError(
            f"EstimatedPosition casts its rays through the env's wall grid, and {type(env.unwrapped).__name__} has none "
            "(a bool array `_walls`, as IMaze and GoalSearch have)"
        )
    return walls


class GridSensor:
    """The ray sensor posed in a grid env (see the module docstring).

    :param jitter: standard deviation of the sensor's offset from the cell centre, in cells.
    :param heading_jitter: standard deviation of its heading offset, in rad.
    :param world: the sensor's settings (rays, field of view, depth scale).
    """

    def __init__(self, jitter: float = 0.05, heading_jitter: float = 0.05, world: WorldConfig = SENSOR) -> None:
        if not (jitter >= 0 and heading_jitter >= 0):
            raise ValueError(f"jitter and heading_jitter must be >= 0, got {jitter!r} and {heading_jitter!r}")
        if world.sensor != "rays":
            raise ValueError(f"the grid sensor is the 2D ray sensor: world.sensor must be 'rays', got {world.sensor!r}")
        self.jitter, self.heading_jitter, self.world = float(jitter), float(heading_jitter), world
        self.walls = np.ones((3, 3), dtype=bool)
        self.colours = np.zeros((3, 3, 3), dtype=np.uint8)

    def new_episode(self, walls: np.ndarray, rng: np.random.Generator) -> None:
        """Take the episode's wall grid and draw a random colour per block."""
        if (
            walls.shape[0] < 3
            or walls.shape[1] < 3
            or not (walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all())
        ):
            raise ValueError(f"the wall grid needs a wall border for the rays to end on, got shape {walls.shape}")
        self.walls = np.array(walls, dtype=bool)
        self.colours = rng.integers(0, 256, size=(*walls.shape, 3), dtype=np.uint8)

    @staticmethod
    def nominal_pose(position: np.ndarray, heading: float) -> np.ndarray:
        """The sim pose ``(x, y, theta)`` of a cell ``(row, col)`` and grid heading (0 north .. 3 west)."""
        return np.array([position[1] + 0.5, position[0] + 0.5, (float(heading) - 1.0) * math.pi / 2])

    def pose(self, position: np.ndarray, heading: float, rng: np.random.Generator) -> np.ndarray:
        """The nominal pose plus this step's offset: ``[3]`` float64."""
        offset = np.clip(rng.normal(0.0, self.jitter, 2), -MAX_OFFSET, MAX_OFFSET) if self.jitter else np.zeros(2)
        turn = rng.normal(0.0, self.heading_jitter) if self.heading_jitter else 0.0
        return self.nominal_pose(position, heading) + np.array([offset[0], offset[1], turn])

    def view(self, pose: np.ndarray) -> np.ndarray:
        """What the sensor sees at ``pose [3]``: ``[rays, 4]`` float32 (RGB in [0, 1], depth / max_depth)."""
        return ray_observation(self.world, self.walls, self.colours, pose[None])[0]


def relative_pose(previous: np.ndarray, current: np.ndarray) -> np.ndarray:
    """The pose ``current [3]`` in the frame of ``previous [3]``, the turn wrapped to ``[-pi, pi)``."""
    cos, sin = math.cos(previous[2]), math.sin(previous[2])
    dx, dy = current[0] - previous[0], current[1] - previous[1]
    turn = (current[2] - previous[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([cos * dx + sin * dy, -sin * dx + cos * dy, turn])


#: ``estimator(previous [N, rays, 4], current [N, rays, 4]) -> delta [N, 3]`` (or ``(delta, ...)``).
Estimator = Callable[[torch.Tensor, torch.Tensor], Any]


class EstimatedPosition(gym.ObservationWrapper[dict[str, Any], Any, dict[str, Any]]):
    """Replace the observed position by one integrated from a local pose estimator's frame-to-frame motion.

    The observation space is unchanged. ``info["true_position"]`` holds the env's position. The
    sensor's colours and offsets come from the wrapper's own generator, seeded by
    ``reset(seed=...)``, so the env's random stream is the same with and without the wrapper.

    :param env: a suite grid env with ``position_signals=True`` (a Dict observation with a bounded
        ``"position"`` ``(row, col)`` and a ``"heading"``, and a wall grid ``_walls``), e.g. ``IMaze``
        or ``GoalSearch``.
    :param estimator: a :class:`~sb3_memory.slam.local.LocalPoseEstimator` built with
        ``observation_shape=(rays, 4)`` and ``use_actions=False`` (:func:`fit_local_estimator` trains
        one), or any callable with its signature.
    :param jitter: the sensor's offset from the cell centre (cells); :param heading_jitter: its heading offset (rad).
    :param world: the sensor's settings.
    :param key: the observation entry to replace.

    >>> import torch
    >>> from sb3_memory.envs import IMaze
    >>> from sb3_memory.slam.local import LocalPoseEstimator
    >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
    <...>
    >>> model = LocalPoseEstimator((241, 4), use_actions=False)  # untrained: see fit_local_estimator
    >>> env = EstimatedPosition(IMaze(size=5, horizon=20, start_heading=1, position_signals=True), model)
    >>> obs, info = env.reset(seed=0)
    >>> bool((obs["position"] == info["true_position"]).all())  # the start is known
    True
    """

    def __init__(
        self,
        env: gym.Env,
        estimator: Estimator,
        *,
        jitter: float = 0.05,
        heading_jitter: float = 0.05,
        world: WorldConfig = SENSOR,
        key: str = POSITION_KEY,
    ) -> None:
        super().__init__(env)
        box = _position_box(env, key)  # the wall grid is read at each reset (GoalSearch draws it there)
        if isinstance(estimator, LocalPoseEstimator):
            if estimator.use_actions:
                raise ValueError(
                    "the estimator must be built with use_actions=False: the grid env's actions make dead reckoning "
                    "exact, so EstimatedPosition gives the model the sensor frames only"
                )
            if estimator.encoder.observation_shape != (world.rays, 4):
                raise ValueError(
                    f"the estimator reads frames of shape {estimator.encoder.observation_shape}, the sensor gives "
                    f"{(world.rays, 4)}: build it with LocalPoseEstimator(({world.rays}, 4), use_actions=False)"
                )
            estimator.eval()
        self.estimator, self.key = estimator, key
        self.sensor = GridSensor(jitter, heading_jitter, world)
        self._low, self._high = box.low.astype(np.float64), box.high.astype(np.float64)
        self._rng = np.random.default_rng()
        self._estimate = np.zeros(3)  # the estimated sim pose (x, y, theta), theta unwrapped
        self._view = np.zeros((world.rays, 4), dtype=np.float32)
        self._true_position = np.zeros(2, dtype=box.dtype)
        self.sensor_pose = np.zeros(3)  #: the true sim pose of the sensor at the last step

    @property
    def estimated_pose(self) -> np.ndarray:
        """The estimated sim pose ``(x, y, theta)`` (a copy)."""
        return self._estimate.copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        self.sensor.new_episode(grid_walls(self.env), self._rng)
        position, heading = np.asarray(obs[self.key], dtype=np.float64), float(obs[HEADING_KEY][0])
        self.sensor_pose = self.sensor.pose(position, heading, self._rng)
        self._view = self.sensor.view(self.sensor_pose)
        self._estimate = self.sensor.nominal_pose(position, heading)
        return self.observation(obs), {**info, "true_position": self._true_position.copy()}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        position, heading = np.asarray(obs[self.key], dtype=np.float64), float(obs[HEADING_KEY][0])
        self.sensor_pose = self.sensor.pose(position, heading, self._rng)
        view = self.sensor.view(self.sensor_pose)
        with torch.no_grad():
            out = self.estimator(torch.as_tensor(self._view[None]), torch.as_tensor(view[None]))
        delta = (out[0] if isinstance(out, tuple) else out).reshape(3).double()
        self._estimate = compose(torch.as_tensor(self._estimate), delta).numpy()
        self._view = view
        return self.observation(obs), float(reward), terminated, truncated, {**info, "true_position": self._true_position.copy()}

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """The observation with the estimated, clipped ``(row, col)`` (the true one is kept for ``info``)."""
        true_position = np.asarray(observation[self.key])
        self._true_position = true_position.copy()
        estimate = np.array([self._estimate[1] - 0.5, self._estimate[0] - 0.5])
        return {**observation, self.key: np.clip(estimate, self._low, self._high).astype(true_position.dtype)}


def sensor_pairs(
    env: gym.Env, n_pairs: int, seed: int, *, jitter: float = 0.05, heading_jitter: float = 0.05, world: WorldConfig = SENSOR
) -> dict[str, np.ndarray]:
    """Training pairs for the estimator: consecutive sensor frames of uniform random actions in ``env``.

    :param env: a grid env as :class:`EstimatedPosition` takes (its layouts are the geometry trained on).
    :param n_pairs: pairs to collect (episodes are played until there are this many steps).
    :param seed: seeds the env, its action space and the sensor.
    :return: ``previous``, ``current`` ``[n_pairs, rays, 4]`` float32 and ``relative [n_pairs, 3]``
        float32, the pose of each current frame in the previous one's frame.
    """
    if n_pairs < 1:
        raise ValueError(f"n_pairs must be >= 1, got {n_pairs}")
    _position_box(env, POSITION_KEY)
    sensor, rng = GridSensor(jitter, heading_jitter, world), np.random.default_rng(seed)
    env.action_space.seed(seed)
    previous: list[np.ndarray] = []
    current: list[np.ndarray] = []
    relative: list[np.ndarray] = []
    obs, _ = env.reset(seed=seed)
    done = True
    while len(relative) < n_pairs:
        if done:
            sensor.new_episode(grid_walls(env), rng)
            pose = sensor.pose(np.asarray(obs[POSITION_KEY], dtype=np.float64), float(obs[HEADING_KEY][0]), rng)
            view = sensor.view(pose)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        new_pose = sensor.pose(np.asarray(obs[POSITION_KEY], dtype=np.float64), float(obs[HEADING_KEY][0]), rng)
        new_view = sensor.view(new_pose)
        previous.append(view)
        current.append(new_view)
        relative.append(relative_pose(pose, new_pose))
        pose, view, done = new_pose, new_view, terminated or truncated
        if done:
            obs, _ = env.reset()
    return {"previous": np.stack(previous), "current": np.stack(current), "relative": np.stack(relative).astype(np.float32)}


def fit_local_estimator(
    pairs: dict[str, np.ndarray],
    *,
    epochs: int = 10,
    minibatch: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    feature_dim: int = 128,
) -> tuple[LocalPoseEstimator, list[float]]:
    """Fit a :class:`~sb3_memory.slam.local.LocalPoseEstimator` (no action input) to :func:`sensor_pairs`.

    The loss is the MSE of ``(dx, dy, dtheta)``, as the slam trainer's local stage
    (:mod:`sb3_memory.slam.train`); that trainer streams the sim's accelerating agent, whose steps
    are a few hundredths of the grid's one-cell jumps and quarter turns, so it is not used here.

    :return: the model (eval mode) and the mean loss of each epoch.
    """
    if epochs < 1 or minibatch < 1:
        raise ValueError(f"epochs and minibatch must be >= 1, got {epochs} and {minibatch}")
    torch.manual_seed(seed)
    previous, current = torch.as_tensor(pairs["previous"]), torch.as_tensor(pairs["current"])
    target = torch.as_tensor(pairs["relative"])
    model = LocalPoseEstimator(tuple(previous.shape[1:]), feature_dim, use_actions=False)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    model.train()
    for _ in range(epochs):
        epoch = []
        for chunk in torch.randperm(len(target), generator=generator).split(minibatch):
            delta, _ = model(previous[chunk], current[chunk])
            loss = torch.nn.functional.mse_loss(delta, target[chunk])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            epoch.append(loss.item())
        losses.append(float(np.mean(epoch)))
    model.eval()
    return model, losses
