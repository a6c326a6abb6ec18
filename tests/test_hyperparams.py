"""The shipped hyperparameter files: one per registered env, valid keys, and a MemoryPPO they build."""

from __future__ import annotations

import configparser
from pathlib import Path

import gymnasium as gym
import pytest
from gymnasium import spaces
from torch import nn

from sb3_memory import MemoryPPO, MetaEpisode
from sb3_memory.envs import ENV_IDS
from sb3_memory.hyperparams import (
    HPARAMS_DIR,
    HyperparameterError,
    default_policy_kwargs,
    feed_forward_kwargs,
    hparams_file,
    load_hparams,
    memory_kind,
    memory_ppo_kwargs,
    read_hparams_file,
    valid_keys,
)

REQUIRED = ("policy", "n_envs", "n_timesteps", "n_steps", "batch_size", "seq_len", "n_epochs", "learning_rate", "gamma")


#: The registered envs that need an optional extra, and the module it brings.
NEEDS_MODULE = {"sb3_memory/MultiReacher-v0": "mujoco"}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_registered_env_has_a_file_that_builds_its_model(env_id: str) -> None:
    if env_id in NEEDS_MODULE:
        pytest.importorskip(NEEDS_MODULE[env_id])
    own = hparams_file(env_id)
    assert own is not None and own.name == f"{env_id.split('/')[1].rsplit('-v', 1)[0]}.yml"
    assert set(read_hparams_file(own)) <= set(valid_keys())
    hparams = load_hparams(env_id)
    assert all(key in hparams for key in REQUIRED)
    assert hparams["seq_len"] <= hparams["n_steps"] and hparams["batch_size"] % hparams["seq_len"] == 0
    env = gym.make(env_id, **hparams["env_kwargs"])
    if hparams.get("meta_trials"):
        env = MetaEpisode(env, n_trials=hparams["meta_trials"], n_exploit=hparams.get("n_exploit"))
    # The policy named in the file reads this env's observations: Mlp for a Box, MultiInput for a Dict.
    prefix = "MultiInput" if isinstance(env.observation_space, spaces.Dict) else "Mlp"
    assert hparams["policy"].startswith(prefix), (env_id, hparams["policy"], env.observation_space)
    kwargs = memory_ppo_kwargs(hparams)
    model = MemoryPPO(hparams["policy"], env, device="cpu", **kwargs)
    assert model.n_steps == hparams["n_steps"]
    env.close()


def test_foreign_ids_get_the_default_and_families_their_file() -> None:
    assert hparams_file("CartPole-v1") is None
    default = read_hparams_file(HPARAMS_DIR / "default.yml")
    assert load_hparams("CartPole-v1") == {**default, "policy_kwargs": default_policy_kwargs(default["policy"])}
    assert hparams_file("metaworld/reach-v3") == HPARAMS_DIR / "metaworld.yml"
    assert hparams_file("highway-fast-v0") == HPARAMS_DIR / "highway.yml"
    assert load_hparams("metaworld/reach-v3")["meta_trials"] >= 1


def test_a_file_replaces_policy_kwargs_as_a_whole(tmp_path: Path) -> None:
    shipped = load_hparams("sb3_memory/GoalSearch-v0")["policy_kwargs"]
    assert shipped["shared_lstm"] is True  # GoalSearch.yml's critic shares the actor's LSTM
    path = tmp_path / "mine.yml"
    path.write_text("policy_kwargs: {lstm_hidden_size: 32}\n")
    assert load_hparams("sb3_memory/GoalSearch-v0", path)["policy_kwargs"] == {"lstm_hidden_size": 32}
    path.write_text("policy_kwargs: {}\n")  # the policy's own defaults
    assert load_hparams("sb3_memory/GoalSearch-v0", path)["policy_kwargs"] == {}


def test_policy_kwargs_follow_the_memory_kind_of_the_policy(tmp_path: Path) -> None:
    gtrxl = default_policy_kwargs("MlpGTrXLPolicy")
    assert "memory_kwargs" in gtrxl and "lstm_hidden_size" not in gtrxl
    # default.yml sets no policy_kwargs: any policy of a foreign id gets its kind's.
    assert load_hparams("CartPole-v1", policy="MlpGTrXLPolicy")["policy_kwargs"] == gtrxl
    assert load_hparams("CartPole-v1")["policy_kwargs"] == default_policy_kwargs("MlpGruPolicy") == {"lstm_hidden_size": 64}
    # A shipped file's policy_kwargs go with a policy of the same kind (the LSTM's to a GRU), not to another kind.
    goal_search = load_hparams("sb3_memory/GoalSearch-v0")["policy_kwargs"]
    assert load_hparams("sb3_memory/GoalSearch-v0", policy="MultiInputGruPolicy")["policy_kwargs"] == goal_search
    assert load_hparams("sb3_memory/GoalSearch-v0", policy="NeuralMapPolicy")["policy_kwargs"] == default_policy_kwargs(
        "NeuralMapPolicy"
    )
    path = tmp_path / "mine.yml"
    path.write_text("policy: MultiInputGTrXLPolicy\n")
    assert load_hparams("sb3_memory/GoalSearch-v0", path)["policy_kwargs"] == gtrxl
    # The user's own policy_kwargs are always used.
    path.write_text("policy_kwargs: {memory_kwargs: {d_model: 16}}\n")
    assert load_hparams("sb3_memory/GoalSearch-v0", path, policy="MultiInputGTrXLPolicy")["policy_kwargs"] == {
        "memory_kwargs": {"d_model": 16}
    }
    with pytest.raises(HyperparameterError, match="--policy: policy 'MlpFooPolicy' unknown; MemoryPPO's policies are"):
        load_hparams("CartPole-v1", policy="MlpFooPolicy")


