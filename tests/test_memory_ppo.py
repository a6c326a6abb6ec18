"""MemoryPPO: replay consistency, spaces, vec envs, save/load, predict, determinism, errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import (
    FakeImageEnv,
    IdentityEnv,
    IdentityEnvBox,
    IdentityEnvMultiBinary,
    IdentityEnvMultiDiscrete,
    SimpleMultiObsEnv,
)
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_memory import MemoryPPO
from sb3_memory.envs import CueRecall
from sb3_memory.testing import replay_errors

SMALL = dict(lstm_hidden_size=16, net_arch=dict(pi=[16], vf=[16]))
POLICIES = ["MlpLstmPolicy", "MlpGruPolicy"]


def cue_env(n_envs: int = 3, delay: int = 4, seed: int = 0) -> DummyVecEnv:
    # Episodes of delay + 1 = 5 steps: boundaries fall at varying positions inside chunks of 8 or 16.
    return make_vec_env(CueRecall, n_envs=n_envs, seed=seed, env_kwargs=dict(delay=delay))


def small_model(policy: str, env: Any, **kwargs: Any) -> MemoryPPO:
    options: dict[str, Any] = dict(n_steps=40, batch_size=32, n_epochs=2, seq_len=8, seed=0, device="cpu")
    options.update(kwargs)
    policy_kwargs = dict(SMALL, **options.pop("policy_kwargs", {}))
    return MemoryPPO(policy, env, policy_kwargs=policy_kwargs, **options)


# --- replay consistency: the central correctness property -----------------------------------


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize(
    "critic",
    [dict(), dict(enable_critic_lstm=False, shared_lstm=True), dict(enable_critic_lstm=False)],
    ids=["critic-memory", "shared", "no-critic-memory"],
)
def test_replay_consistency_with_boundaries_inside_chunks(policy: str, critic: dict[str, Any]) -> None:
    # n_steps=40 and seq_len=16: the last chunk of every env is padded; 5-step episodes start
    # anywhere inside a chunk.
    model = small_model(policy, cue_env(), seq_len=16, policy_kwargs=critic)
    log_prob_error, value_error = replay_errors(model)
    assert model.rollout_buffer.episode_starts[1:].sum() > 10  # boundaries really are inside chunks
    assert log_prob_error < 1e-5
    assert value_error < 1e-5


@pytest.mark.parametrize("policy", POLICIES)
def test_replay_consistency_on_random_episode_lengths(policy: str) -> None:
    model = small_model(policy, make_vec_env("CartPole-v1", n_envs=4, seed=3), n_steps=64, seq_len=32)
    assert max(replay_errors(model)) < 1e-5


def test_replay_consistency_with_two_layers_and_whole_rollout_batches() -> None:
    model = small_model("MlpLstmPolicy", cue_env(), policy_kwargs=dict(n_lstm_layers=2), batch_size=None)
    assert max(replay_errors(model)) < 1e-5


def test_replay_check_detects_a_wrong_start_state() -> None:
    """The check can fail: zeroing the stored chunk-start states breaks it."""
    model = small_model("MlpGruPolicy", make_vec_env("CartPole-v1", n_envs=2, seed=0), n_steps=64, seq_len=16)
    replay_errors(model)
    buffer = model.rollout_buffer
    buffer.chunk_start_states = [model.policy.initial_states(2) for _ in buffer.chunk_start_states]
    buffer._chunks = None
    with th.no_grad():
        worst = 0.0
        for samples in buffer.get(32):
            _, log_prob, _ = model.policy.evaluate_actions(
                samples.observations, samples.actions.long().flatten(), samples.memory_states, samples.episode_starts
            )
            worst = max(worst, float((log_prob - samples.old_log_prob).abs().max()))
    assert worst > 1e-4


# --- spaces ------------------------------------------------------------------------------------

SPACE_ENVS = {
    "box-obs-box-action": lambda: IdentityEnvBox(ep_length=7),
    "discrete-obs-discrete-action": lambda: IdentityEnv(dim=3, ep_length=7),
    "multidiscrete-obs-and-action": lambda: IdentityEnvMultiDiscrete(dim=3, ep_length=7),
    "multibinary-obs-and-action": lambda: IdentityEnvMultiBinary(dim=3, ep_length=7),
    "image-obs": lambda: FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=True),
    "dict-obs": lambda: SimpleMultiObsEnv(random_start=True),
}


@pytest.mark.parametrize("name", sorted(SPACE_ENVS))
@pytest.mark.parametrize("memory", ["Lstm", "Gru"])
def test_spaces_train_and_replay(name: str, memory: str) -> None:
    env = make_vec_env(SPACE_ENVS[name], n_envs=2, seed=0)
    obs_space = env.observation_space
    prefix = "MultiInput" if isinstance(obs_space, spaces.Dict) else "Cnn" if name == "image-obs" else "Mlp"
    kwargs: dict[str, Any] = {}
    if prefix == "Cnn":
        kwargs["policy_kwargs"] = dict(features_extractor_kwargs=dict(features_dim=16))
    model = small_model(f"{prefix}{memory}Policy", env, n_steps=16, seq_len=8, batch_size=16, **kwargs)
    assert max(replay_errors(model)) < 1e-5
    model.learn(64)
    actions, _state = model.predict(env.reset(), deterministic=True)
    assert env.action_space.contains(actions[0])


def test_subproc_vec_env() -> None:
    env = make_vec_env(CueRecall, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        model = small_model("MlpGruPolicy", env)
        model.learn(160)
        assert model.num_timesteps == 160
    finally:
        env.close()


# --- the drop-in promise -------------------------------------------------------------------------


def _contrib_name(name: str) -> str:
    """The name sb3-contrib's policy gives the parameter ``name`` of ours (its LSTMs sit one level higher)."""
    return name.replace("memory_actor.lstm.", "lstm_actor.").replace("memory_critic.lstm.", "lstm_critic.")


