"""MetaEpisode: the wrapper contract, exact trial boundaries and flags, tasks, seeding, ERL², errors."""

from __future__ import annotations

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_memory.envs import IMaze, MontyHall, Numpad
from sb3_memory.tasks import TaskEnvTasks
from sb3_memory.wrappers import MetaEpisode

# prev_reward is unbounded on purpose (any env's rewards), which gymnasium's checker warns about.
pytestmark = [
    pytest.mark.filterwarnings("ignore:.*Box observation space m.* value is .*infinity"),
    pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version"),
]

# Discrete one-step trials, Box actions, multi-step trials.
ENV_FACTORIES = {"MontyHall": lambda: MontyHall(n_doors=3), "Numpad": lambda: Numpad(), "IMaze": lambda: IMaze()}


def make_meta(name: str = "MontyHall", **kwargs: object) -> MetaEpisode:
    return MetaEpisode(ENV_FACTORIES[name](), **{"n_trials": 3, **kwargs})  # type: ignore[arg-type]


@pytest.mark.parametrize("name", sorted(ENV_FACTORIES))
@pytest.mark.parametrize("options", [{}, {"flatten": True}, {"n_exploit": 1}, {"n_exploit": 1, "flatten": True}])
def test_passes_the_checkers(name: str, options: dict) -> None:
    gymnasium_check_env(make_meta(name, **options), skip_render_check=True)
    sb3_check_env(make_meta(name, **options), warn=False)


def test_observation_space_layout() -> None:
    env = make_meta("Numpad", n_exploit=1)
    assert sorted(env.observation_space.spaces) == ["exploit", "observation", "prev_action", "prev_reward", "trial_done"]
    assert env.observation_space["prev_action"].shape == (3,)
    flat = make_meta("MontyHall", flatten=True)  # 1 observation + 4 one-hot + reward + trial_done
    assert flat.observation_space.shape == (7,) and flat.observation_space.dtype == np.float32


def test_inner_dict_keys_are_merged_and_clashes_rejected() -> None:
    class DictObs(gym.ObservationWrapper):
        def __init__(self, env: gym.Env, key: str) -> None:
            super().__init__(env)
            self.key = key
            self.observation_space = gym.spaces.Dict({key: env.observation_space})

        def observation(self, observation: np.ndarray) -> dict:
            return {self.key: observation}

    env = MetaEpisode(DictObs(MontyHall(n_doors=3), "image"), TaskEnvTasks.from_class(MontyHall, n_doors=3), 2)
    assert sorted(env.observation_space.spaces) == ["image", "prev_action", "prev_reward", "trial_done"]
    gymnasium_check_env(env, skip_render_check=True)
    with pytest.raises(ValueError, match="already has the keys"):
        MetaEpisode(DictObs(MontyHall(n_doors=3), "prev_reward"), TaskEnvTasks.from_class(MontyHall, n_doors=3), 2)


def test_trial_boundaries_and_flags_are_exact() -> None:
    env = MetaEpisode(MontyHall(n_doors=3), n_trials=3)
    obs, info = env.reset(seed=0)
    good = env.unwrapped.task  # type: ignore[attr-defined]
    for key in ("prev_action", "prev_reward", "trial_done"):
        assert not obs[key].any(), f"{key} is not zero at the meta-episode start"
    assert info["trial"] == 0
    actions = [0, 1 + good, 1 + (good + 1) % 3]
    rewards = [0.0, 0.1, -1.0]
    for trial, (action, reward) in enumerate(zip(actions, rewards, strict=True)):
        obs, step_reward, terminated, truncated, info = env.step(action)
        assert info["trial"] == trial and info["trial_return"] == reward and info["trial_length"] == 1
        assert info["trial_success"] == (action == 1 + good)
        assert step_reward == reward
        assert np.array_equal(obs["prev_action"], np.eye(4, dtype=np.float32)[action])
        assert obs["prev_reward"][0] == np.float32(reward)
        last = trial == 2
        assert (terminated, truncated) == (last, False), "SB3 must see one episode per meta-episode"
        assert obs["trial_done"][0] == (0.0 if last else 1.0)
    summary = info["meta_episode"]
    assert summary["returns"] == rewards and summary["successes"] == [False, True, False] and summary["lengths"] == [1, 1, 1]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_multi_step_trials_reset_the_inner_env_only_at_its_end() -> None:
    env = MetaEpisode(gym.make("sb3_memory/IMaze-v0"), n_trials=2)
    env.action_space.seed(0)
    env.reset(seed=0)
    inner_ends, lengths = 0, []
    for _ in range(10_000):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs["trial_done"][0] == float("trial_return" in info and not (terminated or truncated))
        if "trial_return" in info:
            inner_ends += 1
            lengths.append(info["trial_length"])
        if terminated or truncated:
            break
    assert inner_ends == 2 and info["meta_episode"]["lengths"] == lengths and min(lengths) > 1


def test_task_fixed_within_and_resampled_across_meta_episodes() -> None:
    env = MetaEpisode(MontyHall(n_doors=10), n_trials=4)
    tasks = []
    env.reset(seed=0)
    for _ in range(20):
        task = env.task
        assert env.unwrapped.task == task  # type: ignore[attr-defined]
        for _ in range(4):
            _, _, terminated, _, _ = env.step(0)
            assert env.unwrapped.task == task, "the task changed within a meta-episode"  # type: ignore[attr-defined]
        assert terminated
        tasks.append(task)
        env.reset()
    assert len(set(tasks)) > 3


