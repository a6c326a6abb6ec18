"""Rollout buffers that hand out whole chunks of ``seq_len`` steps with their start states.

The storage, ``add`` and GAE are SB3's (``RolloutBuffer`` / ``DictRolloutBuffer``); this module adds
the memory states, kept only at chunk starts (every ``seq_len``-th step, one state per env), and a
``get`` that yields minibatches of whole chunks laid out time-major for one batched memory call.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer

from sb3_memory.memory.base import State, cat_states, detach_state, index_state, map_state


class MemoryRolloutSamples(NamedTuple):
    """A minibatch of ``B`` chunks of ``T`` steps; every per-step field is time-major ``[T * B, ...]``.

    :param observations: observations (a dict of tensors for Dict spaces).
    :param actions: actions taken.
    :param old_values: values recorded while acting.
    :param old_log_prob: log-probabilities recorded while acting.
    :param advantages: GAE advantages.
    :param returns: lambda-returns.
    :param memory_states: the policy's ``MemoryStates`` at the chunk starts, batch size ``B``.
    :param episode_starts: 1 where an episode starts.
    :param mask: 1 for real steps, 0 for the padding of a chunk cut short by ``n_steps``.
    """

    observations: Any  # th.Tensor, or TensorDict for Dict spaces
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    memory_states: Any
    episode_starts: th.Tensor
    mask: th.Tensor


class _ChunkedRollouts:
    """Mixin over an SB3 rollout buffer: chunk-start states and chunked minibatches."""

    # Provided by the SB3 buffer this is mixed into.
    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    device: th.device
    observations: Any
    actions: np.ndarray
    values: np.ndarray
    log_probs: np.ndarray
    advantages: np.ndarray
    returns: np.ndarray
    episode_starts: np.ndarray

    def __init__(self, *args: Any, seq_len: int, **kwargs: Any) -> None:
        self.seq_len = int(seq_len)
        self.chunk_start_states: list[State] = []
        self._chunks: dict[str, Any] | None = None
        super().__init__(*args, **kwargs)

    @property
    def n_chunks(self) -> int:
        """Chunks per rollout: ``ceil(n_steps / seq_len)`` per env, times ``n_envs``."""
        return -(-self.buffer_size // self.seq_len) * self.n_envs

    def reset(self) -> None:
        super().reset()  # type: ignore[misc]
        self.chunk_start_states = []
        self._chunks = None

    def add(self, *args: Any, memory_states: State, **kwargs: Any) -> None:  # type: ignore[override]
        """SB3's ``add``, plus ``memory_states``: the states *before* this step, kept at chunk starts."""
        if self.pos % self.seq_len == 0:
            self.chunk_start_states.append(detach_state(memory_states))
        super().add(*args, **kwargs)  # type: ignore[misc]

    def _to_chunks(self, array: np.ndarray) -> th.Tensor:
        """``[n_steps, n_envs, ...]`` -> ``[seq_len, n_chunks, ...]``, chunk ``k * n_envs + e``.

        The last chunk of each env is zero-padded when ``seq_len`` does not divide ``n_steps``.
        """
        n_time_chunks = self.n_chunks // self.n_envs
        padding = n_time_chunks * self.seq_len - self.buffer_size
        if padding:
            array = np.concatenate([array, np.zeros((padding, *array.shape[1:]), dtype=array.dtype)])
        chunks = array.reshape(n_time_chunks, self.seq_len, self.n_envs, *array.shape[2:]).swapaxes(0, 1)
        return th.as_tensor(chunks.reshape(self.seq_len, self.n_chunks, *array.shape[2:]).copy(), device=self.device)

    def _prepare_chunks(self) -> dict[str, Any]:
        mask = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)
        return {
            "observations": map_state(self._to_chunks, self.observations),
            # Float actions, as SB3's buffers hand out (the distributions need float targets).
            "actions": self._to_chunks(self.actions.astype(np.float32, copy=False)),
            "old_values": self._to_chunks(self.values),
            "old_log_prob": self._to_chunks(self.log_probs),
            "advantages": self._to_chunks(self.advantages),
            "returns": self._to_chunks(self.returns),
            "episode_starts": self._to_chunks(self.episode_starts),
            "mask": self._to_chunks(mask),
            "memory_states": cat_states(self.chunk_start_states),
        }

    def get(self, batch_size: int | None = None) -> Generator[MemoryRolloutSamples, None, None]:  # type: ignore[override]
        """Minibatches of whole chunks in random order.

        :param batch_size: transitions per minibatch; rounded down to whole chunks (at least one).
            None gives the whole rollout as one minibatch.
        """
        assert self.full, "get() needs a full rollout"
        if self._chunks is None:
            self._chunks = self._prepare_chunks()
        chunks_per_batch = self.n_chunks if batch_size is None else max(1, batch_size // self.seq_len)
        order = th.as_tensor(np.random.permutation(self.n_chunks), device=self.device)
        for start in range(0, self.n_chunks, chunks_per_batch):
            yield self._get_chunk_samples(order[start : start + chunks_per_batch])

    def _get_chunk_samples(self, chunk_index: th.Tensor) -> MemoryRolloutSamples:
        assert self._chunks is not None
        chunks = self._chunks

        def take(tensor: th.Tensor) -> th.Tensor:
            return tensor[:, chunk_index].reshape(-1, *tensor.shape[2:])

        return MemoryRolloutSamples(
            observations=map_state(take, chunks["observations"]),
            actions=take(chunks["actions"]),
            old_values=take(chunks["old_values"]),
            old_log_prob=take(chunks["old_log_prob"]),
            advantages=take(chunks["advantages"]),
            returns=take(chunks["returns"]),
            memory_states=index_state(chunks["memory_states"], chunk_index),
            episode_starts=take(chunks["episode_starts"]),
            mask=take(chunks["mask"]),
        )


class MemoryRolloutBuffer(_ChunkedRollouts, RolloutBuffer):  # type: ignore[misc]
    """SB3 ``RolloutBuffer`` with memory states at chunk starts and chunked minibatches.

    :param buffer_size: steps per env per rollout (``n_steps``).
    :param observation_space: observation space.
    :param action_space: action space.
    :param device: torch device of the samples.
    :param gae_lambda: GAE lambda.
    :param gamma: discount factor.
    :param n_envs: number of envs.
    :param seq_len: chunk length for truncated BPTT.
    """


class MemoryDictRolloutBuffer(_ChunkedRollouts, DictRolloutBuffer):  # type: ignore[misc]
    """SB3 ``DictRolloutBuffer`` with memory states at chunk starts and chunked minibatches.

    Takes the parameters of :class:`MemoryRolloutBuffer`.
    """
