"""Reward sharing between concurrent explore rollouts (thesis §5.2.2).

Every explore rollout of a meta-episode is trained on one shared return: the exploit sub-episode's
return plus a term of the explore rollouts' returns that the scheme chooses,

* ``"max"`` — Max-Until-Exploit, ``R = sum_t r_t + max_k sum_t r_t^(k)``: one rollout has to do well,
  the others are free to take risks;
* ``"stdev"`` — StDev-Until-Exploit, ``R = sum_t r_t + std_k sum_t r_t^(k)``: rollouts whose returns
  differ are rewarded (the population standard deviation, ``ddof = 0``);
* ``"max+stdev"`` — both terms summed (the "mixing schemes" row of Table 5.2);
* ``"zero"`` — Zero-Until-Exploit, ``R = sum_t r_t``: explore rewards are ignored, as in ERL².
"""

from __future__ import annotations

import torch as th

REWARD_SCHEMES = ("max", "stdev", "max+stdev", "zero")


def check_reward_scheme(scheme: str) -> str:
    """``scheme`` if it is one of :data:`REWARD_SCHEMES`; a ``ValueError`` that lists them otherwise."""
    if scheme not in REWARD_SCHEMES:
        raise ValueError(
            f"reward_scheme must be one of {REWARD_SCHEMES} (Max-, StDev-, Max+StDev- or Zero-Until-Exploit), got {scheme!r}"
        )
    return scheme


def shared_explore_term(explore_returns: th.Tensor, scheme: str) -> th.Tensor:
    """The scheme's term of the explore returns, one per meta-episode.

    :param explore_returns: ``[B, K]``, the return of each explore rollout of each meta-episode.
    :param scheme: one of :data:`REWARD_SCHEMES`.
    :return: ``[B]``.

    >>> returns = th.tensor([[-1.0, 0.1, -1.0]])
    >>> [round(float(shared_explore_term(returns, s)[0]), 4) for s in REWARD_SCHEMES]
    [0.1, 0.5185, 0.6185, 0.0]
    """
    check_reward_scheme(scheme)
    if explore_returns.dim() != 2:
        raise ValueError(f"explore_returns must have shape [B, K], got {tuple(explore_returns.shape)}")
    term = th.zeros(explore_returns.shape[0], dtype=explore_returns.dtype, device=explore_returns.device)
    if "max" in scheme:
        term = term + explore_returns.max(dim=1).values
    if "stdev" in scheme:
        term = term + explore_returns.std(dim=1, unbiased=False)
    return term


def shared_return(explore_returns: th.Tensor, exploit_return: th.Tensor, scheme: str) -> th.Tensor:
    """The return every explore rollout of a meta-episode is trained on: exploit return + the scheme's term.

    :param explore_returns: ``[B, K]``.
    :param exploit_return: ``[B]``, the (undiscounted) return of the exploit sub-episode.
    :return: ``[B]``.
    """
    return exploit_return + shared_explore_term(explore_returns, scheme)