def test_options_task_plays_that_task() -> None:
    env = MetaEpisode(MontyHall(n_doors=10), n_trials=2)
    env.reset(seed=0, options={"task": 7})
    assert env.task == 7 and env.unwrapped.task == 7  # type: ignore[attr-defined]
    assert env.step(8)[1] == 0.1


def rollout(env: gym.Env, seed: int, n_steps: int = 60) -> list:
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    record = [obs]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        record += [obs, reward, terminated, truncated, info["trial"]]
        if terminated or truncated:
            record.append(env.reset()[0])
    return record


def same(a: list, b: list) -> bool:
    def equal(x: object, y: object) -> bool:
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(equal(x[k], y[k]) for k in x)  # type: ignore[union-attr]
        return bool(np.array_equal(np.asarray(x), np.asarray(y)))

    return len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("name", sorted(ENV_FACTORIES))
def test_seeding_is_deterministic(name: str) -> None:
    assert same(rollout(make_meta(name), seed=3), rollout(make_meta(name), seed=3))
    assert not same(rollout(make_meta(name), seed=3), rollout(make_meta(name), seed=4))


def test_cloudpickle_round_trip_continues_identically() -> None:
    env = make_meta("IMaze")
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    clone = cloudpickle.loads(cloudpickle.dumps(env))
    assert clone.task is not None and clone.trial == env.trial
    for action in [0, 1, 2, 3] * 5:
        a, b = env.step(action), clone.step(action)
        assert same(list(a[:4]), list(b[:4]))
        if a[2] or a[3]:
            break


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_vec_envs(vec_env_cls: type) -> None:
    vec = make_vec_env(lambda: make_meta("MontyHall"), n_envs=2, seed=0, vec_env_cls=vec_env_cls)
    try:
        vec.reset()
        dones = 0
        for _ in range(9):
            obs, _, done, infos = vec.step(np.array([0, 1]))
            dones += int(done.sum())
            assert obs["trial_done"].shape == (2, 1)
        assert dones == 6  # 3 one-step trials per meta-episode, 9 steps, 2 envs
        assert "meta_episode" in infos[0] and "episode" in infos[0]  # Monitor logs the meta-episode
    finally:
        vec.close()


def test_erl2_withholds_exploration_rewards_exactly() -> None:
    env = MetaEpisode(MontyHall(n_doors=3), n_trials=3, n_exploit=1)
    obs, _ = env.reset(seed=0)
    good = env.task
    assert obs["exploit"][0] == 0.0
    bad = 1 + (good + 1) % 3
    expected = [(bad, -1.0, 0.0, 0.0), (1 + good, 0.1, 0.0, 1.0), (1 + good, 0.1, 0.1, 1.0)]
    for trial, (action, env_reward, train_reward, next_exploit) in enumerate(expected):
        obs, reward, terminated, _, info = env.step(action)
        assert reward == train_reward and info["env_reward"] == env_reward
        assert info["exploit"] == (trial == 2)
        assert obs["prev_reward"][0] == np.float32(env_reward), "the agent still observes the withheld reward"
        assert obs["exploit"][0] == next_exploit
    assert terminated
    summary = info["meta_episode"]
    assert summary["explore_return"] == pytest.approx(-0.9) and summary["exploit_return"] == pytest.approx(0.1)
    assert summary["returns"] == [-1.0, 0.1, 0.1]


def test_n_exploit_equal_to_n_trials_trains_on_every_reward() -> None:
    env = MetaEpisode(MontyHall(n_doors=3), n_trials=2, n_exploit=2)
    env.reset(seed=0, options={"task": 0})
    assert env.step(2)[1] == -1.0


@pytest.mark.parametrize("n_trials", [0, -1, 1.5, True])
def test_bad_n_trials(n_trials: object) -> None:
    with pytest.raises(ValueError, match="n_trials must be an integer >= 1"):
        MetaEpisode(MontyHall(), n_trials=n_trials)  # type: ignore[arg-type]


@pytest.mark.parametrize("n_exploit", [0, 4, 1.5])
def test_bad_n_exploit(n_exploit: object) -> None:
    with pytest.raises(ValueError, match="n_exploit must be between 1 and n_trials=3"):
        MetaEpisode(MontyHall(), n_trials=3, n_exploit=n_exploit)  # type: ignore[arg-type]


def test_wrong_task_distribution_for_the_env() -> None:
    with pytest.raises(ValueError, match="not a sb3_memory TaskEnv"):
        MetaEpisode(gym.make("CartPole-v1"), TaskEnvTasks.from_class(MontyHall), n_trials=2)
    with pytest.raises(ValueError, match="must be a TaskDistribution"):
        MetaEpisode(MontyHall(), tasks="MontyHall", n_trials=2)  # type: ignore[arg-type]


def test_single_trial_is_the_plain_episode() -> None:
    env = MetaEpisode(MontyHall(n_doors=3), n_trials=1)
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(0)
    assert terminated and info["meta_episode"]["returns"] == [0.0]


def test_does_not_mutate_the_inner_env() -> None:
    inner = MontyHall(n_doors=3)
    space = inner.observation_space
    MetaEpisode(inner, n_trials=3, flatten=True)
    assert inner.observation_space is space and inner.action_space == gym.spaces.Discrete(4)