@pytest.mark.parametrize(
    "policy_kwargs",
    [
        dict(lstm_hidden_size=32),
        dict(lstm_hidden_size=24, n_lstm_layers=2, lstm_kwargs=dict(dropout=0.0)),
        dict(lstm_hidden_size=16, shared_lstm=True, enable_critic_lstm=False),
        dict(lstm_hidden_size=16, enable_critic_lstm=False, net_arch=dict(pi=[8], vf=[8])),
    ],
)
def test_recurrent_ppo_arguments_run_unchanged(policy_kwargs: dict[str, Any]) -> None:
    """The same arguments build RecurrentPPO's network: parameter for parameter, and with its weights, its outputs."""
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    arguments = dict(n_steps=32, batch_size=32, n_epochs=1, learning_rate=1e-3, gamma=0.98, seed=0, device="cpu")
    env = make_vec_env("CartPole-v1", n_envs=2, seed=0)
    ours = MemoryPPO("MlpLstmPolicy", env, policy_kwargs=policy_kwargs, **arguments)
    theirs = RecurrentPPO("MlpLstmPolicy", env, policy_kwargs=policy_kwargs, **arguments)
    their_parameters = dict(theirs.policy.named_parameters())
    assert {_contrib_name(name): p.shape for name, p in ours.policy.named_parameters()} == {
        name: p.shape for name, p in their_parameters.items()
    }
    with th.no_grad():
        for name, parameter in ours.policy.named_parameters():
            parameter.copy_(their_parameters[_contrib_name(name)])

    # Six steps of both policies from their initial states, with an episode start at step 3.
    generator = th.Generator().manual_seed(0)
    observations = th.randn(6, 2, 4, generator=generator)
    starts = th.tensor([[1.0, 1.0], [0, 0], [0, 0], [1, 0], [0, 0], [0, 0]])
    lstm = theirs.policy.lstm_actor
    zeros = th.zeros(lstm.num_layers, 2, lstm.hidden_size)
    our_states, their_states = ours.policy.initial_states(2), RNNStates((zeros, zeros), (zeros, zeros))
    with th.no_grad():
        for obs, start in zip(observations, starts, strict=True):
            our_actions, our_values, our_log_prob, our_states = ours.policy(obs, our_states, start, deterministic=True)
            their_actions, their_values, their_log_prob, their_states = theirs.policy(
                obs, their_states, start, deterministic=True
            )
            th.testing.assert_close(our_actions, their_actions)
            th.testing.assert_close(our_values, their_values)
            th.testing.assert_close(our_log_prob, their_log_prob)
    ours.learn(64)


def test_default_arguments_match_recurrent_ppo() -> None:
    env = make_vec_env("CartPole-v1", n_envs=2, seed=0)
    ours, theirs = MemoryPPO("MlpLstmPolicy", env), RecurrentPPO("MlpLstmPolicy", env)
    for name in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm"):
        assert getattr(ours, name) == getattr(theirs, name), name
    assert ours.seq_len == 64
    assert ours.policy.memory_actor.output_dim == theirs.policy.lstm_actor.hidden_size == 256


# --- save / load, predict, evaluation, determinism ------------------------------------------------


