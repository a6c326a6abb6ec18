"""Episode success, computed once: ``info["is_success"]`` is whether the episode has succeeded so far.

SB3 reads ``info["is_success"]`` at the last step of an episode (``rollout/success_rate``,
``EvalCallback``), so the contract of the package is that every step's ``info["is_success"]``
holds the success of the episode *up to that step*, and the last step's holds the final answer.
Envs that report a per-step signal instead (Meta-World's ``info["success"]``, highway-env's
``info["crashed"]``) get it aggregated here, by :class:`EpisodeSuccess`:

* ``"any"`` — the episode is solved once one step succeeded (Meta-World's criterion);
* ``"all"`` — the episode succeeds only if every step did (e.g. no crash at any step).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym

SUCCESS_MODES = ("any", "all")
IS_SUCCESS_KEY = "is_success"


def check_success_mode(mode: str) -> str:
    """``mode`` if it is ``"any"`` or ``"all"``; a ``ValueError`` otherwise."""
    if mode not in SUCCESS_MODES:
        raise ValueError(f"success_mode must be one of {SUCCESS_MODES} (solved at any step, or at all steps), got {mode!r}")
    return mode


class EpisodeSuccess:
    """The success of an episode so far, from the success signals of its steps.

    Steps that report no signal (None) leave it unchanged; it is None until a step reports one.

    :param mode: ``"any"`` or ``"all"`` (see the module docstring).

    >>> success = EpisodeSuccess("any")
    >>> [success.update(step) for step in (None, False, True, False)]
    [None, False, True, True]
    >>> success.reset(); success.value is None
    True
    """

    def __init__(self, mode: str = "any") -> None:
        self.mode = check_success_mode(mode)
        self.value: bool | None = None

    def reset(self) -> None:
        """Start a new episode."""
        self.value = None

    def update(self, step: object) -> bool | None:
        """Fold in the signal of one step (anything truthy, or None for no signal) and return the success so far."""
        if step is None:
            return self.value
        step = bool(step)
        if self.value is None:
            self.value = step
        elif self.mode == "any":
            self.value = self.value or step
        else:
            self.value = self.value and step
        return self.value


class SuccessInfo(gym.Wrapper[Any, Any, Any, Any]):
    """Add ``info["is_success"]`` (the episode's success so far) to an env that reports a per-step signal.

    The other keys of ``info`` are kept as they are; ``is_success`` is left out of the steps before
    the first one with a signal.

    :param env: the env to wrap.
    :param step_success: the success signal of one step's ``info`` (True, False, or None for none).
    :param mode: ``"any"`` or ``"all"``: how the steps' signals make the episode's.

    >>> import gymnasium as gym
    >>> env = SuccessInfo(gym.make("CartPole-v1"), lambda info: True, mode="all")
    >>> _ = env.reset(seed=0)
    >>> env.step(0)[4]["is_success"]
    True
    """

    def __init__(self, env: gym.Env, step_success: Callable[[dict[str, Any]], bool | None], mode: str = "any") -> None:
        super().__init__(env)
        self.step_success = step_success
        self._success = EpisodeSuccess(mode)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self._success.reset()
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        success = self._success.update(self.step_success(info))
        if success is not None:
            info = {**info, IS_SUCCESS_KEY: success}
        return obs, reward, terminated, truncated, info
