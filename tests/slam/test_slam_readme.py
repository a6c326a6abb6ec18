"""The README's Neural Graph Optimizer example runs as pasted."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"
HEADING = "## Neural Graph Optimizer"


def test_the_readme_example_runs() -> None:
    text = README.read_text()
    start = text.index(HEADING)
    end = text.find("\n## ", start + len(HEADING))
    blocks = re.findall(r"```python\n(.*?)```", text[start : end if end >= 0 else None], re.S)
    assert blocks, f"no python block under {HEADING!r}"
    namespace: dict[str, object] = {"__name__": "__readme__"}
    for index, code in enumerate(blocks):
        exec(compile(code, f"README.md ({HEADING}, block {index})", "exec"), namespace)
