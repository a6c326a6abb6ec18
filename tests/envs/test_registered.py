"""Every registered env: builds by id, keeps the suite's contract, reports SB3's success, trains under MemoryPPO."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_memory import MemoryPPO
from sb3_memory.envs import ENV_IDS, color_choice, doom_mazes, imaze, meta_fetch, monty_hall
from sb3_memory.envs.numpad import NumpadOracle
from sb3_memory.testing import check_env_contract, replay_errors


@pytest.fixture(params=ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    """A registered id; MultiReacher's test is skipped where the ``mujoco`` extra is not installed."""
    if request.param == "sb3_memory/MultiReacher-v0":
        pytest.importorskip("mujoco")
        pytest.importorskip("imageio")  # gymnasium's MuJoCo envs import it
    return str(request.param)


def test_every_env_of_the_suite_is_registered() -> None:
    registered = {env_id for env_id in gym.registry if env_id.startswith("sb3_memory/")}
    assert registered == set(ENV_IDS)
    assert len(ENV_IDS) == 13


def test_registered_env_keeps_the_contract(env_id: str) -> None:
    check_env_contract(lambda **kwargs: gym.make(env_id, **kwargs), n_steps=200)


# The oracle of each env that has one (reads the hidden task), so that episodes succeed.
ORACLES: dict[str, Callable[[Any], Any]] = {
    "GoalSearch": lambda env: env.unwrapped.oracle_actions()[0],
    "IndicatorMaze": doom_mazes.oracle_action,
    "RepeatingMaze": doom_mazes.oracle_action,
    "MinotaurMaze": doom_mazes.oracle_action,
    "IMaze": imaze.oracle_action,
    "IMaze15": imaze.oracle_action,
    "MetaFetch": meta_fetch.oracle_action,
    "Numpad": NumpadOracle(),
    "MontyHall": monty_hall.oracle_action,
    "ColorChoice": color_choice.oracle_action,
    "MultiReacher": lambda env: env.unwrapped.oracle_action(),
}


def test_is_success_is_the_success_of_the_episode_so_far(env_id: str) -> None:
    # SB3's Monitor and EvalCallback read info["is_success"] at the last step of an episode only.
    name = env_id.split("/")[1].removesuffix("-v0")
    env = gym.make(env_id)
    env.action_space.seed(0)
    policies = [("oracle", ORACLES[name])] if name in ORACLES else []
    policies.append(("random", lambda _: env.action_space.sample()))
    outcomes = []
    for policy_name, policy in policies:
        for seed in range(4):
            _, info = env.reset(seed=seed)
            assert info.get("is_success", False) is False, info
            succeeded, terminated, truncated = False, False, False
            while not (terminated or truncated):
                _, _, terminated, truncated, info = env.step(policy(env))
                succeeded = succeeded or bool(info["success"])
                assert type(info["is_success"]) is bool and info["is_success"] == succeeded, (policy_name, info)
            assert info["is_success"] == bool(info["success"]), f"{policy_name}: the last step's success is the episode's"
            outcomes.append((policy_name, info["is_success"]))
    if name in ORACLES:
        assert all(success for policy_name, success in outcomes if policy_name == "oracle"), outcomes
    assert {success for _, success in outcomes} == {True, False}, f"both ends of an episode must be seen: {outcomes}"


def test_memory_ppo_trains_on_it_with_exact_replay(env_id: str) -> None:
    env = make_vec_env(env_id, n_envs=2, seed=0)
    options: dict[str, Any] = dict(n_steps=32, batch_size=32, n_epochs=1, seq_len=16, seed=0, device="cpu")
    policy = "MultiInputGruPolicy" if isinstance(env.observation_space, gym.spaces.Dict) else "MlpGruPolicy"
    model = MemoryPPO(policy, env, policy_kwargs=dict(lstm_hidden_size=16), **options)
    assert max(replay_errors(model)) < 1e-5
    model.learn(64)
    env.close()
