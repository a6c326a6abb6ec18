"""Neural Map and ego-centric Neural Map: the map operations, exactness, replay under MemoryPPO, errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.memory.neural_map import WRITES, EgoNeuralMapMemory, NeuralMapMemory
from sb3_memory.memory.neural_map_ops import context_read, counter_transform, read_cells, write_cells
from sb3_memory.memory.neural_map_recurrence import im2col_index, tap_outputs
from sb3_memory.policies import MapInputExtractor
from sb3_memory.testing import random_episode_starts, replay_errors, step_vs_chunk_error

GRID = 7  # a 7 x 7 position space: rows and columns 0..6


@pytest.fixture(autouse=True)
def one_torch_thread() -> Any:
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def signal_space(grid: int = GRID) -> spaces.Dict:
    high = np.full(2, grid - 1, dtype=np.float32)
    return spaces.Dict(
        {
            "observation": spaces.Box(0.0, 1.0, (5,), dtype=np.float32),
            "position": spaces.Box(np.zeros(2, np.float32), high, dtype=np.float32),
            "heading": spaces.Box(0.0, 3.0, (1,), dtype=np.float32),
            "ego_motion": spaces.Box(-1.0, 1.0, (3,), dtype=np.float32),
        }
    )


def random_side_inputs(n_steps: int, batch: int, generator: th.Generator) -> dict[str, th.Tensor]:
    """A random walk on the grid: positions, headings and the matching ego-motions."""
    position = th.randint(0, GRID, (n_steps, batch, 2), generator=generator).float()
    heading = th.randint(0, 4, (n_steps, batch, 1), generator=generator).float()
    motion = th.randint(-1, 2, (n_steps, batch, 3), generator=generator).float()
    return {"position": position, "heading": heading, "ego_motion": motion}


SMALL = dict(channels=4, state_dim=8, read_channels=4, controller_size=6)
MEMORIES = {
    "nmap-gru": (NeuralMapMemory, dict(write="gru")),
    "nmap-plain-4x4": (NeuralMapMemory, dict(write="plain", map_size=4)),
    "nmap-controller": (NeuralMapMemory, dict(controller=True, read_layers=2)),
    "ego-world": (EgoNeuralMapMemory, dict()),
    "ego-agent-controller": (EgoNeuralMapMemory, dict(frame="agent", controller=True)),
    "ego-coarse": (EgoNeuralMapMemory, dict(cell_size=2)),
}


def make_memory(name: str) -> NeuralMapMemory:
    cls, options = MEMORIES[name]
    th.manual_seed(0)
    return cls(5, observation_space=signal_space(), **SMALL, **options)


# --- the map operations -------------------------------------------------------------------------


def test_write_changes_exactly_one_cell_per_map() -> None:
    maps = th.randn(3, 4, 5, 6)
    cells = th.tensor([0, 7, 29])
    features = th.randn(3, 4)
    written = write_cells(maps, cells, features)
    changed = (written != maps).any(dim=1).flatten(1)  # [B, H * W]
    assert changed.sum(dim=1).tolist() == [1, 1, 1]
    assert changed.nonzero()[:, 1].tolist() == cells.tolist()
    assert th.equal(read_cells(written, cells), features)
    assert not th.equal(maps, written), "the input map must not be modified in place"


def test_memory_step_writes_only_the_agents_cell() -> None:
    memory = make_memory("nmap-gru")
    generator = th.Generator().manual_seed(1)
    state = memory.initial_state(2)
    state = {"map": th.randn(2, 4, GRID, GRID, generator=generator)}
    side = {"position": th.tensor([[[3.0, 5.0], [0.0, 6.0]]])}
    with th.no_grad():
        _, new_state = memory(th.randn(1, 2, 5, generator=generator), state, th.zeros(1, 2), **side)
    changed = (new_state["map"] != state["map"]).any(dim=1)  # [B, H, W]
    assert changed.nonzero().tolist() == [[0, 3, 5], [1, 0, 6]]


def test_counter_transform_shifts_by_minus_the_motion_and_zero_fills() -> None:
    maps = th.arange(1.0, 26.0).view(1, 1, 5, 5).repeat(2, 3, 1, 1)
    # env 0 moved one row down (+1, 0); env 1 one column left (0, -1)
    shifted = counter_transform(maps, th.tensor([[1.0, 0.0], [0.0, -1.0]]))
    assert th.equal(shifted[0, :, :4], maps[0, :, 1:]), "content moves up by one row"
    assert th.equal(shifted[0, :, 4], th.zeros(3, 5)), "the new row is zero"
    assert th.equal(shifted[1, :, :, 1:], maps[1, :, :, :4]), "content moves right by one column"
    assert th.equal(shifted[1, :, :, 0], th.zeros(3, 5)), "the new column is zero"
    assert th.equal(counter_transform(maps, th.zeros(2, 2)), maps)


def test_counter_transform_turns_the_map_against_the_agents_turn() -> None:
    maps = th.zeros(1, 1, 5, 5)
    maps[0, 0, 2, 3] = 1.0  # one cell to the agent's right
    turned = counter_transform(maps, th.zeros(1, 2), th.tensor([1.0]))  # a clockwise quarter turn
    assert turned[0, 0].nonzero().tolist() == [[1, 2]], "what was to the right is now straight ahead"
    back = counter_transform(turned, th.zeros(1, 2), th.tensor([-1.0]))
    assert th.equal(back, maps)


def test_counter_transform_turns_each_map_by_its_own_number_of_quarter_turns() -> None:
    # One batch holds every turn, so a rotation that is right for one k only cannot pass.
    maps = th.randn(1, 2, 5, 5, generator=th.Generator().manual_seed(0)).repeat(4, 1, 1, 1)
    turned = counter_transform(maps, th.zeros(4, 2), th.tensor([0.0, 1.0, 2.0, 3.0]))
    expected = maps.clone()
    for k in range(1, 4):
        for _ in range(k):
            expected[k : k + 1] = counter_transform(expected[k : k + 1], th.zeros(1, 2), th.tensor([1.0]))
    assert th.equal(turned, expected)
    assert th.equal(counter_transform(maps, th.zeros(4, 2), th.tensor([4.0, -3.0, -2.0, -1.0])), expected)


def test_context_weights_sum_to_one_and_read_the_attended_cell() -> None:
    maps = th.zeros(2, 3, 4, 4)
    maps[:, :, 1, 2] = 5.0
    context, weights = context_read(maps, th.ones(2, 3))
    assert th.allclose(weights.sum(dim=(1, 2)), th.ones(2))
    assert weights[0].argmax() == 1 * 4 + 2
    assert th.allclose(context, (weights.flatten(1) @ maps.flatten(2).transpose(1, 2)[0]).view(2, 3))


def test_downsampling_maps_maze_cells_evenly_onto_the_map() -> None:
    memory = NeuralMapMemory(5, observation_space=signal_space(15), map_size=8, **SMALL)
    positions = th.stack([th.arange(15.0), th.zeros(15)], dim=1)
    _, cells = memory._locate({"map": th.zeros(15, 4, 8, 8)}, {"position": positions})
    rows = cells[:, 0].tolist()
    assert rows == sorted(rows) and rows[0] == 0 and rows[-1] == 7
    assert set(rows) == set(range(8)), "every map row is used"
    assert max(rows.count(r) for r in range(8)) == 2


def test_a_position_off_by_less_than_half_a_cell_writes_in_its_own_cell() -> None:
    memory = NeuralMapMemory(5, observation_space=signal_space(), **SMALL)
    true = th.tensor([[2.0, 3.0], [0.0, 0.0], [4.0, 1.0]])
    for error in (-0.49, -0.01, 0.0, 0.01, 0.49):  # OdometryNoise's drift is small and of either sign
        _, cells = memory._locate({"map": th.zeros(3, 4, GRID, GRID)}, {"position": true + error})
        assert th.equal(cells, true.long()), (error, cells.tolist())


def test_ego_map_in_the_world_frame_follows_a_step_east() -> None:
    memory = EgoNeuralMapMemory(5, observation_space=signal_space(), **SMALL)
    assert memory.map_shape == (2 * GRID - 1, 2 * GRID - 1)
    maps = th.zeros(1, 4, 13, 13)
    maps[0, :, 6, 6] = 1.0  # what the agent wrote where it stood
    # It stepped forward facing east (heading 1, no turn): the written cell is now one column west.
    side = {"ego_motion": th.tensor([[1.0, 0.0, 0.0]]), "heading": th.tensor([[1.0]])}
    moved, cells = memory._locate({"map": maps}, side)
    assert moved[0, 0].nonzero().tolist() == [[6, 5]]
    assert cells.tolist() == [[6, 6]]


def test_a_coarse_ego_map_moves_one_cell_per_cell_size_steps() -> None:
    memory = EgoNeuralMapMemory(5, observation_space=signal_space(), cell_size=2, **SMALL)
    assert memory.map_shape == (7, 7)  # 2 * 7 - 1 = 13 squares in cells of 2, made odd
    state = {"map": th.zeros(1, 4, 7, 7), "residual": th.zeros(1, 2)}
    state["map"][0, :, 3, 3] = 1.0
    east = {"ego_motion": th.tensor([[1.0, 0.0, 0.0]]), "heading": th.tensor([[1.0]])}
    maps, _ = memory._locate(state, east)
    assert maps[0, 0].nonzero().tolist() == [[3, 3]] and state["residual"].tolist() == [[0.0, 1.0]]
    state["map"] = maps
    maps, _ = memory._locate(state, east)
    assert maps[0, 0].nonzero().tolist() == [[3, 2]] and state["residual"].tolist() == [[0.0, 0.0]]
    west = {"ego_motion": th.tensor([[1.0, 0.0, 0.0]]), "heading": th.tensor([[3.0]])}
    state["map"] = maps
    maps, _ = memory._locate(state, west)
    assert maps[0, 0].nonzero().tolist() == [[3, 3]] and state["residual"].tolist() == [[0.0, 1.0]]


# --- exactness ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(MEMORIES))
def test_step_by_step_equals_chunked_with_resets(name: str) -> None:
    memory = make_memory(name)
    generator = th.Generator().manual_seed(2)
    n_steps, batch = 12, 3
    side = random_side_inputs(n_steps, batch, generator)
    starts = random_episode_starts(n_steps, batch, 0.2, generator)
    error = step_vs_chunk_error(memory, th.randn(n_steps, batch, 5, generator=generator), starts, side_inputs=side)
    assert error < 1e-5


@pytest.mark.parametrize("name", list(MEMORIES))
def test_an_episode_start_empties_the_map(name: str) -> None:
    memory = make_memory(name)
    generator = th.Generator().manual_seed(3)
    side = random_side_inputs(6, 2, generator)
    x = th.randn(6, 2, 5, generator=generator)
    starts = th.zeros(6, 2)
    starts[3] = 1.0
    with th.no_grad():
        full, _ = memory(x, memory.initial_state(2), starts, **side)
        fresh, _ = memory(x[3:], memory.initial_state(2), th.zeros(3, 2), **{k: v[3:] for k, v in side.items()})
    assert th.allclose(full[3:], fresh, atol=1e-6)


FUSED_SMALL = dict(SMALL, read_channels=3)  # read channels != map channels: layouts cannot be confused
FUSED = {  # options and batch size
    "gru-7x7": (dict(write="gru"), 3),  # odd sides: the last conv taps read the pad row
    "plain-downsampled-4x4": (dict(write="plain", map_size=4), 3),
    "gru-8x6": (dict(write="gru", map_size=(8, 6)), 3),
    "gru-7x7-many-maps": (dict(write="gru"), 10),  # the context read by bmm, not block-diagonal matmuls
    "plain-many-maps": (dict(write="plain", map_size=5), 10),
}


@pytest.mark.parametrize("name", list(FUSED))
def test_the_fused_recurrence_equals_the_step_loop_with_its_gradients(name: str) -> None:
    th.manual_seed(0)
    options, batch = FUSED[name]
    memory = NeuralMapMemory(5, observation_space=signal_space(), **FUSED_SMALL, **options)
    assert memory.fused
    generator = th.Generator().manual_seed(7)
    n_steps = 12
    side = random_side_inputs(n_steps, batch, generator)
    starts = random_episode_starts(n_steps, batch, 0.2, generator)
    starts[5, 1] = 1.0  # a reset inside the chunk, whatever the draw
    x = th.randn(n_steps, batch, 5, generator=generator, requires_grad=True)
    map0 = th.randn(batch, 4, *memory.map_shape, generator=generator, requires_grad=True)
    grad_y = th.randn(n_steps, batch, memory.output_dim, generator=generator)
    grad_map = th.randn(map0.shape, generator=generator)
    results = []
    for run in (memory._run_fused, memory._run_steps):
        y, state, _ = run(x, {"map": map0}, starts, side, False)
        loss = (y * grad_y).sum() + (state["map"] * grad_map).sum()
        results.append([y, state["map"], *th.autograd.grad(loss, [x, map0, *memory.parameters()])])
    names = ["output", "final map", "x", "map0"] + [name for name, _ in memory.named_parameters()]
    errors = {key: float((a - b).detach().abs().max()) for key, a, b in zip(names, *results, strict=True)}
    assert max(errors.values()) < 1e-5, errors


def test_tap_outputs_invert_the_im2col_index() -> None:
    # A cell's rows of a stride-2 conv are the outputs whose 3 x 3 window holds it: 1 on even rows
    # and columns, 2 on a mixed cell, 4 on odd ones (fewer at the last odd row of an even side).
    for shape in ((7, 7), (8, 6)):
        index, taps = im2col_index(shape).view(-1, 9), tap_outputs(shape)
        outputs, cells = index.shape[0], shape[0] * shape[1]
        for output in range(outputs):
            for tap in range(9):
                if index[output, tap] < cells:
                    assert taps[index[output, tap], tap] == output
        assert int((taps < outputs).sum()) == int((index < cells).sum())
        assert taps[0].tolist().count(outputs) == 8 and taps[1 * shape[1] + 1].tolist().count(outputs) == 5


def test_the_incremental_read_does_not_drift_over_a_long_chunk() -> None:
    # The fused loop updates the conv output at the written cell instead of recomputing it: after
    # 128 steps (and two resets) it must still equal the conv of the map.
    th.manual_seed(0)
    memory = NeuralMapMemory(5, observation_space=signal_space(15), channels=8, state_dim=8, read_channels=8)
    generator = th.Generator().manual_seed(9)
    n_steps, batch = 128, 2
    side = {"position": th.randint(0, 15, (n_steps, batch, 2), generator=generator).float()}
    starts = th.zeros(n_steps, batch)
    starts[40, 0] = starts[90, 1] = 1.0
    x = 3 * th.randn(n_steps, batch, 5, generator=generator)
    state = {"map": th.randn(batch, 8, 15, 15, generator=generator)}
    with th.no_grad():
        fused, fused_state, _ = memory._run_fused(x, state, starts, side, False)
        steps, steps_state, _ = memory._run_steps(x, state, starts, side, False)
    assert float((fused - steps).abs().max()) < 1e-5
    assert float((fused_state["map"] - steps_state["map"]).abs().max()) < 1e-5


def test_chunks_in_flight_do_not_share_buffers() -> None:
    # The fused loop reuses its buffers across calls of one size: a graph that is still alive (a
    # second chunk run before the first's backward pass, a retained graph) must keep its own.
    memory = NeuralMapMemory(5, observation_space=signal_space(), **FUSED_SMALL)
    generator = th.Generator().manual_seed(10)
    side = [random_side_inputs(6, 2, generator) for _ in range(2)]
    xs = [th.randn(6, 2, 5, generator=generator, requires_grad=True) for _ in range(2)]
    starts = th.zeros(6, 2)

    def loss(k: int) -> th.Tensor:
        return memory(xs[k], memory.initial_state(2), starts, **side[k])[0].square().sum()

    alone = [th.autograd.grad(loss(k), xs[k])[0] for k in range(2)]
    first, second = loss(0), loss(1)
    assert th.allclose(th.autograd.grad(first, xs[0], retain_graph=True)[0], alone[0], atol=1e-6)
    assert th.allclose(th.autograd.grad(second, xs[1])[0], alone[1], atol=1e-6)
    loss(1).backward()  # another call of the same size while the first graph is retained
    assert th.allclose(th.autograd.grad(first, xs[0])[0], alone[0], atol=1e-6)


def test_buffers_made_in_inference_mode_do_not_break_training() -> None:
    # The fused loop's reused buffers: inference mode's cannot be written outside it.
    memory = NeuralMapMemory(5, observation_space=signal_space(), **FUSED_SMALL)
    side = random_side_inputs(6, 2, th.Generator().manual_seed(11))
    x, starts = th.randn(6, 2, 5), th.zeros(6, 2)
    with th.inference_mode():
        expected, _ = memory(x, memory.initial_state(2), starts, **side)
    y, _ = memory(x, memory.initial_state(2), starts, **side)
    y.sum().backward()
    assert th.allclose(y, expected)


@pytest.mark.parametrize("write", WRITES)
def test_the_fused_backward_passes_gradcheck(write: str) -> None:
    th.manual_seed(0)
    memory = NeuralMapMemory(2, observation_space=signal_space(3), channels=2, state_dim=3, read_channels=2, write=write)
    memory.double()
    generator = th.Generator().manual_seed(8)
    n_steps, batch = 4, 2
    side = {"position": th.randint(0, 3, (n_steps, batch, 2), generator=generator).double()}
    starts = th.zeros(n_steps, batch, dtype=th.float64)
    starts[2, 0] = 1.0
    x = th.randn(n_steps, batch, 2, generator=generator, dtype=th.float64, requires_grad=True)
    map0 = th.randn(batch, 2, 3, 3, generator=generator, dtype=th.float64, requires_grad=True)
    names = [name for name, _ in memory.named_parameters()]

    def run(x: th.Tensor, map0: th.Tensor, *parameters: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        y, state = th.func.functional_call(memory, dict(zip(names, parameters, strict=True)), (x, {"map": map0}, starts), side)
        return y, state["map"]

    parameters = [p.detach().clone().requires_grad_() for p in memory.parameters()]
    assert th.autograd.gradcheck(run, (x, map0, *parameters))


@pytest.mark.parametrize("name", list(MEMORIES))
def test_an_acting_step_makes_no_host_sync(name: str) -> None:
    # Meta tensors have no data: any read of a value on the host (bool(), .item(), .tolist()) raises.
    memory = make_memory(name).to("meta")
    side = {key: value[:1].to("meta") for key, value in random_side_inputs(1, 2, th.Generator()).items()}
    with th.no_grad():
        y, _ = memory(
            th.zeros(1, 2, 5, device="meta"),
            memory.initial_state(2, "meta"),
            th.zeros(1, 2, device="meta"),
            **{key: side[key] for key in memory.side_inputs},
        )
    assert y.shape == (1, 2, memory.output_dim)


@pytest.mark.parametrize("name", list(MEMORIES))
def test_map_constants_are_buffers_outside_saved_models(name: str) -> None:
    # Buffers follow .to(device) instead of being built on every step; non-persistent ones keep the
    # state dict (and model files saved before them) unchanged.
    memory = make_memory(name)
    buffers = {key for key, _ in memory.named_buffers()}
    assert "map_limit" in buffers and ("centre" in buffers) == isinstance(memory, EgoNeuralMapMemory)
    assert not buffers & set(memory.state_dict())


def test_trace_returns_attention_and_written_cells() -> None:
    memory = make_memory("nmap-gru")
    generator = th.Generator().manual_seed(4)
    side = random_side_inputs(5, 2, generator)
    trace = memory.trace(th.randn(5, 2, 5, generator=generator), memory.initial_state(2), th.zeros(5, 2), **side)
    assert trace["attention"].shape == (5, 2, GRID, GRID)
    assert th.allclose(trace["attention"].sum(dim=(2, 3)), th.ones(5, 2))
    assert th.equal(trace["written_cell"], side["position"].long())


def goal_search_env(n_envs: int = 2) -> Any:
    return make_vec_env("sb3_memory/GoalSearch-v0", n_envs=n_envs, seed=0, env_kwargs=dict(position_signals=True))


@pytest.mark.parametrize(
    ("policy", "options"),
    [
        ("NeuralMapPolicy", dict(map_size=8)),
        ("NeuralMapPolicy", dict(controller=True, write="plain")),
        ("EgoNeuralMapPolicy", dict(frame="agent")),
    ],
)
def test_replay_consistency_under_memory_ppo(policy: str, options: dict[str, Any]) -> None:
    # 100-step episodes in 48-step rollouts at seq_len 16: every chunk but the first starts mid-episode.
    env = goal_search_env()
    memory_kwargs = dict(channels=4, state_dim=8, read_channels=4, controller_size=8, **options)
    model = MemoryPPO(policy, env, n_steps=48, batch_size=32, seq_len=16, seed=0, policy_kwargs=dict(memory_kwargs=memory_kwargs))
    log_prob_error, value_error = replay_errors(model)
    assert log_prob_error < 1e-5 and value_error < 1e-5


def test_replay_consistency_with_episode_starts_inside_chunks() -> None:
    env = make_vec_env(
        lambda: gym.wrappers.TimeLimit(gym.make("sb3_memory/GoalSearch-v0", position_signals=True).unwrapped, 7),
        n_envs=2,
        seed=0,
    )
    memory_kwargs = dict(channels=4, state_dim=8, read_channels=4, controller=True, controller_size=8)
    model = MemoryPPO(
        "NeuralMapPolicy", env, n_steps=40, batch_size=32, seq_len=16, seed=0, policy_kwargs=dict(memory_kwargs=memory_kwargs)
    )
    log_prob_error, value_error = replay_errors(model)
    assert bool(model.rollout_buffer.episode_starts[1:].any()), "the rollout must hold episode starts"
    assert log_prob_error < 1e-5 and value_error < 1e-5


def test_save_load_gives_identical_actions(tmp_path: Path) -> None:
    env = goal_search_env()
    model = MemoryPPO(
        "EgoNeuralMapPolicy", env, n_steps=16, batch_size=16, seq_len=8, seed=0, policy_kwargs=dict(memory_kwargs=SMALL)
    )
    model.learn(32)
    model.save(tmp_path / "model.zip")
    loaded = MemoryPPO.load(tmp_path / "model.zip", env=env)
    obs = env.reset()
    state_a = state_b = None
    starts = np.ones(2, dtype=bool)
    for _ in range(5):
        action_a, state_a = model.predict(obs, state_a, starts, deterministic=True)
        action_b, state_b = loaded.predict(obs, state_b, starts, deterministic=True)
        assert np.array_equal(action_a, action_b)
        np.testing.assert_allclose(state_a["map"], state_b["map"], atol=1e-6)
        obs, _, dones, _ = env.step(action_a)
        starts = dones


# --- inputs and errors -------------------------------------------------------------------------


def test_features_leave_out_the_position_signals() -> None:
    extractor = MapInputExtractor(signal_space())
    assert set(extractor.extractors) == {"observation"} and extractor.features_dim == 5
    with_position = MapInputExtractor(signal_space(), exclude=())
    assert with_position.features_dim == 5 + 2 + 1 + 3


def test_a_missing_position_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="position_signals=True"):
        NeuralMapMemory(5, observation_space=spaces.Box(0, 1, (5,)))
    without = spaces.Dict({k: v for k, v in signal_space().spaces.items() if k != "ego_motion"})
    with pytest.raises(ValueError, match="'ego_motion'"):
        EgoNeuralMapMemory(5, observation_space=without)
    env = make_vec_env("sb3_memory/GoalSearch-v0", n_envs=1)
    with pytest.raises(ValueError, match="position_signals=True"):
        MemoryPPO("NeuralMapPolicy", env)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        (dict(write="soft"), "unknown write"),
        (dict(channels=0), "channels"),
        (dict(read_layers=0), "read_layers"),
    ],
)
def test_bad_options_are_clear_errors(options: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NeuralMapMemory(5, observation_space=signal_space(), **options)


def test_ego_map_options_are_checked() -> None:
    with pytest.raises(ValueError, match="odd"):
        EgoNeuralMapMemory(5, observation_space=signal_space(), map_size=12)
    with pytest.raises(ValueError, match="unknown frame"):
        EgoNeuralMapMemory(5, observation_space=signal_space(), frame="polar")
    with pytest.raises(ValueError, match="frame='world'"):
        EgoNeuralMapMemory(5, observation_space=signal_space(), frame="agent", cell_size=2)


def test_side_inputs_are_checked() -> None:
    memory = make_memory("nmap-gru")
    with pytest.raises(ValueError, match="missing"):
        memory(th.zeros(2, 1, 5), memory.initial_state(1), th.zeros(2, 1))
    with pytest.raises(ValueError, match="time-major"):
        memory(th.zeros(2, 1, 5), memory.initial_state(1), th.zeros(2, 1), position=th.zeros(1, 2, 2))
