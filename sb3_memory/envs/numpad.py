"""Numpad: press a hidden sequence of pads with a rolling, jumping sphere (thesis §6.3.1, Fig. 6.2).

A point-mass "sphere" moves on a platform of ``N x N`` square pads (a telephone number pad for
N = 3). A pad is pressed when the sphere, on the ground, touches its centre. A hidden sequence of
pads gives +1 for each correct next pad, once per pad; a wrong pad clears all lit pads and the agent
starts the sequence over. After the full sequence every pad goes dark and the sequence can be
pressed again, for more reward, until the 500-step horizon. The return measures how well the agent
searched for the sequence and memorised it.

The physics is simple numpy (the thesis's env is MuJoCo), in units of pads (1 pad = 1 m):

* horizontal: on the ground, ``v <- v + dt (F a / m - friction v)`` with ``a`` the planar action
  in ``[-1, 1]^2`` (semi-implicit Euler, so the speed of each axis stays below ``F / (m friction)``);
  in the air neither force nor friction acts (a ballistic jump);
* vertical: a jump sets the vertical speed to ``jump_speed`` (an impulse ``m jump_speed``), then
  gravity pulls the sphere back; it lands, at rest vertically, when its height reaches 0;
* walls: the sphere's centre stays on the platform ``[0, N]^2``; hitting an edge stops the motion
  across it.
"""

from __future__ import annotations

import heapq
import itertools
import math
from functools import lru_cache
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_memory.envs.base import EGO_MOTION_KEY, HEADING_KEY, OBSERVATION_KEY, POSITION_KEY, TaskEnv, in_test_split

SIZES = (2, 3, 4)
_PAD_PIXELS = 64  # render scale
_TWO_PI = 2.0 * math.pi


def moore_neighbours(size: int) -> tuple[tuple[int, ...], ...]:
    """For every pad ``row * size + col``, the pads of its Moore neighbourhood (the 8 around it)."""
    neighbours = []
    for pad in range(size * size):
        row, col = divmod(pad, size)
        neighbours.append(
            tuple(
                (row + d_row) * size + col + d_col
                for d_row in (-1, 0, 1)
                for d_col in (-1, 0, 1)
                if (d_row or d_col) and 0 <= row + d_row < size and 0 <= col + d_col < size
            )
        )
    return tuple(neighbours)


def sequence_in_test_split(sequence: tuple[int, ...], size: int, test_fraction: float) -> bool:
    """Whether a pad sequence is held out for the test split (a hash of the pad size and sequence)."""
    return in_test_split(("numpad", size, tuple(sequence)), test_fraction)


@lru_cache(maxsize=16)
def all_sequences(size: int, length: int) -> tuple[tuple[int, ...], ...]:
    """Every valid sequence (Moore-neighbour steps, no pad twice) of ``length`` pads, for small pads."""
    neighbours = moore_neighbours(size)
    found: list[tuple[int, ...]] = []

    def extend(sequence: list[int]) -> None:
        if len(sequence) == length:
            found.append(tuple(sequence))
            return
        for pad in neighbours[sequence[-1]]:
            if pad not in sequence:
                sequence.append(pad)
                extend(sequence)
                sequence.pop()

    for start in range(size * size):
        extend([start])
    return tuple(found)


@lru_cache(maxsize=32)
def split_sequences(size: int, length: int, test_fraction: float, split: str) -> tuple[tuple[int, ...], ...]:
    """The sequences of one split, enumerated (used for ``size <= 3``, where there are at most a few thousand)."""
    want_test = split == "test"
    return tuple(s for s in all_sequences(size, length) if sequence_in_test_split(s, size, test_fraction) == want_test)


