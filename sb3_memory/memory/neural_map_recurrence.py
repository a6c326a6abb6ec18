"""The allocentric Neural Map's recurrence over a chunk, with a hand-written backward pass.

At the sizes PPO trains with (chunks ``[T=32..128, B=4..16]``, ``C=16`` channels, maps of 8 x 8 to
15 x 15) a step of the Neural Map is a few thousand multiply-adds per env, so its time is the fixed
cost of every tensor op, not arithmetic: the step-by-step autograd loop records ~60 autograd nodes
per step, and oneDNN's ``conv2d`` alone costs 100-400 us forward + backward per call at these sizes
(profiled on one CPU thread). This module runs the same equations (those of
:class:`~sb3_memory.memory.neural_map.NeuralMapMemory` without a controller, one read layer) with
17 ops per step forward and 17 backward, none of them over the whole map but the context read's:

* **incremental read**: a write changes one cell, so the read's conv output (3 x 3, stride 2,
  padding 1: at most four outputs see a cell) is computed in full once per chunk and then updated
  by each tap's weights times the written cell's change (one matmul and one ``index_add`` of nine
  rows per map); its backward pass carries the conv output's gradient instead of sending every
  step's read back to the whole map (measured, one thread: a chunk's forward + backward in
  0.87x the time of an im2col conv at every step for 8 x 8 maps, 0.51-0.68x for 15 x 15);
* the map is kept channels-last with one zero pad row, ``[B, H * W + 1, C]``: the first conv is one
  row gather (im2col, out-of-map taps read the pad row) and one matmul, and the context read, the
  cell read and the write are row operations; for up to 8 maps the context read's per-map products
  are single matmuls with block-diagonal weights (``bmm`` loops over the maps on CPU);
* the per-step buffers are laid out so that what one matmul reads is one contiguous slice (the
  written cell's change ``(w, m)``, the write's inputs ``(m, c, r)``, its pre-activations with the
  conv update's gradient), folding additions into the matmuls;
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

    The write reads ``(m, c, r)`` (cell, context, global read) of the loop's per-step buffer, and the
    GRU's candidate ``(c, r, reset * m)``, so the weights of the ``[s, r, c, m]`` inputs are split
    into the part on ``s`` (applied to all steps at once by the caller) and the part on those,
    columns reordered. The conv weight becomes ``[9 C, hidden]`` (rows ordered tap, channel: the im2col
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
    s, r = slice(None, state_dim), slice(state_dim, state_dim + channels)
    c, m = slice(state_dim + channels, state_dim + 2 * channels), slice(state_dim + 2 * channels, None)
    if gru:
        gates, candidate_in = writer.gates.weight, writer.candidate_in.weight
        weights["wg"] = th.cat((gates[:, m], gates[:, c], gates[:, r]), dim=1)  # columns (m, c, r)
        weights["wn"] = th.cat((candidate_in[:, c], candidate_in[:, r], writer.candidate_cell.weight), dim=1)  # (c, r, reset * m)
        weights["s_weight"] = th.cat((query.weight[:, s], gates[:, s], candidate_in[:, s]))
        weights["s_bias"] = th.cat((query.bias, writer.gates.bias, writer.candidate_in.bias))
    else:
        first, second = writer.net[0], writer.net[2]
        weights["w1"] = th.cat((first.weight[:, m], first.weight[:, c], first.weight[:, r]), dim=1)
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
#: Up to this many maps per call the context read's per-map products are one matmul over all maps
#: with block-diagonal weights (B^2 P C multiply-adds, one op); from here on ``bmm``, which loops over
#: the maps on CPU (measured, one thread: the matmul is 1.5-4x faster at B = 4, even at B = 16).
_BLOCK_DIAGONAL_MAX_BATCH = 8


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
    ``hidden`` channels, ``L`` conv outputs, the plain write's ``net`` units; dtype, device, and
    whether inference mode is on (its buffers cannot be written outside it)."""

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
        inference: bool,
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
    """The forward pass's buffers (kept for the backward pass) and their per-step views.

    Per step, ``X`` holds ``(w, m, c, r)`` (the written features, the cell before the write, the
    context and the global read) and, for the GRU write, ``reset * m``: the gates read ``(m, c, r)``,
    the candidate ``(c, r, reset * m)`` and the conv update ``(w, m)``, each a contiguous slice.
    """

    key: tuple[Any, ...]

    def __init__(self, *size: Any) -> None:
        super().__init__(*size)
        n_steps, batch, cells, channels, hidden, outputs = self.dims
        rows, c = cells + 1, channels
        # The call's inputs are copied in, so that their per-step views are made once too.
        self.s = self.empty(n_steps, batch, self.s_width)
        self.keep = self.empty(n_steps, batch)
        self.flat = self.empty(n_steps, batch, dtype=th.long)
        self.tap = self.empty(n_steps, batch, 9, dtype=th.long)
        self.tap_rows = self.empty(n_steps, batch * 9, dtype=th.long)
        self.env_rows = (th.arange(batch, device=self.device) * (outputs + 1)).view(batch, 1)
        self.maps = self.zeros(n_steps + 1, batch, rows, c)  # the pad rows stay zero
        # The conv output before its ReLU, [B, L + 1, hidden]: computed in full for the map before
        # step 0, then updated where a write changes it; row L of each map takes the updates of
        # taps that fall outside the map, and is never read.
        self.conv = self.zeros(batch, outputs + 1, hidden)
        self.cols0 = self.empty(batch, 9 * outputs, c)
        self.feat = self.empty(n_steps, batch, outputs * hidden)
        self.x = self.empty(n_steps, batch, (5 if self.gru else 4) * c)
        self.q = self.empty(n_steps, batch, c)
        self.update = self.empty(batch * 9, hidden)
        self.block = batch <= _BLOCK_DIAGONAL_MAX_BATCH
        if self.block:
            # The context weights of step t sit on the block diagonal of attention[t], [B, B (P + 1)]
            # (the rest stays zero): c = attention[t] @ the map's rows, one matmul for all maps; the
            # logits of all maps against all queries are one matmul too, the diagonal is theirs.
            stride = batch * (cells + 1)
            self.attention = self.zeros(n_steps, batch, stride)
            self.alpha = self.attention.as_strided((n_steps, batch, cells, 1), (batch * stride, stride + cells + 1, 1, 1))
            self.logits = self.empty(batch * (cells + 1), batch)
            self.v_logits = self.logits.as_strided((batch, cells), ((cells + 1) * batch + 1, batch))
        else:
            self.alpha = self.empty(n_steps, batch, cells, 1)
            self.logits = self.empty(batch, cells, 1)
        if self.gru:
            self.gates = self.empty(n_steps, batch, 2 * c)
            self.candidate = self.empty(n_steps, batch, c)
        else:
            self.net_hidden = self.empty(n_steps, batch, self.net)
        # Per-step views.
        s, x = self.s, self.x
        self.v_keep_maps = self.keep.view(n_steps, batch, 1, 1).unbind(0)
        self.v_keep_rows = self.keep.view(n_steps, batch, 1, 1).unbind(0)
        self.v_flat, self.v_tap_rows, self.v_qs = self.flat.unbind(0), self.tap_rows.unbind(0), s[..., :c].unbind(0)
        self.v_maps, self.v_map_rows = self.maps.unbind(0), self.maps.view(n_steps + 1, batch * rows, c).unbind(0)
        self.v_map_cells = self.maps[:, :, :cells].unbind(0)
        self.v_feat = self.feat.view(n_steps, batch, outputs, hidden).unbind(0)
        self.v_feat_rows = self.feat.unbind(0)
        self.v_x_w, self.v_x_m = x[..., :c].unbind(0), x[..., c : 2 * c].unbind(0)
        self.v_x_c_row, self.v_x_r = x[..., 2 * c : 3 * c].unsqueeze(2).unbind(0), x[..., 3 * c : 4 * c].unbind(0)
        self.v_x_wm, self.v_x_in = x[..., : 2 * c].unbind(0), x[..., c : 4 * c].unbind(0)
        self.v_q, self.v_q_cols, self.v_q_rows = self.q.unbind(0), self.q.unsqueeze(3).unbind(0), self.q.unsqueeze(2).unbind(0)
        self.v_alpha, self.v_alpha_rows = self.alpha.unbind(0), self.alpha.transpose(2, 3).unbind(0)
        if self.block:
            self.v_attention, self.v_alpha_2d = self.attention.unbind(0), self.alpha.squeeze(3).unbind(0)
            self.v_q_t, self.v_x_c = self.q.transpose(1, 2).unbind(0), x[..., 2 * c : 3 * c].unbind(0)
        if self.gru:
            self.v_x_rm, self.v_x_cand = x[..., 4 * c :].unbind(0), x[..., 2 * c :].unbind(0)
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
        n_steps, batch, cells, c, hidden, outputs = self.dims
        wc, bc, wl, bl, wq = read
        maps, conv, x = self.maps, self.conv, self.x
        maps[0, :, :cells].view(map0.shape).copy_(map0)
        if reset_steps[0]:
            maps[0].mul_(self.v_keep_maps[0])
        th.index_select(maps[0], 1, index, out=self.cols0)  # im2col of the first map
        conv_main = conv[:, :outputs]
        conv_main.copy_(th.addmm(bc, self.cols0.view(batch * outputs, 9 * c), wc).view(batch, outputs, hidden))
        if n_steps > 1:  # a single step (acting) updates nothing
            taps_weight = wc.view(9, c, hidden).transpose(0, 1).reshape(c, 9 * hidden)  # [C, 9 hidden]
            update_weight = th.cat((taps_weight, -taps_weight))  # (w, m) -> the change of the conv output
            th.add(self.tap.view(n_steps, batch, 9), self.env_rows, out=self.tap_rows.view(n_steps, batch, 9))
        if any(reset_steps[1:]):
            reset_bias = bc.expand(outputs, hidden)  # the conv output of an empty map
        update_rows, conv_rows = self.update.view(batch, 9 * hidden), conv.view(batch * (outputs + 1), hidden)
        if self.gru:
            wg, wn = write
            wg_t, wn_t = wg.t(), wn.t()
            gs, hs, gates, candidate = self.v_gs, self.v_hs, self.v_gates, self.v_candidate
            gate_r, gate_z, x_rm, x_cand = self.v_gate_r, self.v_gate_z, self.v_x_rm, self.v_x_cand
        else:
            w1, w2, b2 = write
            w1_t, w2_t = w1.t(), w2.t()
            ps, net = self.v_ps, self.v_net
        wl_t, wq_t = wl.t(), wq.t()
        keep_maps, keep_rows, flat, tap_rows, qs = self.v_keep_maps, self.v_keep_rows, self.v_flat, self.v_tap_rows, self.v_qs
        map_steps, map_rows, map_cells, feat, feat_rows = (
            self.v_maps,
            self.v_map_rows,
            self.v_map_cells,
            self.v_feat,
            self.v_feat_rows,
        )
        x_w, x_m, x_c_row, x_r, x_wm, x_in = self.v_x_w, self.v_x_m, self.v_x_c_row, self.v_x_r, self.v_x_wm, self.v_x_in
        q, q_cols, alpha, alpha_rows = self.v_q, self.v_q_cols, self.v_alpha, self.v_alpha_rows
        logits, update, block = self.logits, self.update, self.block
        if block:
            logits_diagonal, attention, alpha_2d, q_t, x_c = (
                self.v_logits,
                self.v_attention,
                self.v_alpha_2d,
                self.v_q_t,
                self.v_x_c,
            )
        for t in range(n_steps):
            if t > 0:
                map_steps[t].copy_(map_steps[t - 1])
                map_rows[t].index_copy_(0, flat[t - 1], x_w[t - 1])
                if reset_steps[t]:
                    map_steps[t].mul_(keep_maps[t])
                    # The conv output of an emptied map is the bias.
                    conv_main.mul_(keep_rows[t]).addcmul_(1 - keep_rows[t], reset_bias)
            # Global read: ReLU of the conv output, linear layer.
            th.clamp_min(conv_main, 0, out=feat[t])
            th.addmm(bl, feat_rows[t], wl_t, out=x_r[t])
            # Context read: the query's part on s is in qs.
            th.addmm(qs[t], x_r[t], wq_t, out=q[t])
            if block:
                th.mm(map_rows[t], q_t[t], out=logits)
                th.softmax(logits_diagonal, 1, out=alpha_2d[t])
                th.mm(attention[t], map_rows[t], out=x_c[t])
            else:
                th.bmm(map_cells[t], q_cols[t], out=logits)
                th.softmax(logits, 1, out=alpha[t])
                th.bmm(alpha_rows[t], map_cells[t], out=x_c_row[t])
            th.index_select(map_rows[t], 0, flat[t], out=x_m[t])
            if self.gru:
                th.addmm(gs[t], x_in[t], wg_t, out=gates[t]).sigmoid_()
                th.mul(gate_r[t], x_m[t], out=x_rm[t])
                th.addmm(hs[t], x_cand[t], wn_t, out=candidate[t]).tanh_()
                th.lerp(x_m[t], candidate[t], gate_z[t], out=x_w[t])
            else:
                th.addmm(ps[t], x_in[t], w1_t, out=net[t]).relu_()
                th.addmm(b2, net[t], w2_t, out=x_w[t])
            if t < n_steps - 1:
                # Incremental read: the write changes one cell by w - m, so the conv output changes by
                # each tap's weights times that, at the (at most four) outputs that read the cell.
                th.mm(x_wm[t], update_weight, out=update_rows)
                conv_rows.index_add_(0, tap_rows[t], update)
        map_steps[n_steps].copy_(map_steps[n_steps - 1])
        map_rows[n_steps].index_copy_(0, flat[n_steps - 1], x_w[n_steps - 1])
        y = th.cat((x[..., 3 * c : 4 * c], x[..., 2 * c : 3 * c], x[..., :c]), dim=-1)  # (r, c, w)
        return y, maps[n_steps, :, :cells].clone()


