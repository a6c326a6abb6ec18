"""The belief filter memory: step vs chunk, the env's own filter, collapse onto the true pose, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from localization_rollouts import rollout

from sb3_memory.envs.localization_maze import LocalizationMaze
from sb3_memory.localization.belief import BeliefFilterMemory, belief_argmax
from sb3_memory.testing import step_vs_chunk_error


def make_filter(maze_size: int = 7) -> BeliefFilterMemory:
    return BeliefFilterMemory(1, observation_space=LocalizationMaze(maze_size).observation_space)


def test_step_by_step_equals_the_chunk_with_resets_inside() -> None:
    obs, starts, _, _ = rollout(3, 20)
    assert starts[1:].sum() >= 6  # episodes of 6 steps: every env restarts inside the chunk
    memory = make_filter()
    x = th.zeros(20, 3, 1)
    assert step_vs_chunk_error(memory, x, starts, side_inputs=obs) < 1e-5
    # From the middle of an episode too: a chunk that starts with a carried belief.
    _, state = memory(x[:7], memory.initial_state(3), starts[:7], **{k: v[:7] for k, v in obs.items()})
    assert step_vs_chunk_error(memory, x[7:], starts[7:], state, {k: v[7:] for k, v in obs.items()}) < 1e-5


def test_belief_equals_the_env_filter_at_every_step() -> None:
    obs, starts, env_beliefs, _ = rollout(4, 25, maze_size=15, episode_length=10)
    memory = make_filter(15)
    # The policy passes side inputs flattened to [T, B, -1]; the map must be read back as [M, N].
    flat = {key: value.reshape(25, 4, -1) for key, value in obs.items()}
    beliefs, last = memory(th.zeros(25, 4, 1), memory.initial_state(4), starts, **flat)
    np.testing.assert_allclose(beliefs.reshape(env_beliefs.shape).numpy(), env_beliefs, atol=1e-5)
    assert th.equal(last, beliefs[-1].reshape(last.shape))


def test_belief_of_a_known_trajectory_collapses_onto_the_true_pose() -> None:
    obs, starts, _, poses = rollout(8, 60, episode_length=60, seed=1)
    memory = make_filter()
    beliefs, last = memory(th.zeros(60, 8, 1), memory.initial_state(8), starts, **obs)
    assert starts[1:].sum() == 0
    found = belief_argmax(last).numpy() == poses[-1]
    orientation, row, col = th.as_tensor(poses[-1]).T
    at_pose = last[th.arange(8), orientation, row, col]
    assert found.all(axis=1).mean() >= 0.75 and float(at_pose.median()) > 0.99, (found, at_pose)
    # Before any observation but the first the belief is spread over every pose of that depth.
    first = beliefs[0].reshape(last.shape)
    assert (first.reshape(8, -1).max(-1).values < 0.5).all()


def test_mass_stays_one_on_free_cells_and_a_zero_state_reads_as_the_prior() -> None:
    obs, starts, env_beliefs, _ = rollout(2, 12)
    memory = make_filter()
    starts[0] = 0.0  # the first call of an agent without a start flag: the zero state is the prior
    beliefs, _ = memory(th.zeros(12, 2, 1), memory.initial_state(2), starts, **obs)
    beliefs = beliefs.reshape(env_beliefs.shape)
    np.testing.assert_allclose(beliefs.sum(dim=(2, 3, 4)).numpy(), 1.0, atol=1e-5)
    walls = obs["map"][:, :, None].expand_as(beliefs) == 0
    assert (beliefs[walls] == 0).all()
    np.testing.assert_allclose(beliefs.numpy(), env_beliefs, atol=1e-5)


def test_bad_spaces_and_missing_side_inputs_say_what_to_change() -> None:
    with pytest.raises(ValueError, match="'map' a Box of 2 dimensions"):
        BeliefFilterMemory(1, observation_space=spaces.Box(0, 1, (4,)))
    memory = make_filter()
    with pytest.raises(ValueError, match="missing \\['depth', 'last_action'\\]"):
        memory(th.zeros(1, 1, 1), memory.initial_state(1), th.ones(1, 1), map=th.zeros(1, 1, 7, 7))


def test_a_rotation_symmetric_maze_keeps_the_belief_symmetric() -> None:
    # A maze equal to itself turned by 180 degrees: the pose (o, r, c) and its turned twin
    # (o + 2, M - 1 - r, N - 1 - c) see the same depths after any actions, so no filter tells them apart.
    layout = np.zeros((7, 7), dtype=np.uint8)
    layout[1, 1:6] = layout[5, 1:6] = layout[1:6, 3] = 1
    assert (np.rot90(layout, 2) == layout).all()
    env = LocalizationMaze(7, episode_length=30)
    obs, _ = env.reset(seed=0, options={"task": layout})
    rng = np.random.default_rng(0)
    steps = [obs]
    for _ in range(12):
        steps.append(env.step(int(rng.integers(3)))[0])
    side = {key: th.as_tensor(np.stack([o[key] for o in steps]))[:, None] for key in steps[0]}
    starts = th.zeros(len(steps), 1)
    starts[0] = 1
    memory = make_filter()
    beliefs, _ = memory(th.zeros(len(steps), 1, 1), memory.initial_state(1), starts, **side)
    beliefs = beliefs.reshape(len(steps), 4, 7, 7)
    twin = th.roll(beliefs, 2, dims=1).flip(2, 3)
    th.testing.assert_close(beliefs, twin)
    assert 0.1 < float(beliefs[-1].max()) <= 0.5 + 1e-6  # localized to the pair: never more than half each
