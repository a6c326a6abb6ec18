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
* each buffer is allocated once per call and viewed per step through ``unbind`` (a view costs about
  half an op at these sizes), and the ops write into those views (``out=``).

The backward pass carries ``dM``, the gradient of the map after a step's write. At step ``t`` the
written cell passes its gradient to ``w_t`` and is then replaced by the gradient of the cell read
(the write overwrote the old value); the context read and the reset add theirs.

Weights arrive in the loop's layouts (see :func:`fused_weights`), computed from the module's
parameters with autograd, so the parameters, their names and saved models are those of the module.
"""

from __future__ import annotations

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


def _forward(
    gru: bool,
    reset_steps: list[bool],
    keep: th.Tensor,
    flat: th.Tensor,
    gather: th.Tensor,
    index: th.Tensor,
    qs: th.Tensor,
    map0: th.Tensor,
    read: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, th.Tensor],
    write: tuple[th.Tensor, ...],
) -> dict[str, th.Tensor]:
    """The recurrence without autograd; returns the outputs and every buffer the backward pass reads.

    Arguments as :class:`_Recurrence`.
    """
    n_steps, batch, channels = qs.shape
    cells = map0.shape[1]
    rows = cells + 1
    wc, bc, wl, bl, wq = read
    hidden = wc.shape[1]
    outputs = index.numel() // 9
    width_x = (4 if gru else 3) * channels
    maps = qs.new_empty((n_steps + 1, batch, rows, channels))
    maps[:, :, cells].zero_()
    maps[0, :, :cells].copy_(map0)
    if reset_steps[0]:
        maps[0].mul_(keep[0].view(batch, 1, 1))
    # The conv output before its ReLU, [B * L + 1, hidden]: computed in full for the map before
    # step 0, then updated in the rows that a write changes; the last row takes the updates of taps
    # that fall outside the map.
    conv = qs.new_zeros((batch * outputs + 1, hidden))
    conv_main = conv[:-1].view(batch, outputs * hidden)
    cols0 = th.index_select(maps[0], 1, index)  # im2col, [B, 9 L, C]
    th.addmm(bc, cols0.view(batch * outputs, 9 * channels), wc, out=conv[:-1])
    taps_weight = wc.view(9, channels, hidden).transpose(0, 1).reshape(channels, 9 * hidden)  # [C, 9 hidden]
    reset_bias = bc.repeat(outputs)  # the conv output of an empty map, [L * hidden]
    feat = qs.new_empty((n_steps, batch, outputs * hidden))
    x_all = qs.new_empty((n_steps, batch, width_x))
    q_all = qs.new_empty((n_steps, batch, channels))
    alpha = qs.new_empty((n_steps, batch, cells, 1))
    w_all = qs.new_empty((n_steps, batch, channels))
    delta = qs.new_zeros((n_steps, batch, channels))  # the last step's stays zero (no update after it)
    update = qs.new_empty((batch * 9, hidden))
    logits = qs.new_empty((batch, cells, 1))
    if gru:
        gs, hs, wg, wn = write
        gates = qs.new_empty((n_steps, batch, 2 * channels))
        candidate = qs.new_empty((n_steps, batch, channels))
        wg_t, wn_t = wg.t(), wn.t()
        gate_r, gate_z = gates[..., :channels].unbind(0), gates[..., channels:].unbind(0)
        gate_steps, candidate_steps, gs_steps, hs_steps = gates.unbind(0), candidate.unbind(0), gs.unbind(0), hs.unbind(0)
    else:
        ps, w1, w2, b2 = write
        net_hidden = qs.new_empty((n_steps, batch, w1.shape[0]))
        w1_t, w2_t = w1.t(), w2.t()
        net_steps, ps_steps = net_hidden.unbind(0), ps.unbind(0)
    wl_t, wq_t = wl.t(), wq.t()
    keep_maps, keep_rows = keep.view(n_steps, batch, 1, 1).unbind(0), keep.view(n_steps, batch, 1).unbind(0)
    map_steps, map_rows = maps.unbind(0), maps.view(n_steps + 1, batch * rows, channels).unbind(0)
    map_cells = maps[:, :, :cells].unbind(0)
    feat_rows = feat.unbind(0)
    x_m, x_r = x_all[..., :channels].unbind(0), x_all[..., channels : 2 * channels].unbind(0)
    x_c_row = x_all[..., 2 * channels : 3 * channels].unsqueeze(2).unbind(0)  # [B, 1, C]
    x_in, x_cand = x_all[..., : 3 * channels].unbind(0), x_all[..., channels:].unbind(0)
    x_rm = x_all[..., 3 * channels :].unbind(0)
    q_steps, q_cols = q_all.unbind(0), q_all.unsqueeze(3).unbind(0)
    alpha_steps, alpha_rows = alpha.unbind(0), alpha.transpose(2, 3).unbind(0)
    w_steps, delta_steps, qs_steps = w_all.unbind(0), delta.unbind(0), qs.unbind(0)
    flat_steps, gather_steps = flat.unbind(0), gather.unbind(0)
    update_rows = update.view(batch, 9 * hidden)
    for t in range(n_steps):
        if t > 0:
            map_steps[t].copy_(map_steps[t - 1])
            map_rows[t].index_copy_(0, flat_steps[t - 1], w_steps[t - 1])
            if reset_steps[t]:
                map_steps[t].mul_(keep_maps[t])
                # The conv output of an emptied map is the bias.
                conv_main.mul_(keep_rows[t]).addcmul_(1 - keep_rows[t], reset_bias)
        # Global read: ReLU of the conv output, linear layer.
        th.addmm(bl, th.clamp_min(conv_main, 0, out=feat_rows[t]), wl_t, out=x_r[t])
        # Context read: the query's part on s is in qs.
        th.addmm(qs_steps[t], x_r[t], wq_t, out=q_steps[t])
        th.bmm(map_cells[t], q_cols[t], out=logits)
        th.softmax(logits, 1, out=alpha_steps[t])
        th.bmm(alpha_rows[t], map_cells[t], out=x_c_row[t])
        th.index_select(map_rows[t], 0, flat_steps[t], out=x_m[t])
        if gru:
            th.addmm(gs_steps[t], x_in[t], wg_t, out=gate_steps[t]).sigmoid_()
            th.mul(gate_r[t], x_m[t], out=x_rm[t])
            th.addmm(hs_steps[t], x_cand[t], wn_t, out=candidate_steps[t]).tanh_()
            th.lerp(x_m[t], candidate_steps[t], gate_z[t], out=w_steps[t])
        else:
            th.addmm(ps_steps[t], x_in[t], w1_t, out=net_steps[t]).relu_()
            th.addmm(b2, net_steps[t], w2_t, out=w_steps[t])
        if t < n_steps - 1:
            # Incremental read: the write changes one cell by delta, so the conv output changes by
            # each tap's weights times delta, at the (at most four) outputs that read the cell.
            th.mm(th.sub(w_steps[t], x_m[t], out=delta_steps[t]), taps_weight, out=update_rows)
            conv.index_add_(0, gather_steps[t], update)
    map_steps[n_steps].copy_(map_steps[n_steps - 1])
    map_rows[n_steps].index_copy_(0, flat_steps[n_steps - 1], w_steps[n_steps - 1])
    out = {
        "y": th.cat((x_all[..., channels : 3 * channels], w_all), dim=-1),
        "final": maps[n_steps, :, :cells].clone(),
        "maps": maps,
        "cols0": cols0,
        "feat": feat,
        "x": x_all,
        "q": q_all,
        "alpha": alpha,
        "delta": delta,
    }
    if gru:
        out.update(gates=gates, candidate=candidate)
    else:
        out.update(net_hidden=net_hidden)
    return out


class _Recurrence(th.autograd.Function):
    """The recurrence over ``T`` steps with a hand-written backward pass through time.

    Inputs (``T`` steps, ``B`` maps, ``C`` channels, ``P = H * W`` cells, ``L`` conv outputs):

    * ``gru``: the write kind; ``reset_steps``: per step, whether any map is reset there;
    * ``keep`` ``[T, B]``: 0 where the map is emptied before the step; ``flat`` ``[T, B]``: the
      written cell's row in the batch's flat rows, ``b * (P + 1) + cell``; ``gather`` ``[T, B * 9]``:
      per step, map and tap, the row ``b * L + output`` of the conv output that reads the written
      cell through the tap, ``B * L`` where none does (:func:`tap_outputs`); ``index``: :func:`im2col_index`;
    * ``qs`` ``[T, B, C]``: the query's part on ``s`` (with its bias); ``map0`` ``[B, P, C]``;
    * read weights ``wc, bc, wl, bl, wq`` of :func:`fused_weights`;
    * the write: ``gs`` ``[T, B, 2C]``, ``hs`` ``[T, B, C]`` (the gates' and the candidate's parts
      on ``s``), ``wg``, ``wn`` (GRU); or ``ps`` ``[T, B, hidden]``, ``w1``, ``w2``, ``b2`` (plain).

    Outputs: ``o_t = [r_t, c_t, w_t]`` ``[T, B, 3C]`` and the map after the last write ``[B, P, C]``.
    """

    @staticmethod
    def forward(ctx: Any, gru: bool, reset_steps: list[bool], *tensors: th.Tensor) -> tuple[th.Tensor, th.Tensor]:  # type: ignore[override]
        keep, flat, gather, index, qs, map0, *weights = tensors
        out = _forward(gru, reset_steps, keep, flat, gather, index, qs, map0, tuple(weights[:5]), tuple(weights[5:]))  # type: ignore[arg-type]
        ctx.gru, ctx.reset_steps = gru, reset_steps
        write_saved = (out["gates"], out["candidate"]) if gru else (out["net_hidden"],)
        buffers = (out[name] for name in ("maps", "cols0", "feat", "x", "q", "alpha", "delta"))
        ctx.save_for_backward(keep, flat, gather, index, *buffers, *write_saved, *weights)
        return out["y"], out["final"]

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad_y: th.Tensor, grad_final: th.Tensor | None) -> tuple[th.Tensor | None, ...]:  # type: ignore[override]
        gru: bool = ctx.gru
        reset_steps: list[bool] = ctx.reset_steps
        saved = ctx.saved_tensors
        keep, flat, gather, index, maps, cols0, feat, x_all, q_all, alpha, delta = saved[:11]
        write_saved, weights = (saved[11:13], saved[13:]) if gru else (saved[11:12], saved[12:])
        wc, _, wl, _, wq = weights[:5]
        n_steps, batch, channels = q_all.shape
        cells = alpha.shape[2]
        rows, outputs, hidden = cells + 1, index.numel() // 9, wc.shape[1]

        d_map = q_all.new_zeros((batch, rows, channels))
        if grad_final is not None:
            d_map[:, :cells] = grad_final
        d_map_rows, d_map_cells = d_map.view(batch * rows, channels), d_map[:, :cells]
        # The gradient of the conv output before its ReLU, [B * L + 1, hidden] (the last row, where
        # the updates outside the map went, stays zero).
        d_conv = q_all.new_zeros((batch * outputs + 1, hidden))
        d_conv_main = d_conv[:-1].view(batch, outputs * hidden)
        d_conv_bias = q_all.new_zeros((hidden,))
        taps_weight_t = wc.view(9, channels, hidden).transpose(0, 1).reshape(channels, 9 * hidden).t()  # [9 hidden, C]
        d_update = q_all.new_zeros((n_steps, batch * 9, hidden))  # the conv output's gradient at each update
        # The gradient of X = (m, r, c) that comes from the outputs o_t = [r, c, w]; the loop adds the rest.
        d_x_base = q_all.new_zeros((n_steps, batch, 3 * channels))
        d_x_base[..., channels:] = grad_y[..., : 2 * channels]
        d_x = q_all.new_empty((batch, 3 * channels))
        d_x_m, d_x_r = d_x[:, :channels], d_x[:, channels : 2 * channels]
        d_x_c_col, d_x_c_row = d_x[:, 2 * channels :].unsqueeze(2), d_x[:, 2 * channels :].unsqueeze(1)
        d_w, d_q, d_r = (q_all.new_empty((n_steps, batch, channels)) for _ in range(3))
        d_feat = th.empty_like(feat)
        d_alpha = q_all.new_empty((batch, cells, 1))
        relu_mask = (feat > 0).to(feat.dtype)
        x_m = x_all[..., :channels]
        if gru:
            gates, candidate = write_saved
            wg, wn = weights[7:9]  # after gs, hs
            reset, update = gates[..., :channels], gates[..., channels:]
            # dw times these gives the gradients of the update gate's and the candidate's
            # pre-activations and of the cell through the interpolation; their derivatives are
            # known from the forward pass, so they are computed for all steps at once.
            factors = th.stack(
                (
                    (candidate - x_m) * update * (1 - update),
                    update * (1 - candidate * candidate),
                    1 - update,
                ),
                dim=2,
            )  # [T, B, 3, C]
            reset_factor = x_m * reset * (1 - reset)
            # d_pre holds (reset gate, update gate, candidate, cell) gradients per step; one matmul
            # with this block matrix turns it into the gradient of X = (m, r, c).
            d_pre = q_all.new_empty((n_steps, batch, 4, channels))
            zeros = q_all.new_zeros((channels, channels))
            back = th.cat(
                (
                    wg,
                    th.cat((zeros, wn[:, : 2 * channels]), dim=1),
                    th.cat((th.eye(channels, dtype=q_all.dtype, device=q_all.device), zeros, zeros), dim=1),
                )
            )  # [4C, 3C]
            u = wn[:, 2 * channels :]
            pre_znm, pre_n, pre_r, pre_m = (d_pre[:, :, 1:], d_pre[:, :, 2], d_pre[:, :, 0], d_pre[:, :, 3])
            pre_znm_steps, pre_n_steps, pre_r_steps, pre_m_steps = (v.unbind(0) for v in (pre_znm, pre_n, pre_r, pre_m))
            pre_flat, factor_steps = d_pre.view(n_steps, batch, 4 * channels).unbind(0), factors.unbind(0)
            reset_steps_t, reset_factor_steps = reset.unbind(0), reset_factor.unbind(0)
            d_w_rows = d_w.unsqueeze(2).unbind(0)
        else:
            (net_hidden,) = write_saved
            w1, w2 = weights[6:8]  # after ps
            d_net = th.empty_like(net_hidden)
            net_mask = (net_hidden > 0).to(net_hidden.dtype).unbind(0)
            d_net_steps = d_net.unbind(0)

        keep_maps, keep_rows = keep.view(n_steps, batch, 1, 1).unbind(0), keep.view(n_steps, batch, 1).unbind(0)
        map_cells = maps[:, :, :cells].unbind(0)
        alpha_steps, q_rows = alpha.unbind(0), q_all.unsqueeze(2).unbind(0)
        d_q_rows, d_w_steps, d_q_steps, d_r_steps = d_q.unsqueeze(2).unbind(0), d_w.unbind(0), d_q.unbind(0), d_r.unbind(0)
        d_feat_steps, mask_steps = d_feat.unbind(0), relu_mask.unbind(0)
        grad_w_steps, d_x_base_steps, flat_steps = grad_y[..., 2 * channels :].unbind(0), d_x_base.unbind(0), flat.unbind(0)
        gather_steps, d_update_steps = gather.unbind(0), d_update.unbind(0)
        d_update_rows = d_update.view(n_steps, batch, 9 * hidden).unbind(0)
        for t in range(n_steps - 1, -1, -1):
            # The written cell's gradient goes to w_t; the write replaced it, so the cell's
            # gradient before the write is only what the reads of step t give it (set below).
            th.index_select(d_map_rows, 0, flat_steps[t], out=d_w_steps[t]).add_(grad_w_steps[t])
            if t < n_steps - 1:
                # The later reads see the write through the conv output's update by delta = w - m.
                th.index_select(d_conv, 0, gather_steps[t], out=d_update_steps[t])
                d_w_steps[t].addmm_(d_update_rows[t], taps_weight_t)
            if gru:
                th.mul(d_w_rows[t], factor_steps[t], out=pre_znm_steps[t])
                d_reset_cell = th.mm(pre_n_steps[t], u)
                th.mul(d_reset_cell, reset_factor_steps[t], out=pre_r_steps[t])
                pre_m_steps[t].addcmul_(d_reset_cell, reset_steps_t[t])
                th.addmm(d_x_base_steps[t], pre_flat[t], back, out=d_x)
            else:
                th.mm(d_w_steps[t], w2, out=d_net_steps[t]).mul_(net_mask[t])
                th.addmm(d_x_base_steps[t], d_net_steps[t], w1, out=d_x)
            if t < n_steps - 1:
                d_x_m.addmm_(d_update_rows[t], taps_weight_t, alpha=-1)
            d_map_rows.index_copy_(0, flat_steps[t], d_x_m)
            # Context read c = M^T alpha, alpha = softmax(M q).
            th.bmm(map_cells[t], d_x_c_col, out=d_alpha)
            d_logits = th._softmax_backward_data(d_alpha, alpha_steps[t], 1, d_alpha.dtype)
            th.bmm(d_logits.transpose(1, 2), map_cells[t], out=d_q_rows[t])
            # Two outer products, elementwise: baddbmm loops over the batch at these sizes.
            d_map_cells.addcmul_(alpha_steps[t], d_x_c_row)
            d_map_cells.addcmul_(d_logits, q_rows[t])
            th.addmm(d_x_r, d_q_steps[t], wq, out=d_r_steps[t])
            # Global read: linear layer, ReLU.
            d_conv_main.addcmul_(th.mm(d_r_steps[t], wl, out=d_feat_steps[t]), mask_steps[t])
            if t > 0 and reset_steps[t]:
                d_map.mul_(keep_maps[t])
                d_conv_bias.add_(((1 - keep_rows[t]) * d_conv_main).view(-1, hidden).sum(0))
                d_conv_main.mul_(keep_rows[t])
        # The conv output before step 0 is the full conv of the (reset) first map.
        d_conv0 = d_conv[:-1]
        d_map.index_add_(1, index, th.mm(d_conv0, wc.t()).view(batch, 9 * outputs, channels))
        if reset_steps[0]:
            d_map.mul_(keep_maps[0])

        def rows_of(tensor: th.Tensor, width: int) -> th.Tensor:
            return tensor.reshape(-1, width)

        d_taps = rows_of(delta, channels).t() @ rows_of(d_update, 9 * hidden)  # [C, 9 hidden]
        grads = [
            d_q,  # qs
            d_map[:, :cells].clone(),  # map0
            rows_of(cols0, 9 * channels).t() @ d_conv0 + d_taps.view(channels, 9, hidden).transpose(0, 1).reshape(-1, hidden),
            d_conv0.sum(0) + d_conv_bias,  # bc
            rows_of(d_r, channels).t() @ rows_of(feat, feat.shape[-1]),  # wl
            d_r.sum((0, 1)),  # bl
            rows_of(d_q, channels).t() @ rows_of(x_all[..., channels : 2 * channels], channels),  # wq
        ]
        if gru:
            d_gates, d_candidate = d_pre[:, :, :2].reshape(n_steps, batch, 2 * channels), d_pre[:, :, 2]
            grads += [
                d_gates,  # gs
                d_candidate,  # hs
                rows_of(d_gates, 2 * channels).t() @ rows_of(x_all[..., : 3 * channels], 3 * channels),  # wg
                rows_of(d_candidate, channels).t() @ rows_of(x_all[..., channels:], 3 * channels),  # wn
            ]
        else:
            grads += [
                d_net,  # ps
                rows_of(d_net, d_net.shape[-1]).t() @ rows_of(x_all, 3 * channels),  # w1
                rows_of(d_w, channels).t() @ rows_of(net_hidden, net_hidden.shape[-1]),  # w2
                d_w.sum((0, 1)),  # b2
            ]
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
    :param map0: the map before step 0, channels-last ``[B, P, C]``.
    :param weights: :func:`fused_weights`.
    :param reset_steps: per step, whether ``keep`` has a zero there (steps without skip the mask).
    :param trace: also return the context weights (only without a gradient).
    :return: ``o_t`` ``[T, B, 3C]``, the map after the last step ``[B, P, C]``, and the context
        weights ``[T, B, P]`` when ``trace`` (else None).
    """
    batch, cells_per_map, channels = map0.shape
    envs = th.arange(batch, device=cells.device)
    flat = cells + envs * (cells_per_map + 1)
    outputs = index.numel() // 9
    tap = taps[cells]  # [T, B, 9]
    gather = th.where(tap < outputs, tap + envs.view(1, batch, 1) * outputs, batch * outputs).flatten(1)
    s_parts = th.nn.functional.linear(s_all, weights["s_weight"], weights["s_bias"])
    if gru:
        qs, gs, hs = s_parts.split((channels, 2 * channels, channels), dim=-1)
        write: tuple[th.Tensor, ...] = (gs, hs, weights["wg"], weights["wn"])
    else:
        qs, ps = s_parts.split((channels, s_parts.shape[-1] - channels), dim=-1)
        write = (ps, weights["w1"], weights["w2"], weights["b2"])
    read = (weights["wc"], weights["bc"], weights["wl"], weights["bl"], weights["wq"])
    if th.is_grad_enabled() and not trace:
        y, final = _Recurrence.apply(gru, reset_steps, keep, flat, gather, index, qs, map0, *read, *write)
        return y, final, None
    with th.no_grad():
        out = _forward(gru, reset_steps, keep, flat, gather, index, qs, map0, read, write)
    return out["y"], out["final"], out["alpha"].squeeze(-1) if trace else None
