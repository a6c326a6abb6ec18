"""Reward sharing on hand-made returns; derangements; divergences symmetric and zero for equal policies."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from sb3_memory.cemrl import REWARD_SCHEMES, derangement, jensen_shannon, shared_return, symmetric_kl
from sb3_memory.cemrl.divergence import divergence
from sb3_memory.cemrl.reward_sharing import shared_explore_term


def test_each_reward_scheme_on_hand_made_returns() -> None:
    explore = th.tensor([[-1.0, 0.1, -1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    exploit = th.tensor([0.1, -1.0])
    std = float(np.std([-1.0, 0.1, -1.0, 0.0]))
    expected = {
        "max": [0.1 + 0.1, -1.0],
        "stdev": [0.1 + std, -1.0],
        "max+stdev": [0.1 + 0.1 + std, -1.0],
        "zero": [0.1, -1.0],
    }
    for scheme in REWARD_SCHEMES:
        th.testing.assert_close(shared_return(explore, exploit, scheme), th.tensor(expected[scheme]))


def test_reward_sharing_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="reward_scheme must be one of"):
        shared_return(th.zeros(1, 2), th.zeros(1), "mean")
    with pytest.raises(ValueError, match=r"\[B, K\]"):
        shared_explore_term(th.zeros(3), "max")


@pytest.mark.parametrize("n", [2, 3, 9])
def test_derangements_have_no_fixed_point_and_are_permutations(n: int) -> None:
    rng = np.random.default_rng(0)
    draws = [derangement(n, rng) for _ in range(200)]
    for rho in draws:
        assert sorted(rho.tolist()) == list(range(n))
        assert (rho != np.arange(n)).all()
    if n > 2:  # not always the same one
        assert len({tuple(rho) for rho in draws}) > 1


def test_derangement_of_one_rollout_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="at least 2 rollouts"):
        derangement(1, np.random.default_rng(0))


@pytest.mark.parametrize("fn", [symmetric_kl, jensen_shannon])
def test_divergences_are_symmetric_zero_for_equal_and_positive_otherwise(fn: object) -> None:
    th.manual_seed(0)
    p, q = th.randn(6, 4).log_softmax(-1), th.randn(6, 4).log_softmax(-1)
    th.testing.assert_close(fn(p, q), fn(q, p))  # type: ignore[operator]
    th.testing.assert_close(fn(p, p), th.zeros(6), atol=1e-6, rtol=0)  # type: ignore[operator]
    assert (fn(p, q) > 0).all()  # type: ignore[operator]


def test_jensen_shannon_is_bounded_by_log_2_and_kl_matches_torch() -> None:
    p = th.tensor([[0.0, -1e9]]).log_softmax(-1)
    q = th.tensor([[-1e9, 0.0]]).log_softmax(-1)
    assert float(jensen_shannon(p, q)) == pytest.approx(math.log(2), abs=1e-5)
    a, b = th.tensor([[0.2, 0.8]]).log(), th.tensor([[0.6, 0.4]]).log()
    kl = th.nn.functional.kl_div(b, a, log_target=True, reduction="sum") + th.nn.functional.kl_div(
        a, b, log_target=True, reduction="sum"
    )
    th.testing.assert_close(symmetric_kl(a, b)[0], kl)
    with pytest.raises(ValueError, match="divergence must be one of"):
        divergence(a, b, "wasserstein")
