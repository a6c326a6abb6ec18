"""CueRecall: the suite's contract, the cue as its task (so MetaEpisode plays it), info["is_success"]."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_memory.envs import CueRecall
from sb3_memory.testing import check_env_contract
from sb3_memory.wrappers import MetaEpisode

pytestmark = pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")


def test_keeps_the_contract_of_a_task_env() -> None:
    check_env_contract(lambda **kwargs: CueRecall(n_cues=3, delay=2, **kwargs), n_steps=60)


def test_the_cue_is_drawn_from_the_seeded_generator() -> None:
    cues = []
    for _ in range(2):
        env = CueRecall(n_cues=4, delay=1)
        env.reset(seed=3)
        cues.append([env.task] + [env.reset()[0].argmax() for _ in range(20)])
    assert cues[0] == cues[1] and len(set(cues[0])) > 1


def test_meta_episode_holds_the_cue_across_trials() -> None:
    env = MetaEpisode(CueRecall(n_cues=4, delay=2), n_trials=3)
    shown = []
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        cues = [int(obs["observation"].argmax())]
        while True:
            obs, _, terminated, _, _ = env.step(0)
            if terminated:
                break
            if obs["trial_done"][0]:
                cues.append(int(obs["observation"].argmax()))
        assert cues == [env.task] * 3, "the cue changed between the trials of a meta-episode"
        shown.append(env.task)
    assert len(set(shown)) > 1


@pytest.mark.parametrize("answer_right", [True, False])
def test_is_success_is_false_until_the_query_decides(answer_right: bool) -> None:
    env = CueRecall(n_cues=2, delay=3)
    env.reset(seed=0)
    answer = env.task if answer_right else 1 - env.task
    infos = [env.step(0)[4] for _ in range(3)] + [env.step(answer)[4]]
    assert [info["is_success"] for info in infos] == [False, False, False, answer_right]
    assert all(info["success"] == info["is_success"] for info in infos)


def test_meta_episode_success_follows_the_answers() -> None:
    env = MetaEpisode(CueRecall(n_cues=2, delay=1), n_trials=2)
    env.reset(seed=0, options={"task": 1})
    infos = [env.step(action)[4] for action in (0, 0, 0, 1)]  # wrong in trial 0, right in trial 1
    assert infos[-1]["meta_episode"]["successes"] == [False, True] and infos[-1]["is_success"] is True


def test_bad_options() -> None:
    with pytest.raises(ValueError, match="n_cues must be an integer >= 2"):
        CueRecall(n_cues=1)
    with pytest.raises(ValueError, match="delay must be an integer >= 1"):
        CueRecall(delay=0)
    with pytest.raises(ValueError, match=r"a CueRecall task is the cue, an int in \[0, 2\)"):
        CueRecall(n_cues=2).reset(options={"task": 2})
    assert np.array_equal(CueRecall(n_cues=2).reset(options={"task": 1})[0], [0.0, 1.0, 0.0])
