"""Neural Map and ego-centric Neural Map memories (thesis ch. 2) on the memory protocol.

A Neural Map is a ``C x H x W`` feature map per env, written at the agent's cell and read as a
whole (eq. 2.1)::

    r_t = read(M_t)                      a conv net over the map           -> [B, C]
    c_t = context(M_t, q_t)              q_t = W [s_t, r_t], soft attention -> [B, C]
    w   = write(s_t, r_t, c_t, M_t^(x,y))  plain MLP or the GRU write of eq. 2.3
    M_{t+1} = M_t with cell (x, y) replaced by w (eq. 2.4)
    o_t = [r_t, c_t, w]                  the memory's output               -> [B, 3C]

``s_t`` is a learned embedding ``ReLU(Linear(features))``. With ``controller=True`` (eq. 2.8, the
"Controller NMap" of the Doom tasks) an LSTM cell aggregates ``[s_t, r_t, c_{t-1}]`` and its hidden
state is the query: ``q_t = W h_t``.

* :class:`NeuralMapMemory` (allocentric): the cell is ``psi(position)``, the agent's map position
  from the observation key ``"position"`` (``envs`` with ``position_signals=True``; see
  :mod:`sb3_memory.envs.base`), linearly downsampled when the map is smaller than the maze.
* :class:`EgoNeuralMapMemory` (eq. 2.5-2.7): the map is counter-transformed by the agent's motion
  every step and written only at its centre; it reads ``"ego_motion"`` (and ``"heading"`` in the
  thesis's world-aligned frame), never the position. It spans twice the maze (``2 n - 1`` cells per
  side), so that the whole maze fits whatever the start.

State: ``{"map": [B, C, H, W]}``, plus ``"h"``, ``"c"`` ``[B, controller_size]`` and ``"context"``
``[B, C]`` (the previous context read) with a controller. Episode starts zero the state. The
allocentric map may come back in the ``channels_last`` memory format (same shape and values).

Cost: the recurrence through the map is a loop over the steps of a chunk (every read depends on the
writes before it), batched over envs. The allocentric map without a controller and with one read
layer runs it as the fused loop of :mod:`~sb3_memory.memory.neural_map_recurrence` (an incremental
read and a hand-written backward pass, the same numbers); every other option runs the step loop
under autograd (one conv net call, one ``bmm`` and one scatter per step). MemoryPPO stores the state
at chunk starts only: ``4 C H W`` bytes per env and memory per chunk (``C=16``, a 15 x 15 map:
14.4 kB per env, 225 B per env step at ``seq_len=64``).

Introspection: :meth:`NeuralMapMemory.trace` returns, for every step, the context attention
``alpha_t`` ``[T, B, H, W]`` and the written cell ``[T, B, 2]``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from sb3_memory.memory.base import Memory, State
from sb3_memory.memory.neural_map_ops import (
    GlobalRead,
    GRUWrite,
    PlainWrite,
    context_read,
    counter_transform,
    read_cells,
    write_cells,
)
from sb3_memory.memory.neural_map_recurrence import fused_weights, im2col_index, neural_map_recurrence, tap_outputs
from sb3_memory.observation_keys import EGO_MOTION_KEY, HEADING_KEY, HEADING_STEPS, POSITION_KEY

WRITES = ("gru", "plain")


def _box(observation_space: spaces.Space | None, key: str, shape: tuple[int, ...], memory: str) -> spaces.Box:
    """The Box of ``key`` in a Dict observation space, or a ValueError that says how to get one."""
    found = observation_space.spaces.get(key) if isinstance(observation_space, spaces.Dict) else None
    if not isinstance(found, spaces.Box) or tuple(found.shape) != shape:
        keys = sorted(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else None
        raise ValueError(
            f"{memory} reads the observation entry {key!r}, a Box of shape {shape}, but the observation space "
            f"{'has the keys ' + str(keys) if keys is not None else 'is not a Dict'}: build the env with "
            "position_signals=True (e.g. gym.make('sb3_memory/GoalSearch-v0', position_signals=True)) and use a "
            "NeuralMapPolicy or EgoNeuralMapPolicy"
        )
    return found


class NeuralMapMemory(Memory):
    """The allocentric Neural Map: writes at the agent's map cell, read by conv net and soft attention.

    Pass the options through a policy as ``policy_kwargs=dict(memory_kwargs=dict(map_size=8, ...))``.

    :param input_dim: size ``D`` of the features.
    :param observation_space: the policy's observation space, a Dict with ``"position"`` ``Box(2,)``
        (rows, columns of a grid, from ``low`` to ``high``).
    :param map_size: ``H = W`` of the map (int) or ``(H, W)``; default the extent of the position
        space (one map cell per maze cell). Smaller maps downsample: ``psi`` maps the cells of the
        position space evenly onto the map's.
    :param channels: map features ``C``.
    :param state_dim: size of the embedding ``s_t``.
    :param write: ``"gru"`` (eq. 2.3, default) or ``"plain"`` (an MLP that replaces the cell).
    :param controller: an LSTM cell produces the query (eq. 2.8).
    :param controller_size: hidden units of that LSTM.
    :param read_channels: channels of the global read's conv layers.
    :param read_layers: conv layers of the global read (see :class:`~sb3_memory.memory.neural_map_ops.GlobalRead`).
    """

    reads_observation: ClassVar[bool] = True
    #: Whether the map can run the fused recurrence of :mod:`~sb3_memory.memory.neural_map_recurrence`
    #: (it writes at cells known from the side inputs and does not move; no controller, one read layer).
    fused_recurrence: ClassVar[bool] = True
    position_low: th.Tensor  # buffers: the low corner of the position space, [2]
    cells_per_map_cell: th.Tensor  # the maze cells per map cell along rows and columns, [2]
    map_limit: th.Tensor  # the last map row and column, [2] (int64)
    im2col: th.Tensor  # the fused read's conv taps (im2col_index), [L * 9] (int64)
    conv_taps: th.Tensor  # and their inverse (tap_outputs), [H * W, 9] (int64)

    def __init__(
        self,
        input_dim: int,
        *,
        observation_space: spaces.Space | None = None,
        map_size: int | tuple[int, int] | None = None,
        channels: int = 16,
        state_dim: int = 64,
        write: str = "gru",
        controller: bool = False,
        controller_size: int = 128,
        read_channels: int = 16,
        read_layers: int = 1,
    ) -> None:
        super().__init__(input_dim)
        if write not in WRITES:
            raise ValueError(f"unknown write {write!r}; choose one of {list(WRITES)}")
        for name, value in (("channels", channels), ("state_dim", state_dim), ("controller_size", controller_size)):
            if int(value) < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.channels, self.state_dim, self.write_kind = int(channels), int(state_dim), write
        self.controller_size = int(controller_size) if controller else 0
        self.map_shape = self._configure(observation_space, map_size)
        if min(self.map_shape) < 1:
            raise ValueError(f"map_size must be positive, got {map_size!r}")
        self.embed = nn.Linear(self.input_dim, self.state_dim)
        self.read = GlobalRead(self.channels, self.map_shape, int(read_channels), int(read_layers))
        if controller:
            self.controller = nn.LSTMCell(self.state_dim + 2 * self.channels, self.controller_size)
            self.query = nn.Linear(self.controller_size, self.channels)
        else:
            self.query = nn.Linear(self.state_dim + self.channels, self.channels)
        self.writer: nn.Module = (GRUWrite if write == "gru" else PlainWrite)(self.state_dim, self.channels)
        self.output_dim = 3 * self.channels
        # Constants are non-persistent buffers: they follow .to(device) and stay out of saved models.
        self.register_buffer("map_limit", th.tensor(self.map_shape) - 1, persistent=False)
        self.fused = self.fused_recurrence and not controller and int(read_layers) == 1
        if self.fused:
            self.register_buffer("im2col", im2col_index(self.map_shape), persistent=False)
            self.register_buffer("conv_taps", tap_outputs(self.map_shape), persistent=False)

    # --- what differs between the allocentric and the ego-centric map ---------------------------

    def _configure(self, observation_space: spaces.Space | None, map_size: int | tuple[int, int] | None) -> tuple[int, int]:
        """Check the observation space, set :attr:`side_inputs`; return the map shape ``(H, W)``."""
        box = _box(observation_space, POSITION_KEY, (2,), type(self).__name__)
        self.side_inputs = (POSITION_KEY,)
        low, high = th.as_tensor(box.low, dtype=th.float32), th.as_tensor(box.high, dtype=th.float32)
        if not (th.isfinite(low).all() and th.isfinite(high).all()):
            raise ValueError("the 'position' space must be bounded (finite low and high) to be mapped onto the map")
        extent = high - low + 1  # grid cells per axis
        shape = tuple(int(v) for v in extent.round()) if map_size is None else _pair(map_size)
        self.register_buffer("position_low", low, persistent=False)
        self.register_buffer("cells_per_map_cell", extent / th.tensor(shape, dtype=th.float32), persistent=False)
        return shape  # type: ignore[return-value]

    def _locate(self, memory: dict[str, th.Tensor], side: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """The map to read and the cell to write at one step: ``psi(position)``, clipped to the map.

        :param memory: the state at this step (subclasses may update entries other than ``"map"``).
        :param side: ``{"position": [B, 2]}``.
        :return: the map ``[B, C, H, W]`` and the cells ``[B, 2]`` (int64 rows, columns).
        """
        return memory["map"], self._cells(side[POSITION_KEY])

    def _cells(self, position: th.Tensor) -> th.Tensor:
        """``psi(position)``, clipped to the map: ``[..., 2]`` positions to int64 rows, columns.

        A position names a grid cell, which spans ``[p - 1/2, p + 1/2)``: so a position off by less than
        half a cell (the drift of :class:`~sb3_memory.wrappers.OdometryNoise`, an estimate) still writes in
        the agent's cell. Flooring ``p`` itself would move any negative error, however small, to the
        neighbouring cell: half the writes of a noisy integer position.
        """
        cells = ((position - self.position_low + 0.5) / self.cells_per_map_cell).floor().long()
        return th.minimum(cells.clamp(min=0), self.map_limit)

    # --- the protocol ---------------------------------------------------------------------------

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> dict[str, th.Tensor]:
        """Zeros: ``map`` ``[B, C, H, W]``; with a controller ``h``, ``c`` ``[B, controller_size]`` and ``context`` ``[B, C]``."""
        state = {"map": th.zeros(batch_size, self.channels, *self.map_shape, device=device)}
        if self.controller_size:
            state["h"] = th.zeros(batch_size, self.controller_size, device=device)
            state["c"] = th.zeros(batch_size, self.controller_size, device=device)
            state["context"] = th.zeros(batch_size, self.channels, device=device)
        return state

    def _check(self, x: th.Tensor, state: State, episode_starts: th.Tensor, side: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
        if x.dim() != 3 or x.shape[-1] != self.input_dim:
            raise ValueError(f"x must have shape [T, B, {self.input_dim}] (input_dim), got {list(x.shape)}")
        n_steps, batch = x.shape[:2]
        expected = self.initial_state(0)
        if not isinstance(state, dict) or set(state) != set(expected):
            raise ValueError(f"the {type(self).__name__} state is a dict with keys {sorted(expected)}; start from initial_state")
        for key, value in state.items():
            shape = [batch, *expected[key].shape[1:]]
            if list(value.shape) != shape:
                raise ValueError(f"state[{key!r}] must have shape {shape} (B = x.shape[1]), got {list(value.shape)}")
        if list(episode_starts.shape) != [n_steps, batch]:
            raise ValueError(f"episode_starts must have shape [T, B] = {[n_steps, batch]}, got {list(episode_starts.shape)}")
        missing = [key for key in self.side_inputs if key not in side]
        if missing:
            raise ValueError(f"{type(self).__name__}.forward needs the side inputs {list(self.side_inputs)}; missing {missing}")
        for key in self.side_inputs:
            if side[key].shape[:2] != (n_steps, batch):
                raise ValueError(
                    f"side input {key!r} must be time-major [T, B, ...] = [{n_steps}, {batch}, ...], got {list(side[key].shape)}"
                )
        return state

    def _run(
        self, x: th.Tensor, state: State, episode_starts: th.Tensor, side: dict[str, th.Tensor], trace: bool
    ) -> tuple[th.Tensor, dict[str, th.Tensor], dict[str, th.Tensor]]:
        """The recurrence over the ``T`` steps; ``trace`` also collects attention and written cells."""
        memory = self._check(x, state, episode_starts, side)
        if self.fused:
            return self._run_fused(x, memory, episode_starts, side, trace)
        return self._run_steps(x, memory, episode_starts, side, trace)

    def _run_fused(
        self, x: th.Tensor, memory: dict[str, th.Tensor], episode_starts: th.Tensor, side: dict[str, th.Tensor], trace: bool
    ) -> tuple[th.Tensor, dict[str, th.Tensor], dict[str, th.Tensor]]:
        """:meth:`_run` by the fused recurrence (hand-written backward pass); the same numbers as :meth:`_run_steps`."""
        n_steps, batch = x.shape[:2]
        maps = memory["map"]
        s_all = F.relu(F.linear(x, self.embed.weight, self.embed.bias))  # [T, B, state_dim]
        starts = episode_starts.to(x.dtype)
        # One host sync per chunk, none when acting (T = 1): steps without a reset skip the mask.
        reset_steps = [True] if n_steps == 1 else (starts != 0).any(dim=1).tolist()
        cells = self._cells(side[POSITION_KEY])  # [T, B, 2]
        weights = fused_weights(self.read, self.query, self.writer, self.state_dim, self.write_kind == "gru")
        y, final, alpha = neural_map_recurrence(
            self.write_kind == "gru",
            1.0 - starts,
            cells[..., 0] * self.map_shape[1] + cells[..., 1],
            self.im2col,
            self.conv_taps,
            s_all,
            maps.permute(0, 2, 3, 1),  # channels-last [B, H, W, C]: a view of a map this loop returned
            weights,
            reset_steps,
            trace=trace,
        )
        # [B, C, H, W] in the channels_last memory format: a view, no copy, and the next call's input as is.
        new_map = final.view(batch, *self.map_shape, self.channels).permute(0, 3, 1, 2)
        info = {"attention": alpha.view(n_steps, batch, *self.map_shape), "written_cell": cells} if alpha is not None else {}
        return y, {"map": new_map}, info

    def _run_steps(
        self, x: th.Tensor, state: dict[str, th.Tensor], episode_starts: th.Tensor, side: dict[str, th.Tensor], trace: bool
    ) -> tuple[th.Tensor, dict[str, th.Tensor], dict[str, th.Tensor]]:
        """:meth:`_run` step by step under autograd: every option (the controller, ego maps, deeper reads)."""
        memory = dict(state)
        s_all = F.relu(F.linear(x, self.embed.weight, self.embed.bias))  # [T, B, state_dim]
        keep_all = (1.0 - episode_starts.to(x.dtype)).unsqueeze(-1)  # [T, B, 1]
        width = self.map_shape[1]
        outputs, attention, written = [], [], []
        for t in range(x.shape[0]):
            keep = keep_all[t]
            # Reset at an episode start: the state becomes the initial (zero) state before the step.
            memory = {key: value * keep.view(-1, *([1] * (value.dim() - 1))) for key, value in memory.items()}
            maps, cells = self._locate(memory, {key: value[t] for key, value in side.items()})
            s = s_all[t]
            r = self.read(maps)
            if self.controller_size:
                h, c = self.controller(th.cat((s, r, memory["context"]), dim=-1), (memory["h"], memory["c"]))
                memory["h"], memory["c"] = h, c
                query = self.query(h)
            else:
                query = self.query(th.cat((s, r), dim=-1))
            context, alpha = context_read(maps, query)
            flat_cells = cells[:, 0] * width + cells[:, 1]
            w = self.writer(s, r, context, read_cells(maps, flat_cells))
            memory["map"] = write_cells(maps, flat_cells, w)
            if self.controller_size:
                memory["context"] = context
            outputs.append(th.cat((r, context, w), dim=-1))
            if trace:
                attention.append(alpha)
                written.append(cells)
        info = {"attention": th.stack(attention), "written_cell": th.stack(written)} if trace else {}
        return th.stack(outputs), memory, info

    def forward(  # type: ignore[override]
        self,
        x: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        *,
        return_state: bool = True,
        **side_inputs: th.Tensor,
    ) -> tuple[th.Tensor, State | None]:
        """See :meth:`Memory.forward`.

        :param x: features ``[T, B, D]``.
        :param state: the state before step 0 (see :meth:`initial_state`).
        :param episode_starts: ``[T, B]``, 1 where the map is emptied before the step.
        :param return_state: when False None is returned in place of the state.
        :param side_inputs: the entries named by :attr:`side_inputs`, ``[T, B, ...]`` each.
        :return: ``o_t = [r_t, c_t, w_t]`` ``[T, B, 3 C]`` and the state after step ``T - 1``.
        """
        y, memory, _ = self._run(x, state, episode_starts, side_inputs, trace=False)
        return y, (memory if return_state else None)

    def trace(self, x: th.Tensor, state: State, episode_starts: th.Tensor, **side_inputs: th.Tensor) -> dict[str, th.Tensor]:
        """What the map did at every step, for notebooks (no gradient).

        :return: ``attention`` ``[T, B, H, W]`` (the context weights ``alpha_t``, each summing to 1),
            ``written_cell`` ``[T, B, 2]`` (rows, columns of the map cell written; the centre for the
            ego map), ``output`` ``[T, B, 3 C]`` and ``map`` ``[B, C, H, W]`` after the last step.
        """
        with th.no_grad():
            y, memory, info = self._run(x, state, episode_starts, side_inputs, trace=True)
        return {**info, "output": y, "map": memory["map"]}

    def extra_repr(self) -> str:
        return (
            f"{self.input_dim}, map={self.channels}x{self.map_shape[0]}x{self.map_shape[1]}, write={self.write_kind!r}, "
            f"controller={bool(self.controller_size)}, side_inputs={self.side_inputs}"
        )


class EgoNeuralMapMemory(NeuralMapMemory):
    """The ego-centric Neural Map (eq. 2.5-2.7): the world moves, the agent stays at the centre.

    Every step the map is counter-transformed by the agent's last motion (cells that leave it are
    dropped, new cells are zero), then read, and written at its centre only. The motion comes from
    the observation key ``"ego_motion"`` ``(forward, right, turn)`` of the suite's envs (in the
    agent's previous frame, grid cells and quarter turns):

    * ``frame="world"`` (default, eq. 2.6): the map keeps the world's orientation and only
      translates; the step is turned into rows and columns with the ``"heading"`` entry.
    * ``frame="agent"``: the map also turns with the agent (forward is always up), so it needs
      nothing but the ego-motion.

    With ``cell_size=k > 1`` (world frame only) a map cell covers ``k x k`` maze squares, as the
    thesis's 15x15 ego map over a 15-square maze: the motion is accumulated in the state
    (``"residual"`` ``[B, 2]``, the agent's offset inside the centre cell) and the map moves by one
    cell each time the offset leaves the cell.

    :param map_size: ``H = W`` (odd); default the smallest odd side that holds ``2 n - 1`` squares
        for a position space of ``n`` squares per axis, so that the whole maze fits whatever the start.
    :param frame: ``"world"`` or ``"agent"``.
    :param cell_size: maze squares per map cell along each axis.
    :param kwargs: the other options of :class:`NeuralMapMemory`.
    """

    FRAMES = ("world", "agent")
    fused_recurrence: ClassVar[bool] = False  # the map moves every step
    heading_steps: th.Tensor  # buffer: rows, columns of a step north, east, south, west, [4, 2]
    centre: th.Tensor  # buffer: the centre cell, where the map is written, [2] (int64)

    def __init__(self, input_dim: int, *, frame: str = "world", cell_size: int = 1, **kwargs: Any) -> None:
        if frame not in self.FRAMES:
            raise ValueError(f"unknown frame {frame!r}; choose one of {list(self.FRAMES)}")
        if int(cell_size) < 1:
            raise ValueError(f"cell_size must be a positive integer, got {cell_size!r}")
        if int(cell_size) > 1 and frame != "world":
            raise ValueError("cell_size > 1 needs frame='world' (a coarse map cannot turn about the agent's offset in its cell)")
        self.frame, self.cell_size = frame, int(cell_size)
        super().__init__(input_dim, **kwargs)

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> dict[str, th.Tensor]:
        """As :meth:`NeuralMapMemory.initial_state`, plus ``residual`` ``[B, 2]`` (zeros) when ``cell_size > 1``."""
        state = super().initial_state(batch_size, device)
        if self.cell_size > 1:
            state["residual"] = th.zeros(batch_size, 2, device=device)
        return state

    def _configure(self, observation_space: spaces.Space | None, map_size: int | tuple[int, int] | None) -> tuple[int, int]:
        name = type(self).__name__
        _box(observation_space, EGO_MOTION_KEY, (3,), name)
        self.side_inputs = (EGO_MOTION_KEY,)
        if self.frame == "world":
            _box(observation_space, HEADING_KEY, (1,), name)
            self.side_inputs = (EGO_MOTION_KEY, HEADING_KEY)
        if map_size is None:
            # The extent of the maze, from the position space when there is one (the map never reads it).
            position = observation_space.spaces.get(POSITION_KEY) if isinstance(observation_space, spaces.Dict) else None
            if not isinstance(position, spaces.Box) or not th.isfinite(th.as_tensor(position.high)).all():
                raise ValueError(f"{name} needs map_size=... when the observation has no bounded 'position' entry to size it")
            extent = th.as_tensor(position.high, dtype=th.float32) - th.as_tensor(position.low, dtype=th.float32) + 1
            # ceil((2 n - 1) / cell_size) cells, made odd.
            sides = ((2 * int(v) - 1 + self.cell_size - 1) // self.cell_size for v in extent.round())
            shape = tuple(side + 1 - side % 2 for side in sides)
        else:
            shape = _pair(map_size)
        if shape[0] % 2 == 0 or shape[1] % 2 == 0:
            raise ValueError(f"the ego map needs odd sides (a centre cell), got map_size={shape}")
        steps = th.as_tensor(HEADING_STEPS, dtype=th.float32)  # rows, columns of north, east, south, west
        self.register_buffer("heading_steps", steps, persistent=False)
        self.register_buffer("centre", th.tensor([shape[0] // 2, shape[1] // 2]), persistent=False)
        return shape  # type: ignore[return-value]

    def _locate(self, memory: dict[str, th.Tensor], side: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """Counter-transform the map by the step's motion; the cell is always the centre.

        :param memory: the state at this step; its ``"residual"`` is updated when ``cell_size > 1``.
        :param side: ``{"ego_motion": [B, 3]}`` and, in the world frame, ``{"heading": [B, 1]}``.
        """
        maps = memory["map"]
        motion = side[EGO_MOTION_KEY]
        forward, right, turn = motion[:, 0:1].round(), motion[:, 1:2].round(), motion[:, 2].round()
        if self.frame == "world":
            # The step was made facing the previous heading: current heading minus the turn.
            previous = (side[HEADING_KEY][:, 0].round() - turn).long().remainder(4)
            ahead, to_right = self.heading_steps[previous], self.heading_steps[(previous + 1) % 4]
            shift = forward * ahead + right * to_right  # maze squares, [B, 2]
            if self.cell_size > 1:
                # The offset in the centre cell, in squares from its first square: the map moves a
                # whole cell when the offset leaves [0, cell_size).
                offset = memory["residual"] + shift
                shift = th.div(offset, self.cell_size, rounding_mode="floor")
                memory["residual"] = offset - shift * self.cell_size
            maps = counter_transform(maps, shift)
        else:
            # Forward is up (row - 1), right is column + 1, in the frame before the turn.
            maps = counter_transform(maps, th.cat((-forward, right), dim=1), turn)
        return maps, self.centre.expand(maps.shape[0], 2)


def _pair(size: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(size, int):
        return (size, size)
    height, width = size
    return (int(height), int(width))
