"""Gated Transformer-XL memory (GTrXL, thesis ch. 6) on the memory protocol.

``x [T, B, D] -> Linear(D, d_model) -> n_layers x GTrXL block -> y [T, B, d_model]``

Each block (thesis §6.2, identity-map reordering + gating)::

    Y = g_MHA(E, ReLU(RMHA(LN([SG(M), E]))))
    E' = g_MLP(Y, ReLU(MLP(LN(Y))))

with the relative multi-head attention of Transformer-XL (:mod:`sb3_memory.memory.gtrxl_attention`).
``variant="trxl-i"`` replaces both gates by ``x + y``; ``variant="trxl"`` is the canonical post-LN
block ``Y = LN(E + RMHA([SG(M), E]))``, ``E' = LN(Y + MLP(Y))``.

Exactness: a sliding window, the same for acting and training
----------------------------------------------------------------
Transformer-XL lets every query of a segment read the whole memory of the previous segment. Acting
feeds segments of one step, training feeds chunks of ``seq_len`` steps, so that scheme would give
different numbers in the two (the replay-consistency break of CleanRL's and RLlib's GTrXLs). Here
**every query reads exactly the keys of its own step and of the ``mem_len`` steps before it, of
the same episode**: positions before the chunk come from the state, positions inside from the
chunk; keys older than the most recent episode start at or before the query are masked, and so are
memory slots not yet filled (a validity mask, never zeros attended as keys). The relative distances
are ``0..mem_len`` in both paths. By induction over the layers, a chunk recomputes exactly what
acting computed, whatever the chunk length (longer or shorter than ``mem_len``).

State and caching
-----------------
The state is a dict of plain tensors, batch first:

* ``"kv"``: a tuple of one tensor per layer, ``[B, n_heads, mem_len, 2 * head_dim]``: per head the
  attention key (first ``head_dim`` channels) and value (last ``head_dim``) of each of the last
  ``mem_len`` layer inputs, oldest slot first. For GTrXL and TrXL-I these are ``W_K LN(M)`` and
  ``W_V LN(M)`` of the memory ``M`` of layer inputs, for TrXL ``W_K M`` and ``W_V M``. One tensor per
  layer (not one ``[B, n_layers, ...]``): while acting each is a view of a buffer that the next
  step extends in place (:class:`_AppendBuffers`), so a step copies no memory;
* ``"valid"``: ``[B, mem_len]``, 1.0 where a slot holds a step of the current episode, else 0.0
  (the same for every layer; a float, as it enters the additive attention mask as ``log(valid)``).

Acting therefore costs one block pass over ``mem_len + 1`` positions per layer: the new step is
normalised and projected, the memory is not (it is never re-normalised or re-projected). The
memory slots enter training as these cached keys and values, constants like an LSTM's chunk-start
state, not recomputed from the layer inputs with the current weights: after an update, the first
``mem_len`` steps of the next rollout were acted with keys from the old weights, and recomputing
them would make training see another policy than the one that acted (a break of replay
consistency that tests on the first rollout do not show). So the layer inputs ``M`` themselves are
not part of the state: they would only serve that recomputation, for a third more storage.

Without gradient, ``R = W_R Phi`` is computed once per layer and reused until the weights change:
MemoryPPO calls :meth:`~sb3_memory.memory.base.Memory.on_parameters_changed` after every optimizer
step, and ``load_state_dict`` calls it through a hook (after changing weights in place by other
means, call it yourself). ``Phi`` covers the distances ``mem_len, ..., 0`` only, the ones a query
reads, so acting and training use the same ``R``.

Cost (one CPU thread; ``benchmarks/gtrxl_latency.py`` and ``gtrxl_training.py``, see
``benchmarks/results/gtrxl.md``): with the defaults, an acting step of a MemoryPPO policy with actor
and critic GTrXLs costs about 4-5x that of an LSTM-128 policy at 8 envs, and training runs at about
a fifth of MemoryPPO-LSTM's fps. Acting is bound by the count of small tensor ops (about 37 per
block, 7 per GRU gate). Training is bound by the matmuls, about 11 times the LSTM's FLOPs: per
block, forward and backward over a ``[T=64, B=2]`` chunk take about 4.5 ms, of which the two GRU
gates 2 ms (four fifths of that their nine matmuls, over half of the block's FLOPs), the attention
1.8 ms (its small batched matmuls run at a quarter of the speed of the dense ones, which reach about
100 GFLOP/s) and the MLP 0.7 ms. A hand-written backward of the GRU gate (as fast as autograd's),
fused attention (``scaled_dot_product_attention`` with the position term as a mask: slower) and
``torch.compile`` (two minutes to compile, 7% faster after) were measured and do not pay on CPU.

Storage: ``2 * n_layers * mem_len * n_heads * head_dim + mem_len`` floats per env and memory; with
the defaults 32,832 floats = 131 kB. MemoryPPO keeps states only at chunk starts, so a rollout
stores ``131 kB / seq_len`` per env step and memory (2.1 kB at ``seq_len=64``; twice that with the
critic's own memory).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, cast

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_memory.memory.base import Memory, State
from sb3_memory.memory.gtrxl_attention import GATES, RelativeMultiHeadAttention, ResidualGate, sinusoid_encoding

VARIANTS = ("gtrxl", "trxl-i", "trxl")


class GTrXLBlock(nn.Module):
    """One Transformer-XL block: relative attention and a position-wise MLP, gated or residual.

    :param d_model: size of the embeddings.
    :param n_heads: attention heads.
    :param head_dim: size of each head.
    :param mlp_dim: hidden units of the position-wise MLP.
    :param variant: ``"gtrxl"``, ``"trxl-i"`` or ``"trxl"`` (see :mod:`sb3_memory.memory.gtrxl`).
    :param gating: gating layer of ``"gtrxl"``, a key of :data:`~sb3_memory.memory.gtrxl_attention.GATES`.
    :param gate_bias: the gated identity initialisation ``b_g``.
    """

    attention: RelativeMultiHeadAttention

    def __init__(
        self, d_model: int, n_heads: int, head_dim: int, mlp_dim: int, variant: str, gating: str, gate_bias: float
    ) -> None:
        super().__init__()
        self.prenorm = variant != "trxl"
        self.norm_1 = nn.LayerNorm(d_model)
        self.norm_2 = nn.LayerNorm(d_model)
        self.attention = RelativeMultiHeadAttention(d_model, n_heads, head_dim)
        self.mlp_in = nn.Linear(d_model, mlp_dim)
        self.mlp_out = nn.Linear(mlp_dim, d_model)
        gate_class = GATES[gating] if variant == "gtrxl" else ResidualGate
        self.gate_attention = gate_class(d_model, gate_bias)
        self.gate_mlp = gate_class(d_model, gate_bias)

    @staticmethod
    def _norm(norm: nn.LayerNorm, x: th.Tensor) -> th.Tensor:
        return F.layer_norm(x, norm.normalized_shape, norm.weight, norm.bias, norm.eps)

    def _mlp(self, x: th.Tensor) -> th.Tensor:
        """The position-wise MLP ``Linear -> ReLU -> Linear`` (no activation on its output)."""
        return F.linear(F.linear(x, self.mlp_in.weight, self.mlp_in.bias).relu_(), self.mlp_out.weight, self.mlp_out.bias)

    def forward(
        self,
        e: th.Tensor,
        memory: th.Tensor,
        r: th.Tensor,
        mask: th.Tensor,
        extend: Callable[[th.Tensor], th.Tensor] | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """One block over ``T`` new steps.

        :param e: layer inputs of the new steps ``[B, T, d_model]``.
        :param memory: keys and values of the memory slots ``[B, H, mem_len, 2 * d]`` (constants).
        :param r: relative keys of the distances ``mem_len, ..., 0``: ``[H, d, mem_len + 1]``.
        :param mask: ``[B, 1, T, mem_len + T]``, additive: 0 where a query reads a key, ``-inf`` where not.
        :param extend: ``extend(new)`` returns ``[memory, new]`` along the positions; by default a
            ``cat`` (acting passes :meth:`_Window.extend` of the layer, which avoids the copy).
        :return: the block's outputs ``[B, T, d_model]`` and the keys and values of all
            ``mem_len + T`` positions ``[B, H, mem_len + T, 2 * d]``.
        """
        # Functional calls on the modules' weights and direct forward() calls: at acting sizes
        # nn.Module.__call__ costs as much as a small tensor op, and a step makes dozens.
        q, kv = self.attention.project(self._norm(self.norm_1, e) if self.prenorm else e)
        kv = th.cat((memory, kv), dim=2) if extend is None else extend(kv)
        attended = self.attention.forward(q, kv, r, mask)
        if self.prenorm:
            # relu_ in place: the outputs of the linear layers are not needed by their backward.
            y = self.gate_attention.forward(e, attended.relu_())
            out = self.gate_mlp.forward(y, self._mlp(self._norm(self.norm_2, y)).relu_())
        else:
            y = self._norm(self.norm_1, e + attended)
            out = self._norm(self.norm_2, y + self._mlp(y))
        return out, kv


class _Window:
    """The buffers of one run of acting calls, and the window of its newest state.

    :param buffers: one buffer per layer ``[B, H, mem_len + SLACK, 2 d]``.
    :param start: the window is ``[start, start + mem_len)`` of every buffer.
    :param mem_len: the memory's length.
    """

    def __init__(self, buffers: tuple[th.Tensor, ...], start: int, mem_len: int) -> None:
        self.buffers, self.start, self.mem_len = buffers, start, mem_len
        #: The state's ``kv``: the very tensors handed out, so that a later call can tell them by ``is``.
        self.views = tuple(buffer[:, :, start : start + mem_len] for buffer in buffers)

    def continues(self, memory: tuple[th.Tensor, ...]) -> bool:
        """Whether ``memory`` is this window's own state, with a free slot after it in every buffer."""
        if len(memory) != len(self.views) or any(kv is not view for kv, view in zip(memory, self.views, strict=True)):
            return False
        if self.buffers[0].is_inference() and not th.is_inference_mode_enabled():
            return False  # torch refuses in-place writes into inference tensors outside inference mode
        return self.start + self.mem_len < self.buffers[0].shape[2]

    def extend(self, layer: int, new: th.Tensor) -> th.Tensor:
        """Write one step's keys and values ``new`` ``[B, H, 1, 2 d]`` after the window of ``layer``.

        :return: the window and the new step, ``[B, H, mem_len + 1, 2 d]`` (a view of the buffer).
        """
        end = self.start + self.mem_len
        buffer = self.buffers[layer]
        buffer[:, :, end : end + 1] = new
        return buffer[:, :, self.start : end + 1]