@pytest.mark.parametrize("policy", POLICIES)
def test_save_load_round_trip(policy: str, tmp_path: Path) -> None:
    env = cue_env(n_envs=2)
    model = small_model(policy, env, policy_kwargs=dict(n_lstm_layers=2))
    model.learn(80)
    model.save(tmp_path / "model.zip")
    loaded = MemoryPPO.load(tmp_path / "model.zip", env=env, device="cpu")
    assert loaded.seq_len == model.seq_len
    obs = env.reset()
    state_a = state_b = None
    starts = np.ones(2, dtype=bool)
    for _ in range(6):
        actions_a, state_a = model.predict(obs, state=state_a, episode_start=starts, deterministic=True)
        actions_b, state_b = loaded.predict(obs, state=state_b, episode_start=starts, deterministic=True)
        np.testing.assert_array_equal(actions_a, actions_b)
        for a, b in zip(np.atleast_1d(state_a), np.atleast_1d(state_b), strict=True):
            np.testing.assert_array_equal(a, b)
        obs, _, dones, _ = env.step(actions_a)
        starts = dones
    loaded.learn(80, reset_num_timesteps=False)  # training continues
    assert loaded.num_timesteps == 160


def test_standalone_policy_save_load(tmp_path: Path) -> None:
    from sb3_memory import MlpGruPolicy

    model = small_model("MlpGruPolicy", cue_env(n_envs=1), policy_kwargs=dict(n_lstm_layers=2))
    model.policy.save(tmp_path / "policy.pt")
    policy = MlpGruPolicy.load(tmp_path / "policy.pt")
    obs = np.zeros((1, 3), dtype=np.float32)
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[1], model.predict(obs, deterministic=True)[1])


def test_predict_carries_and_resets_state() -> None:
    model = small_model("MlpLstmPolicy", cue_env(n_envs=2))
    obs = np.ones((2, 3), dtype=np.float32)
    _, first = model.predict(obs)
    _, second = model.predict(obs, state=first, episode_start=np.zeros(2, dtype=bool))
    _, reset = model.predict(obs, state=second, episode_start=np.ones(2, dtype=bool))
    assert not np.allclose(first[0], second[0])  # the state moves on
    np.testing.assert_allclose(reset[0], first[0], atol=1e-6)  # a reset starts over
    single_action, single_state = model.predict(obs[0])  # an unbatched observation
    assert np.shape(single_action) == () and single_state[0].shape[0] == 1


def _leaves(state: Any) -> list[np.ndarray]:
    """Every tensor of a state as a numpy array, whatever ``predict`` returns its leaves as."""
    from sb3_memory.memory.base import state_leaves

    return [th.as_tensor(leaf).detach().cpu().numpy() for leaf in state_leaves(state)]


def test_evaluate_policy_passes_the_state_through() -> None:
    """At every step of evaluate_policy, predict's state is the actor memory run over the whole episode so far."""
    model = small_model("MlpGruPolicy", cue_env(n_envs=1))
    policy = model.policy
    episode: list[np.ndarray] = []
    checked = []

    def check(local: dict[str, Any], _: dict[str, Any]) -> None:
        episode.append(np.array(local["observations"][0]))
        # The reference: the episode's observations in one chunk, from the initial state.
        obs = th.as_tensor(np.stack(episode))
        starts = th.zeros(len(episode))
        starts[0] = 1.0
        with th.no_grad():
            _, reference = policy.get_distribution(obs, policy.initial_states(1).pi, starts)
        for given, expected in zip(_leaves(local["states"]), _leaves(reference), strict=True):
            np.testing.assert_allclose(given, expected, atol=1e-5)
        checked.append(len(episode))
        if local["done"]:
            episode.clear()

    mean_reward, _ = evaluate_policy(model, cue_env(n_envs=1, seed=5), n_eval_episodes=3, callback=check)
    assert 0.0 <= mean_reward <= 1.0
    assert checked == [1, 2, 3, 4, 5] * 3  # three whole 5-step episodes, every step checked


@pytest.mark.parametrize("policy", POLICIES)
def test_same_seed_same_run(policy: str) -> None:
    def run() -> list[th.Tensor]:
        model = small_model(policy, cue_env(), seed=7)
        model.learn(240)
        return [p.detach().clone() for p in model.policy.parameters()]

    first, second = run(), run()
    assert all(th.equal(a, b) for a, b in zip(first, second, strict=True))


def truncated_cue_recall() -> gym.Env:
    """CueRecall cut by a time limit after 3 steps, long before its query at step 9: every episode is truncated."""
    return gym.wrappers.TimeLimit(CueRecall(delay=9), max_episode_steps=3)


