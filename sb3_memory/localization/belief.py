"""The exact Bayes filter over poses as a memory (thesis §3.4.1): the belief is the state.

``Bel(y_t) = Lik(s_t) * sum_{y_{t-1}} p(y_t | y_{t-1}, a_{t-1}) Bel(y_{t-1}) / Z`` over the poses
``y = (orientation, row, col)`` of an ``O x M x N`` grid (``O = 4``): the prediction by the last
action (turns rotate the orientation channels, forward shifts each channel one cell unless a wall
is next), then the correction by the likelihood map of the 2D one-hot depth model (1 where the
map's depth from a pose equals the observed depth, :data:`LIKELIHOOD_FLOOR` elsewhere), normalised.
At an episode start the belief is the uniform prior over the map's free cells and orientations.

The filter reads the map, the depth and the last action from the observation
(:class:`~sb3_memory.envs.localization_maze.LocalizationMaze`'s keys) as side inputs and has no
parameters; its features input ``x`` is ignored.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_memory.envs.base import HEADING_STEPS
from sb3_memory.envs.grid import FORWARD, TURN_LEFT, TURN_RIGHT
from sb3_memory.envs.localization_maze import LIKELIHOOD_FLOOR, NEGLIGIBLE_BELIEF, forward_free, pose_depths
from sb3_memory.memory.base import Memory, State

__all__ = [
    "DEPTH_KEY",
    "LAST_ACTION_KEY",
    "MAP_KEY",
    "BeliefFilterMemory",
    "belief_argmax",
    "depth_likelihood",
    "filter_step",
    "map_tables",
    "predict",
    "uniform_prior",
]

#: The observation keys the filter reads.
MAP_KEY, DEPTH_KEY, LAST_ACTION_KEY = "map", "depth", "last_action"
ORIENTATIONS = 4


def _space(observation_space: spaces.Space | None, key: str, ndim: int) -> spaces.Box:
    found = observation_space.spaces.get(key) if isinstance(observation_space, spaces.Dict) else None
    if not isinstance(found, spaces.Box) or len(found.shape) != ndim:
        keys = sorted(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else None
        raise ValueError(
            f"BeliefFilterMemory reads a Dict observation with {key!r} a Box of {ndim} dimensions "
            f"(LocalizationMaze's observation); got keys {keys} in {observation_space}"
        )
    return found


def map_tables(free: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """The depth of every pose and whether forward moves from it, each computed once per distinct map.

    The maps of a chunk repeat for every step of an episode, so only the distinct ones are computed.

    :param free: ``[K, M, N]`` bool.
    :return: depths ``[K, 4, M, N]`` int64 and forward moves ``[K, 4, M, N]`` bool, on ``free``'s device.
    """
    maps = free.cpu().numpy()
    distinct, inverse = np.unique(maps.reshape(len(maps), -1), axis=0, return_inverse=True)
    distinct = distinct.reshape(-1, *maps.shape[1:])
    inverse = inverse.reshape(-1)
    depths = th.as_tensor(pose_depths(distinct)[inverse], device=free.device)
    moves = th.as_tensor(forward_free(distinct)[inverse], device=free.device)
    return depths, moves


def predict(belief: th.Tensor, moves: th.Tensor, action: th.Tensor) -> th.Tensor:
    """The Differential Drive prediction of a batch of beliefs.

    :param belief: ``[B, 4, M, N]``. :param moves: ``[B, 4, M, N]`` bool, :func:`map_tables`' forward moves.
    :param action: ``[B]`` int64; any value other than the three actions keeps the belief.
    :return: ``[B, 4, M, N]``.
    """
    moved = th.where(moves, belief, th.zeros_like(belief))
    arrived = th.stack(
        [th.roll(moved[:, h], shifts=(d_row, d_col), dims=(1, 2)) for h, (d_row, d_col) in enumerate(HEADING_STEPS.tolist())],
        dim=1,
    )  # mass never leaves the map (the next cell of a moving pose is inside), so roll does not wrap it
    choices = {
        FORWARD: belief - moved + arrived,
        TURN_LEFT: th.roll(belief, -1, dims=1),  # the new orientation h - 1 holds the old h's mass
        TURN_RIGHT: th.roll(belief, 1, dims=1),
    }
    out = belief
    for value, predicted in choices.items():
        out = th.where((action == value).view(-1, 1, 1, 1), predicted, out)
    return out


def uniform_prior(free: th.Tensor) -> th.Tensor:
    """The prior of global localization, uniform over free cells and orientations: ``[K, M, N]`` -> ``[K, 4, M, N]``."""
    poses = free.unsqueeze(1).expand(-1, ORIENTATIONS, -1, -1).float()
    return poses / poses.sum(dim=(1, 2, 3), keepdim=True).clamp_min(1.0)


def depth_likelihood(depths: th.Tensor, observed: th.Tensor, floor: float = LIKELIHOOD_FLOOR) -> th.Tensor:
    """The likelihood map of the one-hot depth model: 1 where a pose sees the observed depth, else ``floor``.

    :param depths: ``[..., 4, M, N]`` :func:`map_tables`' depths. :param observed: ``[...]`` int64 depths.
    :return: ``[..., 4, M, N]`` float32.
    """
    return th.where(depths == observed[..., None, None, None], 1.0, floor)


def filter_step(
    belief: th.Tensor, restart: th.Tensor, prior: th.Tensor, moves: th.Tensor, action: th.Tensor, likelihood: th.Tensor
) -> th.Tensor:
    """One step of the Bayes filter over a batch: predict by the action (or restart from the prior), correct, normalise.

    A belief of all zeros (a memory's initial state) restarts too.

    :param belief: ``[B, 4, M, N]``. :param restart: ``[B]`` bool, an episode starts at this step.
    :param prior: ``[B, 4, M, N]`` :func:`uniform_prior`. :param moves: ``[B, 4, M, N]`` forward moves.
    :param action: ``[B]`` the last action (-1: none). :param likelihood: ``[B, 4, M, N]`` :func:`depth_likelihood`.
    :return: the belief after the step's observation ``[B, 4, M, N]``.
    """
    restart = restart | (belief.sum(dim=(1, 2, 3)) == 0)
    posterior = th.where(restart.view(-1, 1, 1, 1), prior, predict(belief, moves, action)) * likelihood
    posterior = posterior / posterior.sum(dim=(1, 2, 3), keepdim=True).clamp_min(1e-30)
    # Products of likelihood floors sink into denormal floats within a few steps, which CPUs compute
    # tens of times slower; such poses are ruled out anyway (the largest belief is >= 1 / poses).
    return th.where(posterior < NEGLIGIBLE_BELIEF, 0.0, posterior)


class BeliefFilterMemory(Memory):
    """Markov localization's belief as a memory: the exact filter of the 2D one-hot depth model.

    :param input_dim: size of the features (ignored by the filter).
    :param observation_space: the policy's observation space, a Dict with ``"map"`` ``Box(M, N)``
        (1 free), ``"depth"`` ``Box(D,)`` (one-hot) and ``"last_action"`` ``Box(3,)`` (one-hot,
        zeros at reset), as :class:`~sb3_memory.envs.localization_maze.LocalizationMaze` gives.
    :param likelihood_floor: the likelihood of a depth at a pose that sees another one.
    :param output_map: append the map design to the output (the Active Neural Localizer's policy
        reads both, :mod:`sb3_memory.localization.policy`).

    State: the belief ``[B, 4, M, N]`` (all zeros before the first step, read as the prior). Output:
    the belief after each step's observation, flattened, ``[T, B, 4 M N]``; with ``output_map``
    followed by the map, ``[T, B, 5 M N]`` (channels belief 0-3, map 4).
    """

    reads_observation: ClassVar[bool] = True
    side_inputs = (MAP_KEY, DEPTH_KEY, LAST_ACTION_KEY)

    def __init__(
        self,
        input_dim: int,
        observation_space: spaces.Space | None = None,
        *,
        likelihood_floor: float = LIKELIHOOD_FLOOR,
        output_map: bool = False,
    ) -> None:
        super().__init__(input_dim)
        rows, cols = _space(observation_space, MAP_KEY, 2).shape
        self.depth_size = _space(observation_space, DEPTH_KEY, 1).shape[0]
        if _space(observation_space, LAST_ACTION_KEY, 1).shape != (3,):
            raise ValueError("BeliefFilterMemory reads 'last_action' as a one-hot Box(3,) of the three actions")
        if not 0 < likelihood_floor < 1:
            raise ValueError(f"likelihood_floor must be in (0, 1), got {likelihood_floor}")
        self.map_shape = (int(rows), int(cols))
        self.likelihood_floor = float(likelihood_floor)
        self.output_map = bool(output_map)
        self.output_dim = (ORIENTATIONS + self.output_map) * rows * cols

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> State:
        return th.zeros(batch_size, ORIENTATIONS, *self.map_shape, device=device)

    def forward(  # type: ignore[override]
        self,
        x: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        *,
        return_state: bool = True,
        **side_inputs: th.Tensor,
    ) -> tuple[th.Tensor, State | None]:
        """Filter a sequence.

        :param x: features ``[T, B, D]`` (only their shape is read).
        :param state: the belief ``[B, 4, M, N]`` before step 0.
        :param episode_starts: ``[T, B]``; the belief restarts from the prior at each 1.
        :param side_inputs: ``map`` ``[T, B, M, N]`` (or flattened), ``depth`` ``[T, B, D]``,
            ``last_action`` ``[T, B, 3]``.
        :return: beliefs ``[T, B, 4 M N]`` (then the map with ``output_map``) and the last belief.
        """
        missing = [key for key in self.side_inputs if key not in side_inputs]
        if missing:
            raise ValueError(f"BeliefFilterMemory.forward needs the side inputs {list(self.side_inputs)}; missing {missing}")
        n_steps, batch = episode_starts.shape
        rows, cols = self.map_shape
        assert isinstance(state, th.Tensor)
        free = side_inputs[MAP_KEY].reshape(n_steps * batch, rows, cols) > 0.5
        depths, moves = map_tables(free)
        depths = depths.view(n_steps, batch, ORIENTATIONS, rows, cols)
        moves = moves.view(n_steps, batch, ORIENTATIONS, rows, cols)
        observed = side_inputs[DEPTH_KEY].reshape(n_steps, batch, -1).argmax(-1)
        likelihood = depth_likelihood(depths, observed, self.likelihood_floor).to(state.dtype)
        prior = uniform_prior(free).view(n_steps, batch, ORIENTATIONS, rows, cols).to(state.dtype)
        last_action = side_inputs[LAST_ACTION_KEY].reshape(n_steps, batch, -1)
        # No action (the reset's zeros) reads as -1: the prediction keeps the belief.
        action = th.where(last_action.sum(-1) > 0, last_action.argmax(-1), th.full_like(observed, -1))
        belief = state
        outputs = []
        for t in range(n_steps):
            belief = filter_step(belief, episode_starts[t] > 0, prior[t], moves[t], action[t], likelihood[t])
            outputs.append(belief.reshape(batch, -1))
        y = th.stack(outputs)
        if self.output_map:
            y = th.cat([y, free.view(n_steps, batch, rows * cols).to(y.dtype)], dim=-1)
        return y, belief

    def extra_repr(self) -> str:
        return f"map_shape={self.map_shape}, likelihood_floor={self.likelihood_floor}, output_map={self.output_map}"


def belief_argmax(belief: th.Tensor) -> th.Tensor:
    """The most likely pose of each belief (the first maximum), ``[B, 4, M, N]`` -> ``[B, 3]`` int64."""
    flat = belief.reshape(len(belief), -1).argmax(-1)
    shape = belief.shape[1:]
    orientation, rest = flat // (shape[1] * shape[2]), flat % (shape[1] * shape[2])
    return th.stack([orientation, rest // shape[2], rest % shape[2]], dim=-1)
