"""GTrXL memory: relative shift, sliding-window exactness, resets, replay under MemoryPPO, identity map."""

from __future__ import annotations

import copy as copy_module
import pickle
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import FakeImageEnv, SimpleMultiObsEnv
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_memory import MemoryPPO
from sb3_memory.envs import CueRecall
from sb3_memory.memory.base import state_leaves
from sb3_memory.memory.gtrxl import GTrXLBlock, GTrXLMemory, identity_map_alignment, markovian_alignment
from sb3_memory.memory.gtrxl_attention import relative_shift
from sb3_memory.policies import CnnGTrXLPolicy, MlpGTrXLPolicy, MultiInputGTrXLPolicy
from sb3_memory.testing import random_episode_starts, replay_errors, step_vs_chunk_error

# Every gating layer and both ablations.
VARIANTS: dict[str, dict[str, Any]] = {
    "gru": dict(gating="gru"),
    "input": dict(gating="input"),
    "output": dict(gating="output"),
    "highway": dict(gating="highway"),
    "sigtanh": dict(gating="sigtanh"),
    "trxl-i": dict(variant="trxl-i"),
    "trxl": dict(variant="trxl"),
}
# Small but not trivial: 2 layers, heads of size 4; b_g = 0.5 so that the gates do not hide the attention.
SMALL = dict(d_model=16, n_layers=2, n_heads=2, head_dim=4, mlp_dim=24, gate_bias=0.5)


