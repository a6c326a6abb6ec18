"""The policy classes: one alias table, clear errors for the wrong policy or option, predict's inputs."""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import sb3_memory
from sb3_memory import MemoryPPO, MetaEpisode
from sb3_memory.memory import Memory
from sb3_memory.memory.lstm import LSTMState
from sb3_memory.policies import POLICY_ALIASES, MemoryActorCriticPolicy, policy_family


def cartpole(n_envs: int = 2) -> Any:
    return make_vec_env("CartPole-v1", n_envs=n_envs, seed=0)


# --- one alias table ---------------------------------------------------------------------------------


def test_one_alias_table_feeds_memory_ppo_and_the_exports() -> None:
    assert MemoryPPO.policy_aliases is POLICY_ALIASES
    assert {"MlpLstmPolicy", "CnnGruPolicy", "MultiInputGTrXLPolicy", "NeuralMapPolicy", "EgoNeuralMapPolicy"} <= set(
        POLICY_ALIASES
    )
    for name, policy_class in POLICY_ALIASES.items():
        assert policy_class.__name__ == name and issubclass(policy_class, MemoryActorCriticPolicy)
        assert getattr(sb3_memory, name) is policy_class and name in sb3_memory.__all__


@pytest.mark.parametrize("name", sorted(POLICY_ALIASES))
def test_every_policy_class_pickles_by_name(name: str) -> None:
    # model.zip stores the policy class by reference: a class made by the factory must be found again.
    assert pickle.loads(pickle.dumps(POLICY_ALIASES[name])) is POLICY_ALIASES[name]


def test_the_variants_of_one_memory_differ_only_in_their_features() -> None:
    mlp, cnn, multi = (POLICY_ALIASES[f"{kind}GruPolicy"] for kind in ("Mlp", "Cnn", "MultiInput"))
    assert mlp.memory_class is cnn.memory_class is multi.memory_class
    assert [p.default_features_extractor_class.__name__ for p in (mlp, cnn, multi)] == [
        "FlattenExtractor",
        "NatureCNN",
        "CombinedExtractor",
    ]


# --- the wrong policy for the observations --------------------------------------------------------


def test_an_mlp_policy_on_a_meta_episode_names_the_multi_input_policy() -> None:
    # MetaEpisode turns a Box env into Dict observations: the user's Mlp policy must be refused up front.
    env = MetaEpisode(gym.make("CartPole-v1"), n_trials=2)
    with pytest.raises(ValueError, match="use MultiInputGruPolicy"):
        MemoryPPO("MlpGruPolicy", env)


def test_a_multi_input_policy_on_a_box_names_the_mlp_policy() -> None:
    with pytest.raises(ValueError, match="use MlpLstmPolicy"):
        MemoryPPO("MultiInputLstmPolicy", cartpole())


def test_a_cnn_policy_on_vector_observations_names_the_mlp_policy() -> None:
    with pytest.raises(ValueError, match="use MlpGTrXLPolicy"):
        MemoryPPO("CnnGTrXLPolicy", cartpole())


