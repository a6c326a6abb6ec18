"""Central-LSTM: one LSTM over the concatenated explore rollouts, with a factored output (thesis §5.2.1).

``f^(k)(s, a, r) = [s, a, r]`` (no per-rollout memory) and ``g = LSTM([x^(1), ..., x^(K)]; h^m)``:
the concurrent rollouts are one agent with a combinatorial input. Every rollout reads the same
meta state ``h^m_t``; the policy's per-rollout heads factor the joint action distribution.
"""

from __future__ import annotations

from typing import Any, cast

import torch as th

from sb3_memory.memory.base import State
from sb3_memory.memory.lstm import LSTMMemory, LSTMState


class CentralLSTM(LSTMMemory):
    """An :class:`~sb3_memory.memory.lstm.LSTMMemory` over ``K`` rollouts' features, output per rollout.

    State: the LSTM's ``(h, c)``, each ``[B, 1, hidden_size]`` (the meta state ``h^m``).

    :param input_dim: size ``D = K * d`` of the concatenated per-rollout features ``[T, B, K * d]``.
    :param n_rollouts: number of explore rollouts ``K``.
    :param hidden_size: units of the central LSTM.
    """

    def __init__(self, input_dim: int, n_rollouts: int, hidden_size: int = 128, **lstm_kwargs: Any) -> None:
        check_rollout_split(input_dim, n_rollouts)
        super().__init__(input_dim, hidden_size=hidden_size, **lstm_kwargs)
        self.n_rollouts = int(n_rollouts)
        #: per-rollout output size ``F``: output ``[T, B, K * F]``.
        self.slot_dim = self.output_dim
        self.output_dim = self.n_rollouts * self.slot_dim
        #: size of :meth:`meta_features`.
        self.meta_dim = 2 * hidden_size

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> State:
        """Zeros: ``(h, c)`` of shapes ``[B, L, H]`` (``output_dim`` here counts the ``K`` repeated slots)."""
        return LSTMState(
            th.zeros(batch_size, self.num_layers, self.slot_dim, device=device),
            th.zeros(batch_size, self.num_layers, self.hidden_size, device=device),
        )

    def forward(  # type: ignore[override]
        self, x: th.Tensor, state: State, episode_starts: th.Tensor, *, return_state: bool = True
    ) -> tuple[th.Tensor, State | None]:
        """``x``: ``[T, B, K * d]``; returns ``h^m`` repeated per rollout, ``[T, B, K * H]``."""
        y, new_state = super().forward(x, state, episode_starts, return_state=return_state)
        steps, batch, _ = y.shape
        return y.unsqueeze(2).expand(steps, batch, self.n_rollouts, self.slot_dim).reshape(steps, batch, -1), new_state

    def meta_features(self, state: State) -> th.Tensor:
        """``[h^m, c^m]`` of the last layer, ``[B, 2 * H]``: what the exploit sub-episode starts from."""
        h, c = cast(tuple[th.Tensor, th.Tensor], state)
        return th.cat([h[:, -1], c[:, -1]], dim=-1)


def check_rollout_split(input_dim: int, n_rollouts: int) -> None:
    """A ``ValueError`` unless ``input_dim`` is ``n_rollouts`` equal per-rollout parts."""
    if isinstance(n_rollouts, bool) or int(n_rollouts) != n_rollouts or n_rollouts < 1:
        raise ValueError(f"n_rollouts must be an integer >= 1, got {n_rollouts!r}")
    if input_dim % n_rollouts:
        raise ValueError(f"input_dim={input_dim} is not n_rollouts={n_rollouts} equal per-rollout feature vectors")