@pytest.fixture(autouse=True)
def one_torch_thread() -> Any:
    """One torch thread, restored after each test: with two threads on a shared CPU, the OpenMP
    barrier of ``layer_norm`` alone took milliseconds per call at acting sizes (measured here)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def small_memory(mem_len: int = 5, **options: Any) -> GTrXLMemory:
    th.manual_seed(0)
    kwargs = {**SMALL, **options}
    if kwargs.get("variant", "gtrxl") != "gtrxl":
        kwargs.pop("gate_bias")
    return GTrXLMemory(3, mem_len=mem_len, **kwargs)


def warm_state(memory: GTrXLMemory, batch: int, generator: th.Generator) -> Any:
    """A non-initial state: 3 steps of history (a partly filled memory when mem_len > 3)."""
    with th.no_grad():
        return memory(th.randn(3, batch, 3, generator=generator), memory.initial_state(batch), th.zeros(3, batch))[1]


# --- attention building blocks -------------------------------------------------------------------


@pytest.mark.parametrize(("n_queries", "n_keys"), [(1, 1), (1, 6), (4, 4), (5, 9), (7, 20)])
def test_relative_shift_equals_naive_reference(n_queries: int, n_keys: int) -> None:
    x = th.randn(2, 3, n_queries, n_keys)
    shifted = relative_shift(x)
    for i in range(n_queries):
        for j in range(n_keys - n_queries + i + 1):  # keys no later than the query
            distance = n_keys - n_queries + i - j
            assert shifted[..., i, j].equal(x[..., i, n_keys - 1 - distance])


@pytest.mark.parametrize(("n_queries", "n_distances", "n_keys"), [(1, 4, 4), (1, 3, 6), (5, 4, 9), (7, 8, 20)])
def test_relative_shift_of_the_window_distances_only(n_queries: int, n_distances: int, n_keys: int) -> None:
    """Scores of the distances 0..D-1 alone (the sliding window) land on the same keys; farther keys read 0."""
    x = th.randn(2, 3, n_queries, n_distances)
    shifted = relative_shift(x, n_keys)
    assert shifted.shape == (2, 3, n_queries, n_keys)
    for i in range(n_queries):
        for j in range(n_keys - n_queries + i + 1):
            distance = n_keys - n_queries + i - j
            expected = x[..., i, n_distances - 1 - distance] if distance < n_distances else th.zeros(2, 3)
            assert shifted[..., i, j].equal(expected)


def test_softmax_is_scaled_by_the_head_size_and_heads_have_their_own_projections() -> None:
    memory = GTrXLMemory(3, d_model=16, n_heads=2, head_dim=8)
    attention = cast(GTrXLBlock, memory.blocks[0]).attention
    assert attention.scale == pytest.approx(8**-0.5)  # not 16 ** -0.5 (CleanRL's embed_dim)
    assert attention.qkv.weight.shape == (3 * 2 * 8, 16)


# --- exactness of the sliding window -------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(VARIANTS))
@pytest.mark.parametrize(("mem_len", "n_steps"), [(3, 17), (16, 7), (8, 8)], ids=["short-memory", "long-memory", "equal"])
def test_step_by_step_equals_chunked(name: str, mem_len: int, n_steps: int) -> None:
    memory = small_memory(mem_len, **VARIANTS[name])
    generator = th.Generator().manual_seed(1)
    x = th.randn(n_steps, 4, 3, generator=generator)
    starts = random_episode_starts(n_steps, 4, 0.15, generator)
    starts[n_steps // 2, 1] = 1.0  # at least one reset inside the chunk
    assert step_vs_chunk_error(memory, x, starts, warm_state(memory, 4, generator)) < 1e-5
    assert step_vs_chunk_error(memory, x, starts) < 1e-5


@pytest.mark.parametrize("mem_len", [2, 6, 40])
def test_chunks_of_any_length_agree(mem_len: int) -> None:
    """A sequence fed in uneven chunks (shorter and longer than mem_len) equals one call."""
    memory = small_memory(mem_len)
    generator = th.Generator().manual_seed(2)
    x = th.randn(30, 3, 3, generator=generator)
    starts = random_episode_starts(30, 3, 0.1, generator)
    with th.no_grad():
        y_all, _ = memory(x, memory.initial_state(3), starts)
        state, outputs = memory.initial_state(3), []
        for begin, end in [(0, 1), (1, 9), (9, 10), (10, 23), (23, 30)]:
            y, state = memory(x[begin:end], state, starts[begin:end])
            outputs.append(y)
    assert float((th.cat(outputs) - y_all).abs().max()) < 1e-5


def test_outputs_without_state_equal_outputs_with_state() -> None:
    memory = small_memory(4)
    generator = th.Generator().manual_seed(3)
    x = th.randn(11, 3, 3, generator=generator)
    starts = random_episode_starts(11, 3, 0.2, generator)
    state = warm_state(memory, 3, generator)
    with th.no_grad():
        assert memory(x, state, starts, return_state=False)[0].equal(memory(x, state, starts)[0])


def test_no_future_leakage() -> None:
    memory = small_memory(4)
    generator = th.Generator().manual_seed(4)
    x = th.randn(12, 2, 3, generator=generator)
    perturbed = x.clone()
    perturbed[6:] += th.randn(6, 2, 3, generator=generator)
    with th.no_grad():
        y, _ = memory(x, memory.initial_state(2), th.zeros(12, 2))
        y_perturbed, _ = memory(perturbed, memory.initial_state(2), th.zeros(12, 2))
    assert y[:6].equal(y_perturbed[:6])
    assert not th.allclose(y[6:], y_perturbed[6:])


def test_receptive_field_is_the_sliding_window() -> None:
    """With L layers, step t reads steps t - L * mem_len .. t and nothing older (within one chunk)."""
    mem_len, n_layers = 3, 2
    memory = small_memory(mem_len)
    x = th.randn(20, 1, 3)
    with th.no_grad():
        y, _ = memory(x, memory.initial_state(1), th.zeros(20, 1))
        oldest = 19 - n_layers * mem_len
        outside, inside = x.clone(), x.clone()
        outside[oldest - 1] += 1.0
        inside[oldest] += 1.0
        assert memory(outside, memory.initial_state(1), th.zeros(20, 1))[0][19].equal(y[19])
        assert not th.allclose(memory(inside, memory.initial_state(1), th.zeros(20, 1))[0][19], y[19])


@pytest.mark.parametrize("name", ["gru", "trxl"])
def test_attention_never_crosses_an_episode_start(name: str) -> None:
    """After a reset (inside a chunk or at a step) the outputs are those of a fresh run."""
    memory = small_memory(6, **VARIANTS[name])
    generator = th.Generator().manual_seed(5)
    x = th.randn(14, 2, 3, generator=generator)
    starts = th.zeros(14, 2)
    starts[5, 1] = 1.0
    state = warm_state(memory, 2, generator)
    with th.no_grad():
        y, _ = memory(x, state, starts)
        y_fresh, _ = memory(x[5:, 1:], memory.initial_state(1), th.zeros(9, 1))
        y_plain, _ = memory(x, state, th.zeros(14, 2))
    assert float((y[5:, 1:] - y_fresh).abs().max()) < 1e-6
    assert y[:5].equal(y_plain[:5]) and y[:, 0].equal(y_plain[:, 0])


def test_empty_slots_are_masked_not_attended_as_zeros() -> None:
    """A memory whose slots are all invalid behaves as the empty memory, whatever they hold."""
    memory = small_memory(5)
    garbage = memory.initial_state(2)
    garbage["kv"] = tuple(th.randn_like(kv) * 10 for kv in garbage["kv"])
    x = th.randn(7, 2, 3)
    with th.no_grad():
        assert memory(x, garbage, th.zeros(7, 2))[0].equal(memory(x, memory.initial_state(2), th.zeros(7, 2))[0])


def test_forward_does_not_modify_the_state() -> None:
    memory = small_memory(4)
    generator = th.Generator().manual_seed(6)
    state = warm_state(memory, 3, generator)
    copies = [leaf.clone() for leaf in state_leaves(state)]
    memory(th.randn(1, 3, 3), state, th.ones(1, 3))
    memory(th.randn(6, 3, 3), state, th.ones(6, 3))
    assert all(a.equal(b) for a, b in zip(state_leaves(state), copies, strict=True))


def test_gradient_flows_through_the_chunk_not_into_the_memory() -> None:
    memory = small_memory(4)
    state = warm_state(memory, 2, th.Generator().manual_seed(7))
    state = {"kv": tuple(kv.clone().requires_grad_(True) for kv in state["kv"]), "valid": state["valid"]}
    x = th.randn(10, 2, 3, requires_grad=True)
    y, _ = memory(x, state, th.zeros(10, 2), return_state=False)
    y[-1].sum().backward()
    assert x.grad is not None and float(x.grad[2].abs().sum()) > 0  # within the window of 2 layers x 4 steps
    assert all(kv.grad is None for kv in state["kv"])  # SG(M)
    assert all(p.grad is not None for p in cast(GTrXLBlock, memory.blocks[0]).attention.parameters())


def test_state_layout_and_bytes() -> None:
    memory = GTrXLMemory(7)  # the defaults: 2 layers, d_model 128, 4 heads x 32, mem_len 64
    state = memory.initial_state(5)
    assert [tuple(kv.shape) for kv in state["kv"]] == [(5, 4, 64, 64)] * 2
    assert tuple(state["valid"].shape) == (5, 64)
    assert sum(leaf[0].numel() * leaf.element_size() for leaf in state_leaves(state)) == 4 * (2 * 64 * 2 * 128 + 64)


# --- options -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (dict(d_model=30, n_heads=4), "n_heads=4 does not divide d_model=30"),
        (dict(mem_len=0), "mem_len must be >= 1"),
        (dict(gating="lstm"), "unknown gating 'lstm'"),
        (dict(variant="gpt"), "unknown variant 'gpt'"),
        (dict(variant="trxl", gating="gru"), "has no gating layers"),
        (dict(n_layers=0), "n_layers must be a positive integer"),
        (dict(d_model=15, n_heads=3), "d_model must be even"),
    ],
)
def test_bad_options_raise_value_errors_that_say_what_to_change(options: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GTrXLMemory(3, **options)


def test_head_dim_need_not_divide_d_model() -> None:
    memory = GTrXLMemory(3, d_model=30, n_heads=4, head_dim=8, mem_len=2)
    assert memory(th.randn(3, 2, 3), memory.initial_state(2), th.zeros(3, 2))[0].shape == (3, 2, 30)


def test_bad_state_raises() -> None:
    memory = small_memory(4)
    with pytest.raises(ValueError, match="initial_state"):
        memory(th.randn(1, 2, 3), (th.zeros(2, 4),), th.zeros(1, 2))
    with pytest.raises(ValueError, match="must have shape"):
        memory(th.randn(1, 2, 3), memory.initial_state(3), th.zeros(1, 2))


# --- identity map (thesis §6.4.5, Fig. 6.13) and "Markovian at init" ------------------------------


def test_identity_map_reordering_keeps_the_input_aligned() -> None:
    final = {
        p: float(identity_map_alignment(p, depth=24, dim=256, n_samples=200)[-1].mean())
        for p in ("prenorm", "postnorm", "bothnorm", "nonorm")
    }
    assert final["prenorm"] > 0.25
    for placement in ("postnorm", "bothnorm", "nonorm"):
        assert final[placement] < 0.1 and final["prenorm"] > 4 * final[placement]


def test_gtrxl_is_markovian_at_init() -> None:
    th.manual_seed(0)
    gated = markovian_alignment(GTrXLMemory(16))
    th.manual_seed(0)
    ungated_bias = markovian_alignment(GTrXLMemory(16, gate_bias=0.0))
    assert gated > 0.95 and gated > ungated_bias + 0.2


# --- under MemoryPPO -----------------------------------------------------------------------------

TINY_POLICY: dict[str, Any] = dict(memory_kwargs=dict(d_model=16, n_heads=2, mlp_dim=16), net_arch=dict(pi=[16], vf=[16]))


def tiny_model(env: Any, mem_len: int, policy: str = "MlpGTrXLPolicy", **kwargs: Any) -> MemoryPPO:
    options: dict[str, Any] = dict(n_steps=40, batch_size=32, n_epochs=2, seq_len=16, seed=0, device="cpu")
    options.update(kwargs)
    policy_kwargs = {**TINY_POLICY, "memory_kwargs": {**TINY_POLICY["memory_kwargs"], "mem_len": mem_len}}
    policy_kwargs.update(options.pop("policy_kwargs", {}))
    return MemoryPPO(policy, env, policy_kwargs=policy_kwargs, **options)


@pytest.mark.parametrize(
    ("mem_len", "critic"),
    [
        (3, dict()),
        (24, dict()),
        (3, dict(enable_critic_memory=False, shared_memory=True)),
        (3, dict(enable_critic_memory=False)),
    ],
    ids=["memory-shorter-than-chunk", "memory-longer-than-chunk", "shared-memory", "no-critic-memory"],
)
def test_replay_consistency_with_boundaries_inside_chunks(mem_len: int, critic: dict[str, Any]) -> None:
    env = make_vec_env(CueRecall, n_envs=3, seed=0, env_kwargs=dict(delay=4))
    model = tiny_model(env, mem_len, policy_kwargs=critic)
    assert max(replay_errors(model)) < 1e-5
    assert model.rollout_buffer.episode_starts[1:].sum() > 10


def test_replay_consistency_on_cartpole_and_after_updates() -> None:
    """After an update the first steps of a rollout read memory written by the old weights: still exact."""
    model = tiny_model(make_vec_env("CartPole-v1", n_envs=4, seed=3), 8, n_steps=64, seq_len=32)
    assert max(replay_errors(model)) < 1e-5
    model.learn(2 * 64 * 4)
    assert max(replay_errors(model)) < 1e-5


def test_save_load_round_trip(tmp_path: Path) -> None:
    env = make_vec_env(CueRecall, n_envs=2, seed=0, env_kwargs=dict(delay=4))
    model = tiny_model(env, 4, policy_kwargs=dict(memory_kwargs=dict(d_model=16, n_heads=2, mem_len=4, gating="highway")))
    model.learn(80)
    model.save(tmp_path / "model.zip")
    loaded = MemoryPPO.load(tmp_path / "model.zip", env=env, device="cpu")
    assert loaded.policy.memory_actor.gating == "highway"
    obs = cast(np.ndarray, env.reset())
    state_a: Any = None
    state_b: Any = None
    starts = np.ones(2, dtype=bool)
    for _ in range(8):
        actions_a, state_a = model.predict(obs, state=state_a, episode_start=starts, deterministic=True)
        actions_b, state_b = loaded.predict(obs, state=state_b, episode_start=starts, deterministic=True)
        np.testing.assert_array_equal(actions_a, actions_b)
        for a, b in zip(state_leaves(state_a), state_leaves(state_b), strict=True):
            np.testing.assert_array_equal(a, b)
        step = env.step(actions_a)
        obs, starts = cast(np.ndarray, step[0]), step[2]
    loaded.learn(80, reset_num_timesteps=False)
    assert loaded.num_timesteps == 160


def test_policy_aliases_and_spaces() -> None:
    assert MemoryPPO.policy_aliases["MlpGTrXLPolicy"] is MlpGTrXLPolicy
    assert MemoryPPO.policy_aliases["CnnGTrXLPolicy"] is CnnGTrXLPolicy
    assert MemoryPPO.policy_aliases["MultiInputGTrXLPolicy"] is MultiInputGTrXLPolicy
    image = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1)
    for policy, env in [("CnnGTrXLPolicy", image), ("MultiInputGTrXLPolicy", SimpleMultiObsEnv())]:
        model = tiny_model(env, 4, policy=policy, n_steps=8, batch_size=8, seq_len=4, n_epochs=1)
        model.learn(8)
        assert max(replay_errors(model)) < 1e-5


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_every_variant_trains_under_memory_ppo(name: str) -> None:
    env = make_vec_env(CueRecall, n_envs=2, seed=0, env_kwargs=dict(delay=4))
    memory_kwargs = dict(d_model=16, n_heads=2, mlp_dim=16, mem_len=4, **VARIANTS[name])
    model = tiny_model(env, 4, n_steps=16, batch_size=16, seq_len=8, n_epochs=1, policy_kwargs=dict(memory_kwargs=memory_kwargs))
    model.learn(32)
    assert max(replay_errors(model)) < 1e-5


# --- learning ------------------------------------------------------------------------------------

CUE_RECALL = dict(n_cues=2, delay=8)  # optimal return 1, chance 0.5
LEARNING_HYPERPARAMETERS: dict[str, Any] = dict(
    n_steps=64, batch_size=256, n_epochs=4, learning_rate=1e-3, ent_coef=0.01, device="cpu"
)
LEARNING_MEMORY = dict(d_model=64, n_layers=1, n_heads=2, mlp_dim=128, mem_len=16)
LEARNING_BUDGET = 40_000


def test_memory_ppo_gtrxl_solves_cue_recall() -> None:
    env = make_vec_env(CueRecall, n_envs=8, seed=0, env_kwargs=CUE_RECALL)
    model = MemoryPPO(
        "MlpGTrXLPolicy", env, seed=0, policy_kwargs=dict(memory_kwargs=LEARNING_MEMORY), **LEARNING_HYPERPARAMETERS
    )
    model.learn(LEARNING_BUDGET)
    mean_return = cast(float, evaluate_policy(model, make_vec_env(CueRecall, n_envs=4, seed=100, env_kwargs=CUE_RECALL), 200)[0])
    assert mean_return >= 0.95, f"GTrXL reached {mean_return:.3f} of the optimal 1.0"


def test_feed_forward_ppo_stays_at_chance_on_the_same_task() -> None:
    env = make_vec_env(CueRecall, n_envs=8, seed=0, env_kwargs=CUE_RECALL)
    model = PPO("MlpPolicy", env, seed=0, **LEARNING_HYPERPARAMETERS)
    model.learn(LEARNING_BUDGET)
    mean_return = cast(float, evaluate_policy(model, make_vec_env(CueRecall, n_envs=4, seed=100, env_kwargs=CUE_RECALL), 200)[0])
    assert mean_return <= 0.62


# --- acting appends in place (no copy of the memory per step) ------------------------------------


def shares_buffer(a: th.Tensor, b: th.Tensor) -> bool:
    """Whether two tensors are views of one buffer (the step wrote in place instead of copying)."""
    return a.untyped_storage().data_ptr() == b.untyped_storage().data_ptr()


def test_acting_appends_in_place_and_every_state_stays_unchanged() -> None:
    memory = small_memory(mem_len=5)
    generator = th.Generator().manual_seed(7)
    n_steps, batch = 2 * memory._append_buffers.SLACK + 9, 3  # the window moves to new buffers twice
    x = th.randn(n_steps, batch, 3, generator=generator)
    starts = random_episode_starts(n_steps, batch, 0.05, generator)
    state = memory.initial_state(batch)
    kept: list[tuple[Any, list[th.Tensor]]] = []
    with th.no_grad():
        outputs = []
        for t in range(n_steps):
            y, state = memory(x[t : t + 1], state, starts[t : t + 1])
            outputs.append(y)
            kept.append((state, [kv.clone() for kv in state["kv"]]))
        chunk, chunk_state = memory(x, memory.initial_state(batch), starts)
    assert float((th.cat(outputs) - chunk).abs().max()) < 1e-5
    assert all(float((a - b).abs().max()) < 1e-5 for a, b in zip(state["kv"], chunk_state["kv"], strict=True))
    # No state ever changed after it was returned, though later steps wrote into the same buffers.
    assert all(th.equal(kv, copy) for step_state, copies in kept for kv, copy in zip(step_state["kv"], copies, strict=True))
    # Consecutive steps share one buffer: the step wrote in place instead of copying the memory.
    assert shares_buffer(kept[10][0]["kv"][0], kept[11][0]["kv"][0])


def test_two_steps_from_one_state_do_not_disturb_each_other() -> None:
    memory = small_memory(mem_len=4)
    generator = th.Generator().manual_seed(8)
    state = warm_state(memory, 2, generator)
    with th.no_grad():
        _, state = memory(th.randn(1, 2, 3, generator=generator), state, th.zeros(1, 2))  # a view of a buffer
        x_a, x_b = th.randn(1, 2, 3, generator=generator), th.randn(1, 2, 3, generator=generator)
        y_a, state_a = memory(x_a, state, th.zeros(1, 2))
        copy_a = [kv.clone() for kv in state_a["kv"]]
        y_b, state_b = memory(x_b, state, th.zeros(1, 2))  # a fork: the same state again
        y_a2, _ = memory(x_a, state, th.zeros(1, 2))
    assert all(th.equal(kv, copy) for kv, copy in zip(state_a["kv"], copy_a, strict=True))
    assert th.equal(y_a, y_a2) and not th.equal(y_a, y_b)
    assert not shares_buffer(state_b["kv"][0], state_a["kv"][0])


COPIES: dict[str, Any] = {
    "clone": lambda kv: kv.clone(),
    "contiguous": lambda kv: kv.contiguous(),
    "to-same-device": lambda kv: kv.to("cpu"),
    "dtype-round-trip": lambda kv: kv.double().float(),
    "numpy-round-trip": lambda kv: th.as_tensor(kv.numpy().copy()),
}


@pytest.mark.parametrize("copy", sorted(COPIES))
def test_a_copied_state_acts_as_the_original_and_appending_resumes(copy: str) -> None:
    """States are plain tensors: whatever made a copy of one, the copy acts exactly as the original,
    costs one copy of the memory, and the steps after it append in place again."""
    memory = small_memory(mem_len=4)
    generator = th.Generator().manual_seed(9)
    x = th.randn(4, 2, 3, generator=generator)
    with th.no_grad():
        _, state = memory(x[:1], warm_state(memory, 2, generator), th.zeros(1, 2))
        copied = {"kv": tuple(COPIES[copy](kv) for kv in state["kv"]), "valid": COPIES[copy](state["valid"])}
        assert all(vars(leaf) == {} for leaf in state_leaves(state))  # no bookkeeping on the tensors
        original = [state]
        for t in range(1, 4):
            original.append(memory(x[t : t + 1], original[-1], th.zeros(1, 2))[1])
        from_copy = [copied]
        outputs_from_copy = []
        for t in range(1, 4):
            y, next_state = memory(x[t : t + 1], from_copy[-1], th.zeros(1, 2))
            outputs_from_copy.append(y)
            from_copy.append(next_state)
        outputs = [memory(x[t : t + 1], original[t - 1], th.zeros(1, 2))[0] for t in range(1, 4)]
    assert all(th.equal(a, b) for a, b in zip(outputs, outputs_from_copy, strict=True))
    assert all(th.equal(a, b) for s, c in zip(original, from_copy, strict=True) for a, b in zip(s["kv"], c["kv"], strict=True))
    assert shares_buffer(from_copy[2]["kv"][0], from_copy[3]["kv"][0])


def test_a_pickled_or_copied_memory_leaves_its_acting_buffers_behind() -> None:
    """The buffers kept for acting are no part of the module: a saved copy does not carry them, and
    the copy acts as the original."""
    memory = small_memory(mem_len=4)
    size_before = len(pickle.dumps(memory))
    x = th.randn(3, 2, 3)
    with th.no_grad():
        _, state = memory(x[:1], memory.initial_state(2), th.zeros(1, 2))
        assert len(pickle.dumps(memory)) == size_before
        for copy in (copy_module.deepcopy(memory), pickle.loads(pickle.dumps(memory))):
            assert copy._append_buffers.newest is None
            assert th.equal(copy(x[1:2], state, th.zeros(1, 2))[0], memory(x[1:2], state, th.zeros(1, 2))[0])


def test_acting_in_inference_mode_then_without_it() -> None:
    """A state made under ``torch.inference_mode`` continues under ``no_grad`` (torch refuses in-place
    writes into inference tensors there: the step copies instead)."""
    memory = small_memory(mem_len=4)
    x = th.randn(3, 2, 3)
    with th.inference_mode():
        _, state = memory(x[:1], memory.initial_state(2), th.zeros(1, 2))
        _, state = memory(x[1:2], state, th.zeros(1, 2))
    with th.no_grad():
        y, _ = memory(x[2:], state, th.zeros(1, 2))
        y_chunk, _ = memory(x, memory.initial_state(2), th.zeros(3, 2))
    assert float((y[0] - y_chunk[2]).abs().max()) < 1e-5


# --- the relative keys cached for acting ----------------------------------------------------------


def acting_outputs(memory: GTrXLMemory, x: th.Tensor, state: Any) -> tuple[th.Tensor, th.Tensor]:
    """One step from ``state`` as acting computes it (cached ``R``) and as training does (fresh ``R``).

    ``state`` must hold valid slots: over an empty memory a query reads only itself, whatever ``R``.
    """
    starts = th.zeros(1, x.shape[1])
    with th.no_grad():
        acting, _ = memory(x, state, starts)
    with th.enable_grad():
        fresh, _ = memory(x, state, starts, return_state=False)
    return acting, fresh.detach()


def test_constants_are_buffers_kept_out_of_saved_models() -> None:
    memory = small_memory(mem_len=4)
    assert "relative_encoding" in dict(memory.named_buffers())
    assert not any("relative_encoding" in key for key in memory.state_dict())
    # A state dict of a model saved before the buffer existed holds the same keys: it loads strictly.
    small_memory(mem_len=4).load_state_dict(memory.state_dict(), strict=True)
    assert memory.double().relative_encoding.dtype == th.float64


def test_load_state_dict_clears_the_cached_relative_keys() -> None:
    memory, other = small_memory(mem_len=4), small_memory(mem_len=4, gate_bias=1.0)
    with th.no_grad():
        for parameter in other.parameters():
            parameter.add_(0.1 * th.randn_like(parameter))
    x, state = th.randn(1, 2, 3), warm_state(memory, 2, th.Generator().manual_seed(11))
    acting_outputs(memory, x, state)  # fills the cache with the old weights' R
    memory.load_state_dict(other.state_dict())
    acting, fresh = acting_outputs(memory, x, state)
    assert float((acting - fresh).abs().max()) < 1e-6
    assert th.equal(acting, acting_outputs(other, x, state)[0])


def test_acting_after_an_optimizer_step_uses_the_new_weights() -> None:
    """MemoryPPO's update changes W_R in place; the next acting step must not reuse the old R."""
    env = make_vec_env(CueRecall, n_envs=2, seed=0, env_kwargs=dict(delay=4))
    model = tiny_model(env, 4, n_steps=16, batch_size=16, learning_rate=0.05)  # steps large enough to see
    memory = cast(GTrXLMemory, model.policy.memory_actor)
    generator = th.Generator().manual_seed(12)
    x = th.randn(1, 2, memory.input_dim, generator=generator)
    with th.no_grad():
        state = memory(th.randn(3, 2, memory.input_dim, generator=generator), memory.initial_state(2), th.zeros(3, 2))[1]
    before, _ = acting_outputs(memory, x, state)
    model.learn(32)  # a rollout (acting fills the cache), then optimizer steps
    acting, fresh = acting_outputs(memory, x, state)
    assert not th.allclose(acting, before)
    assert float((acting - fresh).abs().max()) < 1e-6


