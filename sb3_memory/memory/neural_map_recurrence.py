"""The allocentric Neural Map's recurrence over a chunk, with a hand-written backward pass.

At the sizes PPO trains with (chunks ``[T=32..128, B=4..16]``, ``C=16`` channels, maps of 8 x 8 to
15 x 15) a step of the Neural Map is a few thousand multiply-adds per env, so its time is the fixed
cost of every tensor op, not arithmetic: the step-by-step autograd loop records ~60 autograd nodes
per step, and oneDNN's ``conv2d`` alone costs 100-400 us forward + backward per call at these sizes
(profiled on one CPU thread). This module runs the same equations (those of
:class:`~sb3_memory.memory.neural_map.NeuralMapMemory` without a controller, one read layer) with
about 17 ops per step forward and 20 backward, none of them over the whole map but the context read:

* **incremental read**: a write changes one cell, so the read's conv output (3 x 3, stride 2,
  padding 1: at most four outputs see a cell) is computed in full once per chunk and then updated
  by each tap's weights times the written cell's change (one matmul and one ``index_add`` of nine
  rows per map); its backward pass carries the conv output's gradient instead of sending every
  step's read back to the whole map (measured, one thread: a chunk's forward + backward in
  0.87x the time of an im2col conv at every step for 8 x 8 maps, 0.51-0.68x for 15 x 15);
* the map is kept channels-last with one zero pad row, ``[B, H * W + 1, C]``: the first conv is one
  row gather (im2col, out-of-map taps read the pad row) and one matmul, and the context read, the
  cell read and the write are row operations;
* everything that does not depend on the previous step is done for all steps at once outside the
  loops: the embedding's projections (left to autograd by the caller), the gate derivatives, and
  every weight gradient (one matmul over ``T * B`` rows each, from buffers kept by the forward pass);
* the ops write into per-step views of preallocated buffers (``out=``); buffers and views are built
  once per problem size and reused by later calls of that size (a view costs about half an op at
  these sizes: building them per call was a fifth of a training call's time).

The backward pass carries ``dM``, the gradient of the map after a step's write. At step ``t`` the
written cell passes its gradient to ``w_t`` and is then replaced by the gradient of the cell read
(the write overwrote the old value); the context read and the reset add theirs.

Weights arrive in the loop's layouts (see :func:`fused_weights`), computed from the module's
parameters with autograd, so the parameters, their names and saved models are those of the module.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import torch as th
from torch.autograd.function import once_differentiable


def im2col_index(map_shape: tuple[int, int], device: th.device | str = "cpu") -> th.Tensor:
    """Map rows under each tap of a 3 x 3, stride-2, padding-1 convolution, the pad row where outside.

    :param map_shape: ``(H, W)``.
    :return: ``[L * 9]`` int64 with ``L = ceil(H / 2) * ceil(W / 2)`` outputs, ordered (output, tap
        row, tap column); an index ``H * W`` selects the zero pad row.
    """
    height, width = map_shape
    out_rows = th.arange((height + 1) // 2, device=device).view(-1, 1, 1, 1) * 2 - 1
    out_cols = th.arange((width + 1) // 2, device=device).view(1, -1, 1, 1) * 2 - 1
    taps = th.arange(3, device=device)
    rows, cols = out_rows + taps.view(1, 1, 3, 1), out_cols + taps.view(1, 1, 1, 3)
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    return th.where(inside, rows * width + cols, th.full_like(rows * cols, height * width)).flatten()


def tap_outputs(map_shape: tuple[int, int], device: th.device | str = "cpu") -> th.Tensor:
    """The inverse of :func:`im2col_index`: per map cell and tap, the conv output reading the cell through the tap.

    :param map_shape: ``(H, W)``.
    :return: ``[H * W, 9]`` int64, the output ``0 .. L - 1``, or ``L`` where no output reads the
        cell through that tap (at most four taps of a stride-2 convolution see a cell).
    """
    index = im2col_index(map_shape, device).view(-1, 9)
    outputs = index.shape[0]
    table = th.full((map_shape[0] * map_shape[1] + 1, 9), outputs, dtype=th.long, device=device)
    # For one tap, distinct outputs read distinct cells: the assignment has no collisions but in
    # the pad row, which is dropped.
    table[index, th.arange(9, device=device)] = th.arange(outputs, device=device).view(-1, 1).expand(-1, 9)
    return table[:-1]


def fused_weights(read: Any, query: Any, writer: Any, state_dim: int, gru: bool) -> dict[str, th.Tensor]:
    """The module's parameters in the loop's layouts (differentiable views and copies).

    The loop's per-step input ``X`` holds ``(m, r, c)`` (cell, global read, context), plus
    ``reset * m`` for the GRU write, so the weights of the ``[s, r, c, m]`` inputs are split into the
    part on ``s`` (applied to all steps at once by the caller) and the part on ``X``, columns
    reordered. The conv weight becomes ``[9 C, hidden]`` (rows ordered tap, channel: the im2col
    rows) and the read's linear layer takes the conv output channels-last.

    :param read: the :class:`~sb3_memory.memory.neural_map_ops.GlobalRead` (one conv layer).
    :param query: the query's ``nn.Linear`` on ``[s, r]``.
    :param writer: the :class:`~sb3_memory.memory.neural_map_ops.GRUWrite` or ``PlainWrite``.
    :param state_dim: size ``S`` of ``s``.
    :param gru: whether ``writer`` is the GRU write.
    """
    conv, linear = read.convs[0], read.linear
    hidden, channels = conv.weight.shape[:2]
    weights = {
        "wc": conv.weight.permute(2, 3, 1, 0).reshape(9 * channels, hidden),
        "bc": conv.bias,
        "wl": linear.weight.view(channels, hidden, -1).transpose(1, 2).reshape(channels, -1),
        "bl": linear.bias,
        "wq": query.weight[:, state_dim:],
    }
    s, r_c, m = slice(None, state_dim), slice(state_dim, state_dim + 2 * channels), slice(state_dim + 2 * channels, None)
    if gru:
        gates, candidate_in = writer.gates.weight, writer.candidate_in.weight
        weights["wg"] = th.cat((gates[:, m], gates[:, r_c]), dim=1)  # columns (m, r, c)
        weights["wn"] = th.cat((candidate_in[:, state_dim:], writer.candidate_cell.weight), dim=1)  # (r, c, reset * m)
        weights["s_weight"] = th.cat((query.weight[:, s], gates[:, s], candidate_in[:, s]))
        weights["s_bias"] = th.cat((query.bias, writer.gates.bias, writer.candidate_in.bias))
    else:
        first, second = writer.net[0], writer.net[2]
        weights["w1"] = th.cat((first.weight[:, m], first.weight[:, r_c]), dim=1)
        weights["w2"], weights["b2"] = second.weight, second.bias
        weights["s_weight"] = th.cat((query.weight[:, s], first.weight[:, s]))
        weights["s_bias"] = th.cat((query.bias, first.bias))
    return weights


#: Workspaces of past calls, by problem size, for calls of the same size: a call's buffers and their
#: per-step views (about 50 views per step, each costing about half an op) are built once, not per
#: call. A workspace is held by one call at a time (a training call holds its forward workspace
#: until autograd frees its graph), so nothing a caller or autograd holds is ever overwritten.
_FREE: OrderedDict[tuple[Any, ...], list[Any]] = OrderedDict()
_MAX_SIZES, _MAX_FREE_PER_SIZE = 8, 2


def _acquire(space_class: type, *size: Any) -> Any:
    """A free workspace of ``space_class`` for ``size``, or a new one."""
    key = (space_class, *size)
    free = _FREE.get(key)
    if free:
        _FREE.move_to_end(key)
        return free.pop()
    space = space_class(*size)
    space.key = key
    return space


def _release(space: Any) -> None:
    """Give a workspace back for the next call of its size."""
    free = _FREE.setdefault(space.key, [])
    _FREE.move_to_end(space.key)
    if len(free) < _MAX_FREE_PER_SIZE:
        free.append(space)
    while len(_FREE) > _MAX_SIZES:
        _FREE.popitem(last=False)


class _Lease:
    """Holds a forward workspace for a call's autograd graph; gives it back when the graph is freed."""

    __slots__ = ("space",)

    def __init__(self, space: Any) -> None:
        self.space = space

    def __del__(self, release: Any = _release) -> None:  # the default survives interpreter shutdown
        release(self.space)


