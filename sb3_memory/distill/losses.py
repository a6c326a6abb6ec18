"""The losses of Actor-Learner Distillation (thesis §7.2) and the learner's off-policy correction.

* :func:`policy_distillation` is eq. 7.1, ``KL(pi_A || pi_L)`` summed over the actions. ALD uses it
  both ways: the actor is trained toward the learner (gradient into ``pi_A``, the learner's
  distribution a constant from the Learner Runner) and the learner is regularised toward the actor
  (gradient into ``pi_L``, the actor's distribution a constant recorded while acting).
* :func:`value_distillation` is eq. 7.2, ``1/2 (V_L - V_A)^2``, training the actor's value only.
* :func:`vtrace` and :func:`corrected_ppo_loss` are the learner's RL objective on the actor's data.

Off-policy correction: importance-clipped PPO with V-trace targets
----------------------------------------------------------------
The thesis trains its learner with V-MPO plus V-trace. Here the learner is trained with the PPO
update that MemoryPPO (our baselines) uses, so that ALD and the baselines differ only in what
ALD adds; PPO's clip alone is not enough, because the data come from the actor ``mu = pi_A``, not
from the learner. The objective is the "decoupled" PPO of Hilton et al. (2022), the proximal
policy being the learner as the Learner Runner saw the batch (``pi_prox``):

* value targets and advantages are V-trace's (Espeholt et al. 2018) with ``rho_t = min(rho_bar,
  pi_prox / mu)`` and ``c_t = lambda min(c_bar, pi_prox / mu)``: ``v_t`` corrects the n-step return
  for the actor's actions, and the advantage of the taken action is ``r_t + gamma v_{t+1} - V(x_t)``;
  they run over each actor's whole trajectory of ``T_U`` steps, not over each ``seq_len`` chunk
  (the learner chains the chunks, :meth:`~sb3_memory.distill.processes.Learner.targets`);
* the surrogate is ``rho_t min(r A, clip(r, 1 - eps, 1 + eps) A)`` with ``r = pi_theta / pi_prox``:
  the clip keeps each update proximal to ``pi_prox``, however far the actor is from the learner,
  and the truncated weight ``rho_t`` corrects for the actor having sampled the action.

Why not plain V-trace: it takes one gradient step per batch, PPO takes ``n_epochs`` passes over a
batch; on two CPU cores the data are the scarce thing, so the learner reuses them as the baselines
do. When the actor is the learner (``mu = pi_prox``) and ``lambda = 1`` the targets are the
discounted returns and the loss is PPO's.
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import (
    CategoricalDistribution,
    DiagGaussianDistribution,
    Distribution,
)
from torch.distributions import Categorical, Normal


def check_action_space(action_space: spaces.Space) -> None:
    """Refuse action spaces whose distribution ALD cannot store and distil."""
    if not isinstance(action_space, (spaces.Discrete, spaces.Box)):
        raise ValueError(
            f"ActorLearnerDistillation distils Discrete and Box action distributions, got {action_space}; "
            "wrap the env to give it one of those action spaces"
        )


def distribution_parameters(distribution: Distribution) -> th.Tensor:
    """The parameters of an SB3 action distribution as one tensor ``[N, K]``.

    Categorical: the logits (``K`` actions); diagonal Gaussian: the means and the log standard
    deviations (``K = 2 x`` action dims). What the replay stores to distil a policy later.
    """
    if isinstance(distribution, CategoricalDistribution):
        return distribution.distribution.logits
    if isinstance(distribution, DiagGaussianDistribution):
        normal = distribution.distribution
        return th.cat([normal.mean, normal.stddev.log()], dim=-1)
    raise ValueError(f"no stored form for {type(distribution).__name__}: ALD distils categorical and Gaussian policies")


def torch_distribution(parameters: th.Tensor, action_space: spaces.Space) -> Categorical | Normal:
    """The torch distribution of :func:`distribution_parameters` ``[N, K]``."""
    if isinstance(action_space, spaces.Discrete):
        return Categorical(logits=parameters)
    mean, log_std = parameters.chunk(2, dim=-1)
    return Normal(mean, log_std.exp())


def kl_divergence(p: Categorical | Normal, q: Categorical | Normal) -> th.Tensor:
    """``KL(p || q)`` per sample ``[N]``, summed over the action dimensions of a Gaussian."""
    kl = th.distributions.kl_divergence(p, q)
    return kl.sum(dim=-1) if isinstance(p, Normal) else kl


def masked_mean(x: th.Tensor, real: th.Tensor) -> th.Tensor:
    """Mean of ``x`` over the steps where ``real`` is True (padding of a short chunk is left out)."""
    return th.where(real, x, th.zeros_like(x)).sum() / real.sum().clamp(min=1)


def policy_distillation(student: Categorical | Normal, teacher: Categorical | Normal, real: th.Tensor) -> th.Tensor:
    """Eq. 7.1 both ways: ``mean KL(pi_A || pi_L)`` over the real steps.

    The argument order is the thesis's, the gradient goes to whichever is not a constant: for the
    actor's distillation ``student = pi_A`` (trained) and ``teacher = pi_L`` (stored); for the
    learner's regulariser pass ``student = pi_A`` stored and ``teacher = pi_L`` trained.
    """
    return masked_mean(kl_divergence(student, teacher), real)


def value_distillation(actor_values: th.Tensor, learner_values: th.Tensor, real: th.Tensor) -> th.Tensor:
    """Eq. 7.2: ``mean 1/2 (V_L - V_A)^2`` over the real steps; ``learner_values`` is a constant."""
    return masked_mean(0.5 * (learner_values.detach() - actor_values) ** 2, real)


class VTrace(NamedTuple):
    """V-trace targets of a batch ``[T, N]``.

    :param values: ``v_t``, the value targets.
    :param advantages: ``r_t + gamma v_{t+1} - V(x_t)`` (not weighted by ``rho_t``).
    :param rho: the truncated importance weights ``min(rho_bar, pi / mu)``.
    """

    values: th.Tensor
    advantages: th.Tensor
    rho: th.Tensor


def vtrace(
    *,
    log_rho: th.Tensor,
    rewards: th.Tensor,
    values: th.Tensor,
    next_episode_starts: th.Tensor,
    gamma: float,
    lam: float = 1.0,
    rho_bar: float = 1.0,
    c_bar: float = 1.0,
    last_correction: th.Tensor | None = None,
) -> VTrace:
    """V-trace (Espeholt et al. 2018, eq. 1) over time-major ``[T, N]`` trajectories.

    :param log_rho: ``log pi(a_t|x_t) - log mu(a_t|x_t)`` of the taken actions, ``[T, N]``.
    :param rewards: ``[T, N]``.
    :param values: ``V(x_t)`` for ``t = 0..T``, ``[T + 1, N]`` (the last row bootstraps).
    :param next_episode_starts: ``[T, N]``, 1 where step ``t + 1`` starts a new episode (step ``t``
        ended one: no bootstrapping through it).
    :param gamma: discount.
    :param lam: the ``lambda`` of ``c_t = lambda min(c_bar, pi / mu)``.
    :param rho_bar: truncation of the weights of the temporal differences.
    :param c_bar: truncation of the traces.
    :param last_correction: ``[N]``, ``v_T - V(x_T)`` of the step after the last, where the
        trajectory goes on (a chunk continued by the next one); None: zeros (bootstrap with ``V``).
    """
    with th.no_grad():
        ratio = log_rho.exp()
        rho = ratio.clamp(max=rho_bar)
        c = lam * ratio.clamp(max=c_bar)
        discount = gamma * (1.0 - next_episode_starts)
        deltas = rho * (rewards + discount * values[1:] - values[:-1])
        correction = th.zeros_like(values)  # v_t - V(x_t); after the last step: given, or zero
        if last_correction is not None:
            correction[-1] = last_correction
        for t in reversed(range(rewards.shape[0])):
            correction[t] = deltas[t] + discount[t] * c[t] * correction[t + 1]
        targets = values + correction
        advantages = rewards + discount * targets[1:] - values[:-1]
    return VTrace(targets[:-1], advantages, rho)


class LearnerLoss(NamedTuple):
    """The learner's loss of a minibatch and its parts (0-dim tensors)."""

    loss: th.Tensor
    policy_loss: th.Tensor
    value_loss: th.Tensor
    entropy_loss: th.Tensor
    distill_loss: th.Tensor
    clip_fraction: th.Tensor


