"""The README's "Actor-Learner Distillation" python blocks run as pasted, ``learn`` cut to one step.

(Its ``py`` block, ALD on Ray, is what ``test_ray.py`` runs at a small scale.)
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
HEADING = "## Actor-Learner Distillation"


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_readme_section_runs_as_pasted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = README.read_text()
    start = text.index(HEADING)
    end = text.find("\n## ", start + len(HEADING))
    blocks = re.findall(r"```python\n(.*?)```", text[start:end], re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)  # the example saves a model
    namespace: dict[str, object] = {"__name__": "__readme__"}
    for index, code in enumerate(blocks):
        tiny = re.sub(r"\.learn\([\d_]+\)", ".learn(1)", code)
        exec(compile(tiny, f"README.md ({HEADING}, block {index})", "exec"), namespace)
    assert (tmp_path / "ald_imaze.zip").exists()
