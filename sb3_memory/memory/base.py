"""The memory protocol: the one interface every memory architecture implements.

A memory is an :class:`torch.nn.Module` that turns a sequence of feature vectors into a sequence of
outputs while carrying a *state* from step to step. MemoryPPO never looks inside a state: it stores,
slices, concatenates and resets states only through the helpers of this module, so a new
architecture is one new file that subclasses :class:`Memory`.

Conventions
-----------
* A state is a tensor, or a (possibly nested) tuple, list or dict of tensors. **Every tensor in a
  state has the batch (env) dimension first**: an LSTM state is ``(h, c)`` with ``h`` of shape
  ``[B, num_layers, hidden]``.
* ``forward`` never modifies the state it is given in place (the rollout buffer keeps references to
  states at chunk starts).
* The state is reset *at* every step whose ``episode_starts`` is 1, inside a sequence too: the output
  at such a step is computed from :meth:`Memory.initial_state`, not from the previous state.
* Step-by-step and chunked calls agree: feeding ``[T, B, D]`` at once equals feeding ``T`` calls of
  ``[1, B, D]`` that pass the state along (to 1e-5; a test for every module).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Union

import numpy as np
import torch as th
from torch import nn

#: A memory state: a tensor or a nested tuple / list / dict of tensors, batch dimension first.
State = Union[th.Tensor, tuple[Any, ...], list[Any], dict[str, Any]]


class Memory(nn.Module):
    """Base class of all memory modules.

    :param input_dim: size ``D`` of the feature vector fed at every step.

    Subclasses set :attr:`output_dim` in ``__init__`` and implement :meth:`initial_state` and
    :meth:`forward`.
    """

    #: size ``H`` of the output vector at every step.
    output_dim: int
    #: Whether the constructor takes ``observation_space=`` (the policy's whole observation space).
    #: Memories that read observation entries besides the features (the Neural Map reads the agent's
    #: position) set it, check the space there and name the entries in :attr:`side_inputs`.
    reads_observation: ClassVar[bool] = False
    #: Keys of the (Dict) observation that the policy passes to :meth:`forward` as keyword
    #: arguments, each time-major ``[T, B, ...]`` like ``x``.
    side_inputs: tuple[str, ...] = ()

    def __init__(self, input_dim: int) -> None:
        super().__init__()
        if int(input_dim) < 1:
            raise ValueError(f"input_dim must be a positive integer, got {input_dim!r}")
        self.input_dim = int(input_dim)

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> State:
        """The state at the start of an episode.

        :param batch_size: number of independent sequences (envs or chunks) ``B``.
        :param device: device of the returned tensors.
        :return: a state whose tensors all have ``B`` as their first dimension.
        """
        raise NotImplementedError

    def forward(  # type: ignore[override]
        self,
        x: th.Tensor,
        state: State,
        episode_starts: th.Tensor,
        *,
        return_state: bool = True,
    ) -> tuple[th.Tensor, State | None]:
        """Run the memory over a sequence.

        :param x: features, shape ``[T, B, D]``.
        :param state: state before step 0, batch size ``B``.
        :param episode_starts: shape ``[T, B]``, 1 where a new episode starts at that step (the state
            is reset before the step is processed).
        :param return_state: when False the module may skip building the final state and return
            ``None`` in its place (training only needs the outputs).
        :return: outputs of shape ``[T, B, H]`` and the state after step ``T - 1``.
        """
        raise NotImplementedError

    def on_parameters_changed(self) -> None:
        """Drop whatever the module caches from its parameters; called after they changed in place.

        MemoryPPO calls it (through :func:`parameters_changed`) after every optimizer step; a memory
        that caches values derived from its weights for acting (the GTrXL's relative keys) clears
        them here. Call it after changing weights in place by other means. The default does nothing.
        """

    def reset_state(self, state: State, episode_starts: th.Tensor) -> State:
        """Replace the state of every sequence whose ``episode_starts`` is 1 by the initial state.

        :param state: state of batch size ``B``.
        :param episode_starts: shape ``[B]``.
        """
        batch_size = episode_starts.shape[0]
        initial = self.initial_state(batch_size, episode_starts.device)
        return reset_where(state, initial, episode_starts)


def parameters_changed(module: nn.Module) -> None:
    """Call :meth:`Memory.on_parameters_changed` on every memory inside ``module`` (a policy, say)."""
    for submodule in module.modules():
        if isinstance(submodule, Memory):
            submodule.on_parameters_changed()


# --- state helpers: the only way MemoryPPO touches a state -------------------------------------


def map_state(fn: Callable[..., Any], state: State, *others: Any) -> Any:
    """Apply ``fn`` to every tensor of ``state`` (and the matching tensors of ``others``)."""
    if isinstance(state, (th.Tensor, np.ndarray)):
        if any(not isinstance(other, (th.Tensor, np.ndarray)) for other in others):
            raise TypeError("the states do not have the same structure: a tensor faces a container")
        return fn(state, *others)
    if any(not _same_container(state, other) for other in others):
        raise TypeError(
            f"the states do not have the same structure: {type(state).__name__} of {len(state)} items "
            f"faces {[type(other).__name__ for other in others]}"
        )
    if isinstance(state, dict):
        return {key: map_state(fn, value, *(other[key] for other in others)) for key, value in state.items()}
    if isinstance(state, (tuple, list)):
        mapped = [map_state(fn, value, *(other[i] for other in others)) for i, value in enumerate(state)]
        if hasattr(state, "_fields"):  # a NamedTuple keeps its type
            return type(state)(*mapped)
        return type(state)(mapped)
    raise TypeError(f"a memory state holds tensors, tuples, lists and dicts; got {type(state).__name__}")


def _same_container(a: Any, b: Any) -> bool:
    """Same container type and length; any two tuples match (an ``LSTMState`` and a plain ``(h, c)``)."""
    same_type = type(a) is type(b) or (isinstance(a, tuple) and isinstance(b, tuple))
    return same_type and len(a) == len(b)


def state_leaves(state: State) -> list[th.Tensor]:
    """All tensors of a state, in a fixed order."""
    leaves: list[th.Tensor] = []

    def collect(leaf: th.Tensor) -> th.Tensor:
        leaves.append(leaf)
        return leaf

    map_state(collect, state)
    return leaves


def state_batch_size(state: State) -> int | None:
    """Batch size ``B`` of a state (its first dimension), or None for a state without tensors."""
    leaves = state_leaves(state)
    return int(leaves[0].shape[0]) if leaves else None


def index_state(state: State, index: th.Tensor | slice | int | np.ndarray) -> State:
    """Select sequences of a state along the batch dimension."""
    return map_state(lambda x: x[index], state)


def cat_states(states: Sequence[State]) -> State:
    """Concatenate states along the batch dimension."""
    return map_state(lambda *xs: th.cat(xs, dim=0), states[0], *states[1:])


def detach_state(state: State) -> State:
    """A copy of the state cut from the autograd graph."""
    return map_state(lambda x: x.detach().clone(), state)


def state_to_numpy(state: State) -> State:
    """The state with every tensor moved to a numpy array (for ``predict``)."""
    return map_state(lambda x: x.detach().cpu().numpy(), state)


def state_to_tensor(state: State, device: th.device | str) -> State:
    """The state with every array or tensor moved to a float32 tensor on ``device``."""
    return map_state(lambda x: th.as_tensor(x, dtype=th.float32, device=device), state)


def reset_where(state: State, initial: State, episode_starts: th.Tensor) -> State:
    """Per sequence, ``initial`` where ``episode_starts`` is 1, else ``state``.

    :param episode_starts: shape ``[B]``.
    """
    starts = episode_starts.bool()

    def pick(current: th.Tensor, init: th.Tensor) -> th.Tensor:
        mask = starts.reshape(-1, *([1] * (current.dim() - 1)))
        return th.where(mask, init.to(current.dtype), current)

    return map_state(pick, state, initial)
