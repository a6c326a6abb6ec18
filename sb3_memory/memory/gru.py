"""GRU memory: a stacked GRU with a hand-written backward pass through time.

``torch.nn.GRU`` has no fused CPU training kernel: its forward + backward over a training chunk is
3-8x slower than ``nn.LSTM``'s at the sizes PPO uses (``[T=64, B=2]``). Those sizes are dominated by
the fixed cost of every tensor op and every tensor view (about 1 and 0.5 microseconds), not by
arithmetic, so this module keeps the number of both per time step as small as it can:

* the input projections of a layer, ``x @ W_ih^T + b_ih``, are one matmul over all steps, left to
  autograd (it gives ``dx``, ``dW_ih`` and ``db_ih``);
* the recurrence is a :class:`torch.autograd.Function` with 5 in-place ops per step forward and 2 per
  step backward (3 for large ``H``), on per-step views made once per call. Everything that does not
  depend on the previous step (gate derivatives, ``dW_hh``, ``db_hh``, the gradient of the input
  projections) is computed for all steps at once, outside the loops;
* acting (one step, no gradient) takes a short path that sets up no buffers.

Measured on one CPU thread (``[64, 2]`` chunks, forward + backward): about 1x ``nn.LSTM``'s time at
``H = 256`` and 2.5x at ``H = 64`` (``nn.GRU``: 3x and 8x). TorchScript made the loops only ~7% faster
and is deprecated, so plain eager ops are used.

The equations, the gate order ``(r, z, n)``, the parameter names and their initialisation are those
of ``nn.GRU``, so weights can be copied from one (see :class:`GRUMemory`).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import torch as th
from torch import nn
from torch.autograd.function import once_differentiable
from torch.nn import functional as F

from sb3_memory.memory.base import Memory, State
from sb3_memory.memory.subsequences import SubsequenceLayout

# Below this hidden size the backward loop folds ``dh * z`` into its matmul (one op fewer per step);
# above it the 4H x H matmul costs more than the op it saves (measured on CPU, one thread).
_FOLD_MAX_HIDDEN = 192
_KERNELS = ("auto", "own", "torch")


def _recurrence(
    gi: th.Tensor, h0: th.Tensor, keep: th.Tensor, weight_hh: th.Tensor, bias_hh: th.Tensor, reset_steps: list[bool]
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """The GRU recurrence of one layer, without autograd, keeping what the backward pass needs.

    :param gi: input projections ``x @ W_ih^T + b_ih``, shape ``[T, B, 3H]``.
    :param h0: state before step 0, shape ``[B, H]``.
    :param keep: ``1 - episode_starts``, shape ``[T, B, 1]``.
    :param weight_hh: ``W_hh``, shape ``[3H, H]``.
    :param bias_hh: ``b_hh``, shape ``[3H]``.
    :param reset_steps: per step, whether any sequence is reset there (the other steps skip the mask).
    :return: ``h`` after every step ``[T, B, H]``; ``c`` ``[T, B, 3H]`` holding ``(r, z, W_hn hp + b_hn)``;
        the candidate ``n`` ``[T, B, H]``.
    """
    n_steps, batch, three_h = gi.shape
    hidden = three_h // 3
    # c[t] starts as (gi_r + b_hr, gi_z + b_hz, b_hn), so one in-place addmm per step gives both the
    # pre-activations of r and z and the W_hn hp + b_hn that r multiplies; n[t] starts as gi_n.
    c_all = th.empty(n_steps, batch, three_h, dtype=gi.dtype, device=gi.device)
    th.add(gi[..., : 2 * hidden], bias_hh[: 2 * hidden], out=c_all[..., : 2 * hidden])
    c_all[..., 2 * hidden :] = bias_hh[2 * hidden :]
    n_all = gi[..., 2 * hidden :].clone(memory_format=th.contiguous_format)
    h_all = th.empty_like(n_all)
    # addmm is markedly faster with a contiguous right operand than with the transposed view.
    weight_t = weight_hh.t().contiguous()
    # Views made once (unbind is one call) rather than sliced anew at every step: at these sizes a
    # view costs about half as much as the op that uses it.
    c_steps = c_all.unbind(0)
    rz_steps = c_all[..., : 2 * hidden].unbind(0)
    r_steps = c_all[..., :hidden].unbind(0)
    z_steps = c_all[..., hidden : 2 * hidden].unbind(0)
    ghn_steps = c_all[..., 2 * hidden :].unbind(0)
    n_steps_ = n_all.unbind(0)
    h_steps = h_all.unbind(0)
    h = h0
    for t in range(n_steps):
        hp = h * keep[t] if reset_steps[t] else h
        c_steps[t].addmm_(hp, weight_t)
        rz_steps[t].sigmoid_()
        n = n_steps_[t]
        n.addcmul_(r_steps[t], ghn_steps[t]).tanh_()
        h = h_steps[t]
        th.lerp(n, hp, z_steps[t], out=h)  # (1 - z) * n + z * hp
    return h_all, c_all, n_all


def _single_step(
    gi: th.Tensor, h0: th.Tensor, keep: th.Tensor, weight_hh: th.Tensor, bias_hh: th.Tensor, reset: bool
) -> th.Tensor:
    """One step without autograd (acting): no buffers to set up, nothing kept for a backward pass.

    Arguments as :func:`_recurrence` with ``T = 1``; returns ``h`` after the step, ``[1, B, H]``.
    """
    hidden = h0.shape[-1]
    gi_t = gi[0]
    hp = h0 * keep[0] if reset else h0
    gh = th.addmm(bias_hh, hp, weight_hh.t())
    rz = th.add(gi_t[:, : 2 * hidden], gh[:, : 2 * hidden]).sigmoid_()
    n = th.addcmul(gi_t[:, 2 * hidden :], rz[:, :hidden], gh[:, 2 * hidden :]).tanh_()
    return th.lerp(n, hp, rz[:, hidden:]).unsqueeze(0)


class _GRURecurrence(th.autograd.Function):
    """The recurrence of one layer with a hand-written backward pass through time.

    Inputs as :func:`_recurrence`; the output is ``h`` after every step, ``[T, B, H]``.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        gi: th.Tensor,
        h0: th.Tensor,
        keep: th.Tensor,
        weight_hh: th.Tensor,
        bias_hh: th.Tensor,
        reset_steps: list[bool],
    ) -> th.Tensor:
        h_all, c_all, n_all = _recurrence(gi, h0, keep, weight_hh, bias_hh, reset_steps)
        ctx.save_for_backward(h0, keep, weight_hh, h_all, c_all, n_all)
        ctx.reset_steps = reset_steps
        return h_all

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad_h: th.Tensor) -> tuple[th.Tensor | None, ...]:  # type: ignore[override]
        h0, keep, weight_hh, h_all, c_all, n_all = ctx.saved_tensors
        reset_steps: list[bool] = ctx.reset_steps
        n_steps, batch, hidden = h_all.shape
        r = c_all[..., :hidden]
        z = c_all[..., hidden : 2 * hidden]
        ghn = c_all[..., 2 * hidden :]
        n = n_all
        hp = th.cat((h0.unsqueeze(0), h_all[:-1])).mul_(keep)  # the (masked) state each step started from

        # With dh the gradient of h at a step, every gate gradient is dh times a factor known from the
        # forward pass: d(gh_r) = d(gi_r) = dh * a_r, d(gh_z) = d(gi_z) = dh * a_z, d(gh_n) = dh * b_n
        # and d(gi_n) = dh * a_n. They are computed for all steps at once, written in place.
        fold = hidden <= _FOLD_MAX_HIDDEN
        factors = th.empty(n_steps, batch, 4 if fold else 3, hidden, dtype=h_all.dtype, device=h_all.device)
        a_r, a_z, b_n = factors[:, :, 0], factors[:, :, 1], factors[:, :, 2]
        one_minus_z = th.rsub(z, 1.0)
        a_n = th.addcmul(th.ones((), dtype=n.dtype, device=n.device), n, n, value=-1.0).mul_(one_minus_z)
        th.mul(a_n, r, out=b_n)
        th.mul(b_n, ghn, out=a_r).mul_(th.rsub(r, 1.0))
        th.sub(hp, n, out=a_z).mul_(z).mul_(one_minus_z)
        if fold:
            # The gradient reaching the previous state is keep * (dh * z + dgh @ W_hh); with an identity
            # appended to W_hh it is one matmul of dh * [a_r, a_z, b_n, z].
            factors[:, :, 3] = z
            weight_back = th.cat((weight_hh, th.eye(hidden, dtype=weight_hh.dtype, device=weight_hh.device)))
        else:
            weight_back = weight_hh
            z_rows = z.unsqueeze(2).unbind(0)

        # dh[t] accumulates in place: the gradient of the output at t, then what step t + 1 sends back.
        dh_all = grad_h.clone(memory_format=th.contiguous_format)
        dh_steps = dh_all.unbind(0)
        dh_rows = dh_all.unsqueeze(2).unbind(0)  # [B, 1, H], broadcasts over the factors
        factor_steps = factors.unbind(0)
        scratch = th.empty(factors.shape[1:], dtype=h_all.dtype, device=h_all.device)
        scratch_2d = scratch.view(batch, -1)
        grad_h0 = th.zeros_like(h0, memory_format=th.contiguous_format)
        grad_h0_row = grad_h0.unsqueeze(1)
        for t in range(n_steps - 1, -1, -1):
            dh_row = dh_rows[t]
            if reset_steps[t]:
                # keep is a per-row scale, so masking dh masks everything sent to the previous state.
                dh_row = dh_row * keep[t].unsqueeze(-1)
            th.mul(dh_row, factor_steps[t], out=scratch)
            if not fold:
                (dh_rows[t - 1] if t > 0 else grad_h0_row).addcmul_(dh_row, z_rows[t])
            (dh_steps[t - 1] if t > 0 else grad_h0).addmm_(scratch_2d, weight_back)

        grad_gh = factors[:, :, :3] * dh_all.unsqueeze(2)  # [T, B, 3, H]
        grad_gh = grad_gh.view(n_steps, batch, 3 * hidden)
        grad_gi = grad_gh.clone()
        th.mul(dh_all, a_n, out=grad_gi[..., 2 * hidden :])
        grad_weight = grad_bias = None
        if ctx.needs_input_grad[3]:
            grad_weight = grad_gh.view(-1, 3 * hidden).t() @ hp.view(-1, hidden)
        if ctx.needs_input_grad[4]:
            grad_bias = grad_gh.sum((0, 1))
        return grad_gi, grad_h0, None, grad_weight, grad_bias, None


