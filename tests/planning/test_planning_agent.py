"""The GPPN head over a Neural Map inside a MemoryPPO policy: construction, exactness, save and load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.planning.agent import PlanningNeuralMapMemory, PlanningNeuralMapPolicy
from sb3_memory.testing import random_episode_starts, replay_errors, step_vs_chunk_error

ENV_KWARGS = dict(size=5, horizon=20, start_heading=1, position_signals=True)
MEMORY_KWARGS = dict(channels=8, state_dim=16, read_channels=4, planner_hidden=8, planner_iterations=3)


@pytest.fixture(autouse=True)
def one_thread() -> None:
    th.set_num_threads(1)


def model(**options: object) -> MemoryPPO:
    env = make_vec_env("sb3_memory/IMaze-v0", n_envs=4, env_kwargs=ENV_KWARGS, seed=0)
    policy_kwargs = dict(memory_kwargs=MEMORY_KWARGS, net_arch=[16])
    return MemoryPPO(
        "PlanningNeuralMapPolicy", env, n_steps=32, batch_size=64, seq_len=8, seed=0, policy_kwargs=policy_kwargs, **options
    )


def test_the_policy_is_registered_and_its_memory_outputs_the_plan_beside_the_map_read() -> None:
    ppo = model()
    assert isinstance(ppo.policy, PlanningNeuralMapPolicy)
    memory = ppo.policy.memory_actor
    assert isinstance(memory, PlanningNeuralMapMemory) and memory.output_dim == 3 * 8 + 4 and memory.map_shape == (5, 5)
    with pytest.raises(ValueError, match="controller"):
        PlanningNeuralMapMemory(4, observation_space=ppo.observation_space, controller=True)


def side_and_features(memory: PlanningNeuralMapMemory, steps: int, batch: int) -> tuple[th.Tensor, dict[str, th.Tensor]]:
    generator = th.Generator().manual_seed(0)
    x = th.randn(steps, batch, memory.input_dim, generator=generator)
    position = th.randint(0, 5, (steps, batch, 2), generator=generator).float()
    return x, {"position": position}


def test_step_by_step_equals_chunked_and_the_rebuilt_maps_end_at_the_state() -> None:
    memory = model().policy.memory_actor
    x, side = side_and_features(memory, 12, 3)
    starts = random_episode_starts(12, 3, 0.2, th.Generator().manual_seed(1))
    starts[0] = 1.0
    assert step_vs_chunk_error(memory, x, starts, side_inputs=side) < 1e-5
    with th.no_grad():
        y, state = memory(x, memory.initial_state(3), starts, **side)
        cells = memory._cells(side["position"])
        maps = memory.maps_after_steps(memory.initial_state(3), starts, cells[..., 0] * 5 + cells[..., 1], y[..., 16:24])
    th.testing.assert_close(maps[-1], state["map"], rtol=0, atol=1e-6)  # the map the Neural Map itself wrote


def test_recomputed_log_probs_equal_the_rollouts_before_the_first_gradient_step() -> None:
    log_prob_error, value_error = replay_errors(model())
    assert log_prob_error < 1e-5 and value_error < 1e-5


def test_a_saved_model_loads_and_acts_the_same(tmp_path: Path) -> None:
    ppo = model()
    ppo.learn(128)
    ppo.save(tmp_path / "agent.zip")
    loaded = MemoryPPO.load(tmp_path / "agent.zip")
    assert isinstance(loaded.policy, PlanningNeuralMapPolicy)
    env = make_vec_env("sb3_memory/IMaze-v0", n_envs=4, env_kwargs=ENV_KWARGS, seed=3)
    obs = env.reset()
    starts = np.ones(4, dtype=bool)
    state_a = state_b = None
    for _ in range(6):
        a, state_a = ppo.predict(obs, state_a, starts, deterministic=True)
        b, state_b = loaded.predict(obs, state_b, starts, deterministic=True)
        assert (a == b).all()
        obs, _, dones, _ = env.step(a)
        starts = dones
    for name, value in ppo.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], value, rtol=0, atol=0)