class Numpad(TaskEnv[Any, np.ndarray]):
    """Numpad: find and repeat a hidden sequence of pads on an ``N x N`` pad by moving a sphere.

    Pads are numbered ``row * N + col``; pad ``(row, col)`` covers ``x in [col, col + 1]``,
    ``y in [row, row + 1]`` and has its centre at ``(col + 0.5, row + 0.5)``. A pad is *pressed*
    when the sphere, on the ground, enters the disc of radius ``activation_radius`` around its
    centre (entering again after leaving presses again; staying does not). Rules of a press:

    * the next pad of the sequence lights up and gives +1 if it has not already been rewarded since
      the last full sequence (each pad's reward comes once: a restart after a mistake earns nothing
      until it gets further than before);
    * any other pad (a lit one too) clears all lit pads: the sequence starts over;
    * the last pad of the sequence completes it: all pads go dark, the rewards are available again.

    Action ``Box(-1, 1, (3,))``: the planar force ``(a_x, a_y) * max_force`` and a jump when the third
    entry is positive (only from the ground). Observation ``Box((13 + N^2,))``, float32 (here
    ``[x, y]`` lie in ``[0, N]``; ``y`` grows with the pad row):

    ``[x, y, z, v_x, v_y, v_z, acc_x, acc_y, acc_z, lit pads (N^2), previous action (3), previous reward]``

    with ``acc`` the velocity change of the last step over ``dt``. With ``position_signals=True`` the
    observation is a Dict: the vector under ``"observation"`` plus ``"position"`` ``(y, x)`` (row and
    column coordinates, in pads), ``"heading"`` (the direction of the horizontal velocity in radians
    clockwise from north, north being decreasing ``y``, in ``[0, 2 pi)``; kept while the sphere is
    at rest, 0 at reset) and ``"ego_motion"`` (``(forward, right, turn)``: the horizontal
    displacement in the previous heading's frame, in pads, and the heading change in radians).

    The task is the sequence, a tuple of ``sequence_length`` pad numbers (default ``N^2``: every
    pad, "a sequence of up to N^2 numbers"), each the Moore neighbour of the previous one, no pad
    twice. The test split holds out ``test_fraction`` of the sequences by a hash
    (:func:`sequence_in_test_split`); for N <= 3 tasks are uniform over the enumerated sequences of
    the split, for N = 4 a random self-avoiding walk is redrawn until it has the full length (not
    exactly uniform). The sphere starts at rest at a uniform point of the platform outside the pad
    discs (``reset(options={"start": (x, y)})`` places it); the episode is truncated after
    ``max_steps`` steps.

    ``info`` at every step: ``"pad_pressed"`` (the pad pressed at this step, -1 for none),
    ``"sequence_progress"`` (pads lit in the current attempt), ``"completed_sequences"`` (full
    sequences so far in the episode), ``"wrong_presses"`` (clears so far), ``"success"`` and
    ``"is_success"`` (at least one full sequence). The thesis reports the episode return.

    Scores per 500-step episode (default physics, full-length sequences), measured: the oracle
    (:class:`NumpadOracle`, which knows the sequence and steers through the gaps between pad
    centres, 200 episodes) returns 37.5 for N = 3 (3.7 full sequences, never a wrong pad), 40.7 for
    N = 2 (9.7 sequences) and 35.5 for N = 4 (2.0 sequences); a uniformly random policy (1,000
    episodes) returns 0.41 (N = 3), 0.70 (N = 2) and 0.25 (N = 4).

    :param size: pad side N, 2 to 4 as in the thesis.
    :param sequence_length: pads in the hidden sequence, 1 to N^2 (None: N^2).
    :param max_steps: horizon (500).
    :param dt: physics step in seconds.
    :param mass: mass of the sphere (kg).
    :param max_force: planar force of a full action (N).
    :param friction: viscous ground friction per second (``friction * dt <= 1``).
    :param gravity: gravitational acceleration (m/s^2).
    :param jump_speed: vertical take-off speed of a jump (m/s).
    :param activation_radius: distance from a pad centre within which the sphere presses it (< 0.5).
    :param test_fraction: share of the sequences held out for the test split, in (0, 1).
    :param position_signals: add the position-signal keys (a Dict observation).
    :param split: ``"train"`` or ``"test"``.
    :param resample_task: draw a new sequence at every reset (True) or keep it (False).
    :param render_mode: None or ``"rgb_array"`` (a top-down view).

    >>> env = Numpad(size=3)
    >>> obs, info = env.reset(seed=0, options={"task": (0, 1, 2)})
    >>> obs.shape
    (22,)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        size: int = 3,
        sequence_length: int | None = None,
        max_steps: int = 500,
        dt: float = 0.05,
        mass: float = 1.0,
        max_force: float = 10.0,
        friction: float = 5.0,
        gravity: float = 9.81,
        jump_speed: float = 3.0,
        activation_radius: float = 0.25,
        test_fraction: float = 0.2,
        position_signals: bool = False,
        *,
        split: str = "train",
        resample_task: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        if size not in SIZES:
            raise ValueError(f"size must be one of {SIZES}, got {size}")
        length = size * size if sequence_length is None else sequence_length
        if not 1 <= length <= size * size:
            raise ValueError(f"sequence_length must be in [1, {size * size}] for size {size}, got {sequence_length}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, got {max_steps}")
        for name, value in (("dt", dt), ("mass", mass), ("max_force", max_force), ("friction", friction), ("gravity", gravity)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
        if friction * dt > 1:
            raise ValueError(f"friction * dt must be at most 1 (stable friction), got friction={friction}, dt={dt}")
        if jump_speed < 0:
            raise ValueError(f"jump_speed must be non-negative, got {jump_speed}")
        if not 0 < activation_radius < 0.5:
            raise ValueError(f"activation_radius must be in (0, 0.5) (pad centres are 1 apart), got {activation_radius}")
        if not 0.0 < test_fraction < 1.0:
            raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
        self.size = int(size)
        self.sequence_length = int(length)
        self.max_steps = int(max_steps)
        self.dt, self.mass, self.max_force = float(dt), float(mass), float(max_force)
        self.friction, self.gravity, self.jump_speed = float(friction), float(gravity), float(jump_speed)
        self.activation_radius = float(activation_radius)
        self.test_fraction = float(test_fraction)
        self.position_signals = bool(position_signals)
        self._neighbours = moore_neighbours(self.size)
        if self.size <= 3 and not split_sequences(self.size, self.sequence_length, self.test_fraction, self.split):
            raise ValueError(
                f"test_fraction={test_fraction} leaves the {split} split of size {size}, sequence_length {length} empty"
            )

        n_pads = self.size * self.size
        self._n_pads = n_pads
        self.max_speed = self.max_force / (self.mass * self.friction)  # per axis, see the module docstring
        # Bounds (1% slack): a step changes a horizontal speed by at most 2 F / m, or stops it at a wall;
        # a landing stops a fall of at most the take-off speed plus the last steps of gravity.
        fall_speed = self.jump_speed + 2 * self.gravity * self.dt
        horizontal_acc = max(2 * self.max_force / self.mass, self.max_speed / self.dt)
        vertical_acc = fall_speed / self.dt + self.gravity
        height = self.jump_speed**2 / (2 * self.gravity) + self.gravity * self.dt**2
        high = np.concatenate(
            [
                [self.size, self.size, height, self.max_speed, self.max_speed, fall_speed],
                [horizontal_acc, horizontal_acc, vertical_acc],
                np.ones(n_pads + 4),  # lit pads, previous action, previous reward
            ]
        )
        high[:9] *= 1.01
        low = -high
        low[:3] = low[9 : 9 + n_pads] = low[-1] = 0.0
        vector_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        if self.position_signals:
            step = 1.01 * math.sqrt(2.0) * self.max_speed * self.dt  # the longest horizontal move of a step
            self.observation_space: spaces.Space[Any] = spaces.Dict(
                {
                    OBSERVATION_KEY: vector_space,
                    POSITION_KEY: spaces.Box(0.0, float(self.size), (2,), dtype=np.float32),
                    HEADING_KEY: spaces.Box(0.0, _TWO_PI, (1,), dtype=np.float32),
                    EGO_MOTION_KEY: spaces.Box(
                        np.array([-step, -step, -math.pi], np.float32), np.array([step, step, math.pi], np.float32)
                    ),
                }
            )
        else:
            self.observation_space = vector_space
        self._centres = np.array([[col + 0.5, row + 0.5] for row in range(self.size) for col in range(self.size)])

        self._obs = np.zeros(13 + n_pads, dtype=np.float32)
        self._lit = np.zeros(n_pads, dtype=np.float32)
        self._x = self._y = self._z = 0.0
        self._vx = self._vy = self._vz = 0.0
        self._acc = (0.0, 0.0, 0.0)
        self._previous_action = (0.0, 0.0, 0.0)
        self._previous_reward = 0.0
        self._touching = -1  # the pad whose centre the sphere touches on the ground, -1 for none
        self._progress = self._rewarded = 0  # pads lit in this attempt; pads rewarded since the last full sequence
        self._completed = self._wrong = self._presses = 0
        self._heading = 0.0
        self._ego_motion = (0.0, 0.0, 0.0)
        self._t = 0

    # ----------------------------------------------------------------- tasks

    def sample_task(self, rng: np.random.Generator) -> tuple[int, ...]:
        """A sequence of this split (see the class docstring for the distribution)."""
        if self.size <= 3:
            sequences = split_sequences(self.size, self.sequence_length, self.test_fraction, self.split)
            return sequences[int(rng.integers(len(sequences)))]
        want_test = self.split == "test"
        for _ in range(100_000):
            pad = int(rng.integers(self._n_pads))
            sequence, seen = [pad], {pad}
            while len(sequence) < self.sequence_length:
                free = [p for p in self._neighbours[pad] if p not in seen]
                if not free:
                    break
                pad = free[int(rng.integers(len(free)))]
                sequence.append(pad)
                seen.add(pad)
            if len(sequence) == self.sequence_length:
                candidate = tuple(sequence)
                if sequence_in_test_split(candidate, self.size, self.test_fraction) == want_test:
                    return candidate
        raise RuntimeError(f"no {self.split} sequence of length {self.sequence_length} was drawn")  # pragma: no cover

    def validate_task(self, task: Any) -> None:
        if not isinstance(task, tuple) or not 1 <= len(task) <= self._n_pads:
            raise ValueError(f"a Numpad task is a tuple of 1 to {self._n_pads} pad numbers, got {task!r}")
        if not all(isinstance(p, (int, np.integer)) and 0 <= p < self._n_pads for p in task):
            raise ValueError(f"pad numbers must be ints in [0, {self._n_pads}), got {task!r}")
        if len(set(task)) != len(task):
            raise ValueError(f"no pad may appear twice in the sequence, got {task!r}")
        for previous, pad in itertools.pairwise(task):
            if pad not in self._neighbours[previous]:
                raise ValueError(f"pad {pad} is not a Moore neighbour of pad {previous} in {task!r}")

    # ------------------------------------------------------------------- API

    def _pad_touched(self) -> int:
        """The pad whose activation disc holds the sphere, if it is on the ground; else -1."""
        if self._z > 0.0:
            return -1
        col, row = min(int(self._x), self.size - 1), min(int(self._y), self.size - 1)
        if (self._x - col - 0.5) ** 2 + (self._y - row - 0.5) ** 2 <= self.activation_radius**2:
            return row * self.size + col
        return -1

    def _observation(self) -> Any:
        obs, n = self._obs, self._n_pads
        obs[:9] = (self._x, self._y, self._z, self._vx, self._vy, self._vz, *self._acc)
        obs[9 : 9 + n] = self._lit
        obs[9 + n : 12 + n] = self._previous_action
        obs[12 + n] = self._previous_reward
        vector = obs.copy()
        if not self.position_signals:
            return vector
        return {
            OBSERVATION_KEY: vector,
            POSITION_KEY: np.array([self._y, self._x], dtype=np.float32),
            HEADING_KEY: np.array([self._heading], dtype=np.float32),
            EGO_MOTION_KEY: np.array(self._ego_motion, dtype=np.float32),
        }

    def _info(self, pressed: int) -> dict[str, Any]:
        return {
            "pad_pressed": pressed,
            "sequence_progress": self._progress,
            "completed_sequences": self._completed,
            "wrong_presses": self._wrong,
            "success": self._completed > 0,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self._task = tuple(int(p) for p in self._select_task(options))
        start = (options or {}).get("start")
        self._z = 0.0
        if start is not None:
            x, y = (float(v) for v in start)
            if not (0.0 <= x <= self.size and 0.0 <= y <= self.size):
                raise ValueError(f"the start {start} lies outside the platform [0, {self.size}]^2")
            self._x, self._y = x, y
        else:
            while True:  # a uniform start that touches no pad centre
                self._x, self._y = (float(v) for v in self.np_random.uniform(0.0, self.size, 2))
                if self._pad_touched() < 0:
                    break
        self._vx = self._vy = self._vz = 0.0
        self._acc = (0.0, 0.0, 0.0)
        self._previous_action = (0.0, 0.0, 0.0)
        self._previous_reward = 0.0
        self._lit[:] = 0.0
        self._touching = self._pad_touched()  # a start on a centre is no press: a press needs entering
        self._progress = self._rewarded = 0
        self._completed = self._wrong = self._presses = 0
        self._heading = 0.0
        self._ego_motion = (0.0, 0.0, 0.0)
        self._t = 0
        return self._observation(), self._with_is_success(self._info(-1), new_episode=True)

    def _press(self, pad: int) -> float:
        self._presses += 1
        sequence = self._task
        if pad != sequence[self._progress]:
            self._lit[:] = 0.0
            self._progress = 0
            self._wrong += 1
            return 0.0
        self._lit[pad] = 1.0
        self._progress += 1
        reward = 0.0
        if self._progress > self._rewarded:  # this pad's reward has not been given since the last full sequence
            self._rewarded = self._progress
            reward = 1.0
        if self._progress == len(sequence):
            self._lit[:] = 0.0
            self._progress = self._rewarded = 0
            self._completed += 1
        return reward

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        a_x, a_y, a_jump = (min(max(float(v), -1.0), 1.0) for v in np.asarray(action, dtype=np.float64).reshape(3))
        dt, size = self.dt, float(self.size)
        x0, y0, vx0, vy0, vz0 = self._x, self._y, self._vx, self._vy, self._vz
        on_ground = self._z <= 0.0
        vx, vy, vz = vx0, vy0, vz0
        if on_ground:
            gain = dt * self.max_force / self.mass
            vx += gain * a_x - dt * self.friction * vx
            vy += gain * a_y - dt * self.friction * vy
            if a_jump > 0.0:
                vz = self.jump_speed
        x, y = x0 + dt * vx, y0 + dt * vy
        if x < 0.0 or x > size:  # an edge wall stops the motion across it
            x, vx = min(max(x, 0.0), size), 0.0
        if y < 0.0 or y > size:
            y, vy = min(max(y, 0.0), size), 0.0
        z = self._z
        if vz > 0.0 or z > 0.0:
            vz -= dt * self.gravity
            z += dt * vz
            if z <= 0.0:
                z, vz = 0.0, 0.0
        self._x, self._y, self._z, self._vx, self._vy, self._vz = x, y, z, vx, vy, vz
        self._acc = ((vx - vx0) / dt, (vy - vy0) / dt, (vz - vz0) / dt)

        touching = self._pad_touched()
        pressed = touching if touching >= 0 and touching != self._touching else -1
        self._touching = touching
        reward = self._press(pressed) if pressed >= 0 else 0.0

        if self.position_signals:
            previous = self._heading
            if vx * vx + vy * vy > 1e-12:
                self._heading = math.atan2(vx, -vy) % _TWO_PI
            sin, cos = math.sin(previous), math.cos(previous)
            d_x, d_y = x - x0, y - y0
            turn = (self._heading - previous + math.pi) % _TWO_PI - math.pi
            self._ego_motion = (d_x * sin - d_y * cos, d_x * cos + d_y * sin, turn)

        self._previous_action = (a_x, a_y, a_jump)
        self._previous_reward = reward
        self._t += 1
        return self._observation(), reward, False, self._t >= self.max_steps, self._with_is_success(self._info(pressed))

    def render(self) -> np.ndarray | None:
        """Top-down RGB ``uint8`` image ``[64 N, 64 N, 3]``: row 0 of the pads at the top.

        Dark pads are grey, lit pads yellow, with their activation disc drawn darker; the sphere is a
        blue disc that grows with its height (the ground shadow stays its size).
        """
        if self.render_mode != "rgb_array":
            return None
        cell, n = _PAD_PIXELS, self.size
        ys, xs = (np.mgrid[0 : cell * n, 0 : cell * n] + 0.5) / cell
        pad_colours = np.where(self._lit[:, None] > 0, [[240, 210, 40]], [[150, 150, 150]]).reshape(n, n, 3)
        image = np.repeat(np.repeat(pad_colours, cell, axis=0), cell, axis=1).astype(np.float64)
        centre_distance = np.hypot(xs % 1.0 - 0.5, ys % 1.0 - 0.5)
        image[centre_distance <= self.activation_radius] *= 0.75
        image[(xs % 1.0 < 0.03) | (ys % 1.0 < 0.03)] = 60.0  # pad borders
        distance = np.hypot(xs - self._x, ys - self._y)
        image[distance <= 0.12] = (30, 30, 30)  # shadow on the ground
        image[distance <= 0.12 * (1.0 + self._z)] = (40, 90, 255)
        return image.astype(np.uint8)


class NumpadOracle:
    """A controller that knows the sequence and presses it again and again, without a wrong pad.

    It routes the sphere from pad centre to pad centre along waypoints on the pad corners (the
    gaps between centres, which are 0.5 or more away from every other centre), by a shortest path
    over the corner graph, and tracks each straight leg with a velocity controller that inverts the
    env's dynamics. It never jumps. Call it as ``oracle(env)`` after each ``reset``.

    :param cruise_speed: travel speed in pads per second (capped below the env's top speed).
    :param clearance: the least distance a leg keeps from every pad centre other than its goal.
    :param switch_radius: distance at which a corner waypoint counts as passed.

    >>> env = Numpad(size=2)
    >>> obs, info = env.reset(seed=0)
    >>> oracle = NumpadOracle()
    >>> obs, reward, terminated, truncated, info = env.step(oracle(env))
    """

    def __init__(self, cruise_speed: float = 1.8, clearance: float = 0.4, switch_radius: float = 0.15) -> None:
        self.cruise_speed = float(cruise_speed)
        self.switch_radius = float(switch_radius)
        self.clearance = float(clearance)
        self._key: tuple[int, ...] | None = None
        self._plan: list[np.ndarray] = []

    def _plan_route(self, env: Numpad, start: np.ndarray, goal_pad: int) -> list[np.ndarray]:
        centres, size = env._centres, env.size
        goal = centres[goal_pad]
        corners = np.array([[x, y] for y in range(size + 1) for x in range(size + 1)], dtype=np.float64)
        nodes = np.vstack([start[None], corners, goal[None]])
        touching = env._touching
        other_pads = [pad for pad in range(len(centres)) if pad != goal_pad or touching == goal_pad]
        # (Already on the goal, as in a one-pad sequence: leave through a corner and come back.)
        others = centres[other_pads]
        # Least distance of each leg (i -> j) from each other centre: [nodes, nodes, centres].
        a, b = nodes[:, None, None, :], nodes[None, :, None, :]
        ab = b - a
        t = np.clip(((others[None, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
        distance = np.linalg.norm(a + t[..., None] * ab - others[None, None], axis=-1)
        # Legs from the start may stay as close to a centre as the start already is, and ignore the pad
        # being touched: a straight leg that starts inside a disc leaves it once and never comes back.
        start_distance = np.linalg.norm(others - start, axis=-1)
        need = np.full(distance.shape, self.clearance)
        need[0] = np.minimum(self.clearance, start_distance - 1e-6)[None]
        if touching >= 0:
            need[0, :, other_pads.index(touching)] = -np.inf
        free = (distance >= need).all(-1)
        if touching >= 0 and touching == goal_pad:
            free[:, -1] = False
            free[1:-1, -1] = True  # any corner leads back to the goal
        lengths = np.linalg.norm(nodes[:, None] - nodes[None], axis=-1)
        best = {0: 0.0}
        previous: dict[int, int] = {}
        heap = [(0.0, 0)]
        while heap:
            cost, node = heapq.heappop(heap)
            if node == len(nodes) - 1:
                break
            if cost > best[node]:
                continue
            for nxt in np.flatnonzero(free[node]).tolist():
                new = cost + float(lengths[node, nxt])
                if new < best.get(nxt, math.inf):
                    best[nxt], previous[nxt] = new, node
                    heapq.heappush(heap, (new, nxt))
        if len(nodes) - 1 not in previous:
            return [goal]  # no clear route (should not happen on the pad grid): head straight for it
        route, node = [], len(nodes) - 1
        while node != 0:
            route.append(nodes[node])
            node = previous[node]
        return route[::-1]

    def __call__(self, env: Any) -> np.ndarray:
        """The action for the current state of ``env`` (a :class:`Numpad` or a wrapper of one)."""
        base: Numpad = env.unwrapped
        if base.task is None:
            raise ValueError("reset the env before asking the oracle")
        goal_pad = base.task[base._progress]
        key = (id(base), base._t == 0, base._presses, goal_pad)
        position = np.array([base._x, base._y])
        if key != self._key or base._t == 0:
            self._plan = self._plan_route(base, position, goal_pad)
            self._key = key
        while len(self._plan) > 1 and np.linalg.norm(self._plan[0] - position) < self.switch_radius:
            self._plan.pop(0)
        offset = self._plan[0] - position
        distance = float(np.linalg.norm(offset))
        # Full speed to the goal too: a press happens on entering its disc, and the sphere stops well inside it.
        speed = min(self.cruise_speed, 0.95 * base.max_speed, distance / base.dt)
        v_x, v_y = (offset / distance * speed) if distance > 1e-9 else (0.0, 0.0)
        # The action that reaches (v_x, v_y) in one step, scaled as a whole so the direction is kept.
        gain = base.dt * base.max_force / base.mass
        command = np.array(
            [(v_x - base._vx * (1 - base.dt * base.friction)) / gain, (v_y - base._vy * (1 - base.dt * base.friction)) / gain]
        )
        command /= max(1.0, float(np.abs(command).max()))
        return np.array([command[0], command[1], -1.0], dtype=np.float32)