class _Sizes:
    """The sizes of one call: ``gru``, ``T``, ``B``, the map's ``(H, W)``, ``C`` channels, the read's
    ``hidden`` channels, ``L`` conv outputs, the plain write's ``net`` units; dtype and device."""

    def __init__(
        self,
        gru: bool,
        n_steps: int,
        batch: int,
        map_shape: tuple[int, int],
        channels: int,
        hidden: int,
        outputs: int,
        net: int,
        dtype: th.dtype,
        device: th.device,
    ) -> None:
        cells = map_shape[0] * map_shape[1]
        self.gru, self.n_steps, self.batch, self.map_shape, self.cells, self.channels = (
            gru,
            n_steps,
            batch,
            map_shape,
            cells,
            channels,
        )
        self.hidden, self.outputs, self.net, self.dtype, self.device = hidden, outputs, net, dtype, device
        self.s_width = 4 * channels if gru else channels + net
        self.dims = (n_steps, batch, cells, channels, hidden, outputs)

    def empty(self, *shape: int, dtype: th.dtype | None = None) -> th.Tensor:
        return th.empty(shape, dtype=self.dtype if dtype is None else dtype, device=self.device)

    def zeros(self, *shape: int) -> th.Tensor:
        return th.zeros(shape, dtype=self.dtype, device=self.device)


