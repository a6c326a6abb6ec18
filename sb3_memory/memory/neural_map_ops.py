"""The operations of the Neural Map (thesis ch. 2), on batches of maps ``[B, C, H, W]``.

* :func:`read_cells` and :func:`write_cells`: the local read of the agent's cell and the update of
  eq. 2.4 (only that cell changes), one indexed gather / scatter per batch, not a loop over envs.
* :func:`context_read`: the soft-attention read of eq. 2.2.
* :func:`counter_transform`: the ego-centric map's shift by the agent's motion (eq. 2.6), cells
  that leave the map dropped and new cells zero; optionally the agent's turn as well.
* :class:`GlobalRead`: the conv net of the global read ``r_t``; :class:`PlainWrite` and
  :class:`GRUWrite`: the write networks ``f_w`` and eq. 2.3.
"""

from __future__ import annotations

import torch as th
from torch import nn
from torch.nn import functional as F


def read_cells(maps: th.Tensor, cells: th.Tensor) -> th.Tensor:
    """The features of one cell per map.

    :param maps: ``[B, C, H, W]``.
    :param cells: flat cell index ``row * W + col`` per map, ``[B]`` (int64).
    :return: ``[B, C]``.
    """
    batch, channels = maps.shape[:2]
    index = cells.view(batch, 1, 1).expand(batch, channels, 1)
    return maps.flatten(2).gather(2, index).squeeze(2)


def write_cells(maps: th.Tensor, cells: th.Tensor, features: th.Tensor) -> th.Tensor:
    """The maps with one cell per map replaced by ``features`` (eq. 2.4); the input is not modified.

    :param maps: ``[B, C, H, W]``.
    :param cells: flat cell index per map ``[B]`` (int64).
    :param features: ``[B, C]``.
    :return: ``[B, C, H, W]``.
    """
    batch, channels = maps.shape[:2]
    index = cells.view(batch, 1, 1).expand(batch, channels, 1)
    # Out of place: autograd keeps the old map for the gradient of the reads that came before.
    return maps.flatten(2).scatter(2, index, features.unsqueeze(2)).view_as(maps)