def corrected_ppo_loss(
    *,
    log_prob: th.Tensor,
    proximal_log_prob: th.Tensor,
    rho: th.Tensor,
    advantages: th.Tensor,
    values: th.Tensor,
    value_targets: th.Tensor,
    entropy: th.Tensor,
    distill: th.Tensor,
    real: th.Tensor,
    clip_range: float,
    ent_coef: float,
    vf_coef: float,
    distill_coef: float,
    normalize_advantage: bool = True,
) -> LearnerLoss:
    """Importance-clipped PPO on the actor's data (see the module docstring); every tensor is ``[N]``.

    :param log_prob: log-probabilities of the taken actions under the learner being trained.
    :param proximal_log_prob: the same under the learner of the Learner Runner.
    :param rho: truncated weights ``min(rho_bar, pi_prox / mu)`` (constants).
    :param advantages: V-trace advantages of the taken actions.
    :param values: the learner's values.
    :param value_targets: V-trace targets.
    :param entropy: entropies of the learner's distribution.
    :param distill: per-step ``KL(pi_A || pi_L)``, the regulariser toward the actor (eq. 7.1).
    :param real: bool, False on padding.
    """
    if normalize_advantage:
        valid = advantages[real]
        if valid.numel() > 1:
            advantages = (advantages - valid.mean()) / (valid.std() + 1e-8)
    ratio = th.exp(log_prob - proximal_log_prob)
    surrogate = rho * th.min(advantages * ratio, advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
    policy_loss = -masked_mean(surrogate, real)
    value_loss = masked_mean((value_targets - values) ** 2, real)
    entropy_loss = -masked_mean(entropy, real)
    distill_loss = masked_mean(distill, real)
    with th.no_grad():
        clip_fraction = masked_mean(((ratio - 1).abs() > clip_range).float(), real)
    loss = policy_loss + vf_coef * value_loss + ent_coef * entropy_loss + distill_coef * distill_loss
    return LearnerLoss(loss, policy_loss, value_loss, entropy_loss, distill_loss, clip_fraction)
