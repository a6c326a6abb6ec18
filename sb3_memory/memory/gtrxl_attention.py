"""Building blocks of the Gated Transformer-XL (thesis ch. 6): relative attention and gating layers.

* :func:`sinusoid_encoding` and :func:`relative_shift`: the relative position scheme of
  Transformer-XL (Dai et al. 2019), the ``Phi`` and the shift of equation RMHA in §6.1.1.
* :class:`RelativeMultiHeadAttention`: RMHA with separate query / key / value projections per head
  (one ``[d_model, 3 * n_heads * head_dim]`` matrix, not one shared across heads) and the softmax
  scaled by ``sqrt(head_dim)`` (CleanRL scales by ``sqrt(embed_dim)``, a known bug).
* The gating layers of §6.2.2 (:data:`GATES`): GRU, Input, Output, Highway, SigTanh, and the plain
  residual ``x + y`` of TrXL-I.
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from torch import nn
from torch.nn import functional as F


def sinusoid_encoding(distances: th.Tensor, dim: int) -> th.Tensor:
    """The sinusoid encoding ``Phi`` of relative distances.

    :param distances: ``[K]`` distances (any order; Transformer-XL uses ``K - 1, ..., 0``).
    :param dim: size of the encoding (even).
    :return: ``[K, dim]``: ``sin`` in the first half, ``cos`` in the second, as in Transformer-XL.
    """
    inv_freq = 1.0 / (10000 ** (th.arange(0.0, dim, 2.0, device=distances.device, dtype=distances.dtype) / dim))
    angles = th.outer(distances, inv_freq)
    return th.cat((angles.sin(), angles.cos()), dim=-1)


def relative_shift(x: th.Tensor, n_keys: int | None = None) -> th.Tensor:
    """Transformer-XL's relative shift: from scores per (query, distance) to scores per (query, key).

    With ``T`` queries that are the last ``T`` of ``K`` keys and column ``c`` of ``x`` holding
    distance ``D - 1 - c`` (``D <= K`` distances), the result holds at ``[..., i, j]`` the score of
    distance ``K - T + i - j`` (query ``i`` to key ``j``), i.e. ``x[..., i, D - 1 - (K - T + i - j)]``,
    for every ``j`` with ``0 <= K - T + i - j < D``. Distances of ``D`` or more read 0, and entries
    for ``j > K - T + i`` (future keys) are garbage: mask both.

    :param x: ``[..., T, D]``.
    :param n_keys: ``K >= max(T, D)``; ``D`` by default.
    :return: ``[..., T, K]``.
    """
    *batch, n_queries, n_distances = x.shape
    n_keys = n_distances if n_keys is None else n_keys
    # Pad zero columns in front (the distances K - 1 .. D, plus one), read the [T, K + 1] rows as
    # [K + 1, T], drop the first row: the pad-and-reshape trick shifts row i left by T - 1 - i
    # without a gather.
    padded = F.pad(x, (n_keys + 1 - n_distances, 0)).view(*batch, n_keys + 1, n_queries)
    return padded[..., 1:, :].reshape(*batch, n_queries, n_keys)


class RelativeMultiHeadAttention(nn.Module):
    """Relative multi-head attention of Transformer-XL (RMHA, thesis §6.1.1).

    ``alpha = (q + u) . k + (q + v) . R`` with ``R = W_R Phi``, scaled by ``1 / sqrt(head_dim)``,
    masked, softmax over the keys, then an output projection to ``d_model``. ``u`` and ``v`` are
    ``uv[0]`` and ``uv[1]``.

    The hot path calls ``F.linear`` on the weights of its ``nn.Linear`` modules (and callers call
    :meth:`forward` directly): at acting sizes ``nn.Module.__call__`` costs as much as a small op.

    Keys and values are kept together, head-major: ``kv`` of shape ``[B, H, K, 2 * d]`` holds a
    head's key in its first ``d`` and its value in its last ``d`` channels, so that a memory is
    one tensor per layer and the attention matmuls read it without a copy.

    :param d_model: size of the embeddings.
    :param n_heads: number of heads ``H``.
    :param head_dim: size ``d`` of each head's query, key and value.
    """

    def __init__(self, d_model: int, n_heads: int, head_dim: int) -> None:
        super().__init__()
        self.d_model, self.n_heads, self.head_dim = d_model, n_heads, head_dim
        inner = n_heads * head_dim
        # Per head its own W_Q, W_K, W_V (blocks of one matrix, computed in one matmul): the first
        # H * d outputs are the queries, then per head its key and value.
        self.qkv = nn.Linear(d_model, 3 * inner, bias=False)
        self.r_net = nn.Linear(d_model, inner, bias=False)
        self.out = nn.Linear(inner, d_model, bias=False)
        # The content bias u and the position bias v of Transformer-XL, stacked: q + [u, v] is one op.
        self.uv = nn.Parameter(th.zeros(2, n_heads, head_dim))
        self.scale = 1.0 / math.sqrt(head_dim)
        # R of the current weights for calls without gradient; see relative_keys and clear_cache.
        self._relative_keys_cache: th.Tensor | None = None

    def __getstate__(self) -> dict[str, Any]:
        # A cache is no part of the module: a pickled or deep-copied one computes R afresh.
        return {**super().__getstate__(), "_relative_keys_cache": None}

    def clear_cache(self) -> None:
        """Forget the cached ``R``: call it whenever the weights change in place.

        :class:`~sb3_memory.memory.gtrxl.GTrXLMemory` calls it from
        :meth:`~sb3_memory.memory.base.Memory.on_parameters_changed`: after every optimizer step of
        MemoryPPO and after every ``load_state_dict``.
        """
        self._relative_keys_cache = None

    def relative_keys(self, phi: th.Tensor) -> th.Tensor:
        """``R = W_R Phi`` per head, ``[H, d, D]`` (transposed for the matmul), from ``phi`` ``[D, d_model]``.

        Without gradient (acting, replay) ``R`` is computed once and reused until
        :meth:`clear_cache`: ``phi`` is a constant of the owning memory, so ``R`` depends on ``W_R``
        only. With gradient it is computed afresh (training needs its graph).
        """
        if th.is_grad_enabled():
            return self._relative_keys(phi)
        cached = self._relative_keys_cache
        if cached is None or cached.device != phi.device or cached.dtype != phi.dtype or cached.shape[-1] != phi.shape[0]:
            cached = self._relative_keys_cache = self._relative_keys(phi)
        return cached

    def _relative_keys(self, phi: th.Tensor) -> th.Tensor:
        return F.linear(phi, self.r_net.weight).view(phi.shape[0], self.n_heads, self.head_dim).permute(1, 2, 0)

    def project(self, e: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Queries ``[B, T, H, d]`` and head-major keys / values ``[B, H, T, 2 * d]`` of ``e`` ``[B, T, d_model]``."""
        batch, n_steps, _ = e.shape
        inner = self.n_heads * self.head_dim
        qkv = F.linear(e, self.qkv.weight)
        # split, not two slices: its backward is one cat instead of a zero-filled buffer per slice.
        q, kv = qkv.split([inner, 2 * inner], dim=-1)
        q = q.reshape(batch, n_steps, self.n_heads, self.head_dim)
        kv = kv.reshape(batch, n_steps, self.n_heads, 2 * self.head_dim).transpose(1, 2)
        return q, kv

    def forward(self, q: th.Tensor, kv: th.Tensor, r: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """Attend ``T`` queries over ``K`` keys.

        :param q: queries ``[B, T, H, d]`` (of the last ``T`` of the ``K`` positions).
        :param kv: keys and values ``[B, H, K, 2 * d]``.
        :param r: relative keys ``[H, d, D]`` of distances ``D - 1, ..., 0`` (``D <= K``; a query's
            keys at distance ``D`` or more must be masked).
        :param mask: ``[B, 1, T, K]`` additive mask: 0 where a query may read a key, ``-inf`` where not
            (never ``-inf`` for all keys of a query).
        :return: ``[B, T, d_model]``.
        """
        batch, n_queries, heads, dim = q.shape
        n_keys = kv.shape[2]
        keys, values = kv.split(dim, dim=-1)
        # (q + u) / sqrt(d) and (q + v) / sqrt(d) in one op: scaling the T x d queries rather than
        # the T x K scores saves a pass over the scores, forward and backward.
        qu, qv = th.add(self.uv.view(2, 1, 1, heads, dim) * self.scale, q, alpha=self.scale).unbind(0)
        # The position term per head as one [B * T, d] x [d, D] matmul: a batched matmul against R
        # broadcast over B would first copy R for every sequence.
        qv = qv.permute(2, 0, 1, 3).reshape(heads, batch * n_queries, dim)
        position = (qv @ r).view(heads, batch, n_queries, -1).transpose(0, 1)  # [B, H, T, D] per distance
        if n_queries > 1 or position.shape[-1] != n_keys:  # for one query over D = K distances it is the identity
            position = relative_shift(position, n_keys)
        # The mask is additive (log(1) = 0, log(0) = -inf: masked keys get a weight of exactly 0); the
        # content term is added by the matmul itself.
        scores = th.baddbmm(
            (position + mask).reshape(batch * heads, n_queries, n_keys),
            qu.transpose(1, 2).reshape(batch * heads, n_queries, dim),
            keys.transpose(2, 3).reshape(batch * heads, dim, n_keys),
        )
        weights = th.softmax(scores.view(batch, heads, n_queries, n_keys), dim=-1)
        y = (weights @ values).transpose(1, 2).reshape(batch, n_queries, heads * dim)
        return F.linear(y, self.out.weight)


class ResidualGate(nn.Module):
    """``g(x, y) = x + y``: the ungated residual of TrXL-I (and TrXL)."""

    def __init__(self, dim: int, bias: float = 0.0) -> None:
        super().__init__()

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        return x + y


class InputGate(nn.Module):
    """``g(x, y) = sigmoid(W_g x) * x + y`` (thesis §6.2.2, "Input"; ``bias`` unused)."""

    def __init__(self, dim: int, bias: float = 2.0) -> None:
        super().__init__()
        self.w_g = nn.Linear(dim, dim, bias=False)

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        return th.sigmoid(self.w_g(x)) * x + y


class OutputGate(nn.Module):
    """``g(x, y) = x + sigmoid(W_g x - b_g) * y`` (thesis §6.2.2, "Output")."""

    def __init__(self, dim: int, bias: float = 2.0) -> None:
        super().__init__()
        self.w_g = nn.Linear(dim, dim, bias=False)
        self.b_g = nn.Parameter(th.full((dim,), float(bias)))

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        return x + th.sigmoid(self.w_g(x) - self.b_g) * y


class HighwayGate(nn.Module):
    """``g(x, y) = s * x + (1 - s) * y`` with ``s = sigmoid(W_g x + b_g)`` (thesis §6.2.2, "Highway")."""

    def __init__(self, dim: int, bias: float = 2.0) -> None:
        super().__init__()
        self.w_g = nn.Linear(dim, dim, bias=False)
        self.b_g = nn.Parameter(th.full((dim,), float(bias)))

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        return th.lerp(y, x, th.sigmoid(self.w_g(x) + self.b_g))


class SigTanhGate(nn.Module):
    """``g(x, y) = x + sigmoid(W_g y - b_g) * tanh(U_g y)`` (thesis §6.2.2, "SigTanh")."""

    def __init__(self, dim: int, bias: float = 2.0) -> None:
        super().__init__()
        self.w_u = nn.Linear(dim, 2 * dim, bias=False)  # [W_g; U_g], both read y
        self.b_g = nn.Parameter(th.full((dim,), float(bias)))

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        gate, candidate = self.w_u(y).chunk(2, dim=-1)
        return x + th.sigmoid(gate - self.b_g) * th.tanh(candidate)


class GRUGate(nn.Module):
    """GRU-type gating in depth (thesis §6.2.2), the GTrXL default.

    ``r = sigmoid(W_r y + U_r x)``, ``z = sigmoid(W_z y + U_z x - b_g)``,
    ``h = tanh(W_g y + U_g (r * x))``, ``g(x, y) = (1 - z) * x + z * h``. With ``b_g > 0`` the gate
    starts close to the identity ``g(x, y) = x`` (gated identity initialisation).

    ``-b_g`` is stored as the ``z`` part of the bias of ``w`` (the ``r`` and ``h`` parts start at 0
    and are learned too, as in a GRU), so that each projection is one fused ``addmm``: the gate is
    7 tensor ops, which sets its cost at acting sizes.
    """

    def __init__(self, dim: int, bias: float = 2.0) -> None:
        super().__init__()
        self.w = nn.Linear(dim, 3 * dim)  # [W_r; W_z; W_g], read y
        self.u_rz = nn.Linear(dim, 2 * dim, bias=False)  # [U_r; U_z], read x
        self.u_g = nn.Linear(dim, dim, bias=False)
        with th.no_grad():
            self.w.bias.zero_()
            self.w.bias[dim : 2 * dim] = -float(bias)

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        shape = x.shape
        dim = shape[-1]
        x2, y2 = x.reshape(-1, dim), y.reshape(-1, dim)
        wy_rz, wy_g = th.addmm(self.w.bias, y2, self.w.weight.t()).split([2 * dim, dim], dim=1)
        r, z = th.addmm(wy_rz, x2, self.u_rz.weight.t()).sigmoid_().split(dim, dim=1)
        h = th.addmm(wy_g, r * x2, self.u_g.weight.t()).tanh_()
        return th.lerp(x2, h, z).view(shape)


#: The gating layers by their option name (``GTrXLMemory(gating=...)``).
GATES: dict[str, type[nn.Module]] = {
    "gru": GRUGate,
    "input": InputGate,
    "output": OutputGate,
    "highway": HighwayGate,
    "sigtanh": SigTanhGate,
}
