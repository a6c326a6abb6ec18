"""The communication memories: step by step equals chunked (resets inside), slots, meta features, bad input."""

from __future__ import annotations

import pytest
import torch as th

from sb3_memory.cemrl import CentralLSTM, MetaLSTM
from sb3_memory.memory.base import index_state

K, D, T, B = 3, 5, 7, 4


def make(name: str) -> CentralLSTM | MetaLSTM:
    th.manual_seed(0)
    return MetaLSTM(K * D, K, hidden_size=6, meta_hidden_size=8) if name == "MetaLSTM" else CentralLSTM(K * D, K, hidden_size=6)


def episode_starts() -> th.Tensor:
    starts = th.zeros(T, B)
    starts[0] = 1
    starts[3, 1] = 1  # a reset inside the chunk
    starts[5, 2] = 1
    return starts


@pytest.mark.parametrize("name", ["MetaLSTM", "CentralLSTM"])
@pytest.mark.parametrize("grad", [False, True])
def test_step_by_step_equals_chunked_with_resets_inside(name: str, grad: bool) -> None:
    memory = make(name)
    x, starts = th.randn(T, B, K * D), episode_starts()
    with th.set_grad_enabled(grad):
        chunked, final = memory(x, memory.initial_state(B), starts)
        state, steps = memory.initial_state(B), []
        for t in range(T):
            y, state = memory(x[t : t + 1], state, starts[t : t + 1])
            steps.append(y)
    assert chunked.shape == (T, B, memory.output_dim) == (T, B, K * memory.slot_dim)
    th.testing.assert_close(th.cat(steps), chunked, atol=1e-5, rtol=0)
    th.testing.assert_close(memory.meta_features(state), memory.meta_features(final), atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", ["MetaLSTM", "CentralLSTM"])
def test_a_reset_forgets_what_came_before(name: str) -> None:
    memory = make(name)
    x, starts = th.randn(T, B, K * D), episode_starts()
    y, _ = memory(x, memory.initial_state(B), starts)
    fresh_starts = th.zeros(T - 3, 1)
    fresh_starts[0] = 1
    fresh, _ = memory(x[3:, 1:2], memory.initial_state(1), fresh_starts)
    th.testing.assert_close(y[3:, 1:2], fresh, atol=1e-5, rtol=0)


def test_meta_lstm_rollouts_share_weights_and_read_the_channel() -> None:
    memory = make("MetaLSTM")
    x = th.randn(1, 1, D).repeat(2, 2, K)  # every rollout sees the same input
    y, _ = memory(x, memory.initial_state(2), th.tensor([[1.0, 1.0], [0.0, 0.0]]))
    slots = y.reshape(2, 2, K, memory.slot_dim)
    th.testing.assert_close(slots[:, :, 0], slots[:, :, 1])  # shared weights: same input, same state
    changed = x.clone()
    changed[0, :, :D] += 1.0  # rollout 0 sees something else at step 0 ...
    y2, _ = memory(changed, memory.initial_state(2), th.tensor([[1.0, 1.0], [0.0, 0.0]]))
    other = y2.reshape(2, 2, K, memory.slot_dim)[1, :, 1, : memory.hidden_size]
    assert not th.allclose(other, slots[1, :, 1, : memory.hidden_size])  # ... rollout 1 hears it at step 1


def test_central_lstm_gives_every_rollout_the_meta_state() -> None:
    memory = make("CentralLSTM")
    y, state = memory(th.randn(T, B, K * D), memory.initial_state(B), episode_starts())
    slots = y.reshape(T, B, K, memory.slot_dim)
    for k in range(1, K):
        th.testing.assert_close(slots[:, :, k], slots[:, :, 0])
    th.testing.assert_close(index_state(state, slice(0, 2)).h[:, -1], slots[-1, :2, 0])


def test_bad_options_raise_value_errors() -> None:
    with pytest.raises(ValueError, match="equal per-rollout"):
        MetaLSTM(10, 3)
    with pytest.raises(ValueError, match="n_rollouts"):
        CentralLSTM(10, 0)
    with pytest.raises(ValueError, match="hidden_size"):
        MetaLSTM(9, 3, hidden_size=0)
    memory = make("MetaLSTM")
    with pytest.raises(ValueError, match="features of size"):
        memory(th.randn(2, 1, K * D + 1), memory.initial_state(1), th.ones(2, 1))