class _BackwardSpace(_Sizes):
    """The backward pass's buffers and their per-step views.

    Per step, ``E`` holds the gradients of the write's pre-activations (GRU: reset gate, update gate,
    candidate, and the cell through the interpolation; plain: the hidden layer), of the conv
    output's rows that the step's update changed (``G``), and of ``w`` from the outputs: one matmul
    of ``(G, grad w)`` gives ``dw``'s part from later steps, one of ``(pre-activations, G)`` the
    gradient of ``(m, c, r)``. ``Y`` holds that gradient and the query's: ``(r, q)`` is one matmul
    from the conv output's gradient.
    """

    key: tuple[Any, ...]

    def __init__(self, *size: Any) -> None:
        super().__init__(*size)
        n_steps, batch, cells, c, hidden, outputs = self.dims
        self.write_width = 4 * c if self.gru else self.net
        taps = 9 * hidden
        self.d_map = self.empty(batch, cells + 1, c)
        # The gradient of the conv output before its ReLU (rows L, where updates outside the map
        # went, stay zero) and of its bias through resets.
        self.d_conv = self.empty(batch, outputs + 1, hidden)
        self.d_conv_bias = self.empty(hidden)
        self.e = self.zeros(n_steps, batch, self.write_width + taps + c)  # the last step's G stays zero
        self.y = self.empty(n_steps, batch, 4 * c)  # (m, c, r, q)
        self.d_x_base = self.zeros(n_steps, batch, 3 * c)  # the gradient of (m, c, r) from the outputs
        self.d_w = self.empty(n_steps, batch, c)
        self.d_feat, self.relu_mask = self.empty(n_steps, batch, outputs * hidden), self.empty(n_steps, batch, outputs * hidden)
        self.block = batch <= _BLOCK_DIAGONAL_MAX_BATCH
        if self.block:  # as in the forward pass: the context read's products as block-diagonal matmuls
            self.d_alpha = self.empty(batch * (cells + 1), batch)
            self.v_d_alpha = self.d_alpha.as_strided((batch, cells), ((cells + 1) * batch + 1, batch))
            self.d_logits = self.zeros(batch, batch * (cells + 1))
            self.v_d_logits = self.d_logits.as_strided((batch, cells), (batch * (cells + 1) + cells + 1, 1))
            self.v_d_logits_col = self.v_d_logits.unsqueeze(2)
        else:
            self.d_alpha = self.empty(batch, cells, 1)
        e, y, ww = self.e, self.y, self.write_width
        self.v_e_g = e[..., ww : ww + taps].view(n_steps, batch, 9, hidden).unbind(0)
        self.v_e_g_w, self.v_e_in = e[..., ww:].unbind(0), e[..., : ww + taps].unbind(0)
        self.v_y_x, self.v_y_m = y[..., : 3 * c].unbind(0), y[..., :c].unbind(0)
        self.v_y_c_col, self.v_y_c_row = y[..., c : 2 * c].unsqueeze(3).unbind(0), y[..., c : 2 * c].unsqueeze(2).unbind(0)
        self.v_y_q_row, self.v_y_rq = y[..., 3 * c :].unsqueeze(2).unbind(0), y[..., 2 * c :].unbind(0)
        if self.block:
            self.v_y_c_t, self.v_y_q = y[..., c : 2 * c].transpose(1, 2).unbind(0), y[..., 3 * c :].unbind(0)
        self.v_d_x_base, self.v_d_w, self.v_d_w_rows = (
            self.d_x_base.unbind(0),
            self.d_w.unbind(0),
            self.d_w.unsqueeze(2).unbind(0),
        )
        self.v_d_feat, self.v_mask = self.d_feat.unbind(0), self.relu_mask.unbind(0)
        if self.gru:
            self.factors = self.empty(n_steps, batch, 3, c)
            self.reset_factor = self.empty(n_steps, batch, c)
            self.v_pre_znm, self.v_pre_n = e[..., c : 4 * c].view(n_steps, batch, 3, c).unbind(0), e[..., 2 * c : 3 * c].unbind(0)
            self.v_pre_r, self.v_pre_m = e[..., :c].unbind(0), e[..., 3 * c : 4 * c].unbind(0)
            self.v_factors, self.v_reset_factor = self.factors.unbind(0), self.reset_factor.unbind(0)
        else:
            self.net_mask = self.empty(n_steps, batch, self.net)
            self.v_d_net, self.v_net_mask = e[..., :ww].unbind(0), self.net_mask.unbind(0)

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
        n_steps, batch, cells, c, hidden, outputs = self.dims
        ww, taps = self.write_width, 9 * hidden
        wc, _, wl, _, wq = read
        self.e[..., ww + taps :].copy_(grad_y[..., 2 * c :])  # grad w
        self.d_x_base[..., c : 2 * c].copy_(grad_y[..., c : 2 * c])  # grad c
        self.d_x_base[..., 2 * c :].copy_(grad_y[..., :c])  # grad r
        d_map, d_conv, d_conv_bias = self.d_map.zero_(), self.d_conv.zero_(), self.d_conv_bias.zero_()
        if grad_final is not None:
            d_map[:, :cells] = grad_final
        d_map_rows, d_map_cells = d_map.view(batch * (cells + 1), c), d_map[:, :cells]
        d_conv_main = d_conv[:, :outputs]
        d_conv_flat = d_conv_main.view(batch, outputs * hidden)
        th.sign(fwd.feat, out=self.relu_mask)  # feat >= 0: its sign is the ReLU's derivative
        taps_weight_t = wc.view(9, c, hidden).transpose(0, 1).reshape(c, taps).t()  # [9 hidden, C]
        eye = th.eye(c, dtype=wc.dtype, device=wc.device)
        # (G, grad w) -> dw, and the update's share of (m, c, r): minus the taps' weights on m.
        later = th.cat((taps_weight_t, eye))
        update_back = th.cat((-taps_weight_t, taps_weight_t.new_zeros((taps, 2 * c))), dim=1)
        x_m = fwd.x[..., c : 2 * c]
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
                (wg, th.cat((zeros, wn[:, : 2 * c]), dim=1), th.cat((eye, zeros, zeros), dim=1), update_back)
            )  # (reset gate, update gate, candidate, cell, G) -> (m, c, r)
            u = wn[:, 2 * c :]
            pre_znm, pre_n, pre_r, pre_m = self.v_pre_znm, self.v_pre_n, self.v_pre_r, self.v_pre_m
            factors, reset_factor, d_w_rows, reset_t = self.v_factors, self.v_reset_factor, self.v_d_w_rows, fwd.v_gate_r
        else:
            w1, w2, _ = write
            back = th.cat((w1, update_back))  # (hidden layer, G) -> (m, c, r)
            th.sign(fwd.net_hidden, out=self.net_mask)
            d_net, net_mask = self.v_d_net, self.v_net_mask
        rq_weight = th.cat((wl, wq @ wl))  # (r, q) -> the conv output's gradient, before the ReLU's mask
        d_alpha, block = self.d_alpha, self.block
        if block:
            d_alpha_diagonal, d_logits, d_logits_all, d_logits_cols = (
                self.v_d_alpha,
                self.v_d_logits,
                self.d_logits,
                self.v_d_logits_col,
            )
            map_rows, alpha_2d, y_c_t, y_q = fwd.v_map_rows, fwd.v_alpha_2d, self.v_y_c_t, self.v_y_q
        keep_maps, keep_rows, flat = fwd.v_keep_maps, fwd.v_keep_rows, fwd.v_flat
        tap_index = fwd.tap.unsqueeze(3).expand(n_steps, batch, 9, hidden).unbind(0)
        map_cells, alpha, q_rows = fwd.v_map_cells, fwd.v_alpha, fwd.v_q_rows
        e_g, e_g_w, e_in = self.v_e_g, self.v_e_g_w, self.v_e_in
        y_x, y_m, y_c_col, y_c_row, y_q_row, y_rq = (
            self.v_y_x,
            self.v_y_m,
            self.v_y_c_col,
            self.v_y_c_row,
            self.v_y_q_row,
            self.v_y_rq,
        )
        d_x_base, d_w, d_feat, mask = self.v_d_x_base, self.v_d_w, self.v_d_feat, self.v_mask
        for t in range(n_steps - 1, -1, -1):
            # dw: the written cell's gradient in the next map (the write replaced the cell, so its
            # gradient before the write is only what the reads of step t give it, set below), the
            # later reads through the conv update (G) and the output.
            th.index_select(d_map_rows, 0, flat[t], out=d_w[t])
            if t < n_steps - 1:
                th.gather(d_conv, 1, tap_index[t], out=e_g[t])
            d_w[t].addmm_(e_g_w[t], later)
            if self.gru:
                th.mul(d_w_rows[t], factors[t], out=pre_znm[t])
                d_reset_cell = th.mm(pre_n[t], u)
                th.mul(d_reset_cell, reset_factor[t], out=pre_r[t])
                pre_m[t].addcmul_(d_reset_cell, reset_t[t])
            else:
                th.mm(d_w[t], w2, out=d_net[t]).mul_(net_mask[t])
            th.addmm(d_x_base[t], e_in[t], back, out=y_x[t])
            d_map_rows.index_copy_(0, flat[t], y_m[t])
            # Context read c = M^T alpha, alpha = softmax(M q).
            if block:
                th.mm(map_rows[t], y_c_t[t], out=d_alpha)
                d_logits.copy_(th._softmax_backward_data(d_alpha_diagonal, alpha_2d[t], 1, d_alpha.dtype))
                th.mm(d_logits_all, map_rows[t], out=y_q[t])
                d_logits_col = d_logits_cols
            else:
                th.bmm(map_cells[t], y_c_col[t], out=d_alpha)
                d_logits_col = th._softmax_backward_data(d_alpha, alpha[t], 1, d_alpha.dtype)
                th.bmm(d_logits_col.transpose(1, 2), map_cells[t], out=y_q_row[t])
            # Two outer products, elementwise: baddbmm loops over the batch at these sizes.
            d_map_cells.addcmul_(alpha[t], y_c_row[t])
            d_map_cells.addcmul_(d_logits_col, q_rows[t])
            # Global read and query: linear layers, ReLU.
            d_conv_flat.addcmul_(th.mm(y_rq[t], rq_weight, out=d_feat[t]), mask[t])
            if t > 0 and reset_steps[t]:
                d_map.mul_(keep_maps[t])
                d_conv_bias.add_(((1 - keep_rows[t]) * d_conv_main).sum((0, 1)))
                d_conv_main.mul_(keep_rows[t])
        # The conv output before step 0 is the full conv of the (reset) first map.
        d_conv0 = d_conv_main.reshape(batch * outputs, hidden)
        d_map.index_add_(1, index, th.mm(d_conv0, wc.t()).view(batch, 9 * outputs, c))
        if reset_steps[0]:
            d_map.mul_(keep_maps[0])

        def rows_of(tensor: th.Tensor) -> th.Tensor:
            return tensor.reshape(-1, tensor.shape[-1])

        x, e, d_q = fwd.x, self.e, self.y[..., 3 * c :]
        d_r = self.y[..., 2 * c : 3 * c] + d_q @ wq
        delta = x[..., :c] - x[..., c : 2 * c]  # the written cell's change: the last step's G is zero
        d_taps = rows_of(delta).t() @ rows_of(e[..., ww : ww + taps])  # [C, 9 hidden]
        grads = [
            d_map[:, :cells].clone().view(batch, *self.map_shape, c),  # map0
            rows_of(fwd.cols0.view(batch * outputs, 9 * c)).t() @ d_conv0
            + d_taps.view(c, 9, hidden).transpose(0, 1).reshape(-1, hidden),
            d_conv0.sum(0) + d_conv_bias,  # bc
            rows_of(d_r).t() @ rows_of(fwd.feat),  # wl
            d_r.sum((0, 1)),  # bl
            rows_of(d_q).t() @ rows_of(x[..., 3 * c : 4 * c]),  # wq
        ]
        if self.gru:
            d_gates, d_candidate = e[..., : 2 * c], e[..., 2 * c : 3 * c]
            grad_s = th.cat((d_q, e[..., : 3 * c]), dim=-1)  # (query, reset gate, update gate, candidate)
            grads += [rows_of(d_gates).t() @ rows_of(x[..., c : 4 * c]), rows_of(d_candidate).t() @ rows_of(x[..., 2 * c :])]
        else:
            d_net_all = e[..., :ww]
            grad_s = th.cat((d_q, d_net_all), dim=-1)
            grads += [
                rows_of(d_net_all).t() @ rows_of(x[..., c : 4 * c]),  # w1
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
      written cell's row in the batch's flat rows, ``b * (P + 1) + cell``; ``tap`` ``[T, B, 9]``:
      per step, map and tap, the conv output that reads the written cell through the tap, ``L``
      where none does (:func:`tap_outputs`); ``index``: :func:`im2col_index`;
    * ``s_parts`` ``[T, B, ...]``: the parts on ``s`` (with their biases) of the query and of the
      write's gates and candidate (GRU) or first layer (plain); ``map0`` ``[B, H, W, C]``;
    * read weights ``wc, bc, wl, bl, wq`` and the write's ``wg, wn`` (GRU) or ``w1, w2, b2``
      (plain) of :func:`fused_weights`.

    Outputs: ``o_t = [r_t, c_t, w_t]`` ``[T, B, 3C]`` and the map after the last write ``[B, P, C]``.
    """

    @staticmethod
    def forward(ctx: Any, size: tuple[Any, ...], reset_steps: list[bool], *tensors: th.Tensor) -> tuple[th.Tensor, th.Tensor]:  # type: ignore[override]
        keep, flat, tap, index, s_parts, map0, *weights = tensors
        space = _acquire(_ForwardSpace, *size)
        for buffer, value in ((space.keep, keep), (space.flat, flat), (space.tap, tap), (space.s, s_parts)):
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
    s_parts = th.nn.functional.linear(s_all, weights["s_weight"], weights["s_bias"])
    read = (weights["wc"], weights["bc"], weights["wl"], weights["bl"], weights["wq"])
    write = (weights["wg"], weights["wn"]) if gru else (weights["w1"], weights["w2"], weights["b2"])
    net = 0 if gru else weights["w1"].shape[0]
    dims = (gru, s_all.shape[0], batch, (height, width), channels, read[0].shape[1], outputs, net)
    size = (*dims, s_parts.dtype, s_parts.device, th.is_inference_mode_enabled())
    if th.is_grad_enabled() and not trace:
        y, final = _Recurrence.apply(size, reset_steps, keep, flat, tap, index, s_parts, map0, *read, *write)
        return y, final, None
    with th.no_grad():
        space = _acquire(_ForwardSpace, *size)
        for buffer, value in ((space.keep, keep), (space.flat, flat), (space.tap, tap), (space.s, s_parts)):
            buffer.copy_(value)
        y, final = space.run(reset_steps, index, map0, read, write)
        alpha = space.alpha.squeeze(-1).clone() if trace else None
        _release(space)
    return y, final, alpha