class SmallImages(gym.Env[np.ndarray, int]):
    """20x20 RGB frames, below NatureCNN's 36x36 (as the suite's images are at their default size)."""

    observation_space = gym.spaces.Box(0, 255, (20, 20, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self.observation_space.sample(), 0.0, False, False, {}


def test_a_cnn_policy_on_too_small_images_says_how_large_they_must_be() -> None:
    with pytest.raises(ValueError, match=r"needs images of at least 36x36 pixels, got \[3, 20, 20\]"):
        MemoryPPO("CnnLstmPolicy", make_vec_env(SmallImages, n_envs=1))


# --- options of the wrong memory --------------------------------------------------------------------


def test_recurrent_options_on_a_gtrxl_policy_name_memory_kwargs() -> None:
    with pytest.raises(ValueError, match=r"does not take \['lstm_hidden_size'\].*GTrXLMemory takes \[.*'d_model'.*memory_kwargs"):
        MemoryPPO("MlpGTrXLPolicy", cartpole(), policy_kwargs=dict(lstm_hidden_size=64))


def test_memory_kwargs_on_a_recurrent_policy_name_the_contrib_options() -> None:
    with pytest.raises(ValueError, match=r"sb3-contrib's option names, not \['memory_kwargs'\]: lstm_hidden_size"):
        MemoryPPO("MlpLstmPolicy", cartpole(), policy_kwargs=dict(memory_kwargs=dict(hidden_size=64)))


def test_an_unknown_memory_option_lists_the_memorys_options() -> None:
    with pytest.raises(
        ValueError, match=r"GTrXLMemory does not take \['hidden'\] in memory_kwargs; its options are \[.*'mem_len'"
    ):
        MemoryPPO("MlpGTrXLPolicy", cartpole(), policy_kwargs=dict(memory_kwargs=dict(hidden=64)))


def test_an_unknown_policy_option_lists_the_policys_options() -> None:
    with pytest.raises(ValueError, match=r"does not take the options \['net_archs'\].*'net_arch'"):
        MemoryPPO("MlpGTrXLPolicy", cartpole(), policy_kwargs=dict(net_archs=[32]))


# --- predict's inputs -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_layer_lstm() -> MemoryPPO:
    return MemoryPPO("MlpLstmPolicy", cartpole(), n_steps=16, policy_kwargs=dict(lstm_hidden_size=8, n_lstm_layers=2), seed=0)


def test_predict_refuses_episode_starts_other_than_0_and_1(two_layer_lstm: MemoryPPO) -> None:
    obs = np.zeros((2, 4), dtype=np.float32)
    with pytest.raises(ValueError, match="episode_start must hold booleans or 0/1"):
        two_layer_lstm.predict(obs, episode_start=np.array([2, 0]))
    two_layer_lstm.predict(obs, episode_start=np.array([1.0, 0.0]))  # floats of 0 and 1 are fine


def test_predict_refuses_a_state_in_contribs_layout_even_when_layers_equal_envs(two_layer_lstm: MemoryPPO) -> None:
    # sb3-contrib's state is a plain tuple of (n_layers, n_envs, H); with 2 layers and 2 envs the
    # shapes equal ours and the layers and envs would be swapped silently.
    obs = np.zeros((2, 4), dtype=np.float32)
    contrib_state = (np.zeros((2, 2, 8), dtype=np.float32), np.zeros((2, 2, 8), dtype=np.float32))
    with pytest.raises(ValueError, match=r"sb3-contrib's RecurrentPPO states are \(n_layers, n_envs, hidden\)"):
        two_layer_lstm.predict(obs, state=contrib_state)


def test_predict_names_a_state_for_other_envs(two_layer_lstm: MemoryPPO) -> None:
    _, state = two_layer_lstm.predict(np.zeros((2, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="is for 2 envs but 3 observations"):
        two_layer_lstm.predict(np.zeros((3, 4), dtype=np.float32), state=state)


def test_predict_returns_the_memorys_own_state_and_takes_it_back_untouched(two_layer_lstm: MemoryPPO) -> None:
    obs = np.random.default_rng(0).normal(size=(2, 4)).astype(np.float32)
    _, state = two_layer_lstm.predict(obs)
    assert isinstance(state, LSTMState) and isinstance(state.h, th.Tensor) and state.h.shape == (2, 2, 8)
    # The same numbers whether the state comes back as predict gave it or as numpy arrays.
    numpy_state = LSTMState(state.h.numpy(), state.c.numpy())
    actions_a, next_a = two_layer_lstm.predict(obs, state=state, deterministic=True)
    actions_b, next_b = two_layer_lstm.predict(obs, state=numpy_state, deterministic=True)
    assert np.array_equal(actions_a, actions_b) and th.equal(next_a.h, next_b.h) and th.equal(next_a.c, next_b.c)
    # predict must not write into the state it was given.
    h_before = state.h.clone()
    two_layer_lstm.predict(obs, state=state)
    assert th.equal(state.h, h_before)


@pytest.mark.parametrize("policy", ["MlpGruPolicy", "MlpGTrXLPolicy"])
def test_predict_with_the_state_equals_the_acting_forward(policy: str) -> None:
    # predict carries the state exactly as the rollout does: the same actions step after step.
    model = MemoryPPO(
        policy, cartpole(), n_steps=16, seed=0, policy_kwargs=dict(enable_critic_memory=False) if "GTrXL" in policy else None
    )
    rng = np.random.default_rng(0)
    state, starts = None, np.array([True, True])
    states = model.policy.initial_states(2)
    for step in range(12):
        obs = rng.normal(size=(2, 4)).astype(np.float32)
        actions, state = model.predict(obs, state=state, episode_start=starts, deterministic=True)
        with th.no_grad():
            expected, _, _, states = model.policy(
                th.as_tensor(obs), states, th.as_tensor(starts, dtype=th.float32), deterministic=True
            )
        assert np.array_equal(actions, expected.numpy()), step
        starts = np.array([step == 5, False])


# --- a new memory is one file and one line ------------------------------------------------------------


class LeakyAverage(Memory):
    """A user's memory: an exponential average of the features, reset at episode starts."""

    def __init__(self, input_dim: int, decay: float = 0.9) -> None:
        super().__init__(input_dim)
        self.output_dim = input_dim
        self.decay = decay

    def initial_state(self, batch_size: int, device: th.device | str = "cpu") -> th.Tensor:
        return th.zeros(batch_size, self.input_dim, device=device)

    def forward(self, x: th.Tensor, state: Any, episode_starts: th.Tensor, *, return_state: bool = True) -> tuple[th.Tensor, Any]:
        outputs = []
        for t in range(x.shape[0]):
            state = self.decay * self.reset_state(state, episode_starts[t]) + (1 - self.decay) * x[t]
            outputs.append(state)
        return th.stack(outputs), state


@pytest.fixture
def leaky_average_policies() -> Any:
    """The user's line, ``MlpLeakyAveragePolicy, ... = policy_family("LeakyAverage", LeakyAverage)``,
    unregistered afterwards so that other tests see the package's policies only."""
    classes = policy_family("LeakyAverage", LeakyAverage)
    globals().update({policy_class.__name__: policy_class for policy_class in classes})  # pickled by name
    yield classes
    for policy_class in classes:
        del POLICY_ALIASES[policy_class.__name__], globals()[policy_class.__name__]


def test_one_line_registers_a_users_memory_that_trains_saves_and_loads(leaky_average_policies: Any, tmp_path: Any) -> None:
    mlp_policy = leaky_average_policies[0]
    assert MemoryPPO.policy_aliases["MlpLeakyAveragePolicy"] is mlp_policy
    model = MemoryPPO(
        "MlpLeakyAveragePolicy",
        cartpole(),
        n_steps=16,
        batch_size=16,
        n_epochs=1,
        policy_kwargs=dict(memory_kwargs=dict(decay=0.5)),
    )
    model.learn(32)
    model.save(tmp_path / "model.zip")
    loaded = MemoryPPO.load(tmp_path / "model.zip")
    assert type(loaded.policy) is mlp_policy and loaded.policy.memory_actor.decay == 0.5
    with pytest.raises(ValueError, match="a policy named 'MlpLeakyAveragePolicy' is registered already"):
        policy_family("LeakyAverage", LeakyAverage)