class _ForwardSpace(_Sizes):
    """The forward pass's buffers (kept for the backward pass) and their per-step views."""

    key: tuple[Any, ...]

    def __init__(self, *size: Any) -> None:
        super().__init__(*size)
        n_steps, batch, cells, channels, hidden, outputs = self.dims
        rows = cells + 1
        # The call's inputs are copied in, so that their per-step views are made once too.
        self.s = self.empty(n_steps, batch, self.s_width)
        self.keep = self.empty(n_steps, batch)
        self.flat = self.empty(n_steps, batch, dtype=th.long)
        self.gather = self.empty(n_steps, batch * 9, dtype=th.long)
        self.maps = self.zeros(n_steps + 1, batch, rows, channels)  # the pad rows stay zero
        # The conv output before its ReLU, [B * L + 1, hidden]: computed in full for the map before
        # step 0, then updated where a write changes it; the last row takes the updates of taps
        # that fall outside the map.
        self.conv = self.zeros(batch * outputs + 1, hidden)
        self.cols0 = self.empty(batch, 9 * outputs, channels)
        self.feat = self.empty(n_steps, batch, outputs * hidden)
        self.x = self.empty(n_steps, batch, (4 if self.gru else 3) * channels)
        self.q = self.empty(n_steps, batch, channels)
        self.alpha = self.empty(n_steps, batch, cells, 1)
        self.w = self.empty(n_steps, batch, channels)
        self.delta = self.zeros(n_steps, batch, channels)  # the last step's stays zero (no update after it)
        self.update = self.empty(batch * 9, hidden)
        self.logits = self.empty(batch, cells, 1)
        if self.gru:
            self.gates = self.empty(n_steps, batch, 2 * channels)
            self.candidate = self.empty(n_steps, batch, channels)
        else:
            self.net_hidden = self.empty(n_steps, batch, self.net)
        # Per-step views.
        s, x, c = self.s, self.x, channels
        self.v_keep_maps = self.keep.view(n_steps, batch, 1, 1).unbind(0)
        self.v_keep_rows = self.keep.view(n_steps, batch, 1).unbind(0)
        self.v_flat, self.v_gather, self.v_qs = self.flat.unbind(0), self.gather.unbind(0), s[..., :c].unbind(0)
        self.v_maps, self.v_map_rows = self.maps.unbind(0), self.maps.view(n_steps + 1, batch * rows, c).unbind(0)
        self.v_map_cells = self.maps[:, :, :cells].unbind(0)
        self.v_feat = self.feat.unbind(0)
        self.v_x_m, self.v_x_r = x[..., :c].unbind(0), x[..., c : 2 * c].unbind(0)
        self.v_x_c_row = x[..., 2 * c : 3 * c].unsqueeze(2).unbind(0)  # [B, 1, C]
        self.v_x_in, self.v_x_cand, self.v_x_rm = x[..., : 3 * c].unbind(0), x[..., c:].unbind(0), x[..., 3 * c :].unbind(0)
        self.v_q, self.v_q_cols, self.v_q_rows = self.q.unbind(0), self.q.unsqueeze(3).unbind(0), self.q.unsqueeze(2).unbind(0)
        self.v_alpha, self.v_alpha_rows = self.alpha.unbind(0), self.alpha.transpose(2, 3).unbind(0)
        self.v_w, self.v_delta = self.w.unbind(0), self.delta.unbind(0)
        if self.gru:
            self.v_gs, self.v_hs = s[..., c : 3 * c].unbind(0), s[..., 3 * c :].unbind(0)
            self.v_gates, self.v_candidate = self.gates.unbind(0), self.candidate.unbind(0)
            self.v_gate_r, self.v_gate_z = self.gates[..., :c].unbind(0), self.gates[..., c:].unbind(0)
        else:
            self.v_ps, self.v_net = s[..., c:].unbind(0), self.net_hidden.unbind(0)

    def run(
        self,
        reset_steps: list[bool],
        index: th.Tensor,
        map0: th.Tensor,
        read: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, th.Tensor],
        write: tuple[th.Tensor, ...],
    ) -> tuple[th.Tensor, th.Tensor]:
        """The recurrence without autograd, from the inputs already copied in; returns ``o`` and the final map (new tensors)."""
        n_steps, batch, cells, channels, hidden, outputs = self.dims
        wc, bc, wl, bl, wq = read
        maps, conv = self.maps, self.conv
        conv[-1].zero_()  # the row of the updates outside the map, never read
        maps[0, :, :cells].view(map0.shape).copy_(map0)
        if reset_steps[0]:
            maps[0].mul_(self.v_keep_maps[0])
        th.index_select(maps[0], 1, index, out=self.cols0)  # im2col of the first map
        th.addmm(bc, self.cols0.view(batch * outputs, 9 * channels), wc, out=conv[:-1])
        conv_main = conv[:-1].view(batch, outputs * hidden)
        if n_steps > 1:  # a single step (acting) updates nothing
            taps_weight = wc.view(9, channels, hidden).transpose(0, 1).reshape(channels, 9 * hidden)  # [C, 9 hidden]
        if any(reset_steps[1:]):
            reset_bias = bc.repeat(outputs)  # the conv output of an empty map, [L * hidden]
        update_rows = self.update.view(batch, 9 * hidden)
        if self.gru:
            wg, wn = write
            wg_t, wn_t = wg.t(), wn.t()
            gs, hs, gates, candidate = self.v_gs, self.v_hs, self.v_gates, self.v_candidate
            gate_r, gate_z = self.v_gate_r, self.v_gate_z
        else:
            w1, w2, b2 = write
            w1_t, w2_t = w1.t(), w2.t()
            ps, net = self.v_ps, self.v_net
        wl_t, wq_t = wl.t(), wq.t()
        keep_maps, keep_rows, flat, gather, qs = self.v_keep_maps, self.v_keep_rows, self.v_flat, self.v_gather, self.v_qs
        map_steps, map_rows, map_cells, feat = self.v_maps, self.v_map_rows, self.v_map_cells, self.v_feat
        x_m, x_r, x_c_row, x_in, x_cand, x_rm = self.v_x_m, self.v_x_r, self.v_x_c_row, self.v_x_in, self.v_x_cand, self.v_x_rm
        q, q_cols, alpha, alpha_rows, w, delta = self.v_q, self.v_q_cols, self.v_alpha, self.v_alpha_rows, self.v_w, self.v_delta
        logits, update = self.logits, self.update
        for t in range(n_steps):
            if t > 0:
                map_steps[t].copy_(map_steps[t - 1])
                map_rows[t].index_copy_(0, flat[t - 1], w[t - 1])
                if reset_steps[t]:
                    map_steps[t].mul_(keep_maps[t])
                    # The conv output of an emptied map is the bias.
                    conv_main.mul_(keep_rows[t]).addcmul_(1 - keep_rows[t], reset_bias)
            # Global read: ReLU of the conv output, linear layer.
            th.addmm(bl, th.clamp_min(conv_main, 0, out=feat[t]), wl_t, out=x_r[t])
            # Context read: the query's part on s is in qs.
            th.addmm(qs[t], x_r[t], wq_t, out=q[t])
            th.bmm(map_cells[t], q_cols[t], out=logits)
            th.softmax(logits, 1, out=alpha[t])
            th.bmm(alpha_rows[t], map_cells[t], out=x_c_row[t])
            th.index_select(map_rows[t], 0, flat[t], out=x_m[t])
            if self.gru:
                th.addmm(gs[t], x_in[t], wg_t, out=gates[t]).sigmoid_()
                th.mul(gate_r[t], x_m[t], out=x_rm[t])
                th.addmm(hs[t], x_cand[t], wn_t, out=candidate[t]).tanh_()
                th.lerp(x_m[t], candidate[t], gate_z[t], out=w[t])
            else:
                th.addmm(ps[t], x_in[t], w1_t, out=net[t]).relu_()
                th.addmm(b2, net[t], w2_t, out=w[t])
            if t < n_steps - 1:
                # Incremental read: the write changes one cell by delta, so the conv output changes by
                # each tap's weights times delta, at the (at most four) outputs that read the cell.
                th.mm(th.sub(w[t], x_m[t], out=delta[t]), taps_weight, out=update_rows)
                conv.index_add_(0, gather[t], update)
        map_steps[n_steps].copy_(map_steps[n_steps - 1])
        map_rows[n_steps].index_copy_(0, flat[n_steps - 1], w[n_steps - 1])
        y = th.cat((self.x[..., channels : 3 * channels], self.w), dim=-1)
        return y, maps[n_steps, :, :cells].clone()


