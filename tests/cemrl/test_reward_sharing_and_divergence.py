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


def expected_shared_return(scheme: str, opened: int, n_doors: int = 10, n_explore: int = 9) -> tuple[float, float]:
    """Mean shared return and exploit success over the good door when ``opened`` rollouts open distinct doors, the rest NOOP.

    The exploit plays the best it can on what the explore phase shows: the good door when a rollout
    found it or one door is left; else the NOOP (a guess among two or more doors is worth < 0).
    """
    total, successes = 0.0, 0
    for good in range(n_doors):
        returns = [0.1 if door == good else -1.0 for door in range(opened)] + [0.0] * (n_explore - opened)
        known = good < opened or n_doors - opened == 1
        total += float(shared_return(th.tensor([returns]), th.tensor([0.1 if known else 0.0]), scheme)[0])
        successes += known
    return total / n_doors, successes / n_doors


def test_on_10_monty_hall_the_schemes_optima_do_not_open_9_doors() -> None:
    """With the thesis's rewards (+0.1, -1, NOOP 0), Max-Until-Exploit is best with 8 doors and a NOOP.

    Nine doors make the exploit sure of the door every time, but cost -1 in the explore maximum when
    the tenth door is the good one: 0.09 against 0.16 for eight doors, whose exploit succeeds 80% of
    the time. So a run that reaches the scheme's optimum ends at 80% exploit success; the thesis's
    100% with 9.00 doors visited is the nine-door configuration, where one rollout's switch to the
    NOOP would gain 0.07. StDev-Until-Exploit is best at 6 doors (60%).
    """
    for scheme, best, success in (("max", 8, 0.8), ("stdev", 6, 0.6), ("zero", 9, 1.0)):
        values = [expected_shared_return(scheme, m)[0] for m in range(10)]
        assert int(np.argmax(values)) == best, (scheme, values)
        assert expected_shared_return(scheme, best)[1] == pytest.approx(success)
    assert expected_shared_return("max", 9)[0] == pytest.approx(0.09)
    assert expected_shared_return("max", 8)[0] == pytest.approx(0.16)
