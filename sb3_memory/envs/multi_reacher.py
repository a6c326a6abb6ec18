"""MultiReacher: the N-Reacher of the thesis (§5.3), gymnasium's MuJoCo Reacher with N targets.

A two-joint arm (gymnasium's ``Reacher-v5`` simulator, used by composition) must bring its
fingertip to one of ``n_targets`` target positions. Exactly one target is worth ``+1``, the others
``-1``; which one is the hidden task. The targets' positions are observed (Fig. 5.4 shows them as
coloured spheres), their rewards are not, so an agent must find the good target by trying them,
remembering across episodes (e.g. in a multi-trial meta-episode with ``keep_task``) which it tried.
The episode ends as soon as the fingertip is within ``distance_threshold`` of any target, checked
after each 0.02-s step (a fast arm can sweep past a target between two checks: full torque gives
about 4 rad/s more per step). Needs ``pip install sb3-memory[mujoco]``; about 30k steps/s.

**Geometry.** The thesis draws target positions "within the ``[-1, 1] x [-1, 1]``-sized area". The
Reacher arm reaches ``0.21`` (links 0.1 and 0.11), so a target is ``target_scale * u`` with ``u``
uniform in ``[-1, 1]^2``; ``u`` outside the unit disk is drawn again (Reacher-v2's own goal rule:
the corners of ``0.2 * [-1, 1]^2`` lie at radius 0.28, out of reach). Targets also keep
``min_separation`` from each other and stay more than ``distance_threshold`` from any fingertip
position the reset noise can produce, so no episode ends at its first observation.

**Held-out tasks.** A task's key is the cell of the good target and the sorted cells of the others
on a grid of ``holdout_cell`` (in units of ``u``: 0.25 gives 8 x 8 cells); a stable hash of the
key puts a fraction ``test_fraction`` of keys in the test split. Train never draws a test key.

**Scores** (defaults: 3 targets, horizon 100; 2000 episodes, seeds 0..1999). Uniform random
actions reach some target in 77% of episodes and the good one in 25% (mean return -0.28); doing
nothing scores 0, the local optimum the thesis reports RL2 falling into.
:meth:`MultiReacher.oracle_action`, which knows the task, succeeds in 99.95% (train) and 100%
(test) within 19 steps (10.5 on average).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, SupportsInt

import numpy as np
from gymnasium import error as gym_error
from gymnasium import spaces
from numpy.typing import ArrayLike

from sb3_memory.envs.base import TaskEnv, in_test_split

# Reacher-v5's arm (reacher.xml): link 0 is 0.1 long, the fingertip sits 0.11 along link 1.
LINK_LENGTHS = (0.1, 0.11)
REACH = sum(LINK_LENGTHS)
ELBOW_LIMIT = 3.0  # joint1 range in reacher.xml
ARENA = 0.3  # half side of the walled arena in reacher.xml
# |fingertip - (REACH, 0)| <= JITTER_LEVER * noise for joint noise in [-noise, noise] (0.21 + 0.11).
JITTER_LEVER = REACH + LINK_LENGTHS[1]
# Torque gear and joint armature of reacher.xml: one unit of control accelerates a joint by about
# GEAR / ARMATURE rad/s^2; the oracle plans with this.
GEAR, ARMATURE = 200.0, 1.0
# Observed joint speeds are clipped here: full torque against the joints' damping (1) settles at
# GEAR rad/s, and random actions stay under 60 rad/s, so the clip only keeps the space finite.
VELOCITY_LIMIT = 1.25 * GEAR

TARGET_COLOURS = np.array(
    [[230, 60, 60], [60, 160, 60], [60, 90, 230], [230, 170, 30], [170, 60, 200], [40, 190, 200]], dtype=np.uint8
)


def _as_pairs(targets: ArrayLike) -> tuple[tuple[float, float], ...]:
    array = np.asarray(targets, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"targets must have shape (n_targets, 2), got {array.shape}")
    return tuple((float(x), float(y)) for x, y in array)


@dataclass(frozen=True)
class MultiReacherTask:
    """The hidden part of a MultiReacher episode.

    :param targets: ``n_targets`` positions ``(x, y)`` in the arena's frame (metres), as float
        pairs so that tasks compare by value (:meth:`from_array` converts an array).
    :param good: index of the one target worth the good reward.
    """

    targets: tuple[tuple[float, float], ...]
    good: int

    def __post_init__(self) -> None:
        # Normalise what reached the constructor anyway (numpy scalars, lists) so equality holds.
        object.__setattr__(self, "targets", _as_pairs(self.targets))
        object.__setattr__(self, "good", int(self.good))

    @classmethod
    def from_array(cls, targets: ArrayLike, good: SupportsInt) -> MultiReacherTask:
        """The task with targets ``[n_targets, 2]`` given as any array-like."""
        return cls(_as_pairs(targets), int(good))


class MultiReacher(TaskEnv[np.ndarray, np.ndarray]):
    """Reach the one good target among ``n_targets`` visible ones (thesis §5.3, N-Reacher).

    Observation ``Box((8 + 2 * n_targets,), float32)``: ``cos(q0), cos(q1), sin(q0), sin(q1)``
    of the joint angles, the joint velocities ``q0', q1'`` (rad/s, clipped to +-250), the fingertip ``(x, y)``, then
    the targets' ``(x, y)`` in task order (omitted with ``observe_targets=False``).

    Action ``MultiDiscrete([3, 3])``: per joint, ``0, 1, 2`` apply the torque ``-1, 0, +1``
    (times ``torque_scale``) for one step of 0.02 s (Reacher's two physics frames). MultiDiscrete
    rather than ``Discrete(9)`` because the thesis gives the torques per joint.

    Reward 0 while no target is within ``distance_threshold`` of the fingertip; when one is (the
    nearest, should several be), the episode terminates with that target's reward. ``horizon``
    steps truncate it. ``info``: ``success`` and ``is_success`` (the good target was reached), ``target_reached``
    (its index, -1 if none yet) and ``target_reward`` (its reward, 0 if none); ``goal_entered`` and
    ``goal_reward`` repeat the last two under the keys of the other §5.3 envs.

    :param n_targets: number of targets N (>= 2).
    :param horizon: steps before truncation (the thesis gives none; 100 is twice Reacher's 50).
    :param distance_threshold: fingertip-target distance that ends the episode (metres); 0.02 is
        the fingertip and target spheres touching (radii 0.01 and 0.009).
    :param target_scale: metres per unit of the thesis's ``[-1, 1]^2`` target area.
    :param min_separation: least distance between two targets (metres).
    :param good_reward: reward of the good target (thesis: +1).
    :param bad_reward: reward of every other target (thesis: -1).
    :param torque_scale: control of the torque actions (thesis: 1, the full range of Reacher).
    :param reset_noise_scale: joint angles start uniform in ``[-s, s]``, velocities in
        ``[-0.05 s, 0.05 s]`` (Reacher's 0.1 and 0.005); at most 0.5, as targets keep clear of
        every start.
    :param observe_targets: append the targets' positions to the observation.
    :param test_fraction: fraction of task keys held out for ``split="test"`` (0 < f < 1).
    :param holdout_cell: cell size, in units of the target area, of the held-out key.
    :param split: ``"train"`` or ``"test"``.
    :param resample_task: draw a new task at every reset.
    :param render_mode: None or ``"rgb_array"`` (a top-down numpy drawing; see :meth:`render`).

    >>> env = MultiReacher(n_targets=3)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space
    ((14,), MultiDiscrete([3 3]))
    >>> obs, reward, terminated, truncated, info = env.step(env.oracle_action())
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        n_targets: int = 3,
        horizon: int = 100,
        distance_threshold: float = 0.02,
        target_scale: float = 0.2,
        min_separation: float = 0.05,
        good_reward: float = 1.0,
        bad_reward: float = -1.0,
        torque_scale: float = 1.0,
        reset_noise_scale: float = 0.1,
        observe_targets: bool = True,
        test_fraction: float = 0.2,
        holdout_cell: float = 0.25,
        *,
        split: str = "train",
        resample_task: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(split=split, resample_task=resample_task, render_mode=render_mode)
        if n_targets < 2:
            raise ValueError(f"n_targets must be at least 2, got {n_targets}")
        if horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        if not 0 < distance_threshold < REACH:
            raise ValueError(f"distance_threshold must be in (0, {REACH}), got {distance_threshold}")
        if not 0 < target_scale <= REACH:
            raise ValueError(f"target_scale must be in (0, {REACH}] (the arm's reach), got {target_scale}")
        if min_separation < 0:
            raise ValueError(f"min_separation must be non-negative, got {min_separation}")
        if not 0 < torque_scale <= 1:
            raise ValueError(f"torque_scale must be in (0, 1] (Reacher's control range), got {torque_scale}")
        if not 0 <= reset_noise_scale <= 0.5:
            raise ValueError(f"reset_noise_scale must be in [0, 0.5], got {reset_noise_scale}")
        if not 0 < test_fraction < 1:
            raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
        if not 0 < holdout_cell <= 2:
            raise ValueError(f"holdout_cell must be in (0, 2], got {holdout_cell}")
        self.n_targets = int(n_targets)
        self.horizon = int(horizon)
        self.distance_threshold = float(distance_threshold)
        self.target_scale = float(target_scale)
        self.min_separation = float(min_separation)
        self.good_reward = float(good_reward)
        self.bad_reward = float(bad_reward)
        self.torque_scale = float(torque_scale)
        self.reset_noise_scale = float(reset_noise_scale)
        self.observe_targets = bool(observe_targets)
        self.test_fraction = float(test_fraction)
        self.holdout_cell = float(holdout_cell)
        # No target within the threshold of any fingertip position at reset (plus a margin).
        self._start_clearance = self.distance_threshold + JITTER_LEVER * self.reset_noise_scale + 0.01
        try:  # a probe draw turns an infeasible geometry into a ValueError here, not a hang in reset
            self._draw_targets(np.random.default_rng(0), max_tries=2000)
        except RuntimeError as error:
            raise ValueError(f"min_separation={min_separation} is too large for {n_targets} targets: {error}") from None

        try:
            from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
        except (ImportError, gym_error.DependencyNotInstalled) as error:  # gymnasium raises the latter without mujoco
            raise ImportError(f"MultiReacher needs MuJoCo ({error}): pip install sb3-memory[mujoco]") from error
        import mujoco  # the module itself is not kept: an attribute would make the env unpicklable

        self._reacher = ReacherEnv()  # only its model, data and do_simulation are used
        self._scratch = mujoco.MjData(self._model)  # the oracle's lookahead never touches the episode
        self._fingertip_id = self._model.body("fingertip").id

        high = [1.0] * 4 + [VELOCITY_LIMIT] * 2 + [ARENA] * 2 + [self.target_scale] * (2 * self.n_targets * self.observe_targets)
        high_array = np.array(high, dtype=np.float32)
        self.observation_space = spaces.Box(-high_array, high_array, dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([3, 3])
        self._targets = np.zeros((self.n_targets, 2))
        self._t = 0
        self._reached = -1

    # ----------------------------------------------------------------- tasks

    def task_key(self, task: MultiReacherTask) -> tuple[Any, ...]:
        """The quantised configuration that decides a task's split: good cell, sorted other cells."""
        n_cells = math.ceil(2 / self.holdout_cell)
        units = np.asarray(task.targets) / self.target_scale
        cells = [tuple(c) for c in np.clip(np.floor((units + 1) / self.holdout_cell), 0, n_cells - 1).astype(int).tolist()]
        return (cells[task.good], tuple(sorted(cells[: task.good] + cells[task.good + 1 :])))

    def is_test_task(self, task: MultiReacherTask) -> bool:
        """Whether ``task`` belongs to the held-out split (a hash of :meth:`task_key`)."""
        return in_test_split(("multi-reacher", self.task_key(task)), self.test_fraction)

    def _draw_targets(self, rng: np.random.Generator, max_tries: int = 100_000) -> np.ndarray:
        start = np.array([REACH, 0.0])
        targets: list[np.ndarray] = []
        for _ in range(max_tries):
            unit = rng.uniform(-1.0, 1.0, size=2)
            point = self.target_scale * unit
            if (
                unit @ unit <= 1.0
                and np.linalg.norm(point - start) > self._start_clearance
                and all(np.linalg.norm(point - other) >= self.min_separation for other in targets)
            ):
                targets.append(point)
                if len(targets) == self.n_targets:
                    return np.array(targets)
        raise RuntimeError(f"placed only {len(targets)} of {self.n_targets} targets in {max_tries} draws")

    def sample_task(self, rng: np.random.Generator) -> MultiReacherTask:
        """Draw targets and the good one, until the task falls in ``self.split``."""
        want_test = self.split == "test"
        while True:
            task = MultiReacherTask.from_array(self._draw_targets(rng), int(rng.integers(self.n_targets)))
            if self.is_test_task(task) == want_test:
                return task

    def validate_task(self, task: Any) -> None:
        """Check ``task`` is a :class:`MultiReacherTask` with ``n_targets`` targets in the target area."""
        if not isinstance(task, MultiReacherTask):
            raise ValueError(f"task must be a MultiReacherTask, got {type(task).__name__}")
        targets = np.asarray(task.targets)
        if targets.shape != (self.n_targets, 2):
            raise ValueError(f"task must have {self.n_targets} targets, got {len(task.targets)}")
        if not (np.isfinite(targets).all() and (np.abs(targets) <= self.target_scale).all()):
            raise ValueError(f"task targets must lie in [-{self.target_scale}, {self.target_scale}]^2, got {task.targets}")
        if not 0 <= task.good < self.n_targets:
            raise ValueError(f"task.good must be in [0, {self.n_targets}), got {task.good}")

    # ------------------------------------------------------------ simulation

    # Read through the Reacher rather than kept: MuJoCo's own copy and pickle of MjData do not share
    # references, so a second reference would part from the simulated data in a copied env.
    @property
    def _model(self) -> Any:
        return self._reacher.model

    @property
    def _data(self) -> Any:
        return self._reacher.data

    def _fingertip(self) -> np.ndarray:
        return self._data.xpos[self._fingertip_id, :2].copy()

    def _observation(self) -> np.ndarray:
        angles, velocities = self._data.qpos[:2], self._data.qvel[:2]
        parts = [np.cos(angles), np.sin(angles), np.clip(velocities, -VELOCITY_LIMIT, VELOCITY_LIMIT), self._fingertip()]
        if self.observe_targets:
            parts.append(self._targets.ravel())
        return np.concatenate(parts).astype(np.float32)

    def _info(self) -> dict[str, Any]:
        reward = 0.0 if self._reached < 0 else self._target_reward(self._reached)
        # goal_* repeat target_* under the keys of MontyHall and ColorChoice, so that one metric
        # callback serves all the envs of thesis §5.3.
        return {
            "success": self._reached == self.task.good,
            "target_reached": self._reached,
            "target_reward": reward,
            "goal_entered": self._reached,
            "goal_reward": reward,
        }

    def _target_reward(self, index: int) -> float:
        return self.good_reward if index == self.task.good else self.bad_reward

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        task = self._select_task(options)
        self._targets = np.array(task.targets)
        import mujoco

        mujoco.mj_resetData(self._model, self._data)
        qpos = self._reacher.init_qpos.copy()  # Reacher's own target joints keep their (unused) place
        qvel = np.zeros_like(self._reacher.init_qvel)
        qpos[:2] += self.np_random.uniform(-self.reset_noise_scale, self.reset_noise_scale, size=2)
        qvel[:2] = self.np_random.uniform(-0.05, 0.05, size=2) * self.reset_noise_scale
        self._reacher.set_state(qpos, qvel)
        self._t = 0
        self._reached = -1
        return self._observation(), self._with_is_success(self._info(), new_episode=True)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        import mujoco

        torques = (np.asarray(action, dtype=np.float64).reshape(2) - 1.0) * self.torque_scale
        self._reacher.do_simulation(torques, self._reacher.frame_skip)
        # mj_step leaves body positions at the start of its last frame; bring them to the new state.
        mujoco.mj_kinematics(self._model, self._data)
        self._t += 1
        distances = np.linalg.norm(self._targets - self._fingertip(), axis=1)
        nearest = int(np.argmin(distances))
        terminated = bool(distances[nearest] < self.distance_threshold)
        reward = 0.0
        if terminated:
            self._reached = nearest
            reward = self._target_reward(nearest)
        truncated = not terminated and self._t >= self.horizon
        return self._observation(), reward, terminated, truncated, self._with_is_success(self._info())

    # gymnasium's MuJoCo envs pickle as their constructor arguments (EzPickle), which loses the
    # simulation state; carry it over so that a copied or pickled env goes on where it was.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_simulation_state"] = (self._data.qpos.copy(), self._data.qvel.copy(), float(self._data.time))
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        qpos, qvel, time = state.pop("_simulation_state")
        self.__dict__.update(state)
        self._reacher.set_state(qpos, qvel)
        self._data.time = time

    # ---------------------------------------------------------------- oracle

    def _joint_goals(self, point: np.ndarray, angles: np.ndarray) -> list[np.ndarray]:
        """Joint angles that put the fingertip on ``point``: both elbows, joint 0 either way round."""
        l1, l2 = LINK_LENGTHS
        cosine = (float(point @ point) - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        elbow = min(math.acos(float(np.clip(cosine, -1.0, 1.0))), ELBOW_LIMIT)
        goals = []
        for q1 in (elbow, -elbow):
            q0 = math.atan2(point[1], point[0]) - math.atan2(l2 * math.sin(q1), l1 + l2 * math.cos(q1))
            short = (q0 - angles[0] + math.pi) % (2 * math.pi) - math.pi  # joint 0 has no limit
            for turn in (short, short - math.copysign(2 * math.pi, short)):
                goals.append(np.array([angles[0] + turn, q1]))
        return goals

    def _track(self, goal: np.ndarray, angles: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """Bang-bang tracking of the braking speed ``0.5 sqrt(2 a |error|)`` towards ``goal``.

        Each joint is close to a damped double integrator (armature 1, gear 200); the dead band is
        half the change of speed of one step at full torque.
        """
        acceleration = GEAR * self.torque_scale / ARMATURE
        error = goal - angles
        push = np.sign(error) * 0.5 * np.sqrt(2 * acceleration * np.abs(error)) - velocities
        dead_band = 0.5 * acceleration * self._reacher.dt
        return np.where(push > dead_band, 2, np.where(push < -dead_band, 0, 1)).astype(np.int64)

    def oracle_action(self, target: int | None = None, lookahead: int = 40) -> np.ndarray:
        """An action of a controller that knows the task (for tests and baselines, not for agents).

        For each joint-space solution of the target (two elbows, joint 0 turning either way) it
        simulates, on a scratch copy of the MuJoCo state, :meth:`_track` for up to ``lookahead``
        steps, and follows the solution that reaches the target soonest without first passing
        within the threshold of another target.

        :param target: the target to reach; the good one by default.
        :param lookahead: steps simulated per candidate.
        :return: an action of ``action_space``.
        """
        import mujoco

        index = self.task.good if target is None else int(target)
        model, scratch = self._model, self._scratch
        angles, velocities = self._data.qpos[:2].copy(), self._data.qvel[:2].copy()
        goals = sorted(self._joint_goals(self._targets[index], angles), key=lambda goal: float(np.abs(goal - angles).sum()))
        # Should no solution reach the target cleanly yet, head for the nearest one in joint space.
        best_action, best_steps = self._track(goals[0], angles, velocities), lookahead + 1
        for goal in goals:
            scratch.qpos[:], scratch.qvel[:] = self._data.qpos, self._data.qvel
            first = self._track(goal, angles, velocities)
            action = first
            for steps in range(1, best_steps):
                scratch.ctrl[:] = (action - 1.0) * self.torque_scale
                mujoco.mj_step(model, scratch, nstep=self._reacher.frame_skip)
                mujoco.mj_kinematics(model, scratch)
                distances = np.linalg.norm(self._targets - scratch.xpos[self._fingertip_id, :2], axis=1)
                if distances.min() < self.distance_threshold:
                    if int(np.argmin(distances)) == index:
                        best_action, best_steps = first, steps
                    break
                action = self._track(goal, scratch.qpos[:2], scratch.qvel[:2])
        return best_action

    # ------------------------------------------------------------- rendering

    def render(self) -> np.ndarray | None:
        """A top-down RGB image ``[128, 128, 3]`` of the arena: targets, arm and fingertip.

        Drawn with numpy rather than MuJoCo's renderer, which needs an OpenGL context (EGL or
        OSMesa) that headless machines often lack. Targets have one colour each by index and show
        nothing of their reward; a reached target gets a black ring.
        """
        if self.render_mode != "rgb_array":
            return None
        size = 128
        scale = size / (2 * ARENA)
        coords = (np.arange(size) + 0.5) / scale - ARENA
        x, y = np.meshgrid(coords, -coords)  # row 0 is the top (+y)
        image = np.full((size, size, 3), 235, dtype=np.uint8)
        image[(np.abs(x) > ARENA - 0.01) | (np.abs(y) > ARENA - 0.01)] = (230, 100, 150)

        def disk(centre: np.ndarray, radius: float) -> np.ndarray:
            return (x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius**2

        def segment(a: np.ndarray, b: np.ndarray, width: float) -> np.ndarray:
            d = b - a
            s = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
            return (x - a[0] - s * d[0]) ** 2 + (y - a[1] - s * d[1]) ** 2 <= width**2

        for index, point in enumerate(self._targets):
            if index == self._reached:
                image[disk(point, self.distance_threshold + 0.012)] = 0
            image[disk(point, max(self.distance_threshold, 0.012))] = TARGET_COLOURS[index % len(TARGET_COLOURS)]
        elbow = self._data.xpos[self._model.body("body1").id, :2]
        tip = self._fingertip()
        image[segment(np.zeros(2), elbow, 0.01)] = (0, 100, 150)
        image[segment(elbow, tip, 0.01)] = (0, 100, 150)
        image[disk(np.zeros(2), 0.012)] = (230, 100, 150)  # the fixed base, as in reacher.xml
        image[disk(tip, 0.012)] = (0, 200, 150)
        return image

    def close(self) -> None:
        if hasattr(self, "_reacher"):
            self._reacher.close()
