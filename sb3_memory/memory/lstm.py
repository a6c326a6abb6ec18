"""LSTM memory: ``torch.nn.LSTM`` on the memory protocol, one fused call per training chunk."""

from __future__ import annotations

import itertools
from typing import Any, NamedTuple, cast

import torch as th
from torch import nn

from sb3_memory.memory.base import Memory, State
from sb3_memory.memory.subsequences import SubsequenceLayout

# Options of nn.LSTM that would break the protocol: the layout is ours, and a bidirectional LSTM
# would read the future of the chunk.
_REJECTED_LSTM_KWARGS = ("batch_first", "bidirectional", "input_size", "hidden_size", "num_layers")


class LSTMState(NamedTuple):
    """The state of an :class:`LSTMMemory`, batch first (sb3-contrib's is ``[num_layers, B, H]``).

    A type of its own, so that a state in sb3-contrib's layout (a plain tuple) is told apart even
    when ``num_layers`` equals the number of envs and the shapes agree.

    :param h: hidden state ``[B, num_layers, H_out]``.
    :param c: cell state ``[B, num_layers, H]``.
    """

    h: th.Tensor
    c: th.Tensor


class LSTMMemory(Memory):
    """A stacked LSTM as a memory.

    The state is an :class:`LSTMState` ``(h, c)``, each of shape ``[B, num_layers, hidden_size]`` (batch first, as the
    protocol requires; ``nn.LSTM`` itself wants ``[num_layers, B, hidden_size]``).

    Training chunks may contain episode starts at any step. Instead of stepping through time, the
    chunk is re-laid out into sub-sequences that each begin at a chunk start or an episode start
    (:class:`~sb3_memory.memory.subsequences.SubsequenceLayout`), padded to the longest one and run
    through ``nn.LSTM`` in one call, which keeps its fused kernel (packed sequences lose it on CPU:
    measured 3.5x slower). Grouping the sub-sequences by length into a few calls was measured
    slower still (2x at ``[64, 2]``, ``H = 256``): a call costs by its length, not its width.

    :param input_dim: size ``D`` of the features.
    :param hidden_size: number of units ``H`` per layer.
    :param num_layers: number of stacked LSTM layers.
    :param lstm_kwargs: further keyword arguments for ``nn.LSTM`` (``bias``, ``dropout``,
        ``proj_size``).
    """

    def __init__(self, input_dim: int, hidden_size: int = 256, num_layers: int = 1, **lstm_kwargs: Any) -> None:
        super().__init__(input_dim)
        rejected = sorted(set(lstm_kwargs) & set(_REJECTED_LSTM_KWARGS))
        if rejected:
            raise ValueError(
                f"lstm_kwargs {rejected} are not supported by LSTMMemory: the sequence layout is fixed by "
                "the memory protocol and a bidirectional LSTM would see the future. Remove them."
            )
        if hidden_size < 1 or num_layers < 1:
            raise ValueError(f"hidden_size and num_layers must be >= 1, got {hidden_size} and {num_layers}")
        self.lstm = nn.LSTM(self.input_dim, hidden_size, num_layers=num_layers, **lstm_kwargs)
        proj_size = int(lstm_kwargs.get("proj_size", 0))
        self.output_dim = proj_size or hidden_size
        self.hidden_size = hidden_size
        self.num_layers = num_layers

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> State:
        """Zeros: ``(h, c)`` of shapes ``[B, L, H_out]`` and ``[B, L, H]``."""
        return LSTMState(
            th.zeros(batch_size, self.num_layers, self.output_dim, device=device),
            th.zeros(batch_size, self.num_layers, self.hidden_size, device=device),
        )

    def forward(  # type: ignore[override]
        self,
        x: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        *,
        return_state: bool = True,
    ) -> tuple[th.Tensor, State | None]:
        """See :meth:`Memory.forward`. ``x``: ``[T, B, D]``; returns ``[T, B, H]``."""
        if x.shape[0] == 1 and self._cell_path_applies(x):
            return self._step(x, self.reset_state(state, episode_starts[0]))
        if x.shape[0] == 1 or not bool(episode_starts[1:].any()):
            # No reset after step 0 (always so when acting): reset once, one call over the chunk.
            return self._run(x, self.reset_state(state, episode_starts[0]))
        if not return_state:
            return self._forward_subsequences(x, state, episode_starts), None
        # The padded layout cannot give the exact final (h, c) of a sub-sequence shorter than the
        # padding; when the state is wanted (tests, whole-sequence evaluation), run the segments
        # between distinct reset times one after the other instead.
        return self._forward_segments(x, state, episode_starts)

    def _cell_path_applies(self, x: th.Tensor) -> bool:
        # torch.lstm_cell has no projection and no dropout; it is used without gradient only, so
        # that training always goes through the same fused kernel as the chunks.
        return not th.is_grad_enabled() and self.lstm.proj_size == 0 and not (self.training and self.lstm.dropout > 0)

    def _step(self, x: th.Tensor, state: State) -> tuple[th.Tensor, State]:
        """One acting step with ``torch.lstm_cell`` per layer: measured 2.7x faster than an
        ``nn.LSTM`` call for one step of 8 envs at ``H = 256`` (the fused kernel's setup dominates)."""
        h, c = cast(tuple[th.Tensor, th.Tensor], state)
        layer_input = x[0]
        new_h, new_c = [], []
        for layer in range(self.num_layers):
            weights = [getattr(self.lstm, f"weight_{kind}_l{layer}") for kind in ("ih", "hh")]
            biases = [getattr(self.lstm, f"bias_{kind}_l{layer}") for kind in ("ih", "hh")] if self.lstm.bias else [None, None]
            h_l, c_l = th.lstm_cell(layer_input, (h[:, layer], c[:, layer]), *weights, *biases)
            new_h.append(h_l)
            new_c.append(c_l)
            layer_input = h_l
        return layer_input.unsqueeze(0), LSTMState(th.stack(new_h, dim=1), th.stack(new_c, dim=1))

    def _run(self, x: th.Tensor, state: State) -> tuple[th.Tensor, State]:
        """One ``nn.LSTM`` call; converts the batch-first state to the LSTM's layout and back."""
        h, c = cast(tuple[th.Tensor, th.Tensor], state)
        y, (h_n, c_n) = self.lstm(x, (h.transpose(0, 1).contiguous(), c.transpose(0, 1).contiguous()))
        return y, LSTMState(h_n.transpose(0, 1), c_n.transpose(0, 1))

    def _forward_subsequences(self, x: th.Tensor, state: State, episode_starts: th.Tensor) -> th.Tensor:
        """Outputs of a chunk with resets inside it, in one padded ``nn.LSTM`` call.

        :param x: ``[T, B, D]``; :param episode_starts: ``[T, B]``.
        """
        layout = SubsequenceLayout(episode_starts)
        h, c = cast(tuple[th.Tensor, th.Tensor], state)
        start = self.reset_state(LSTMState(h[layout.chunk_of_sub], c[layout.chunk_of_sub]), layout.reset_sub)
        y_padded, _ = self._run(layout.pad(x), start)
        return layout.unpad(y_padded)

    def _forward_segments(self, x: th.Tensor, state: State, episode_starts: th.Tensor) -> tuple[th.Tensor, State]:
        """Outputs and exact final state, one call per segment between distinct reset times."""
        reset_times = th.nonzero(episode_starts[1:].any(dim=1)).squeeze(1) + 1
        bounds = [0, *reset_times.tolist(), x.shape[0]]
        outputs = []
        for begin, end in itertools.pairwise(bounds):
            y, state = self._run(x[begin:end], self.reset_state(state, episode_starts[begin]))
            outputs.append(y)
        return th.cat(outputs), state
