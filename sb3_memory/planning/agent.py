"""A planner inside an agent: a GPPN head over a Neural Map's memory and a goal embedding.

:class:`PlanningNeuralMapMemory` is the allocentric :class:`~sb3_memory.memory.neural_map.NeuralMapMemory`
(same read, context and write, the same fused recurrence) whose output also carries a plan. After
each step's write, the map ``M_{t+1}`` ``[B, C, H, W]`` goes into a
:class:`~sb3_memory.planning.models.GPPN` together with a *goal map*, and the GPPN's action logits
at the agent's own cell are appended to the Neural Map's output::

    e_t   = W_e [r_t, c_t]                                  goal embedding       -> [B, E]
    g_t   = softmax_xy( e_t . K^(x,y) + u . M_{t+1}^(x,y) )  goal map (learned keys K, [E, H, W])
    P_t   = GPPN(M_{t+1}, g_t)                              plan logits          -> [B, A_p, 1, H, W]
    o_t   = [r_t, c_t, w_t, P_t^(x_t, y_t)]                  the memory's output  -> [B, 3C + A_p]

The goal is not given: the agent learns where to put it from what it has read (in the I-Maze the
indicator seen at the start decides which corner), and the planner's actions are ``plan_actions``
learned directions (the policy's heads read them; they need not be the env's actions).

The maps after every step of a chunk are rebuilt from the state at the chunk start and the writes
``w_t`` (part of the Neural Map's output) by the write of eq. 2.4 (:func:`~sb3_memory.memory.neural_map_ops.write_cells`),
with the resets of the episode starts; so the fast fused recurrence still computes the map, and one
GPPN call plans for all ``T x B`` steps at once. The state is the Neural Map's (``{"map": ...}``): the
plan is a function of the map and the read, so the step-by-step and chunked outputs agree as for the
Neural Map.

:class:`PlanningNeuralMapPolicy` is the :class:`~sb3_memory.policies.NeuralMapPolicy` with this
memory, registered for ``MemoryPPO("PlanningNeuralMapPolicy", env)``.
"""

from __future__ import annotations

from typing import Any

import torch as th
from torch import nn

from sb3_memory.memory.base import State
from sb3_memory.memory.neural_map import NeuralMapMemory
from sb3_memory.memory.neural_map_ops import write_cells
from sb3_memory.observation_keys import POSITION_KEY
from sb3_memory.planning.models import GPPN
from sb3_memory.policies import NeuralMapPolicy, register_policy

__all__ = ["PlanningNeuralMapMemory", "PlanningNeuralMapPolicy"]