def test_set_parameters_makes_a_model_act_as_the_other() -> None:
    env = make_vec_env(CueRecall, n_envs=2, seed=0, env_kwargs=dict(delay=4))
    model, other = tiny_model(env, 4, n_steps=16, batch_size=16), tiny_model(env, 4, n_steps=16, batch_size=16, seed=1)
    other.learn(32)
    obs = cast(np.ndarray, env.reset())
    model.predict(obs, deterministic=True)  # fills the cache with the model's own weights
    model.set_parameters(other.get_parameters())
    state_model: Any = None
    state_other: Any = None
    for _ in range(3):
        actions_model, state_model = model.predict(obs, state=state_model, deterministic=True)
        actions_other, state_other = other.predict(obs, state=state_other, deterministic=True)
        np.testing.assert_array_equal(actions_model, actions_other)
        assert all(th.equal(a, b) for a, b in zip(state_leaves(state_model), state_leaves(state_other), strict=True))


# --- on a GPU, where there is one ------------------------------------------------------------------

needs_cuda = pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device")


@needs_cuda
def test_step_by_step_equals_chunked_on_cuda_without_host_syncs() -> None:
    memory = small_memory(mem_len=6).to("cuda")
    generator = th.Generator().manual_seed(10)
    x = th.randn(12, 4, 3, generator=generator).cuda()
    starts = random_episode_starts(12, 4, 0.15, generator).cuda()
    with th.no_grad():
        chunk, _ = memory(x, memory.initial_state(4, "cuda"), starts)
        state, outputs = memory.initial_state(4, "cuda"), []
        th.cuda.set_sync_debug_mode("error")  # acting must not wait for the device
        try:
            for t in range(12):
                y, state = memory(x[t : t + 1], state, starts[t : t + 1])
                outputs.append(y)
        finally:
            th.cuda.set_sync_debug_mode("default")
    assert float((th.cat(outputs) - chunk).abs().max()) < 1e-5


@needs_cuda
def test_replay_consistency_on_cuda() -> None:
    env = make_vec_env(CueRecall, n_envs=3, seed=0, env_kwargs=dict(delay=4))
    model = tiny_model(env, 3, device="cuda")
    assert max(replay_errors(model)) < 1e-5
