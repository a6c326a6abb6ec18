"""ALD on Ray: the pipeline end to end on a tiny env, with an actor and a distill worker killed mid-run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_memory import ActorLearnerDistillation

ray = pytest.importorskip("ray")

ACTOR = dict(lstm_hidden_size=8, enable_critic_lstm=False, shared_lstm=True, net_arch=[8])
LEARNER = dict(lstm_hidden_size=16, enable_critic_lstm=False, shared_lstm=True, net_arch=[8])


class KillOnce(BaseCallback):
    """At the second trajectory, kill actor 0 and distill worker 0; later, read their new process ids."""

    def __init__(self) -> None:
        super().__init__()
        self.killed: dict[str, int] = {}
        self.restarted: dict[str, int] = {}

    def _on_step(self) -> bool:
        processes = self.model.ray_processes
        handles = {"actor": processes.actors[0], "distill": processes.distillers[0]}
        if self.n_calls == 2:
            for name, handle in handles.items():
                self.killed[name] = ray.get(handle.pid.remote())
                ray.kill(handle, no_restart=False)
        elif self.killed and not self.restarted:
            self.restarted = {name: ray.get(handle.pid.remote()) for name, handle in handles.items()}
        return True


# Slow on the shared machine: eight Ray worker processes (and two restarts) each import torch; it
# took 287 s at a load average of 12 on 2 cores (`make test-slow`).
@pytest.mark.slow
def test_pipeline_survives_a_killed_actor_and_distill_worker(local_ray: Any, tmp_path: Path) -> None:
    model = ActorLearnerDistillation(
        "MlpLstmPolicy",
        "CartPole-v1",
        learner_policy="MlpLstmPolicy",
        policy_kwargs=ACTOR,
        learner_policy_kwargs=LEARNER,
        n_envs=2,
        n_steps=16,
        seq_len=8,
        batch_size=32,
        distill_batch_size=32,
        n_epochs=1,
        backend="ray",
        n_actors=1,  # each Ray worker is a process importing torch: few, so that the test stays short
        n_distill_workers=2,
        seed=0,
        device="cpu",
    )
    initial = [p.detach().clone() for p in model.policy.parameters()]
    callback = KillOnce()
    model.learn(640, callback=callback)
    assert model.num_timesteps >= 640
    assert set(callback.restarted) == {"actor", "distill"}
    assert all(callback.restarted[name] != callback.killed[name] for name in callback.killed)
    # The driver holds the run's last models: both moved, and they save, load and act.
    assert any(not th.equal(a, b) for a, b in zip(initial, model.policy.parameters(), strict=True))
    assert model.timings["dprl_ratio"] > 0.5
    model.save(tmp_path / "ald")
    loaded = ActorLearnerDistillation.load(tmp_path / "ald", device="cpu")
    for a, b in zip(model.learner.state_dict().values(), loaded.learner.state_dict().values(), strict=True):
        assert th.equal(a, b)
    actions, _ = loaded.predict(np.zeros((3, 4), dtype=np.float32), None, np.ones(3, dtype=bool))
    assert actions.shape == (3,)