class PlanningNeuralMapMemory(NeuralMapMemory):
    """The Neural Map with a GPPN head (see the module docstring).

    :param input_dim: size ``D`` of the features.
    :param planner_hidden: the GPPN's hidden size.
    :param planner_iterations: K, its recurrent planning steps.
    :param planner_kernel_size: F, the odd size of its planning convolution.
    :param plan_actions: A_p, the planner's actions (its logits at the agent's cell join the output).
    :param goal_dim: E, size of the goal embedding and of the learned cell keys.
    :param kwargs: the options of :class:`~sb3_memory.memory.neural_map.NeuralMapMemory`
        (``observation_space``, ``map_size``, ``channels``, ``write``, ...); no controller.
    """

    def __init__(
        self,
        input_dim: int,
        *,
        planner_hidden: int = 32,
        planner_iterations: int = 5,
        planner_kernel_size: int = 3,
        plan_actions: int = 4,
        goal_dim: int = 16,
        **kwargs: Any,
    ) -> None:
        if kwargs.get("controller"):
            raise ValueError("PlanningNeuralMapMemory has no controller option: leave controller out")
        if min(planner_hidden, planner_iterations, plan_actions, goal_dim) < 1:
            raise ValueError("planner_hidden, planner_iterations, plan_actions and goal_dim must be >= 1")
        super().__init__(input_dim, **kwargs)
        self.planner = GPPN(
            in_channels=self.channels,
            num_actions=int(plan_actions),
            num_orientations=1,
            iterations=int(planner_iterations),
            kernel_size=int(planner_kernel_size),
            hidden=int(planner_hidden),
        )
        self.goal_embedding = nn.Linear(2 * self.channels, int(goal_dim))
        self.goal_keys = nn.Parameter(th.randn(int(goal_dim), *self.map_shape) / int(goal_dim) ** 0.5)
        self.goal_from_map = nn.Conv2d(self.channels, 1, 1)
        self.plan_actions = int(plan_actions)
        self.output_dim = 3 * self.channels + self.plan_actions

    def maps_after_steps(
        self, state: dict[str, th.Tensor], episode_starts: th.Tensor, cells: th.Tensor, writes: th.Tensor
    ) -> th.Tensor:
        """The map after each step, from the map before the chunk and the writes (eq. 2.4).

        :param state: ``{"map": [B, C, H, W]}`` before step 0; :param episode_starts: ``[T, B]``.
        :param cells: ``[T, B]`` flat cells written; :param writes: ``[T, B, C]`` the features written.
        :return: ``[T, B, C, H, W]``.
        """
        maps, keep = state["map"], 1.0 - episode_starts.to(writes.dtype)
        after = []
        for t in range(writes.shape[0]):
            maps = write_cells(maps * keep[t].view(-1, 1, 1, 1), cells[t], writes[t])
            after.append(maps)
        return th.stack(after)

    def forward(  # type: ignore[override]
        self,
        x: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        *,
        return_state: bool = True,
        **side_inputs: th.Tensor,
    ) -> tuple[th.Tensor, State | None]:
        """The Neural Map's step plus the plan at the agent's cell.

        :param x: features ``[T, B, D]``; :param state: ``{"map": [B, C, H, W]}``;
        :param episode_starts: ``[T, B]``; :param side_inputs: ``position`` ``[T, B, 2]``.
        :return: ``[T, B, 3 C + plan_actions]`` and the state after step ``T - 1``.
        """
        y, memory, _ = self._run(x, state, episode_starts, side_inputs, trace=False)
        n_steps, batch = x.shape[:2]
        height, width = self.map_shape
        cells = self._cells(side_inputs[POSITION_KEY])  # [T, B, 2]
        flat_cells = cells[..., 0] * width + cells[..., 1]  # [T, B]
        channels = self.channels
        maps = self.maps_after_steps(state, episode_starts, flat_cells, y[..., 2 * channels :])  # type: ignore[arg-type]
        maps = maps.reshape(n_steps * batch, channels, height, width)
        embedding = self.goal_embedding(y[..., : 2 * channels].reshape(n_steps * batch, -1))  # [TB, E]
        goal_logits = th.einsum("ne,ehw->nhw", embedding, self.goal_keys) + self.goal_from_map(maps).squeeze(1)
        goal = th.softmax(goal_logits.flatten(1), dim=-1).view(-1, 1, height, width)
        plan = self.planner(maps, goal).view(n_steps * batch, self.plan_actions, height * width)
        at_agent = plan.gather(2, flat_cells.reshape(-1, 1, 1).expand(-1, self.plan_actions, 1)).squeeze(2)
        output = th.cat((y, at_agent.view(n_steps, batch, self.plan_actions)), dim=-1)
        return output, (memory if return_state else None)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, plan_actions={self.plan_actions}"


@register_policy
class PlanningNeuralMapPolicy(NeuralMapPolicy):
    """Neural Map policy with a GPPN head (:class:`PlanningNeuralMapMemory`), for Dict observations with ``"position"``.

    Options in ``memory_kwargs`` (the Neural Map's and the planner's)::

        env = make_vec_env("sb3_memory/IMaze-v0", n_envs=8, env_kwargs=dict(size=5, horizon=20, position_signals=True))
        MemoryPPO("PlanningNeuralMapPolicy", env, policy_kwargs=dict(memory_kwargs=dict(planner_iterations=5)))
    """

    memory_class = PlanningNeuralMapMemory