class _AppendBuffers:
    """Acting without copying the memory: keys and values live in buffers with room to grow.

    While acting, a state's ``kv`` are views ``buffer[:, :, o : o + mem_len]`` of one buffer per layer
    ``[B, H, mem_len + SLACK, 2 d]``, which holds the steps of a run of acting calls, each written
    once, in order. The memory remembers the newest window it handed out (:class:`_Window`). When an
    acting call is given exactly that state (the same tensor objects, checked with ``is``), the step
    writes its keys and values in place at slot ``o + mem_len``, which no state can see yet, attends
    over ``[o, o + mem_len + 1)`` and returns the window ``[o + 1, o + mem_len + 1)``: no copy of the
    memory. Any other state (an older one, the newest one a second time, a clone, one rebuilt from
    numpy or taken from the rollout buffer) is first copied into new buffers, which become the
    newest; so does a window whose buffers are full (one copy every ``SLACK`` steps).

    No slot that a state can see is ever written again, so states stay immutable whoever keeps
    them, and nothing is stored on the tensors: the state is plain views, the bookkeeping is here.
    """

    SLACK = 64

    def __init__(self, mem_len: int) -> None:
        self.mem_len = mem_len
        self.newest: _Window | None = None

    def __getstate__(self) -> dict[str, Any]:
        # A pickled or deep-copied memory starts without a window: no state of the copy is its view.
        return {"mem_len": self.mem_len, "newest": None}

    def open(self, memory: tuple[th.Tensor, ...]) -> _Window:
        """The window to extend by one step from the state ``memory`` (one ``[B, H, mem_len, 2 d]`` per layer)."""
        newest = self.newest
        if newest is not None and newest.continues(memory):
            return newest
        batch, heads, _, width = memory[0].shape
        buffers = tuple(kv.new_empty(batch, heads, self.mem_len + self.SLACK, width) for kv in memory)
        for buffer, kv in zip(buffers, memory, strict=True):
            buffer[:, :, : self.mem_len] = kv
        return _Window(buffers, 0, self.mem_len)

    def close(self, window: _Window) -> tuple[th.Tensor, ...]:
        """The state's ``kv`` after the step written by ``window.extend``; it becomes the newest window."""
        self.newest = _Window(window.buffers, window.start + 1, self.mem_len)
        return self.newest.views


