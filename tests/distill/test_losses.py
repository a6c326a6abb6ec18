"""ALD's losses on hand-made distributions and V-trace on a hand-made batch."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from torch.distributions import Categorical, Normal

from sb3_memory.distill.losses import corrected_ppo_loss, kl_divergence, policy_distillation, value_distillation, vtrace


def test_kl_is_zero_for_equal_policies_and_positive_otherwise() -> None:
    logits = th.tensor([[0.1, 2.0, -1.0], [0.0, 0.0, 0.0]])
    assert th.allclose(kl_divergence(Categorical(logits=logits), Categorical(logits=logits.clone())), th.zeros(2), atol=1e-7)
    other = Categorical(logits=th.tensor([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]]))
    assert (kl_divergence(Categorical(logits=logits), other) > 1e-3).all()
    mean, std = th.tensor([[0.0, 1.0]]), th.tensor([[1.0, 0.5]])
    assert th.allclose(kl_divergence(Normal(mean, std), Normal(mean.clone(), std.clone())), th.zeros(1), atol=1e-7)
    assert kl_divergence(Normal(mean, std), Normal(mean + 1, std)).shape == (1,)  # summed over action dims


def test_kl_direction_is_the_thesis_one() -> None:
    # Eq. 7.1 is KL(pi_A || pi_L) = sum_a pi_A(a) log(pi_A(a) / pi_L(a)).
    p, q = th.tensor([[0.7, 0.2, 0.1]]), th.tensor([[0.4, 0.4, 0.2]])
    expected = float((p * (p / q).log()).sum())
    real = th.ones(1, dtype=th.bool)
    assert float(policy_distillation(Categorical(probs=p), Categorical(probs=q), real)) == pytest.approx(expected, rel=1e-6)


def test_distillation_gradient_reaches_only_the_trained_side() -> None:
    actor_logits = th.zeros(4, 3, requires_grad=True)
    learner_logits = th.randn(4, 3, requires_grad=True)
    real = th.ones(4, dtype=th.bool)
    # The actor toward the learner: the learner's distribution is a stored constant.
    policy_distillation(Categorical(logits=actor_logits), Categorical(logits=learner_logits.detach()), real).backward()
    assert actor_logits.grad is not None and actor_logits.grad.abs().sum() > 0 and learner_logits.grad is None
    actor_logits.grad = None
    # The learner regularised toward the actor: the actor's distribution is the one recorded while acting.
    policy_distillation(Categorical(logits=actor_logits.detach()), Categorical(logits=learner_logits), real).backward()
    assert learner_logits.grad is not None and learner_logits.grad.abs().sum() > 0 and actor_logits.grad is None
    # Value distillation trains the actor's value only, even if the learner's value carries a graph.
    actor_values, learner_values = th.zeros(4, requires_grad=True), th.ones(4, requires_grad=True)
    loss = value_distillation(actor_values, learner_values, real)
    assert float(loss) == pytest.approx(0.5)
    loss.backward()
    assert actor_values.grad is not None and learner_values.grad is None


def test_masked_steps_do_not_count() -> None:
    p = Categorical(logits=th.tensor([[0.0, 0.0], [5.0, 0.0]]))
    q = Categorical(logits=th.tensor([[0.0, 0.0], [0.0, 5.0]]))
    assert float(policy_distillation(p, q, th.tensor([True, False]))) == pytest.approx(0.0, abs=1e-7)


def test_vtrace_on_a_hand_made_batch() -> None:
    # T = 2, one env; rho = min(1, [2, 0.5]) = [1, 0.5], c = [1, 0.5], gamma 0.9, lambda 1.
    # delta_0 = 1 (1 + 0.9 * 1.0 - 0.5) = 1.4, delta_1 = 0.5 (2 + 0.9 * 2.0 - 1.0) = 1.4
    # v_1 = 1.0 + 1.4 = 2.4, v_0 = 0.5 + 1.4 + 0.9 * 1 * 1.4 = 3.16
    # advantages: 1 + 0.9 * 2.4 - 0.5 = 2.66 and 2 + 0.9 * 2.0 - 1.0 = 2.8
    result = vtrace(
        log_rho=th.tensor([[float(np.log(2.0))], [float(np.log(0.5))]]),
        rewards=th.tensor([[1.0], [2.0]]),
        values=th.tensor([[0.5], [1.0], [2.0]]),
        next_episode_starts=th.zeros(2, 1),
        gamma=0.9,
    )
    assert th.allclose(result.values.flatten(), th.tensor([3.16, 2.4]), atol=1e-6)
    assert th.allclose(result.advantages.flatten(), th.tensor([2.66, 2.8]), atol=1e-6)
    assert th.allclose(result.rho.flatten(), th.tensor([1.0, 0.5]))


def test_vtrace_does_not_bootstrap_through_an_episode_end() -> None:
    # Step 0 ends its episode: v_0 = V_0 + (r_0 - V_0) = 1.0, advantage r_0 - V_0 = 0.5; v_1 = 1.0 + 2.8.
    result = vtrace(
        log_rho=th.zeros(2, 1),
        rewards=th.tensor([[1.0], [2.0]]),
        values=th.tensor([[0.5], [1.0], [2.0]]),
        next_episode_starts=th.tensor([[1.0], [0.0]]),
        gamma=0.9,
    )
    assert th.allclose(result.values.flatten(), th.tensor([1.0, 3.8]), atol=1e-6)
    assert th.allclose(result.advantages.flatten(), th.tensor([0.5, 2.8]), atol=1e-6)


def test_on_policy_vtrace_targets_are_the_gae_returns() -> None:
    generator = th.Generator().manual_seed(0)
    rewards, values = th.rand(20, 3, generator=generator), th.rand(21, 3, generator=generator)
    ends = (th.rand(20, 3, generator=generator) < 0.2).float()
    gamma, lam = 0.99, 0.95
    result = vtrace(log_rho=th.zeros(20, 3), rewards=rewards, values=values, next_episode_starts=ends, gamma=gamma, lam=lam)
    advantage, gae = th.zeros(3), th.zeros(20, 3)
    for t in reversed(range(20)):
        delta = rewards[t] + gamma * (1 - ends[t]) * values[t + 1] - values[t]
        advantage = delta + gamma * lam * (1 - ends[t]) * advantage
        gae[t] = advantage
    assert th.allclose(result.values, gae + values[:-1], atol=1e-5)


def test_vtrace_of_two_halves_chained_by_the_last_correction_is_vtrace_of_the_whole() -> None:
    generator = th.Generator().manual_seed(1)
    log_rho = th.randn(20, 3, generator=generator)
    rewards, values = th.rand(20, 3, generator=generator), th.rand(21, 3, generator=generator)
    ends = (th.rand(20, 3, generator=generator) < 0.1).float()
    options = dict(gamma=0.99, lam=0.95)
    whole = vtrace(log_rho=log_rho, rewards=rewards, values=values, next_episode_starts=ends, **options)
    second = vtrace(log_rho=log_rho[10:], rewards=rewards[10:], values=values[10:], next_episode_starts=ends[10:], **options)
    first = vtrace(
        log_rho=log_rho[:10],
        rewards=rewards[:10],
        values=values[:11],
        next_episode_starts=ends[:10],
        last_correction=second.values[0] - values[10],
        **options,
    )
    assert th.allclose(th.cat([first.values, second.values]), whole.values, atol=1e-5)
    assert th.allclose(th.cat([first.advantages, second.advantages]), whole.advantages, atol=1e-5)


def test_corrected_ppo_is_ppo_when_the_actor_is_the_learner() -> None:
    generator = th.Generator().manual_seed(1)
    log_prob = th.randn(8, generator=generator, requires_grad=True)
    advantages = th.randn(8, generator=generator)
    terms = corrected_ppo_loss(
        log_prob=log_prob,
        proximal_log_prob=log_prob.detach(),
        rho=th.ones(8),
        advantages=advantages,
        values=th.zeros(8),
        value_targets=th.zeros(8),
        entropy=th.zeros(8),
        distill=th.zeros(8),
        real=th.ones(8, dtype=th.bool),
        clip_range=0.2,
        ent_coef=0.0,
        vf_coef=0.0,
        distill_coef=0.0,
        normalize_advantage=False,
    )
    assert float(terms.policy_loss) == pytest.approx(-float(advantages.mean()), rel=1e-6)
    terms.loss.backward()
    assert th.allclose(log_prob.grad, -advantages / 8, atol=1e-6)  # d/dlogp of -mean(A exp(logp - logp_old))


def test_a_truncated_weight_scales_the_surrogate() -> None:
    options = dict(
        proximal_log_prob=th.zeros(1),
        advantages=th.ones(1),
        values=th.zeros(1),
        value_targets=th.zeros(1),
        entropy=th.zeros(1),
        distill=th.zeros(1),
        real=th.ones(1, dtype=th.bool),
        clip_range=0.2,
        ent_coef=0.0,
        vf_coef=0.0,
        distill_coef=0.0,
        normalize_advantage=False,
    )
    full = corrected_ppo_loss(log_prob=th.zeros(1), rho=th.ones(1), **options)
    half = corrected_ppo_loss(log_prob=th.zeros(1), rho=th.full((1,), 0.5), **options)
    assert float(half.policy_loss) == pytest.approx(0.5 * float(full.policy_loss))
