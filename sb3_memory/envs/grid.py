"""What the grid envs share: the forward/turn step, shortest paths, drawing helpers.

An agent on a grid stands on a cell ``(row, col)`` facing one of four headings (0 north, 1 east,
2 south, 3 west; :data:`~sb3_memory.observation_keys.HEADING_STEPS`). Shortest paths are searched
over a *successor table*: states are numbered (cells ``row * W + col``, or cell-and-heading states
``(row * W + col) * 4 + heading``), and ``successors[s, a]`` is the state that action ``a`` leads to
from state ``s`` (the state itself where the action is not allowed). :func:`bfs_distances` is the
one breadth-first search of the suite, vectorised over all states; :func:`cell_successors` and
:func:`turn_move_successors` build the two kinds of table.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from functools import lru_cache

import numpy as np

from sb3_memory.envs.base import HEADING_STEPS

#: The actions of the forward/turn agent (IMaze, MetaFetch, the Doom mazes, ColorChoice).
FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2
#: :func:`bfs_distances` of a state from which no target can be reached.
UNREACHABLE = np.iinfo(np.int64).max
#: :data:`HEADING_STEPS` as ``(d_row, d_col)`` int pairs, for the step path (no numpy scalars).
STEPS = tuple((int(d_row), int(d_col)) for d_row, d_col in HEADING_STEPS)


def _read_only(values: list[float]) -> np.ndarray:
    array = np.array(values, dtype=np.float32)
    array.setflags(write=False)
    return array


#: Ego-motion ``(forward, right, turn)`` of a step (:func:`~sb3_memory.envs.base.grid_ego_motion`):
#: no motion, one cell forward, a quarter turn left, a quarter turn right. Read-only: copy to emit.
EGO_STILL = _read_only([0.0, 0.0, 0.0])
EGO_FORWARD = _read_only([1.0, 0.0, 0.0])
EGO_TURN_LEFT = _read_only([0.0, 0.0, -1.0])
EGO_TURN_RIGHT = _read_only([0.0, 0.0, 1.0])


def grid_step(walls: np.ndarray, row: int, col: int, heading: int, action: int) -> tuple[int, int, int, np.ndarray]:
    """One step of the forward/turn agent: forward one cell unless a wall is there, or a quarter turn.

    :param walls: ``[H, W]`` True where the agent cannot stand; the grid needs a wall border.
    :param row: the agent's cell before the step; :param col: see ``row``.
    :param heading: the agent's heading before the step (0 north .. 3 west).
    :param action: :data:`FORWARD`, :data:`TURN_LEFT` or :data:`TURN_RIGHT`; any other value is a
        no-op (IMaze's NOOP).
    :return: ``(row, col, heading)`` after the step and its ego-motion, one of the read-only
        ``EGO_*`` arrays (:data:`EGO_FORWARD` exactly when the agent moved).
    """
    if action == FORWARD:
        d_row, d_col = STEPS[heading]
        if walls[row + d_row, col + d_col]:
            return row, col, heading, EGO_STILL
        return row + d_row, col + d_col, heading, EGO_FORWARD
    if action == TURN_LEFT:
        return row, col, (heading + 3) % 4, EGO_TURN_LEFT
    if action == TURN_RIGHT:
        return row, col, (heading + 1) % 4, EGO_TURN_RIGHT
    return row, col, heading, EGO_STILL


@lru_cache(maxsize=64)
def _neighbours(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``[H * W, 4]`` flat index of the cell one step along each heading, and whether it lies inside the grid."""
    height, width = shape
    rows, cols = np.divmod(np.arange(height * width), width)
    to_rows = rows[:, None] + np.array([d_row for d_row, _ in STEPS])
    to_cols = cols[:, None] + np.array([d_col for _, d_col in STEPS])
    inside = (to_rows >= 0) & (to_rows < height) & (to_cols >= 0) & (to_cols < width)
    neighbours = np.where(inside, to_rows * width + to_cols, np.arange(height * width)[:, None])
    neighbours.setflags(write=False)
    inside.setflags(write=False)
    return neighbours, inside


def cell_successors(free: np.ndarray, enterable: np.ndarray | None = None) -> np.ndarray:
    """The successor table ``[H * W, 4]`` of moves between 4-neighbour cells (column = heading).

    :param free: ``[H, W]`` True where the agent may stand (a move starts there); outside the grid is wall.
    :param enterable: ``[H, W]`` cells a move may enter (default ``free``).
    """
    neighbours, inside = _neighbours(free.shape)
    enterable = free if enterable is None else enterable
    allowed = inside & free.reshape(-1, 1) & enterable.ravel()[neighbours]
    return np.where(allowed, neighbours, np.arange(free.size)[:, None])


def turn_move_successors(free: np.ndarray, enterable: np.ndarray | None = None, *, backward: bool = False) -> np.ndarray:
    """The successor table ``[H * W * 4, A]`` of cell-and-heading states ``(row * W + col) * 4 + heading``.

    The columns are the actions forward, then (with ``backward``) one cell backward keeping the
    heading, then a quarter turn left and a quarter turn right: :data:`FORWARD`, :data:`TURN_LEFT`,
    :data:`TURN_RIGHT`, or GoalSearch's forward, backward, left, right.

    :param free: ``[H, W]`` True where the agent may stand.
    :param enterable: ``[H, W]`` cells a move may enter (default ``free``).
    :param backward: add the backward move.
    """
    cells = cell_successors(free, enterable)  # [H * W, heading]
    headings = np.arange(4)
    columns = [cells * 4 + headings]  # forward: the next cell, same heading
    if backward:
        columns.append(np.roll(cells, -2, axis=1) * 4 + headings)  # the cell behind: a step along heading + 2
    here = np.arange(free.size)[:, None] * 4
    columns += [here + (headings + 3) % 4, here + (headings + 1) % 4]
    return np.stack(columns, axis=-1).reshape(free.size * 4, len(columns))


def bfs_distances(successors: np.ndarray, targets: np.ndarray | int) -> np.ndarray:
    """Fewest actions from every state to a target state: the breadth-first search of the grid envs.

    It runs backwards from the targets over the predecessors of each state, which numpy sorts out
    of the table; the queue itself is plain Python, faster than numpy rounds on corridors one cell wide.

    :param successors: ``[N, A]`` int table (see the module docstring).
    :param targets: the target states, as indices or an ``[N]`` bool mask.
    :return: ``[N]`` int64 distances, :data:`UNREACHABLE` where no target can be reached.
    """
    n_states, n_actions = successors.shape
    sources = np.repeat(np.arange(n_states), n_actions)
    ends = successors.ravel()
    moves = sources != ends  # an action that keeps the state never shortens a path
    sources, ends = sources[moves], ends[moves]
    order = np.argsort(ends, kind="stable")
    predecessors = sources[order].tolist()
    bounds = np.searchsorted(ends[order], np.arange(n_states + 1)).tolist()  # predecessors[bounds[s]:bounds[s + 1]]
    distance = np.full(n_states, -1, dtype=np.int64)
    distance[targets] = 0
    found = distance.tolist()
    queue = deque(np.flatnonzero(distance == 0).tolist())
    while queue:
        state = queue.popleft()
        step = found[state] + 1
        for previous in predecessors[bounds[state] : bounds[state + 1]]:
            if found[previous] < 0:
                found[previous] = step
                queue.append(previous)
    distance = np.array(found, dtype=np.int64)
    distance[distance < 0] = UNREACHABLE
    return distance


def shortest_paths(
    successors: np.ndarray, targets: np.ndarray | int
) -> tuple[np.ndarray, Callable[[int], tuple[list[int], list[int]] | None]]:
    """:func:`bfs_distances`, and a function that walks a shortest path from any state to a target.

    The walk takes, at every step, the lowest-numbered action that brings a target one step closer.

    :return: the distances ``[N]``, and ``path(state) -> (actions, states entered)`` (both empty at
        a target; None where no target can be reached).
    """
    distance = bfs_distances(successors, targets)
    closer = distance[successors] == (distance - 1)[:, None]  # [N, A]; never true where unreachable
    first = closer.argmax(axis=1)
    action_list = first.tolist()
    next_list = successors[np.arange(len(successors)), first].tolist()
    remaining = distance.tolist()

    def path(state: int) -> tuple[list[int], list[int]] | None:
        if remaining[state] == UNREACHABLE:
            return None
        actions, states = [], []
        for _ in range(remaining[state]):
            actions.append(action_list[state])
            state = next_list[state]
            states.append(state)
        return actions, states

    return distance, path


def placement_is_open(free: np.ndarray, cells: tuple[tuple[int, int], ...]) -> bool:
    """Whether objects on ``cells`` leave the other free cells one 4-connected region that borders each object.

    Otherwise some free cell or object could only be reached through another object.

    :param free: ``[H, W]`` True where the agent may stand without objects; outside the grid is wall.
    :param cells: the objects' cells ``(row, col)``, all free.
    """
    objects = np.zeros_like(free)
    objects[tuple(np.array(cells, dtype=np.int64).reshape(-1, 2).T)] = True
    open_cells = free & ~objects
    flat = np.flatnonzero(open_cells)
    if not len(flat):
        return False
    reached = bfs_distances(cell_successors(open_cells), flat[0]) != UNREACHABLE
    if reached.sum() != len(flat):
        return False
    # A step from an object onto an open cell exists exactly when the object borders the region.
    steps = cell_successors(free, open_cells)[objects.ravel()]
    return bool((steps != np.flatnonzero(objects)[:, None]).any(axis=1).all())


def turn_move_distances(free: np.ndarray, goal: tuple[int, int], blocked: frozenset[tuple[int, int]] = frozenset()) -> np.ndarray:
    """Fewest forward/turn actions from every ``(row, col, heading)`` to enter ``goal``.

    :param free: ``[H, W]`` True where the agent may stand; the cells outside the grid are walls.
    :param goal: the cell to reach.
    :param blocked: free cells that must not be entered (the agent may still leave them).
    :return: ``[H, W, 4]`` int64 distances, :data:`UNREACHABLE` where the goal cannot be reached.
    """
    enterable = free.copy()
    for cell in blocked:
        enterable[cell] = False
    goal_states = (goal[0] * free.shape[1] + goal[1]) * 4 + np.arange(4)
    return bfs_distances(turn_move_successors(free, enterable), goal_states).reshape(*free.shape, 4)


def turn_move_action(
    distance: np.ndarray, free: np.ndarray, row: int, col: int, heading: int, blocked: frozenset[tuple[int, int]] = frozenset()
) -> int:
    """The first action of a shortest path by :func:`turn_move_distances` (``FORWARD`` if none reaches the goal).

    Ties go to the lowest action: moving before turning, left before right.

    :param distance: ``[H, W, 4]`` from :func:`turn_move_distances` with the same ``free`` and ``blocked``.
    :param free: see :func:`turn_move_distances`; :param blocked: see there.
    :param row: the agent's cell; :param col: see ``row``; :param heading: its heading.
    """
    d_row, d_col = STEPS[heading]
    front = (row + d_row, col + d_col)
    inside = 0 <= front[0] < free.shape[0] and 0 <= front[1] < free.shape[1]
    moves = inside and free[front] and front not in blocked
    forward = distance[front[0], front[1], heading] if moves else distance[row, col, heading]
    left, right = distance[row, col, (heading + 3) % 4], distance[row, col, (heading + 1) % 4]
    return int(np.argmin([forward, left, right]))  # FORWARD, TURN_LEFT, TURN_RIGHT


def heading_arrow(cell: int) -> np.ndarray:
    """Boolean masks ``[4, cell, cell]`` of a triangle pointing north, east, south, west."""
    y, x = np.mgrid[0:cell, 0:cell] + 0.5
    margin = cell * 0.15
    north = (y >= margin) & (y <= cell - margin) & (np.abs(x - cell / 2) <= (y - margin) * 0.4)
    return np.stack([np.rot90(north, -heading) for heading in range(4)])
