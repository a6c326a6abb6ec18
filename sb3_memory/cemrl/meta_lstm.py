"""Meta-LSTM: weight-shared Rollout-LSTMs that talk through a central Meta-LSTM (thesis §5.2.1).

Per step ``t`` and rollout ``k``::

    x_t^(k) = [s_t^(k), a^(k), r^(k), h^m_{t-1}]
    h_t^(k) = LSTM_rollout(x_t^(k); h_{t-1}^(k))             (weights shared by the K rollouts)
    h_t^m   = LSTM_meta([h_t^(1), ..., h_t^(K)]; h^m_{t-1})

The rollout ``k`` reads ``[h_t^(k), h_t^m]``. The Meta-LSTM's input at ``t`` needs every rollout's
state at ``t``, and each rollout's input needs the meta state at ``t - 1``: the recurrence is
stepped in Python (the explore sub-episodes are short; ``T`` is the env's horizon, not the meta
horizon).
"""

from __future__ import annotations

from typing import Any

import torch as th
from torch import nn

from sb3_memory.cemrl.central_lstm import check_rollout_split
from sb3_memory.memory.base import Memory, State, reset_where


class MetaLSTM(Memory):
    """Rollout-LSTMs with shared weights and a Meta-LSTM channel, on the memory protocol.

    State: a dict ``{"h", "c"}`` of ``[B, K, H_r]`` (the rollouts) and ``{"meta_h", "meta_c"}`` of
    ``[B, H_m]`` (the channel); zeros at an episode start.

    :param input_dim: size ``D = K * d`` of the concatenated per-rollout features ``[T, B, K * d]``.
    :param n_rollouts: number of explore rollouts ``K``.
    :param hidden_size: units ``H_r`` of a Rollout-LSTM.
    :param meta_hidden_size: units ``H_m`` of the Meta-LSTM.
    """

    def __init__(self, input_dim: int, n_rollouts: int, hidden_size: int = 64, meta_hidden_size: int = 128) -> None:
        check_rollout_split(input_dim, n_rollouts)
        super().__init__(input_dim)
        if hidden_size < 1 or meta_hidden_size < 1:
            raise ValueError(f"hidden_size and meta_hidden_size must be >= 1, got {hidden_size} and {meta_hidden_size}")
        self.n_rollouts = int(n_rollouts)
        self.rollout_input_dim = input_dim // self.n_rollouts
        self.hidden_size = int(hidden_size)
        self.meta_hidden_size = int(meta_hidden_size)
        self.rollout_cell = nn.LSTMCell(self.rollout_input_dim + self.meta_hidden_size, self.hidden_size)
        self.meta_cell = nn.LSTMCell(self.n_rollouts * self.hidden_size, self.meta_hidden_size)
        #: per-rollout output size ``F = H_r + H_m``: output ``[T, B, K * F]``.
        self.slot_dim = self.hidden_size + self.meta_hidden_size
        self.output_dim = self.n_rollouts * self.slot_dim
        #: size of :meth:`meta_features`.
        self.meta_dim = 2 * self.meta_hidden_size

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> State:
        """Zeros: rollouts ``[B, K, H_r]``, channel ``[B, H_m]``."""
        rollout = th.zeros(batch_size, self.n_rollouts, self.hidden_size, device=device)
        meta = th.zeros(batch_size, self.meta_hidden_size, device=device)
        return {"h": rollout, "c": rollout.clone(), "meta_h": meta, "meta_c": meta.clone()}

    def forward(  # type: ignore[override]
        self, x: th.Tensor, state: State, episode_starts: th.Tensor, *, return_state: bool = True
    ) -> tuple[th.Tensor, State | None]:
        """``x``: ``[T, B, K * d]``, ``episode_starts``: ``[T, B]``; returns ``[T, B, K * (H_r + H_m)]``."""
        steps, batch, _ = x.shape
        if x.shape[-1] != self.input_dim:
            raise ValueError(f"MetaLSTM expects features of size {self.input_dim}, got {x.shape[-1]}")
        initial = self.initial_state(batch, x.device)
        current: Any = state
        outputs = []
        for t in range(steps):
            current = reset_where(current, initial, episode_starts[t])
            h, c, meta_h, meta_c = current["h"], current["c"], current["meta_h"], current["meta_c"]
            rollout_x = x[t].reshape(batch, self.n_rollouts, self.rollout_input_dim)
            channel = meta_h.unsqueeze(1).expand(batch, self.n_rollouts, self.meta_hidden_size)
            h, c = self.rollout_cell(
                th.cat([rollout_x, channel], dim=-1).reshape(batch * self.n_rollouts, -1),
                (h.reshape(batch * self.n_rollouts, -1), c.reshape(batch * self.n_rollouts, -1)),
            )
            h = h.reshape(batch, self.n_rollouts, self.hidden_size)
            c = c.reshape(batch, self.n_rollouts, self.hidden_size)
            meta_h, meta_c = self.meta_cell(h.reshape(batch, -1), (meta_h, meta_c))
            slot = th.cat([h, meta_h.unsqueeze(1).expand(batch, self.n_rollouts, self.meta_hidden_size)], dim=-1)
            outputs.append(slot.reshape(batch, -1))
            current = {"h": h, "c": c, "meta_h": meta_h, "meta_c": meta_c}
        return th.stack(outputs), current

    def meta_features(self, state: State) -> th.Tensor:
        """``[h^m, c^m]``, ``[B, 2 * H_m]``: what the exploit sub-episode starts from."""
        assert isinstance(state, dict)
        return th.cat([state["meta_h"], state["meta_c"]], dim=-1)