def _zero_where(h: th.Tensor, episode_starts: th.Tensor) -> th.Tensor:
    """``h`` ``[B, L, H]`` with the sequences that start an episode (``episode_starts`` ``[B]``) reset to zeros."""
    return th.where(episode_starts.bool().reshape(-1, 1, 1), th.zeros_like(h), h)


class GRUMemory(Memory):
    """A stacked GRU as a memory, computed like ``torch.nn.GRU`` but fast to train on CPU.

    The state is one tensor ``h`` of shape ``[B, num_layers, hidden_size]`` (batch first, as the
    protocol requires; ``nn.GRU`` wants ``[num_layers, B, hidden_size]``), zeros at an episode start.

    Per layer ``l`` the parameters are named as in ``nn.GRU`` and have its shapes, gate order
    ``(r, z, n)`` and initialisation ``U(-1/sqrt(H), 1/sqrt(H))``: ``weight_ih_l{l}`` ``[3H, D_l]``,
    ``weight_hh_l{l}`` ``[3H, H]``, ``bias_ih_l{l}`` and ``bias_hh_l{l}`` ``[3H]``. Hence
    ``memory.load_state_dict(gru.state_dict())`` copies the weights of an ``nn.GRU`` with the same
    sizes and ``bias`` (and back). Float64 works too (``memory.double()``, e.g. for gradcheck).

    :param input_dim: size ``D`` of the features.
    :param hidden_size: number of units ``H`` per layer.
    :param num_layers: number of stacked GRU layers.
    :param bias: whether the layers have the biases ``b_ih`` and ``b_hh``.
    :param dropout: probability of dropping each output of every layer but the last, in training
        mode (as in ``nn.GRU``).
    :param kernel: ``"own"`` (the hand-written recurrence above), ``"torch"`` (torch's fused GRU,
        cuDNN on CUDA; chunks with resets inside run as padded sub-sequences, as the LSTM's do) or
        ``"auto"`` (default): ``"torch"`` on CUDA, where a per-step loop would cost a kernel launch
        per op, ``"own"`` elsewhere.
    """

    def __init__(
        self,
        input_dim: int,
        hidden_size: int = 256,
        num_layers: int = 1,
        bias: bool = True,
        dropout: float = 0.0,
        kernel: str = "auto",
    ) -> None:
        super().__init__(input_dim)
        if int(hidden_size) < 1:
            raise ValueError(f"hidden_size must be a positive integer, got {hidden_size!r}")
        if int(num_layers) < 1:
            raise ValueError(f"num_layers must be a positive integer, got {num_layers!r}")
        if not 0.0 <= float(dropout) < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
        if kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {_KERNELS}, got {kernel!r}")
        self.kernel = kernel
        self.hidden_size = int(hidden_size)
        self.num_layers = int(num_layers)
        self.bias = bool(bias)
        self.dropout = float(dropout)
        self.output_dim = self.hidden_size
        three_h = 3 * self.hidden_size
        for layer in range(self.num_layers):
            layer_input = self.input_dim if layer == 0 else self.hidden_size
            self.register_parameter(f"weight_ih_l{layer}", nn.Parameter(th.empty(three_h, layer_input)))
            self.register_parameter(f"weight_hh_l{layer}", nn.Parameter(th.empty(three_h, self.hidden_size)))
            if self.bias:
                self.register_parameter(f"bias_ih_l{layer}", nn.Parameter(th.empty(three_h)))
                self.register_parameter(f"bias_hh_l{layer}", nn.Parameter(th.empty(three_h)))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Draw every parameter from ``U(-1/sqrt(H), 1/sqrt(H))``, as ``nn.GRU`` does."""
        bound = 1.0 / math.sqrt(self.hidden_size)
        for parameter in self.parameters():
            nn.init.uniform_(parameter, -bound, bound)

    def _layer_parameters(self, layer: int) -> tuple[th.Tensor, th.Tensor, th.Tensor | None, th.Tensor | None]:
        """``(W_ih, W_hh, b_ih, b_hh)`` of a layer; the biases are None without ``bias``."""
        if self.bias:
            return (
                getattr(self, f"weight_ih_l{layer}"),
                getattr(self, f"weight_hh_l{layer}"),
                getattr(self, f"bias_ih_l{layer}"),
                getattr(self, f"bias_hh_l{layer}"),
            )
        return getattr(self, f"weight_ih_l{layer}"), getattr(self, f"weight_hh_l{layer}"), None, None

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> th.Tensor:
        """Zeros of shape ``[B, num_layers, hidden_size]``."""
        return th.zeros(batch_size, self.num_layers, self.hidden_size, device=device)

    def extra_repr(self) -> str:
        return (
            f"{self.input_dim}, {self.hidden_size}, num_layers={self.num_layers}, bias={self.bias}, "
            f"dropout={self.dropout}, kernel={self.kernel!r}"
        )

    def _check_inputs(self, x: th.Tensor, state: State, episode_starts: th.Tensor) -> None:
        if x.dim() != 3 or x.shape[-1] != self.input_dim:
            raise ValueError(f"x must have shape [T, B, {self.input_dim}] (input_dim), got {list(x.shape)}")
        n_steps, batch = x.shape[0], x.shape[1]
        if n_steps < 1:
            raise ValueError("x must hold at least one step (T >= 1), got T = 0")
        if not isinstance(state, th.Tensor):
            raise ValueError(f"the GRU state is one tensor of shape [B, L, H], got a {type(state).__name__}")
        expected = [batch, self.num_layers, self.hidden_size]
        if list(state.shape) != expected:
            raise ValueError(
                f"state must have shape {expected} ([B, num_layers, hidden_size] with B = x.shape[1]), got {list(state.shape)}"
            )
        if list(episode_starts.shape) != [n_steps, batch]:
            raise ValueError(f"episode_starts must have shape [T, B] = {[n_steps, batch]}, got {list(episode_starts.shape)}")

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
        :param state: ``h`` before step 0, ``[B, num_layers, hidden_size]``.
        :param episode_starts: ``[T, B]``, 1 where the state is reset to zeros before the step.
        :param return_state: when False the final state is not built and None is returned instead.
        :return: outputs of the last layer ``[T, B, H]`` and ``h`` after step ``T - 1``
            ``[B, num_layers, H]``.
        """
        self._check_inputs(x, state, episode_starts)
        assert isinstance(state, th.Tensor)
        if self.kernel == "torch" or (self.kernel == "auto" and x.device.type == "cuda"):
            return self._forward_torch(x, state, episode_starts.to(x.device), return_state)
        starts = episode_starts.to(x.device).bool()
        keep = (~starts).to(x.dtype).unsqueeze(-1)  # [T, B, 1]
        # One host sync for the chunk; steps without any reset skip the masking op.
        reset_steps = starts.any(dim=1).tolist()
        h0 = state.to(x.dtype)
        needs_grad = th.is_grad_enabled()
        n_steps = x.shape[0]
        layer_input = x
        finals = []
        for layer in range(self.num_layers):
            weight_ih, weight_hh, bias_ih, bias_hh = self._layer_parameters(layer)
            if bias_hh is None:
                bias_hh = weight_hh.new_zeros(weight_hh.shape[0])
            gi = F.linear(layer_input, weight_ih, bias_ih)  # [T, B, 3H], autograd gives dx, dW_ih, db_ih
            h0_layer = h0[:, layer]
            if needs_grad and (gi.requires_grad or h0_layer.requires_grad or weight_hh.requires_grad):
                h_all = _GRURecurrence.apply(gi, h0_layer, keep, weight_hh, bias_hh, reset_steps)
            elif n_steps == 1:
                h_all = _single_step(gi, h0_layer, keep, weight_hh, bias_hh, reset_steps[0])
            else:
                h_all = _recurrence(gi, h0_layer, keep, weight_hh, bias_hh, reset_steps)[0]
            finals.append(h_all[-1])
            layer_input = h_all
            if self.dropout > 0.0 and self.training and layer < self.num_layers - 1:
                layer_input = F.dropout(h_all, p=self.dropout, training=True)
        if not return_state:
            return layer_input, None
        return layer_input, th.stack(finals, dim=1)

    # --- torch's fused kernel ---------------------------------------------------------------------

    def _run_torch(self, x: th.Tensor, h0: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """One call of torch's GRU from ``h0`` ``[B, L, H]``; returns ``[T, B, H]`` and ``[B, L, H]``."""
        weights = [w for layer in range(self.num_layers) for w in self._layer_parameters(layer) if w is not None]
        y, h_n = th.gru(
            x, h0.transpose(0, 1).contiguous(), weights, self.bias, self.num_layers, self.dropout, self.training, False, False
        )
        return y, h_n.transpose(0, 1)

    def _forward_torch(
        self, x: th.Tensor, state: th.Tensor, episode_starts: th.Tensor, return_state: bool
    ) -> tuple[th.Tensor, th.Tensor | None]:
        if x.shape[0] == 1 or not bool(episode_starts[1:].any()):
            # No reset after step 0 (always so when acting): one call over the chunk.
            y, h_n = self._run_torch(x, _zero_where(state, episode_starts[0]))
            return y, h_n if return_state else None
        if not return_state:
            layout = SubsequenceLayout(episode_starts)
            start = _zero_where(state[layout.chunk_of_sub], layout.reset_sub)
            y_padded, _ = self._run_torch(layout.pad(x), start)
            return layout.unpad(y_padded), None
        # The exact final state of every sequence: one call per segment between distinct reset times.
        reset_times = th.nonzero(episode_starts[1:].any(dim=1)).squeeze(1) + 1
        bounds = [0, *reset_times.tolist(), x.shape[0]]
        outputs = []
        for begin, end in itertools.pairwise(bounds):
            y, state = self._run_torch(x[begin:end], _zero_where(state, episode_starts[begin]))
            outputs.append(y)
        return th.cat(outputs), state
