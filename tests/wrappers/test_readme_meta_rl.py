"""The README's meta-RL examples run as pasted (each block on its own), with every ``learn`` budget cut to one rollout."""

from __future__ import annotations

import importlib.util
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch as th

README = Path(__file__).resolve().parents[2] / "README.md"
SECTION = "## Meta-RL in one line"
# What a block needs beyond the base install, and whether it is too slow for the default run.
EXTRAS = {"MetaWorldTasks": "metaworld", "HighwayTasks": "highway_env"}
SLOW = ("MetaWorldTasks",)  # 4 envs x 500 steps per rollout, then 2 x 13 Meta-World trials of 500 steps


def section_blocks() -> list[str]:
    text = README.read_text()
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    return re.findall(r"```python\n(.*?)```", text[start : end if end >= 0 else None], re.S)


def block_param(index: int, code: str) -> object:
    marks = [pytest.mark.slow] if any(name in code for name in SLOW) else []
    return pytest.param(code, id=f"block{index}", marks=marks)


BLOCKS = section_blocks()


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    # Small networks train faster on one thread, and a shared machine does not oversubscribe.
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def test_the_section_shows_a_seed_task_and_a_task_distribution_on_a_plain_gymnasium_env() -> None:
    plain = [code for code in BLOCKS if 'gym.make("CartPole-v1")' in code]
    assert any("TaskDistribution" not in code for code in plain), "the seed-as-task example is missing"
    assert any("(TaskDistribution[" in code for code in plain), "the user's own TaskDistribution example is missing"


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("code", [block_param(index, code) for index, code in enumerate(BLOCKS)])
@pytest.mark.usefixtures("one_torch_thread")
def test_readme_meta_rl_example_runs(code: str) -> None:
    for name, module in EXTRAS.items():
        if name in code and importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed")
    tiny = re.sub(r"\.learn\([\d_]+\)", ".learn(1)", code)
    assert tiny != code or ".learn(" not in code
    exec(compile(tiny, f"{README.name} ({SECTION})", "exec"), {"__name__": "__readme__"})