class _BackwardSpace(_Sizes):
    """The backward pass's buffers and their per-step views."""

    key: tuple[Any, ...]

    def __init__(self, *size: Any) -> None:
        super().__init__(*size)
        n_steps, batch, cells, channels, hidden, outputs = self.dims
        c = channels
        self.grad_y = self.empty(n_steps, batch, 3 * c)
        self.d_map = self.empty(batch, cells + 1, c)
        # The gradient of the conv output before its ReLU (its last row, where the updates outside
        # the map went, stays zero) and of its bias through resets.
        self.d_conv = self.empty(batch * outputs + 1, hidden)
        self.d_conv_bias = self.empty(hidden)
        self.d_update = self.zeros(n_steps, batch * 9, hidden)  # at each update; the last step's stays zero
        self.d_x_base = self.zeros(n_steps, batch, 3 * c)  # the gradient of X = (m, r, c) from the outputs
        self.d_x = self.empty(batch, 3 * c)
        self.d_w, self.d_r = self.empty(n_steps, batch, c), self.empty(n_steps, batch, c)
        self.d_feat, self.relu_mask = self.empty(n_steps, batch, outputs * hidden), self.empty(n_steps, batch, outputs * hidden)
        self.d_alpha = self.empty(batch, cells, 1)
        if self.gru:
            # Per step the gradients of (query, reset gate, update gate, candidate, cell): the first
            # four are those of s's parts, the last four go through one matmul to X.
            self.d_pre = self.empty(n_steps, batch, 5, c)
            self.factors = self.empty(n_steps, batch, 3, c)
            self.reset_factor = self.empty(n_steps, batch, c)
            self.d_q = self.d_pre[:, :, 0]
        else:
            self.d_q, self.d_net = self.empty(n_steps, batch, c), self.empty(n_steps, batch, self.net)
            self.net_mask = self.empty(n_steps, batch, self.net)
        self.v_grad_w = self.grad_y[..., 2 * c :].unbind(0)
        self.v_d_x_base = self.d_x_base.unbind(0)
        self.v_d_w, self.v_d_w_rows, self.v_d_r = self.d_w.unbind(0), self.d_w.unsqueeze(2).unbind(0), self.d_r.unbind(0)
        self.v_d_q, self.v_d_q_rows = self.d_q.unbind(0), self.d_q.unsqueeze(2).unbind(0)
        self.v_d_feat, self.v_mask = self.d_feat.unbind(0), self.relu_mask.unbind(0)
        self.v_d_update, self.v_d_update_rows = self.d_update.unbind(0), self.d_update.view(n_steps, batch, 9 * hidden).unbind(0)
        if self.gru:
            d_pre = self.d_pre
            self.v_pre_znm, self.v_pre_n = d_pre[:, :, 2:].unbind(0), d_pre[:, :, 3].unbind(0)
            self.v_pre_r = d_pre[:, :, 1].unbind(0)
            self.v_pre_m, self.v_pre_flat = d_pre[:, :, 4].unbind(0), d_pre[:, :, 1:].flatten(2).unbind(0)
            self.v_factors, self.v_reset_factor = self.factors.unbind(0), self.reset_factor.unbind(0)
        else:
            self.v_d_net, self.v_net_mask = self.d_net.unbind(0), self.net_mask.unbind(0)

    def run(
        self,
        fwd: _ForwardSpace,
        reset_steps: list[bool],
        index: th.Tensor,
        grad_y: th.Tensor,
        grad_final: th.Tensor | None,
        read: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, th.Tensor],
        write: tuple[th.Tensor, ...],
    ) -> list[th.Tensor]:
        """The backward pass through the ``T`` steps.

        :return: the gradients of ``s_parts``, ``map0``, the read's and the write's weights.
        """
        n_steps, batch, cells, channels, hidden, outputs = self.dims
        c = channels
        wc, _, wl, _, wq = read
        self.grad_y.copy_(grad_y)
        self.d_x_base[..., c:].copy_(self.grad_y[..., : 2 * c])
        d_map, d_conv, d_conv_bias = self.d_map.zero_(), self.d_conv.zero_(), self.d_conv_bias.zero_()
        if grad_final is not None:
            d_map[:, :cells] = grad_final
        d_map_rows, d_map_cells = d_map.view(batch * (cells + 1), c), d_map[:, :cells]
        d_conv_main = d_conv[:-1].view(batch, outputs * hidden)
        th.sign(fwd.feat, out=self.relu_mask)  # feat >= 0: its sign is the ReLU's derivative
        taps_weight_t = wc.view(9, c, hidden).transpose(0, 1).reshape(c, 9 * hidden).t()  # [9 hidden, C]
        x_m = fwd.x[..., :c]
        if self.gru:
            wg, wn = write
            reset, update, candidate = fwd.gates[..., :c], fwd.gates[..., c:], fwd.candidate
            # dw times these gives the gradients of the update gate's and the candidate's
            # pre-activations and of the cell through the interpolation; their derivatives are
            # known from the forward pass, so they are computed for all steps at once.
            a_z, a_n, one_minus_z = self.factors.unbind(2)
            th.neg(update, out=one_minus_z).add_(1)
            th.sub(candidate, x_m, out=a_z).mul_(update).mul_(one_minus_z)
            th.mul(candidate, candidate, out=a_n).neg_().add_(1).mul_(update)
            th.neg(reset, out=self.reset_factor).add_(1).mul_(reset).mul_(x_m)
            zeros = wn.new_zeros((c, c))
            back = th.cat(
                (
                    wg,
                    th.cat((zeros, wn[:, : 2 * c]), dim=1),
                    th.cat((th.eye(c, dtype=wg.dtype, device=wg.device), zeros, zeros), dim=1),
                )
            )  # [4C, 3C]: (reset gate, update gate, candidate, cell) to X = (m, r, c)
            u = wn[:, 2 * c :]
            pre_znm, pre_n, pre_r, pre_m, pre_flat = self.v_pre_znm, self.v_pre_n, self.v_pre_r, self.v_pre_m, self.v_pre_flat
            factors, reset_factor, d_w_rows, reset_t = self.v_factors, self.v_reset_factor, self.v_d_w_rows, fwd.v_gate_r
        else:
            w1, w2, _ = write
            th.sign(fwd.net_hidden, out=self.net_mask)
            d_net, net_mask = self.v_d_net, self.v_net_mask
        d_x, d_alpha = self.d_x, self.d_alpha
        d_x_m, d_x_r = d_x[:, :c], d_x[:, c : 2 * c]
        d_x_c_col, d_x_c_row = d_x[:, 2 * c :].unsqueeze(2), d_x[:, 2 * c :].unsqueeze(1)
        keep_maps, keep_rows, flat, gather = fwd.v_keep_maps, fwd.v_keep_rows, fwd.v_flat, fwd.v_gather
        map_cells, alpha, q_rows = fwd.v_map_cells, fwd.v_alpha, fwd.v_q_rows
        grad_w, d_x_base, d_w, d_r = self.v_grad_w, self.v_d_x_base, self.v_d_w, self.v_d_r
        d_q, d_q_rows = self.v_d_q, self.v_d_q_rows
        d_feat, mask, d_update, d_update_rows = self.v_d_feat, self.v_mask, self.v_d_update, self.v_d_update_rows
        for t in range(n_steps - 1, -1, -1):
            # The written cell's gradient goes to w_t; the write replaced it, so the cell's
            # gradient before the write is only what the reads of step t give it (set below).
            th.index_select(d_map_rows, 0, flat[t], out=d_w[t]).add_(grad_w[t])
            if t < n_steps - 1:
                # The later reads see the write through the conv output's update by delta = w - m.
                th.index_select(d_conv, 0, gather[t], out=d_update[t])
                d_w[t].addmm_(d_update_rows[t], taps_weight_t)
            if self.gru:
                th.mul(d_w_rows[t], factors[t], out=pre_znm[t])
                d_reset_cell = th.mm(pre_n[t], u)
                th.mul(d_reset_cell, reset_factor[t], out=pre_r[t])
                pre_m[t].addcmul_(d_reset_cell, reset_t[t])
                th.addmm(d_x_base[t], pre_flat[t], back, out=d_x)
            else:
                th.mm(d_w[t], w2, out=d_net[t]).mul_(net_mask[t])
                th.addmm(d_x_base[t], d_net[t], w1, out=d_x)
            if t < n_steps - 1:
                d_x_m.addmm_(d_update_rows[t], taps_weight_t, alpha=-1)
            d_map_rows.index_copy_(0, flat[t], d_x_m)
            # Context read c = M^T alpha, alpha = softmax(M q).
            th.bmm(map_cells[t], d_x_c_col, out=d_alpha)
            d_logits = th._softmax_backward_data(d_alpha, alpha[t], 1, d_alpha.dtype)
            th.bmm(d_logits.transpose(1, 2), map_cells[t], out=d_q_rows[t])
            # Two outer products, elementwise: baddbmm loops over the batch at these sizes.
            d_map_cells.addcmul_(alpha[t], d_x_c_row)
            d_map_cells.addcmul_(d_logits, q_rows[t])
            th.addmm(d_x_r, d_q[t], wq, out=d_r[t])
            # Global read: linear layer, ReLU.
            d_conv_main.addcmul_(th.mm(d_r[t], wl, out=d_feat[t]), mask[t])
            if t > 0 and reset_steps[t]:
                d_map.mul_(keep_maps[t])
                d_conv_bias.add_(((1 - keep_rows[t]) * d_conv_main).view(-1, hidden).sum(0))
                d_conv_main.mul_(keep_rows[t])
        # The conv output before step 0 is the full conv of the (reset) first map.
        d_conv0 = d_conv[:-1]
        d_map.index_add_(1, index, th.mm(d_conv0, wc.t()).view(batch, 9 * outputs, c))
        if reset_steps[0]:
            d_map.mul_(keep_maps[0])

        def rows_of(tensor: th.Tensor) -> th.Tensor:
            return tensor.reshape(-1, tensor.shape[-1])

        d_taps = rows_of(fwd.delta).t() @ rows_of(self.d_update.view(n_steps, batch, 9 * hidden))  # [C, 9 hidden]
        x = fwd.x
        grads = [
            d_map[:, :cells].clone().view(batch, *self.map_shape, c),  # map0
            rows_of(fwd.cols0.view(batch * outputs, 9 * c)).t() @ d_conv0
            + d_taps.view(c, 9, hidden).transpose(0, 1).reshape(-1, hidden),
            d_conv0.sum(0) + d_conv_bias,  # bc
            rows_of(self.d_r).t() @ rows_of(fwd.feat),  # wl
            self.d_r.sum((0, 1)),  # bl
            rows_of(self.d_q).t() @ rows_of(x[..., c : 2 * c]),  # wq
        ]
        if self.gru:
            d_gates, d_candidate = self.d_pre[:, :, 1:3].flatten(2), self.d_pre[:, :, 3]
            grad_s = self.d_pre[:, :, :4].reshape(n_steps, batch, 4 * c)
            grads += [rows_of(d_gates).t() @ rows_of(x[..., : 3 * c]), rows_of(d_candidate).t() @ rows_of(x[..., c:])]  # wg, wn
        else:
            grad_s = th.cat((self.d_q, self.d_net), dim=-1)
            grads += [
                rows_of(self.d_net).t() @ rows_of(x),  # w1
                rows_of(self.d_w).t() @ rows_of(fwd.net_hidden),  # w2
                self.d_w.sum((0, 1)),  # b2
            ]
        return [grad_s, *grads]


