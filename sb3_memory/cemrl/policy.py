"""The CEMRL policy: a communication memory with one head per explore rollout, and a separate exploit LSTM.

Explore sub-episodes: the ``K`` rollouts' features ``[T, B, K, d]`` go through the communication
memory (:class:`~sb3_memory.cemrl.central_lstm.CentralLSTM` or
:class:`~sb3_memory.cemrl.meta_lstm.MetaLSTM`); rollout ``k`` acts with its own policy and value
head on its slot of the output (the factored output of Fig. 5.2; with shared memory weights the
heads are what makes rollout ``i``'s policy differ from rollout ``j``'s, which the divergence
losses act on). The exploit sub-episode has its own LSTM and heads (the thesis separates explore
and exploit parameters, §5.1), started from ``h^exploit_0 = r(h^m_T)``, a linear map of the
channel's final state.

A step's features ``d`` are ``[observation (flattened), previous action (one-hot per dimension),
previous reward, alive]``: ``alive`` is 0 once a rollout's sub-episode is over (its later inputs
are zeros otherwise), so the memory can tell a finished rollout from one that saw nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_memory.cemrl.central_lstm import CentralLSTM
from sb3_memory.cemrl.divergence import divergence
from sb3_memory.cemrl.meta_lstm import MetaLSTM
from sb3_memory.memory.base import State
from sb3_memory.memory.lstm import LSTMMemory, LSTMState

COMMUNICATION_MEMORIES = {"MetaLSTM": MetaLSTM, "CentralLSTM": CentralLSTM}


class FactoredCategorical:
    """Categorical actions of a ``Discrete`` or ``MultiDiscrete`` space, one block of logits per dimension.

    :param action_space: ``Discrete(n)`` or ``MultiDiscrete(nvec)``.
    """

    def __init__(self, action_space: spaces.Space) -> None:
        if isinstance(action_space, spaces.Discrete):
            self.nvec = [int(action_space.n)]
        elif isinstance(action_space, spaces.MultiDiscrete) and action_space.nvec.ndim == 1:
            self.nvec = [int(n) for n in action_space.nvec]
        else:
            raise ValueError(f"CEMRL acts in Discrete or MultiDiscrete action spaces, got {action_space}")
        self.multi = isinstance(action_space, spaces.MultiDiscrete)
        self.n_logits = int(sum(self.nvec))

    def log_softmax(self, logits: th.Tensor) -> th.Tensor:
        """Per-block log-probabilities, ``[..., sum(nvec)]``."""
        return th.cat([block.log_softmax(-1) for block in logits.split(self.nvec, dim=-1)], dim=-1)

    def log_prob(self, log_probs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``[...]`` from log-probabilities ``[..., sum(nvec)]`` and actions ``[..., n_dims]`` (int64)."""
        blocks = log_probs.split(self.nvec, dim=-1)
        return sum(block.gather(-1, actions[..., i : i + 1]).squeeze(-1) for i, block in enumerate(blocks))  # type: ignore[return-value]

    def entropy(self, log_probs: th.Tensor) -> th.Tensor:
        return sum(-(block.exp() * block).sum(-1) for block in log_probs.split(self.nvec, dim=-1))  # type: ignore[return-value]

    def sample(self, log_probs: th.Tensor, deterministic: bool = False) -> th.Tensor:
        """Actions ``[..., n_dims]`` (int64)."""
        chosen = []
        for block in log_probs.split(self.nvec, dim=-1):
            if deterministic:
                chosen.append(block.argmax(-1))
            else:
                flat = block.reshape(-1, block.shape[-1]).exp()
                chosen.append(th.multinomial(flat, 1).reshape(block.shape[:-1]))
        return th.stack(chosen, dim=-1)

    def one_hot(self, actions: th.Tensor) -> th.Tensor:
        """``[..., sum(nvec)]`` float one-hots of actions ``[..., n_dims]``."""
        return th.cat(
            [nn.functional.one_hot(actions[..., i], n).float() for i, n in enumerate(self.nvec)],
            dim=-1,
        )

    def divergence(self, log_p: th.Tensor, log_q: th.Tensor, name: str) -> th.Tensor:
        """The divergence summed over the action dimensions, ``[...]``."""
        pairs = zip(log_p.split(self.nvec, dim=-1), log_q.split(self.nvec, dim=-1), strict=True)
        return sum(divergence(p, q, name) for p, q in pairs)  # type: ignore[return-value]

    def to_env(self, actions: np.ndarray) -> Any:
        """One env action from ``[n_dims]``."""
        return actions.astype(np.int64) if self.multi else int(actions[0])


