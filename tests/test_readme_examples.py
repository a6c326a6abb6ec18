"""The README's code examples outside the meta-RL section run as pasted, every ``learn`` cut to one step.

The blocks of a section run one after the other in one namespace, as a reader pastes them (the
``predict`` loop of "Swap your policy" uses the model of the block before it).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch as th

README = Path(__file__).resolve().parents[1] / "README.md"
SECTIONS = ("## Swap your policy", "## Neural Maps", "## Active Neural Localization", "## CEMRL")


def section_blocks(heading: str) -> list[str]:
    text = README.read_text()
    start = text.index(heading)
    end = text.find("\n## ", start + len(heading))
    return re.findall(r"```python\n(.*?)```", text[start : end if end >= 0 else None], re.S)


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("heading", SECTIONS)
@pytest.mark.usefixtures("one_torch_thread")
def test_readme_section_runs_as_pasted(heading: str) -> None:
    blocks = section_blocks(heading)
    assert blocks, f"no python block under {heading!r}"
    namespace: dict[str, object] = {"__name__": "__readme__"}
    for index, code in enumerate(blocks):
        tiny = re.sub(r"\.learn\([\d_]+\)", ".learn(1)", code)
        exec(compile(tiny, f"{README.name} ({heading}, block {index})", "exec"), namespace)