class _Recurrence(th.autograd.Function):
    """The recurrence over ``T`` steps with a hand-written backward pass through time.

    Inputs (``T`` steps, ``B`` maps, ``C`` channels, ``P = H * W`` cells, ``L`` conv outputs):

    * ``size``: the call's :class:`_Sizes` arguments; ``reset_steps``: per step, whether any map is
      reset there;
    * ``keep`` ``[T, B]``: 0 where the map is emptied before the step; ``flat`` ``[T, B]``: the
      written cell's row in the batch's flat rows, ``b * (P + 1) + cell``; ``gather`` ``[T, B * 9]``:
      per step, map and tap, the row ``b * L + output`` of the conv output that reads the written
      cell through the tap, ``B * L`` where none does (:func:`tap_outputs`); ``index``: :func:`im2col_index`;
    * ``s_parts`` ``[T, B, ...]``: the parts on ``s`` (with their biases) of the query and of the
      write's gates and candidate (GRU) or first layer (plain); ``map0`` ``[B, H, W, C]``;
    * read weights ``wc, bc, wl, bl, wq`` and the write's ``wg, wn`` (GRU) or ``w1, w2, b2``
      (plain) of :func:`fused_weights`.

    Outputs: ``o_t = [r_t, c_t, w_t]`` ``[T, B, 3C]`` and the map after the last write ``[B, P, C]``.
    """

    @staticmethod
    def forward(ctx: Any, size: tuple[Any, ...], reset_steps: list[bool], *tensors: th.Tensor) -> tuple[th.Tensor, th.Tensor]:  # type: ignore[override]
        keep, flat, gather, index, s_parts, map0, *weights = tensors
        space = _acquire(_ForwardSpace, *size)
        for buffer, value in ((space.keep, keep), (space.flat, flat), (space.gather, gather), (space.s, s_parts)):
            buffer.copy_(value)
        y, final = space.run(reset_steps, index, map0, tuple(weights[:5]), tuple(weights[5:]))  # type: ignore[arg-type]
        # The workspace stays with the graph (a backward pass with retain_graph=True may run again).
        ctx.size, ctx.reset_steps, ctx.lease = size, reset_steps, _Lease(space)
        ctx.save_for_backward(index, *weights)
        return y, final

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad_y: th.Tensor, grad_final: th.Tensor | None) -> tuple[th.Tensor | None, ...]:  # type: ignore[override]
        index, *weights = ctx.saved_tensors
        bwd = _acquire(_BackwardSpace, *ctx.size)
        grads = bwd.run(ctx.lease.space, ctx.reset_steps, index, grad_y, grad_final, tuple(weights[:5]), tuple(weights[5:]))
        _release(bwd)
        return (None, None, None, None, None, None, *grads)