def _clear_caches_after_load(memory: GTrXLMemory, _incompatible_keys: Any) -> None:
    """``load_state_dict`` post hook: new weights, so no cache of the old ones survives."""
    memory.on_parameters_changed()


class GTrXLMemory(Memory):
    """Gated Transformer-XL as a memory: exact sliding-window attention, cached keys and values.

    See :mod:`sb3_memory.memory.gtrxl` for the semantics and the state. Pass the options through
    a policy as ``policy_kwargs=dict(memory_kwargs=dict(d_model=..., mem_len=...))``.

    :param input_dim: size ``D`` of the features.
    :param d_model: size of the embeddings and of the output (``output_dim``).
    :param n_layers: number of blocks.
    :param n_heads: attention heads per block.
    :param head_dim: size of each head; by default ``d_model // n_heads`` (then ``n_heads`` must
        divide ``d_model``).
    :param mlp_dim: hidden units of each block's position-wise MLP.
    :param mem_len: past steps each step attends to (besides itself), per layer.
    :param variant: ``"gtrxl"`` (identity-map reordering + gating, default), ``"trxl-i"``
        (reordering, residual ``x + y``) or ``"trxl"`` (the canonical post-LN block).
    :param gating: the gating layer of ``"gtrxl"``: ``"gru"`` (default), ``"input"``, ``"output"``,
        ``"highway"`` or ``"sigtanh"``; must be None for the other variants.
    :param gate_bias: gated identity initialisation ``b_g`` (thesis §6.2.2; 2 as in the thesis
        ablation and RLlib).
    """

    #: ``Phi`` of the distances ``mem_len, ..., 0``, ``[mem_len + 1, d_model]`` (a non-persistent buffer).
    relative_encoding: th.Tensor

    def __init__(
        self,
        input_dim: int,
        d_model: int = 128,
        n_layers: int = 2,
        n_heads: int = 4,
        head_dim: int | None = None,
        mlp_dim: int = 256,
        mem_len: int = 64,
        variant: str = "gtrxl",
        gating: str | None = None,
        gate_bias: float = 2.0,
    ) -> None:
        super().__init__(input_dim)
        for name, value in (("d_model", d_model), ("n_layers", n_layers), ("n_heads", n_heads), ("mlp_dim", mlp_dim)):
            if int(value) < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if int(mem_len) < 1:
            raise ValueError(
                f"mem_len must be >= 1 (the number of past steps each step attends to), got {mem_len!r}; "
                "for a memoryless policy use SB3's PPO instead"
            )
        if head_dim is None:
            if d_model % n_heads != 0:
                raise ValueError(
                    f"n_heads={n_heads} does not divide d_model={d_model}: choose n_heads among the divisors of "
                    f"d_model, or pass head_dim explicitly"
                )
            head_dim = d_model // n_heads
        if int(head_dim) < 1:
            raise ValueError(f"head_dim must be a positive integer, got {head_dim!r}")
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose one of {list(VARIANTS)}")
        if variant == "gtrxl":
            gating = "gru" if gating is None else gating
            if gating not in GATES:
                raise ValueError(f"unknown gating {gating!r}; choose one of {sorted(GATES)} (or variant='trxl-i' for none)")
        elif gating is not None:
            raise ValueError(f"variant={variant!r} has no gating layers: leave gating=None or use variant='gtrxl'")
        if d_model % 2 != 0:
            raise ValueError(f"d_model must be even (the sinusoid encoding has sin and cos halves), got {d_model}")
        self.d_model, self.n_layers, self.n_heads, self.head_dim = int(d_model), int(n_layers), int(n_heads), int(head_dim)
        self.mlp_dim, self.mem_len, self.variant, self.gating = int(mlp_dim), int(mem_len), variant, gating
        self.gate_bias = float(gate_bias)
        self.output_dim = self.d_model
        self.input_projection = nn.Linear(self.input_dim, self.d_model)
        self.blocks = nn.ModuleList(
            GTrXLBlock(self.d_model, self.n_heads, self.head_dim, self.mlp_dim, variant, gating or "gru", self.gate_bias)
            for _ in range(self.n_layers)
        )
        # Phi of the distances mem_len, ..., 0: every query reads keys at those distances only (the
        # sliding window), acting and training alike. A constant: a buffer that follows .to(), kept
        # out of saved models.
        distances = th.arange(self.mem_len, -1, -1, dtype=th.float32)
        self.register_buffer("relative_encoding", sinusoid_encoding(distances, self.d_model), persistent=False)
        self._append_buffers = _AppendBuffers(self.mem_len)
        self.register_load_state_dict_post_hook(_clear_caches_after_load)

    def extra_repr(self) -> str:
        return (
            f"{self.input_dim}, d_model={self.d_model}, n_layers={self.n_layers}, n_heads={self.n_heads}, "
            f"head_dim={self.head_dim}, mem_len={self.mem_len}, variant={self.variant!r}, gating={self.gating!r}"
        )

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> dict[str, Any]:
        """An empty memory: ``kv`` zeros ``[B, n_heads, mem_len, 2 * head_dim]`` per layer, ``valid`` zeros ``[B, mem_len]``."""
        shape = (batch_size, self.n_heads, self.mem_len, 2 * self.head_dim)
        return {
            "kv": tuple(th.zeros(shape, device=device) for _ in range(self.n_layers)),
            "valid": th.zeros(batch_size, self.mem_len, device=device),
        }

    def on_parameters_changed(self) -> None:
        """Drop the relative keys ``R = W_R Phi`` cached for acting (see :meth:`Memory.on_parameters_changed`)."""
        for block in cast(list[GTrXLBlock], self.blocks):
            block.attention.clear_cache()

    def _check_inputs(self, x: th.Tensor, state: State, episode_starts: th.Tensor) -> dict[str, Any]:
        if x.dim() != 3 or x.shape[-1] != self.input_dim:
            raise ValueError(f"x must have shape [T, B, {self.input_dim}] (input_dim), got {list(x.shape)}")
        n_steps, batch = x.shape[0], x.shape[1]
        if n_steps < 1:
            raise ValueError("x must hold at least one step (T >= 1), got T = 0")
        if not isinstance(state, dict) or set(state) != {"kv", "valid"} or len(state["kv"]) != self.n_layers:
            raise ValueError(
                f"the GTrXL state is a dict with 'kv' (a tuple of {self.n_layers} tensors, one per layer) and 'valid'; "
                "start from GTrXLMemory.initial_state"
            )
        kv_shape = [batch, self.n_heads, self.mem_len, 2 * self.head_dim]
        for layer, kv in enumerate(state["kv"]):
            if list(kv.shape) != kv_shape:
                raise ValueError(f"state['kv'][{layer}] must have shape {kv_shape} (B = x.shape[1]), got {list(kv.shape)}")
        if list(state["valid"].shape) != [batch, self.mem_len]:
            raise ValueError(f"state['valid'] must have shape {[batch, self.mem_len]}, got {list(state['valid'].shape)}")
        if list(episode_starts.shape) != [n_steps, batch]:
            raise ValueError(f"episode_starts must have shape [T, B] = {[n_steps, batch]}, got {list(episode_starts.shape)}")
        return state

    def _masks(self, valid: th.Tensor, episode_starts: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Which key each query reads, and the validity of the memory after the chunk.

        :param valid: validity of the memory slots before the chunk ``[B, M]`` (float 0 / 1).
        :param episode_starts: ``[T, B]``.
        :return: the additive mask ``[B, 1, T, M + T]`` (0 or ``-inf``) and the new ``valid``
            ``[B, M]`` (float 0 / 1).
        """
        n_steps, batch = episode_starts.shape
        mem_len = self.mem_len
        if n_steps == 1:
            # Acting: the window is the whole memory plus the step itself; a reset empties the memory.
            readable = F.pad(valid * (1.0 - episode_starts[0].to(valid.dtype)).unsqueeze(1), (0, 1), value=1.0)
            return readable.log().view(batch, 1, 1, mem_len + 1), readable[:, 1:]
        device = valid.device
        starts = episode_starts.transpose(0, 1).bool()  # [B, T]
        steps = th.arange(n_steps, device=device)
        # Chunk index of the most recent episode start at or before each step (-1: none in the chunk).
        last_start = th.where(starts, steps, -1).cummax(dim=1).values
        # Concatenated position of the oldest key a query may read: its window's start, or its episode's.
        oldest = th.maximum(steps, th.where(last_start >= 0, mem_len + last_start, 0))  # [B, T]
        positions = th.arange(mem_len + n_steps, device=device)
        key_valid = th.cat((valid.bool(), th.ones(batch, n_steps, dtype=th.bool, device=device)), dim=1)  # [B, M + T]
        allowed = (positions >= oldest.unsqueeze(-1)) & (positions <= (mem_len + steps).unsqueeze(-1)) & key_valid.unsqueeze(1)
        mask = th.zeros(allowed.shape, dtype=valid.dtype, device=device).masked_fill_(~allowed, float("-inf"))
        # After the chunk the memory holds the last M positions, minus those before the last episode start.
        final_oldest = th.where(last_start[:, -1:] >= 0, mem_len + last_start[:, -1:], 0)
        new_valid = (key_valid & (positions >= final_oldest))[:, n_steps:]
        return mask.unsqueeze(1), new_valid.to(valid.dtype)

    def forward(  # type: ignore[override]
        self,
        x: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        *,
        return_state: bool = True,
    ) -> tuple[th.Tensor, State | None]:
        """See :meth:`Memory.forward`.

        :param x: features ``[T, B, D]``.
        :param state: the memory before step 0 (see :meth:`initial_state`).
        :param episode_starts: ``[T, B]``, 1 where the memory is emptied before the step.
        :param return_state: when False the new state is not built and None is returned instead.
        :return: outputs of the last block ``[T, B, d_model]`` and the memory after step ``T - 1``.
        """
        memory = self._check_inputs(x, state, episode_starts)
        n_steps = x.shape[0]
        mask, new_valid = self._masks(memory["valid"].to(x.dtype), episode_starts.to(x.device))
        e = F.linear(x.transpose(0, 1), self.input_projection.weight, self.input_projection.bias)  # [B, T, d_model]
        # Acting: a step's keys and values are appended in place after the memory's window (no copy
        # of the memory per step); see _AppendBuffers. Training and other calls concatenate.
        acting = n_steps == 1 and return_state and not th.is_grad_enabled()
        acting = acting and all(kv.dtype == x.dtype for kv in memory["kv"])
        window = self._append_buffers.open(memory["kv"]) if acting else None
        new_kv = []
        for layer, (block, memory_kv) in enumerate(zip(cast(list[GTrXLBlock], self.blocks), memory["kv"], strict=True)):
            r = block.attention.relative_keys(self.relative_encoding)
            if window is None:
                # SG(M): the memory is a constant of the chunk, whatever the caller's state tracks.
                e, kv = block.forward(e, memory_kv.detach().to(x.dtype), r, mask)
                # A view of the last mem_len positions: the next call copies it once, in its cat.
                new_kv.append(kv[:, :, n_steps:])
            else:
                e, _ = block.forward(e, memory_kv, r, mask, functools.partial(window.extend, layer))
        y = e.transpose(0, 1)
        if not return_state:
            return y, None
        kv_state = tuple(new_kv) if window is None else self._append_buffers.close(window)
        return y, {"kv": kv_state, "valid": new_valid}


# --- the identity-map claim (thesis §6.4.5, Fig. 6.13) ----------------------------------------

PLACEMENTS = ("prenorm", "postnorm", "bothnorm", "nonorm")


def identity_map_alignment(placement: str, depth: int = 24, dim: int = 256, n_samples: int = 1000, seed: int = 0) -> th.Tensor:
    """Cosine alignment of the input with each layer's features in a random deep linear residual net.

    The experiment of thesis §6.4.5: blocks ``y = x + f(x)`` with ``f`` one ``nn.Linear(dim, dim)``
    (PyTorch's default initialisation, no activation) and layer norms placed as ``placement``:
    ``"nonorm"`` ``x + f(x)``, ``"prenorm"`` ``x + f(LN(x))`` (the identity-map reordering),
    ``"postnorm"`` ``LN(x + f(x))``, ``"bothnorm"`` ``LN(x + f(LN(x)))``. Inputs are
    ``n_samples`` standard Gaussian embeddings.

    :param placement: one of :data:`PLACEMENTS`.
    :param depth: number of residual blocks.
    :param dim: embedding size.
    :param n_samples: number of input embeddings.
    :param seed: seed of the weights and inputs.
    :return: ``[depth, n_samples]``: the cosine of each input with its features after each block.
    """
    if placement not in PLACEMENTS:
        raise ValueError(f"unknown placement {placement!r}; choose one of {list(PLACEMENTS)}")
    generator = th.Generator().manual_seed(seed)
    x0 = th.randn(n_samples, dim, generator=generator)
    bound = 1.0 / dim**0.5  # nn.Linear's default: kaiming_uniform(a=sqrt(5)) gives U(-1/sqrt(dim), 1/sqrt(dim))
    x = x0
    alignments = []
    with th.no_grad():
        for _ in range(depth):
            weight = (th.rand(dim, dim, generator=generator) * 2 - 1) * bound
            bias = (th.rand(dim, generator=generator) * 2 - 1) * bound
            inner = F.layer_norm(x, (dim,)) if placement in ("prenorm", "bothnorm") else x
            x = x + F.linear(inner, weight, bias)
            if placement in ("postnorm", "bothnorm"):
                x = F.layer_norm(x, (dim,))
            alignments.append(F.cosine_similarity(x0, x, dim=-1))
    return th.stack(alignments)


def markovian_alignment(memory: GTrXLMemory, n_steps: int = 32, batch: int = 16, seed: int = 0) -> float:
    """Mean cosine between a memory's outputs and its input embeddings, at its current weights.

    Near 1 means the outputs pass the current step's embedding through almost unchanged: the
    "Markovian at init" property of the identity-map reordering with gated identity initialisation
    (thesis §6.2): ``pi(. | s_t, ..., s_1) ~ pi(. | s_t)``.

    :param memory: the module (not changed).
    :param n_steps: length of the random input sequence.
    :param batch: number of sequences.
    :param seed: seed of the Gaussian inputs.
    """
    generator = th.Generator().manual_seed(seed)
    x = th.randn(n_steps, batch, memory.input_dim, generator=generator)
    with th.no_grad():
        y, _ = memory(x, memory.initial_state(batch), th.zeros(n_steps, batch), return_state=False)
        embedding = memory.input_projection(x)
    return float(F.cosine_similarity(y, embedding, dim=-1).mean())