def context_read(maps: th.Tensor, query: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Soft attention over all cells (eq. 2.2): ``alpha = softmax(q . M^(x,y))``, ``c = sum alpha M^(x,y)``.

    :param maps: ``[B, C, H, W]``.
    :param query: ``[B, C]``.
    :return: ``c_t`` ``[B, C]`` and ``alpha`` ``[B, H, W]`` (sums to 1 per map).
    """
    flat = maps.flatten(2)  # [B, C, HW]
    weights = th.softmax(th.bmm(query.unsqueeze(1), flat).squeeze(1), dim=-1)  # [B, HW]
    context = th.bmm(flat, weights.unsqueeze(2)).squeeze(2)
    return context, weights.view(maps.shape[0], *maps.shape[2:])


def counter_transform(maps: th.Tensor, shift: th.Tensor, quarter_turns: th.Tensor | None = None) -> th.Tensor:
    """Move the map content by ``-shift`` (eq. 2.6), then turn it by ``-quarter_turns`` about the centre.

    ``shift[b] = (u, v)`` is the agent's motion in map cells (rows, columns) since the last step, so
    the feature that was at ``(a + u, b + v)`` is now at ``(a, b)``: the agent stays at the centre
    while the world moves. Cells whose source lies outside the map are zero (new, unseen space);
    features moved out of the map are dropped. With ``quarter_turns[b] = k`` the agent also turned
    ``k`` quarter turns clockwise after moving, and the map turns the other way, so that "up" stays
    the agent's forward direction (an agent-aligned frame; the thesis's ego map only translates).

    :param maps: ``[B, C, H, W]`` with odd ``H`` and ``W`` (a centre cell).
    :param shift: ``[B, 2]`` integer-valued (rows, columns).
    :param quarter_turns: ``[B]`` integer-valued, or None for no rotation.
    :return: ``[B, C, H, W]``.
    """
    batch, channels, height, width = maps.shape
    device = maps.device
    rows = th.arange(height, device=device).view(1, height, 1) - height // 2  # relative to the centre
    cols = th.arange(width, device=device).view(1, 1, width) - width // 2
    rows, cols = rows.expand(batch, height, width), cols.expand(batch, height, width)
    if quarter_turns is not None:
        # Express each new cell in the frame the agent had before its turn: a clockwise quarter
        # turn maps relative (row, col) to (col, -row) (what is ahead now was to the right before),
        # k turns to (cos row + sin col, cos col - sin row) with the cosine and sine of k quarter
        # turns, integers computed on the device (no host sync to branch on the turns).
        turns = quarter_turns.round().long().remainder(4).view(batch, 1, 1)
        cos, sin = (1 - turns % 2) * (1 - turns), (turns % 2) * (2 - turns)
        rows, cols = cos * rows + sin * cols, cos * cols - sin * rows
    shift = shift.round().long()
    src_rows = rows + height // 2 + shift[:, 0].view(batch, 1, 1)
    src_cols = cols + width // 2 + shift[:, 1].view(batch, 1, 1)
    inside = (src_rows >= 0) & (src_rows < height) & (src_cols >= 0) & (src_cols < width)
    index = (src_rows.clamp(0, height - 1) * width + src_cols.clamp(0, width - 1)).view(batch, 1, height * width)
    moved = maps.flatten(2).gather(2, index.expand(batch, channels, height * width))
    return (moved * inside.view(batch, 1, height * width).to(maps.dtype)).view_as(maps)


class GlobalRead(nn.Module):
    """The global read ``r_t = read(M_t)``: a conv net over the whole map, then a linear layer to ``C``.

    ``layers`` 3x3 convolutions with ReLU, the last of stride 2 (``C -> hidden -> ... -> hidden``),
    then ``Linear -> C``. One layer is the default: on CPU the read's convolutions are most of the
    Neural Map's cost (measured: a second layer doubles it at a 15 x 15 map).

    :param channels: map features ``C``.
    :param map_shape: ``(H, W)``.
    :param hidden: channels of the conv layers.
    :param layers: number of conv layers (>= 1).
    """

    def __init__(self, channels: int, map_shape: tuple[int, int], hidden: int = 16, layers: int = 1) -> None:
        super().__init__()
        if int(layers) < 1:
            raise ValueError(f"read_layers must be >= 1, got {layers!r}")
        height, width = map_shape
        convs = [nn.Conv2d(channels if i == 0 else hidden, hidden, 3, padding=1) for i in range(int(layers) - 1)]
        convs.append(nn.Conv2d(channels if layers == 1 else hidden, hidden, 3, stride=2, padding=1))
        self.convs = nn.ModuleList(convs)
        self.linear = nn.Linear(hidden * ((height + 1) // 2) * ((width + 1) // 2), channels)

    def forward(self, maps: th.Tensor) -> th.Tensor:
        """``[B, C, H, W] -> [B, C]``."""
        hidden = maps
        for conv in self.convs:
            hidden = F.relu(conv(hidden))
        return self.linear(hidden.flatten(1))


class PlainWrite(nn.Module):
    """``w = f_w([s, r, c, M^(x,y)])``: a two-layer MLP whose output replaces the cell.

    :param state_dim: size of ``s_t``; :param channels: map features ``C``; :param hidden: MLP units.
    """

    def __init__(self, state_dim: int, channels: int, hidden: int = 64) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(state_dim + 3 * channels, hidden), nn.ReLU(), nn.Linear(hidden, channels))

    def forward(self, s: th.Tensor, r: th.Tensor, c: th.Tensor, cell: th.Tensor) -> th.Tensor:
        """The new features of the cell ``[B, C]``."""
        return self.net(th.cat((s, r, c, cell), dim=-1))


class GRUWrite(nn.Module):
    """The GRU-based write of eq. 2.3: the cell's features are gated towards a candidate.

    ``r = sigma(W_r [s, r, c, m])``, ``z = sigma(W_z [s, r, c, m])``,
    ``w_hat = tanh(W_h [s, r, c] + U_h (r * m))``, ``w = (1 - z) * m + z * w_hat``.

    :param state_dim: size of ``s_t``; :param channels: map features ``C``.
    """

    def __init__(self, state_dim: int, channels: int) -> None:
        super().__init__()
        self.gates = nn.Linear(state_dim + 3 * channels, 2 * channels)  # [W_r; W_z]
        self.candidate_in = nn.Linear(state_dim + 2 * channels, channels)  # W_h
        self.candidate_cell = nn.Linear(channels, channels, bias=False)  # U_h

    def forward(self, s: th.Tensor, r: th.Tensor, c: th.Tensor, cell: th.Tensor) -> th.Tensor:
        """The new features of the cell ``[B, C]``."""
        inputs = th.cat((s, r, c), dim=-1)
        reset, update = th.sigmoid(self.gates(th.cat((inputs, cell), dim=-1))).chunk(2, dim=-1)
        candidate = th.tanh(self.candidate_in(inputs) + self.candidate_cell(reset * cell))
        return th.lerp(cell, candidate, update)
