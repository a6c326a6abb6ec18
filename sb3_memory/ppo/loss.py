"""The masked PPO loss of one minibatch of chunks.

Chunks cut short by ``n_steps`` are zero-padded (``MemoryRolloutSamples.mask`` is 0 there), so every
mean, and the advantage normalisation, runs over the real steps only.
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th


class PPOLoss(NamedTuple):
    """The loss of a minibatch and its parts (0-dim tensors).

    :param loss: what the optimizer minimises: ``policy + ent_coef * entropy + vf_coef * value``.
    :param policy_loss: the clipped surrogate, negated.
    :param value_loss: mean squared error of the (optionally clipped) values against the returns.
    :param entropy_loss: the mean entropy, negated (``-mean(-log_prob)`` where the distribution
        has no closed-form entropy).
    :param clip_fraction: share of real steps whose probability ratio left ``[1 - clip, 1 + clip]``.
    :param approx_kl: ``mean((r - 1) - log r)``, the KL estimate SB3 stops on (``target_kl``).
    """

    loss: th.Tensor
    policy_loss: th.Tensor
    value_loss: th.Tensor
    entropy_loss: th.Tensor
    clip_fraction: th.Tensor
    approx_kl: th.Tensor


def normalize_advantages(advantages: th.Tensor, real: th.Tensor) -> th.Tensor:
    """Advantages with zero mean and unit standard deviation over the real steps.

    A minibatch with a single real step (a chunk that holds one step of a rollout) is returned
    unchanged, as SB3's PPO does: the standard deviation of one value is undefined.

    :param advantages: ``[N]``.
    :param real: ``[N]`` bool, False on padding.
    """
    valid = advantages[real]
    if valid.numel() < 2:
        return advantages
    return (advantages - valid.mean()) / (valid.std() + 1e-8)


def ppo_loss(
    *,
    log_prob: th.Tensor,
    old_log_prob: th.Tensor,
    values: th.Tensor,
    old_values: th.Tensor,
    entropy: th.Tensor | None,
    advantages: th.Tensor,
    returns: th.Tensor,
    real: th.Tensor,
    clip_range: float,
    clip_range_vf: float | None,
    ent_coef: float,
    vf_coef: float,
    normalize_advantage: bool,
) -> PPOLoss:
    """PPO's clipped objective over the real steps of a minibatch; every tensor is ``[N]``.

    :param log_prob: log-probabilities of the taken actions under the current policy.
    :param old_log_prob: the same, recorded while acting.
    :param values: values of the current critic.
    :param old_values: values recorded while acting.
    :param entropy: entropies of the current policy, or None where the distribution has none.
    :param advantages: GAE advantages.
    :param returns: lambda-returns (the value targets).
    :param real: bool, False on the padding of a chunk.
    :param clip_range: clipping parameter of the probability ratio.
    :param clip_range_vf: clipping parameter of the value change, or None for no value clipping.
    :param ent_coef: entropy coefficient.
    :param vf_coef: value-loss coefficient.
    :param normalize_advantage: normalise the advantages over the real steps first.
    """
    if normalize_advantage:
        advantages = normalize_advantages(advantages, real)
    n_real = real.sum().clamp(min=1)

    def mean(x: th.Tensor) -> th.Tensor:
        # A masked sum, not x[real].mean(): no gather, and padding never enters the graph.
        return th.where(real, x, th.zeros_like(x)).sum() / n_real

    log_ratio = log_prob - old_log_prob
    ratio = th.exp(log_ratio)
    surrogate = th.min(advantages * ratio, advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
    policy_loss = -mean(surrogate)
    if clip_range_vf is not None:
        values = old_values + th.clamp(values - old_values, -clip_range_vf, clip_range_vf)
    value_loss = mean((returns - values) ** 2)
    entropy_loss = -mean(entropy) if entropy is not None else -mean(-log_prob)
    with th.no_grad():
        clip_fraction = mean(((ratio - 1).abs() > clip_range).float())
        approx_kl = mean((ratio - 1) - log_ratio)
    loss = policy_loss + ent_coef * entropy_loss + vf_coef * value_loss
    return PPOLoss(loss, policy_loss, value_loss, entropy_loss, clip_fraction, approx_kl)