def neural_map_recurrence(
    gru: bool,
    keep: th.Tensor,
    cells: th.Tensor,
    index: th.Tensor,
    taps: th.Tensor,
    s_all: th.Tensor,
    map0: th.Tensor,
    weights: dict[str, th.Tensor],
    reset_steps: list[bool],
    trace: bool = False,
) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
    """Run the recurrence; with autograd when a gradient is needed, else straight through.

    :param gru: whether the write is the GRU write (else the plain MLP write).
    :param keep: ``1 - episode_starts``, ``[T, B]``.
    :param cells: the written cell ``row * W + col`` per step and map, ``[T, B]`` (int64).
    :param index: :func:`im2col_index` of the map.
    :param taps: :func:`tap_outputs` of the map.
    :param s_all: the embedding ``s_t`` ``[T, B, S]``.
    :param map0: the map before step 0, channels-last ``[B, H, W, C]`` (any strides).
    :param weights: :func:`fused_weights`.
    :param reset_steps: per step, whether ``keep`` has a zero there (steps without skip the mask).
    :param trace: also return the context weights (only without a gradient).
    :return: ``o_t`` ``[T, B, 3C]``, the map after the last step ``[B, H * W, C]``, and the context
        weights ``[T, B, P]`` when ``trace`` (else None).
    """
    batch, height, width, channels = map0.shape
    cells_per_map = height * width
    envs = th.arange(batch, device=cells.device)
    flat = cells + envs * (cells_per_map + 1)
    outputs = index.numel() // 9
    tap = taps[cells]  # [T, B, 9]
    gather = th.where(tap < outputs, tap + envs.view(1, batch, 1) * outputs, batch * outputs).flatten(1)
    s_parts = th.nn.functional.linear(s_all, weights["s_weight"], weights["s_bias"])
    read = (weights["wc"], weights["bc"], weights["wl"], weights["bl"], weights["wq"])
    write = (weights["wg"], weights["wn"]) if gru else (weights["w1"], weights["w2"], weights["b2"])
    net = 0 if gru else weights["w1"].shape[0]
    size = (gru, s_all.shape[0], batch, (height, width), channels, read[0].shape[1], outputs, net, s_parts.dtype, s_parts.device)
    if th.is_grad_enabled() and not trace:
        y, final = _Recurrence.apply(size, reset_steps, keep, flat, gather, index, s_parts, map0, *read, *write)
        return y, final, None
    with th.no_grad():
        space = _acquire(_ForwardSpace, *size)
        for buffer, value in ((space.keep, keep), (space.flat, flat), (space.gather, gather), (space.s, s_parts)):
            buffer.copy_(value)
        y, final = space.run(reset_steps, index, map0, read, write)
        alpha = space.alpha.squeeze(-1).clone() if trace else None
        _release(space)
    return y, final, alpha
