"""EstimatedPosition: visual-odometry positions for the Neural Map, from a local pose estimator."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from sb3_memory.envs import GoalSearch, IMaze
from sb3_memory.slam.local import LocalPoseEstimator
from sb3_memory.wrappers import EstimatedPosition
from sb3_memory.wrappers.estimated_position import GridSensor, fit_local_estimator, relative_pose, sensor_pairs

IMAZE = dict(size=9, position_signals=True)  # horizon 150


def untrained() -> LocalPoseEstimator:
    torch.manual_seed(0)
    return LocalPoseEstimator((241, 4), use_actions=False)


class PerfectOdometry:
    """A stand-in estimator that returns the true motion of the wrapper's sensor (plus ``bias`` in dx)."""

    def __init__(self, bias: float = 0.0) -> None:
        self.wrapper: EstimatedPosition | None = None
        self.last = np.zeros(3)
        self.bias = bias

    def start(self) -> None:
        assert self.wrapper is not None
        self.last = self.wrapper.sensor_pose.copy()

    def __call__(self, previous: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        assert self.wrapper is not None
        now = self.wrapper.sensor_pose.copy()
        delta = relative_pose(self.last, now) + np.array([self.bias, 0.0, 0.0])
        self.last = now
        return torch.as_tensor(delta[None])


def play(env: EstimatedPosition, seed: int, steps: int, odometry: PerfectOdometry | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Observed and true positions ``[<= steps + 1, 2]`` of one episode of random, mostly forward actions.

    Action 0 is forward in every grid env of the suite; the others turn (or step back, or wait).
    """
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    if odometry is not None:
        odometry.start()
    observed, true = [obs["position"]], [info["true_position"]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(int(rng.choice(4, p=[0.55, 0.15, 0.15, 0.15])))
        observed.append(obs["position"])
        true.append(info["true_position"])
        if terminated or truncated:
            break
    return np.array(observed), np.array(true)


def test_passes_gymnasium_check_env() -> None:
    check_env(EstimatedPosition(IMaze(**IMAZE), untrained()), skip_render_check=True)


def test_estimate_equals_truth_at_reset_and_truth_is_the_envs_position() -> None:
    env = EstimatedPosition(IMaze(**IMAZE), untrained())
    observed, true = play(env, seed=3, steps=30)
    np.testing.assert_array_equal(observed[0], true[0])
    # The same seed and actions on the bare env give the same true positions: the wrapper leaves the env's stream alone.
    bare, rng = IMaze(**IMAZE), np.random.default_rng(3)
    obs, _ = bare.reset(seed=3)
    positions = [obs["position"]]
    for _ in range(len(true) - 1):
        positions.append(bare.step(int(rng.choice(4, p=[0.55, 0.15, 0.15, 0.15])))[0]["position"])
    np.testing.assert_array_equal(np.array(positions), true)


def test_seeding_is_reproducible() -> None:
    first = play(EstimatedPosition(IMaze(**IMAZE), untrained()), seed=5, steps=30)[0]
    second = play(EstimatedPosition(IMaze(**IMAZE), untrained()), seed=5, steps=30)[0]
    other = play(EstimatedPosition(IMaze(**IMAZE), untrained()), seed=6, steps=30)[0]
    np.testing.assert_array_equal(first, second)
    assert first.shape != other.shape or not np.array_equal(first, other)


@pytest.mark.parametrize("make", [lambda: IMaze(**IMAZE), lambda: GoalSearch(maze_sizes=(9,), position_signals=True)])
def test_perfect_odometry_integrates_to_the_true_position(make: object) -> None:
    # Catches a wrong composition order, a swapped (row, col) <-> (x, y) or a wrong heading convention.
    odometry = PerfectOdometry()
    env = EstimatedPosition(make(), odometry, jitter=0.0, heading_jitter=0.0)  # type: ignore[operator]
    odometry.wrapper = env
    cells = 0
    for seed in range(4):
        observed, true = play(env, seed=seed, steps=150, odometry=odometry)
        cells += len(np.unique(true, axis=0))
        np.testing.assert_allclose(observed, true, atol=1e-5)
    assert cells >= 16  # the agent went places


def test_perfect_odometry_with_sensor_offsets_stays_within_the_offsets() -> None:
    # With offsets the integrated pose is the sensor's (up to the start offset's frame), never a drift.
    odometry = PerfectOdometry()
    env = EstimatedPosition(IMaze(**IMAZE), odometry, jitter=0.05, heading_jitter=0.05)
    odometry.wrapper = env
    observed, true = play(env, seed=0, steps=60, odometry=odometry)
    error = np.linalg.norm(observed - true, axis=1)
    assert error[0] == 0 and error.max() < 1.0


def test_error_of_a_biased_odometry_is_finite_and_grows() -> None:
    odometry = PerfectOdometry(bias=0.02)
    env = EstimatedPosition(IMaze(**IMAZE), odometry, jitter=0.0, heading_jitter=0.0)
    odometry.wrapper = env
    errors = []
    for seed in range(5):
        observed, true = play(env, seed=seed, steps=40, odometry=odometry)
        errors.append(np.linalg.norm(observed - true, axis=1)[:41])
    errors = [e for e in errors if len(e) == 41]
    assert errors and np.isfinite(errors).all()
    mean = np.mean(errors, axis=0)
    assert mean[0] == 0 and mean[40] > mean[5] > 0


def test_untrained_estimator_gives_finite_positions_within_the_map() -> None:
    env = EstimatedPosition(IMaze(**IMAZE), untrained())
    observed, _ = play(env, seed=1, steps=60)
    space = env.observation_space["position"]
    assert np.isfinite(observed).all() and (observed >= space.low).all() and (observed <= space.high).all()


def test_sensor_depth_to_a_known_wall() -> None:
    # I-Maze 5: from cell (1, 1) facing east the straight-ahead ray meets the border wall at col 4, 2.5 blocks away.
    sensor = GridSensor(jitter=0.0, heading_jitter=0.0)
    sensor.new_episode(IMaze(size=5, horizon=20)._walls, np.random.default_rng(0))
    pose = sensor.nominal_pose(np.array([1.0, 1.0]), heading=1)
    np.testing.assert_allclose(pose, [1.5, 1.5, 0.0])
    view = sensor.view(pose)
    assert view.shape == (241, 4)
    assert view[120, 3] == pytest.approx(2.5 / 16)
    # Facing south from (1, 2) (the top junction), the column runs to row 4: 2.5 blocks too.
    view = sensor.view(sensor.nominal_pose(np.array([1.0, 2.0]), heading=2))
    assert view[120, 3] == pytest.approx(2.5 / 16)


def test_fit_reduces_the_error() -> None:
    # 64 pairs fitted for a while (a larger set first sits on a plateau at the mean motion for ~150 steps).
    pairs = sensor_pairs(IMaze(size=5, horizon=20, position_signals=True), 64, seed=0)
    assert pairs["previous"].shape == (64, 241, 4) and pairs["relative"].shape == (64, 3)
    model, losses = fit_local_estimator(pairs, epochs=40, minibatch=16)
    assert not model.training and not model.use_actions
    assert losses[-1] < 0.5 * losses[0], losses


def test_bad_inputs_raise_value_errors() -> None:
    with pytest.raises(ValueError, match="position_signals=True"):
        EstimatedPosition(IMaze(size=5, horizon=20), untrained())
    with pytest.raises(ValueError, match="use_actions=False"):
        EstimatedPosition(IMaze(**IMAZE), LocalPoseEstimator((241, 4), use_actions=True))
    with pytest.raises(ValueError, match="LocalPoseEstimator"):
        EstimatedPosition(IMaze(**IMAZE), LocalPoseEstimator((61, 4), use_actions=False))
    with pytest.raises(ValueError, match="jitter"):
        EstimatedPosition(IMaze(**IMAZE), untrained(), jitter=-1.0)
    with pytest.raises(ValueError, match="n_pairs"):
        sensor_pairs(IMaze(**IMAZE), 0, seed=0)