@pytest.mark.parametrize("policy", list(MemoryPPO.policy_aliases))
def test_every_policy_has_a_memory_kind(policy: str) -> None:
    # Found from the class's memory_class (a subclass's nearest listed base), never from the name.
    kind = memory_kind(MemoryPPO.policy_aliases[policy])
    assert kind is not None and kind == memory_kind(policy)
    assert default_policy_kwargs(policy)


def test_a_user_file_overrides_key_by_key(tmp_path: Path) -> None:
    path = tmp_path / "mine.yml"
    # 3e-4 without a dot is a string in YAML 1.1 (PyYAML): it is read as the number it means.
    path.write_text("learning_rate: 3e-4\nenv_kwargs:\n  delay: 16\npolicy_kwargs: {lstm_hidden_size: 32}\n")
    hparams = load_hparams("sb3_memory/CueRecall-v0", path)
    assert hparams["learning_rate"] == pytest.approx(3e-4)
    assert hparams["env_kwargs"] == {"n_cues": 2, "delay": 16}  # merged one level deep
    assert hparams["policy_kwargs"] == {"lstm_hidden_size": 32}
    assert hparams["n_steps"] == load_hparams("sb3_memory/CueRecall-v0")["n_steps"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("n_step: 64\n", "unknown key 'n_step'; valid keys are batch_size, "),
        ("- 1\n- 2\n", "must hold a YAML mapping"),
        ("'just a string'\n", "must hold a YAML mapping"),
        ("policy: MlpFooPolicy\n", "MemoryPPO's policies are"),
        ("n_steps: 0\n", "n_steps must be an integer >= 1"),
        ("learning_rate: lin_3e-4\n", "learning_rate must be a number"),
        ("env_kwargs: 3\n", "env_kwargs must be a mapping"),
        ("meta_trials: -1\n", "meta_trials must be an integer >= 0"),
        # safe_load: a Python tag is refused, never constructed.
        ("policy: !!python/object/apply:os.getcwd []\n", "is not valid YAML"),
        ("n_steps: [unclosed\n", "is not valid YAML"),
    ],
)
def test_bad_files_say_what_to_change(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(HyperparameterError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_hparams("sb3_memory/CueRecall-v0", path)


def test_constructor_keywords_for_memory_ppo_and_the_baseline() -> None:
    hparams = {**load_hparams("sb3_memory/CueRecall-v0"), "policy_kwargs": {"lstm_hidden_size": 32, "activation_fn": "nn.Tanh"}}
    kwargs = memory_ppo_kwargs(hparams)
    assert "n_envs" not in kwargs and "env_kwargs" not in kwargs and kwargs["policy_kwargs"]["activation_fn"] is nn.Tanh
    baseline = feed_forward_kwargs(kwargs)
    assert "seq_len" not in baseline and baseline["policy_kwargs"] == {"activation_fn": nn.Tanh}
    assert baseline["n_steps"] == kwargs["n_steps"]
    with pytest.raises(HyperparameterError, match="activation_fn 'swish' unknown; use one of Tanh, ReLU"):
        memory_ppo_kwargs({"policy_kwargs": {"activation_fn": "swish"}})


def test_the_package_ships_the_files() -> None:
    config = configparser.ConfigParser()
    config.read(Path(__file__).resolve().parent.parent / "setup.cfg")
    assert "*.yml" in config["options.package_data"]["sb3_memory.hyperparams"]
    assert "pyyaml" in config["options"]["install_requires"]
    assert {path.stem for path in HPARAMS_DIR.glob("*.yml")} >= {
        "default",
        *(i.split("/")[1].rsplit("-v", 1)[0] for i in ENV_IDS),
    }


def test_metaworld_chunks_reach_across_its_fixed_length_trials() -> None:
    """Meta-World's trials never end early: a BPTT chunk must not start at a trial boundary (only at a
    meta-episode's start), or no gradient crosses it and RL² cannot learn to adapt (the file once had
    ``seq_len`` = one trial)."""
    config = read_hparams_file(HPARAMS_DIR / "metaworld.yml")
    trial = config["env_kwargs"]["max_episode_steps"]
    meta_episode = config["meta_trials"] * trial
    n_steps, seq_len = config["n_steps"], config["seq_len"]
    # Rollouts follow each other and are cut into chunks from their first step; meta-episodes start at step 0.
    chunk_starts = (
        rollout + start for rollout in range(0, 8 * meta_episode * n_steps, n_steps) for start in range(0, n_steps, seq_len)
    )
    cut = sorted({step for step in chunk_starts if step % trial == 0 and step % meta_episode != 0})
    assert not cut, f"chunks start at the trial boundaries {cut[:4]} of {config['meta_trials']} trials of {trial} steps"
