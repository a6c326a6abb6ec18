"""Divergence losses between explore rollout policies on permuted trajectories (thesis §5.2.3).

Rollout ``i``'s policy is run on rollout ``rho(i)``'s trajectory (the communication memory sees the
permuted set of trajectories, so every memory state is a proper one), and its action distribution
is compared with the distribution that rollout ``rho(i)`` had on its own trajectory, cached while
acting. ``rho`` is a derangement, so no rollout is compared with itself. Training *maximises* the
divergence (the loss is its negative times a coefficient), which drives the rollouts apart.
"""

from __future__ import annotations

import numpy as np
import torch as th

DIVERGENCES = ("js", "kl")


def check_divergence(name: str) -> str:
    """``name`` if it is ``"js"`` (Jensen-Shannon) or ``"kl"`` (symmetric KL); a ``ValueError`` otherwise."""
    if name not in DIVERGENCES:
        raise ValueError(f"divergence must be one of {DIVERGENCES} (Jensen-Shannon or symmetric KL), got {name!r}")
    return name


def derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random permutation of ``range(n)`` without a fixed point (rejection sampling).

    :param n: number of rollouts, at least 2 (one rollout has no derangement).

    >>> rho = derangement(5, np.random.default_rng(0))
    >>> sorted(rho.tolist()), bool((rho != np.arange(5)).all())
    ([0, 1, 2, 3, 4], True)
    """
    if n < 2:
        raise ValueError(f"a derangement needs at least 2 rollouts, got {n}; use n_explore >= 2 or divergence_coef=0")
    while True:  # about e tries on average
        rho = rng.permutation(n)
        if not (rho == np.arange(n)).any():
            return rho


def symmetric_kl(log_p: th.Tensor, log_q: th.Tensor) -> th.Tensor:
    """``KL(p || q) + KL(q || p)`` over the last dimension, from log-probabilities.

    :param log_p: ``[..., A]``; :param log_q: ``[..., A]``. :return: ``[...]``.
    """
    return ((log_p.exp() - log_q.exp()) * (log_p - log_q)).sum(-1)


def jensen_shannon(log_p: th.Tensor, log_q: th.Tensor) -> th.Tensor:
    """``(KL(p || m) + KL(q || m)) / 2`` with ``m = (p + q) / 2`` over the last dimension (at most ``log 2``).

    :param log_p: ``[..., A]``; :param log_q: ``[..., A]``. :return: ``[...]``.
    """
    p, q = log_p.exp(), log_q.exp()
    log_m = th.log((p + q) / 2).clamp_min(-1e4)
    return 0.5 * ((p * (log_p - log_m)).sum(-1) + (q * (log_q - log_m)).sum(-1))


def divergence(log_p: th.Tensor, log_q: th.Tensor, name: str) -> th.Tensor:
    """The divergence ``name`` (``"js"`` or ``"kl"``) between two batches of categorical distributions."""
    return jensen_shannon(log_p, log_q) if check_divergence(name) == "js" else symmetric_kl(log_p, log_q)
