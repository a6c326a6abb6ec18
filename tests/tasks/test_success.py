"""EpisodeSuccess and SuccessInfo: the one place where per-step success becomes the episode's."""

from __future__ import annotations

import gymnasium as gym
import pytest

from sb3_memory.tasks import EpisodeSuccess, SuccessInfo


@pytest.mark.parametrize(
    ("mode", "steps", "expected"),
    [
        ("any", [None, False, True, False, None], [None, False, True, True, True]),
        ("all", [None, True, False, True, None], [None, True, False, False, False]),
    ],
)
def test_success_so_far(mode: str, steps: list, expected: list) -> None:
    success = EpisodeSuccess(mode)
    assert [success.update(step) for step in steps] == expected
    success.reset()
    assert success.value is None


def test_bad_mode() -> None:
    with pytest.raises(ValueError, match="success_mode must be one of"):
        EpisodeSuccess("sometimes")


class Flags(gym.Env):
    """Reports the per-step flags it is given, one per step, in ``info["flag"]``."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(1)

    def __init__(self, flags: list) -> None:
        self.flags = flags

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        super().reset(seed=seed)
        self._t = 0
        return 0, {}

    def step(self, action: int) -> tuple:
        flag = self.flags[self._t]
        self._t += 1
        return 0, 0.0, self._t == len(self.flags), False, {"flag": flag}


@pytest.mark.parametrize(
    ("mode", "expected"), [("any", [None, False, True, True, True]), ("all", [None, False, False, False, False])]
)
def test_success_info_aggregates_and_restarts_at_reset(mode: str, expected: list) -> None:
    env = SuccessInfo(Flags([None, False, True, False, None]), lambda info: info["flag"], mode=mode)
    for _ in range(2):
        env.reset(seed=0)
        infos = [env.step(0)[4] for _ in range(5)]
        assert [info.get("is_success") for info in infos] == expected
        assert "is_success" not in infos[0], "no signal yet: no is_success"
        assert [info["flag"] for info in infos] == [None, False, True, False, None], "other keys kept"
