"""CEMRL learns 3-Monty-Hall where RL² collapses to the NOOP (issue 14, item 7), in the benchmark's settings.

Both agents are trained by ``benchmarks/cemrl.py``'s ``train_cell`` (CEMRL: Meta-LSTM, A2C,
Max-Until-Exploit, Jensen-Shannon divergence, normalised head inputs, exploit head gain 1, exploit
entropy decayed from 1 to 0.01; RL²: MemoryPPO in its A2C setting over ``MetaEpisode``), on 3 doors
with ``K = 3`` explore rollouts (RL²: 4 one-step trials per meta-episode), 16 meta-episodes per update.
The success is that of the exploit sub-episode (sampled actions), averaged over the last 100 updates.

Why ``K = 3`` and not the thesis's ``N - 1 = 2``: with the thesis's rewards (+0.1 for the good door,
-1 for a bad one, 0 for the NOOP) the optimum of Max-Until-Exploit at ``K = 2`` is one rollout
opening a door and the other taking the NOOP (expected shared return 0.067, against -0.167 for two
distinct doors), with an exploit success of 1/3 only; measured at 400 updates: 0.341 for seed 0, 0.000
and 0.001 for seeds 1 and 2 (the exploit still at the NOOP), and 0.138 / 0.176 for seeds 1 / 2 at
1,200 updates. At ``K = 3`` the scheme's optimum opens at least two doors and the exploit always knows
the good one (success 1). Measured (``n_explore=3``, 400 updates): CEMRL 0.343 / 0.986 / 0.972
(exploit return 0.033 / 0.098 / 0.093) for seeds 0 / 1 / 2; RL² (200 updates) 0.002 / 0.001 / 0.001
(return 0.000 / -0.001 / -0.002): it takes the NOOP in every trial. With ``learning_rate=0`` (seed 1)
CEMRL's success is 0.141 and its exploit return -0.289.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

cemrl_benchmark = load_benchmark("cemrl")
harness = load_benchmark("harness")

#: 3-Monty-Hall with 3 explore rollouts; everything else as the benchmark's table.
SETTINGS = {"n_doors": 3, "n_explore": 3}
SEED = 1
CEMRL_UPDATES, RL2_UPDATES, FINAL = 400, 200, 100


def final_exploit(policy: str, updates: int, **config: object) -> tuple[float, float]:
    """Train one benchmark cell for ``updates`` updates; its exploit success and return over the last ``FINAL`` updates."""
    settings = cemrl_benchmark.Config(**{**SETTINGS, **config})  # type: ignore[arg-type]
    budget = updates * settings.n_envs * (settings.n_explore + 1)  # one-step trials: K + 1 env steps per meta-episode
    cell = harness.Cell(f"{settings.n_doors}-MontyHall", policy, SEED, budget)
    curves = cemrl_benchmark.train_cell(cell, dataclasses.asdict(settings))
    assert curves["updates"] == updates
    return float(np.mean(curves["success"][-FINAL:])), float(np.mean(curves["exploit_return"][-FINAL:]))


@pytest.mark.timeout(600)  # about 30 s alone; a loaded 2-core machine doubles it
def test_cemrl_beats_rl2_on_3_monty_hall() -> None:
    """CEMRL's exploit opens the good door; RL²'s takes the NOOP (success 0, return 0)."""
    th.set_num_threads(1)
    rl2 = rl2_success, rl2_return = final_exploit("RL2", RL2_UPDATES)
    assert rl2_success <= 0.05, rl2  # RL²'s collapse with the thesis's rewards
    success, exploit_return = final_exploit("CEMRL-max", CEMRL_UPDATES)
    # Margins that held over seeds 0-2 (0.34 / 0.99 / 0.97 against 0.00): an untrained exploit
    # (learning_rate=0) gets 0.14 and a return of -0.29, below RL²'s NOOP.
    assert success >= rl2_success + 0.3, (success, rl2)
    assert exploit_return >= rl2_return + 0.02, (exploit_return, rl2)
