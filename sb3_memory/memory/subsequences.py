"""Re-lay a training chunk with resets inside it into sub-sequences, for one call of a fused RNN kernel.

Fused kernels (``nn.LSTM`` on CPU, cuDNN's LSTM and GRU on CUDA) run a whole sequence from one
initial state and cannot reset it mid-sequence. A chunk ``[T, B]`` whose episodes start anywhere is
cut at every episode start into sub-sequences, each beginning at a chunk start or an episode start;
they are padded at the end to the longest one and run as one batch ``[L, S]``. Padding sits after
the last real step of a sub-sequence, so it never changes a real output.
"""

from __future__ import annotations

import torch as th


class SubsequenceLayout:
    """Where every step of a chunk sits in the padded sub-sequence batch.

    :param episode_starts: ``[T, B]``, 1 where an episode starts.

    Attributes (all tensors on the device of ``episode_starts``):

    * ``chunk_of_sub`` ``[S]`` — the chunk (column ``b``) each sub-sequence belongs to;
    * ``reset_sub`` ``[S]`` — bool, True where the sub-sequence begins with an episode start (it then
      starts from the initial state, else from the chunk's state);
    * ``max_len`` — the padded length ``L``.
    """

    def __init__(self, episode_starts: th.Tensor) -> None:
        self.n_steps, self.batch = episode_starts.shape
        starts = episode_starts.bool().t()  # [B, T]: flat positions below are batch-major
        begins = starts.clone()
        begins[:, 0] = True
        flat_begins = begins.reshape(-1)
        self._sub_id = th.cumsum(flat_begins.long(), 0) - 1  # sub-sequence of every (b, t)
        begin_index = th.nonzero(flat_begins).squeeze(1)  # flat position where each sub-sequence begins
        self._offset = th.arange(flat_begins.numel(), device=episode_starts.device) - begin_index[self._sub_id]
        self.n_sub = int(begin_index.numel())
        self.max_len = int(self._offset.max().item()) + 1  # one host sync per chunk (CPU: free)
        self.chunk_of_sub = begin_index // self.n_steps
        self.reset_sub = starts.reshape(-1)[begin_index]

    def pad(self, x: th.Tensor) -> th.Tensor:
        """``[T, B, D]`` -> ``[L, S, D]``, zeros after each sub-sequence's end."""
        padded = x.new_zeros(self.max_len, self.n_sub, x.shape[-1])
        padded[self._offset, self._sub_id] = x.transpose(0, 1).reshape(-1, x.shape[-1])
        return padded

    def unpad(self, y: th.Tensor) -> th.Tensor:
        """``[L, S, H]`` -> ``[T, B, H]``, the real steps back in their places."""
        return y[self._offset, self._sub_id].reshape(self.batch, self.n_steps, -1).transpose(0, 1)
