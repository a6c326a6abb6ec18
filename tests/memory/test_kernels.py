"""The fused kernels the recurrent memories pick by device, and the exactness tests on every device.

The CUDA cases run where a GPU is present and are skipped otherwise; there they check the cuDNN
paths (the GRU's ``kernel="auto"`` picks cuDNN on CUDA) with TF32 on and off.
"""

from __future__ import annotations

from typing import Any

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.memory import GRUMemory, LSTMMemory
from sb3_memory.memory.subsequences import SubsequenceLayout
from sb3_memory.testing import random_episode_starts, replay_errors, step_vs_chunk_error

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device"))]


@pytest.fixture(params=[False, True], ids=["tf32-off", "tf32-on"])
def tf32(request: pytest.FixtureRequest) -> Any:
    """TF32 matmuls and cuDNN convolutions/RNNs off or on (only CUDA is affected)."""
    saved = th.backends.cuda.matmul.allow_tf32, th.backends.cudnn.allow_tf32
    th.backends.cuda.matmul.allow_tf32 = th.backends.cudnn.allow_tf32 = request.param
    yield request.param
    th.backends.cuda.matmul.allow_tf32, th.backends.cudnn.allow_tf32 = saved


def test_the_layout_pads_sub_sequences_and_puts_every_step_back() -> None:
    starts = th.tensor([[1, 0], [0, 0], [1, 0], [0, 1], [0, 0]], dtype=th.float32)  # [T=5, B=2]
    layout = SubsequenceLayout(starts)
    # Chunk 0: steps 0-1 and 2-4; chunk 1: steps 0-2 and 3-4.
    assert layout.n_sub == 4 and layout.max_len == 3
    assert layout.chunk_of_sub.tolist() == [0, 0, 1, 1] and layout.reset_sub.tolist() == [True, True, False, True]
    x = th.arange(10.0).reshape(5, 2, 1)
    padded = layout.pad(x)
    assert padded[:, :, 0].t().tolist() == [[0.0, 2.0, 0.0], [4.0, 6.0, 8.0], [1.0, 3.0, 5.0], [7.0, 9.0, 0.0]]
    assert th.equal(layout.unpad(padded), x)


@pytest.mark.parametrize("layers", [1, 2])
def test_the_gru_on_torchs_kernel_equals_its_own_with_resets_inside(layers: int) -> None:
    generator = th.Generator().manual_seed(0)
    own = GRUMemory(5, 16, num_layers=layers, kernel="own")
    fused = GRUMemory(5, 16, num_layers=layers, kernel="torch")
    fused.load_state_dict(own.state_dict())
    x = th.randn(40, 3, 5, generator=generator)
    starts = random_episode_starts(40, 3, 0.15, generator)
    h0 = th.randn(3, layers, 16, generator=generator)
    y_own, h_own = own(x, h0, starts)
    y_fused, h_fused = fused(x, h0, starts)
    assert th.allclose(y_own, y_fused, atol=1e-6) and th.allclose(h_own, h_fused, atol=1e-6)  # type: ignore[arg-type]
    # Training calls (no final state: the padded sub-sequences) and their gradients.
    x_own, x_fused = x.clone().requires_grad_(), x.clone().requires_grad_()
    own(x_own, h0, starts, return_state=False)[0].pow(2).sum().backward()
    fused(x_fused, h0, starts, return_state=False)[0].pow(2).sum().backward()
    assert th.allclose(x_own.grad, x_fused.grad, atol=1e-5)  # type: ignore[arg-type]
    for a, b in zip(own.parameters(), fused.parameters(), strict=True):
        assert th.allclose(a.grad, b.grad, atol=1e-4), "parameter gradients"  # type: ignore[arg-type]


def test_a_bad_gru_kernel_is_refused() -> None:
    with pytest.raises(ValueError, match="kernel must be one of"):
        GRUMemory(4, 8, kernel="cudnn")


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("memory_class", [LSTMMemory, GRUMemory])
@pytest.mark.parametrize("kernel", ["auto", "torch"])
def test_step_by_step_equals_chunked_on_every_device(device: str, memory_class: type, kernel: str, tf32: bool) -> None:
    if memory_class is LSTMMemory and kernel == "torch":
        pytest.skip("the LSTM has one kernel")
    generator = th.Generator().manual_seed(1)
    options = {"kernel": kernel} if memory_class is GRUMemory else {}
    memory = memory_class(6, 32, num_layers=2, **options).to(device)
    x = th.randn(48, 4, 6, generator=generator).to(device)
    starts = random_episode_starts(48, 4, 0.1, generator).to(device)
    assert step_vs_chunk_error(memory, x, starts) < 1e-5


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize(
    ("policy", "policy_kwargs"),
    [("MlpLstmPolicy", {}), ("MlpGruPolicy", {}), ("MlpGruPolicy", {"lstm_kwargs": {"kernel": "torch"}})],
)
def test_replay_consistency_on_every_device(device: str, policy: str, policy_kwargs: dict[str, Any], tf32: bool) -> None:
    env = make_vec_env("CartPole-v1", n_envs=4, seed=0)
    model = MemoryPPO(
        policy,
        env,
        n_steps=64,
        batch_size=64,
        seq_len=32,
        device=device,
        seed=0,
        policy_kwargs=dict(lstm_hidden_size=32, **policy_kwargs),
    )
    assert max(replay_errors(model)) < 1e-5