def test_timeout_bootstrap_uses_the_critic_memory() -> None:
    """A truncated episode adds gamma * V(terminal obs), valued by the critic memory that saw the whole episode."""
    env = make_vec_env(truncated_cue_recall, n_envs=2, seed=0)
    model = small_model("MlpGruPolicy", env, n_steps=9, seq_len=9, batch_size=18, gamma=0.5)
    replay_errors(model)
    buffer, policy = model.rollout_buffer, model.policy
    # CueRecall pays nothing before its query: every non-zero reward is a bootstrap, at truncations.
    truncation_rows = [2, 5, 8]
    assert np.all(np.delete(buffer.rewards, truncation_rows, axis=0) == 0.0)
    terminal = np.zeros(3, dtype=np.float32)  # the observation at step 3: no cue (step 0 only), no query (step 9)
    for row in truncation_rows:
        for env_index in range(2):
            # The episode's three observations and then the terminal one, in one chunk from the initial state.
            episode = np.concatenate([buffer.observations[row - 2 : row + 1, env_index], terminal[None]])
            starts = th.tensor([1.0, 0.0, 0.0, 0.0])
            with th.no_grad():
                values = policy.predict_values(th.as_tensor(episode), policy.initial_states(1), starts).flatten()
                from_reset = policy.predict_values(th.as_tensor(terminal[None]), policy.initial_states(1), th.ones(1))
            assert abs(float(values[-1] - from_reset)) > 1e-4  # the test can tell the two states apart
            assert buffer.rewards[row, env_index] == pytest.approx(0.5 * float(values[-1]), abs=1e-5)


# --- errors that say what to change ------------------------------------------------------------------


def test_unsupported_spaces_raise_value_error() -> None:
    class TupleObsEnv(gym.Env):
        observation_space = spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3)))
        action_space = spaces.Discrete(2)

    class TupleActionEnv(gym.Env):
        observation_space = spaces.Box(-1, 1, (2,))
        action_space = spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3)))

    with pytest.raises(ValueError, match=r"observation space.*FlattenObservation"):
        MemoryPPO("MlpLstmPolicy", TupleObsEnv())
    with pytest.raises(ValueError, match="action space"):
        MemoryPPO("MlpLstmPolicy", TupleActionEnv())


@pytest.mark.parametrize("seq_len", [0, -3, 41, 2.5])
def test_bad_seq_len_raises_value_error(seq_len: Any) -> None:
    with pytest.raises(ValueError, match="seq_len must be an integer between 1 and n_steps=40"):
        small_model("MlpLstmPolicy", cue_env(), seq_len=seq_len)


def test_batch_size_not_a_multiple_of_seq_len_warns() -> None:
    with pytest.warns(UserWarning, match="whole chunk"):
        small_model("MlpLstmPolicy", cue_env(), batch_size=20, seq_len=8)


def test_non_memory_policy_raises_value_error() -> None:
    with pytest.raises(ValueError, match="needs a memory policy"):
        MemoryPPO(ActorCriticPolicy, cue_env())
    with pytest.raises(ValueError, match=r"'MlpPolicy' unknown: MemoryPPO's policies are \[.*'MlpGruPolicy'"):
        MemoryPPO("MlpPolicy", cue_env())


def test_predict_with_a_state_for_other_envs_raises_value_error() -> None:
    model = small_model("MlpGruPolicy", cue_env(n_envs=2))
    _, state = model.predict(np.zeros((2, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="state passed to predict is for 2 envs but 3 observations"):
        model.predict(np.zeros((3, 3), dtype=np.float32), state=state)
    with pytest.raises(ValueError, match="episode_start has 3 entries for 2 observations"):
        model.predict(np.zeros((2, 3), dtype=np.float32), state=state, episode_start=np.zeros(3))
    with pytest.raises(ValueError, match="structure"):
        model.predict(np.zeros((2, 3), dtype=np.float32), state=(state, state))


def test_conflicting_critic_options_raise_value_error() -> None:
    with pytest.raises(ValueError, match="enable_critic"):
        small_model("MlpLstmPolicy", cue_env(), policy_kwargs=dict(shared_lstm=True))


def test_unknown_memory_option_raises_value_error() -> None:
    with pytest.raises(ValueError, match=r"does not take \['proj_size'\] in lstm_kwargs"):
        small_model("MlpGruPolicy", cue_env(), policy_kwargs=dict(lstm_kwargs=dict(proj_size=4)))