class CEMRLPolicy(nn.Module):
    """Explore: communication memory + per-rollout heads; exploit: LSTM from ``r(h^m_T)`` + its heads.

    :param observation_space: the inner env's observation space (flattened to a vector).
    :param action_space: ``Discrete`` or ``MultiDiscrete``.
    :param n_explore: explore rollouts ``K``.
    :param memory: ``"MetaLSTM"`` (default) or ``"CentralLSTM"``.
    :param hidden_size: units of a Rollout-LSTM (MetaLSTM) or of the central LSTM (CentralLSTM).
    :param meta_hidden_size: units of the Meta-LSTM (MetaLSTM only).
    :param exploit_hidden_size: units of the exploit LSTM.
    :param exploit_pi_gain: orthogonal gain of the exploit policy head (SB3's heads use 0.01). The
        exploit sub-episode learns what the explore phase found only through ``r(h^m_T)``, whose
        differences between tasks are small at initialisation (about 1e-3 on 3-Monty-Hall); at 0.01
        they reach the logits at about 1e-6 and learning waits on a long plateau, during which the
        uninformed exploit policy drifts to the NOOP. Gain 1 shortens the plateau (measured with a
        scripted explore phase, ``tests/cemrl/test_exploit_learning.py``).
    :param normalize_slots: the explore heads read their slot of the memory output layer-normalised
        (no affine parameters). Without it, the explore policies become deterministic (what the
        divergence loss asks) by growing the memory's output: on 10-Monty-Hall the channel's state
        after the first step grew from 0.02 to 0.5 within 400 updates, dominated the Rollout-LSTMs'
        gates at the step that reads the explore rewards, and cut the final channel state's
        response to a rollout's reward tenfold (2.2e-3 to 1.4e-4), so the exploit never learned to
        read it. Normalised, the heads' weights carry the determinism and the response stays
        (1.6e-3 after 500 updates, then grows as the exploit learns to read it).
    :param normalize_exploit: the exploit heads read the exploit LSTM's output layer-normalised (no
        affine parameters): the task-dependent part of that output is small beside its common part
        at initialisation, and normalising its scale let the exploit learn from a scripted explore
        phase on 10-Monty-Hall about three times sooner (greedy success 0.5 at 400 updates against
        1,200-1,600 without, entropy coefficient 1).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        n_explore: int,
        memory: str = "MetaLSTM",
        hidden_size: int = 64,
        meta_hidden_size: int = 128,
        exploit_hidden_size: int = 64,
        exploit_pi_gain: float = 1.0,
        normalize_slots: bool = True,
        normalize_exploit: bool = True,
    ) -> None:
        super().__init__()
        if memory not in COMMUNICATION_MEMORIES:
            raise ValueError(f"memory must be one of {sorted(COMMUNICATION_MEMORIES)}, got {memory!r}")
        if not np.isfinite(exploit_pi_gain) or exploit_pi_gain <= 0:
            raise ValueError(f"exploit_pi_gain must be a finite number > 0, got {exploit_pi_gain!r}")
        self.observation_space = observation_space
        self.action_space = action_space
        self.actions = FactoredCategorical(action_space)
        self.n_explore = int(n_explore)
        self.obs_dim = int(spaces.flatdim(observation_space))
        #: per-step features ``d``: observation, previous action one-hots, previous reward, alive.
        self.feature_dim = self.obs_dim + self.actions.n_logits + 2
        memory_input = self.n_explore * self.feature_dim
        if memory == "MetaLSTM":
            self.memory: MetaLSTM | CentralLSTM = MetaLSTM(memory_input, self.n_explore, hidden_size, meta_hidden_size)
        else:
            self.memory = CentralLSTM(memory_input, self.n_explore, hidden_size)
        slot, n_logits = self.memory.slot_dim, self.actions.n_logits
        self.normalize_slots = bool(normalize_slots)
        self.normalize_exploit = bool(normalize_exploit)
        # Per-rollout heads as stacked weights: one einsum for all rollouts. Small policy weights as SB3.
        self.explore_pi_weight = nn.Parameter(th.randn(self.n_explore, slot, n_logits) * 0.01 / np.sqrt(slot))
        self.explore_pi_bias = nn.Parameter(th.zeros(self.n_explore, n_logits))
        self.explore_vf_weight = nn.Parameter(th.randn(self.n_explore, slot, 1) / np.sqrt(slot))
        self.explore_vf_bias = nn.Parameter(th.zeros(self.n_explore, 1))
        self.exploit_memory = LSTMMemory(self.feature_dim, hidden_size=exploit_hidden_size)
        self.exploit_init = nn.Linear(self.memory.meta_dim, 2 * exploit_hidden_size)  # r(h^m_T)
        self.exploit_pi = nn.Linear(exploit_hidden_size, n_logits)
        self.exploit_vf = nn.Linear(exploit_hidden_size, 1)
        nn.init.orthogonal_(self.exploit_pi.weight, gain=exploit_pi_gain)
        nn.init.zeros_(self.exploit_pi.bias)

    def explore_initial_state(self, batch_size: int, device: th.device | str = "cpu") -> State:
        return self.memory.initial_state(batch_size, device)

    def explore_forward(self, features: th.Tensor, state: State, starts: th.Tensor) -> tuple[th.Tensor, th.Tensor, State]:
        """Log-probabilities ``[T, B, K, sum(nvec)]`` and values ``[T, B, K]`` of the explore rollouts.

        :param features: ``[T, B, K, d]``; rollout ``k`` of slot ``k`` acts on its slot of the output.
        :param state: the communication memory's state, batch ``B``.
        :param starts: ``[T, B]``, 1 at the first step of a meta-episode.
        """
        slots, new_state = self.explore_slots(features, state, starts)
        log_probs, values = self.explore_heads(slots)
        return log_probs, values, new_state

    def explore_slots(self, features: th.Tensor, state: State, starts: th.Tensor) -> tuple[th.Tensor, State]:
        """The communication memory's output per rollout, ``[T, B, K, F]``, and its new state."""
        steps, batch = features.shape[:2]
        y, new_state = self.memory(features.reshape(steps, batch, -1), state, starts)
        return y.reshape(steps, batch, self.n_explore, self.memory.slot_dim), new_state

    def explore_heads(self, slots: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Rollout ``k``'s heads on its slot ``[T, B, K, F]``: log-probs ``[T, B, K, sum(nvec)]``, values ``[T, B, K]``."""
        if self.normalize_slots:
            slots = nn.functional.layer_norm(slots, slots.shape[-1:])
        logits = th.einsum("tbkf,kfa->tbka", slots, self.explore_pi_weight) + self.explore_pi_bias
        values = (th.einsum("tbkf,kfa->tbka", slots, self.explore_vf_weight) + self.explore_vf_bias).squeeze(-1)
        return self.actions.log_softmax(logits), values

    def exploit_initial_state(self, explore_state: State) -> State:
        """``h^exploit_0 = r(h^m_T)``: the exploit LSTM's ``(h, c)`` ``[B, 1, H]`` from the channel's final state."""
        h, c = self.exploit_init(self.memory.meta_features(explore_state)).chunk(2, dim=-1)
        return LSTMState(th.tanh(h).unsqueeze(1), c.unsqueeze(1))

    def exploit_forward(self, features: th.Tensor, state: State, starts: th.Tensor) -> tuple[th.Tensor, th.Tensor, State]:
        """Log-probabilities ``[T, B, sum(nvec)]`` and values ``[T, B]`` of the exploit sub-episode.

        :param features: ``[T, B, d]``; :param state: from :meth:`exploit_initial_state`;
        :param starts: ``[T, B]`` (zeros: the start state is not reset to zeros).
        """
        y, new_state = self.exploit_memory(features, state, starts)
        if self.normalize_exploit:
            y = nn.functional.layer_norm(y, y.shape[-1:])
        return self.actions.log_softmax(self.exploit_pi(y)), self.exploit_vf(y).squeeze(-1), new_state

    def set_training_mode(self, mode: bool) -> None:
        self.train(mode)
