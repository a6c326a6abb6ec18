"""The notebooks: each runs top to bottom in small-budget mode, and each is committed without outputs.

A notebook runs in a fresh kernel of this interpreter (the venv's python, through a kernel spec
written for the test), with ``SB3_MEMORY_NOTEBOOK_BUDGET=small`` and a throwaway working folder.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

REASON = "the notebook tests need nbclient, nbformat and ipykernel (pip install nbclient nbformat ipykernel)"
nbclient = pytest.importorskip("nbclient", reason=REASON)
nbformat = pytest.importorskip("nbformat", reason=REASON)
pytest.importorskip("ipykernel", reason=REASON)

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
KERNEL = "sb3-memory-test"
CELL_TIMEOUT_S = 120


@pytest.fixture(scope="module")
def kernel_spec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A kernel spec that starts this very interpreter, found first through JUPYTER_PATH."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True)
    kernel = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "sb3-memory tests",
        "language": "python",
        "env": {"SB3_MEMORY_NOTEBOOK_BUDGET": "small"},
    }
    (spec / "kernel.json").write_text(json.dumps(kernel))
    return root


def test_there_are_notebooks() -> None:
    assert len(NOTEBOOKS) >= 2, NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path: Path) -> None:
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    dirty = [i for i, cell in enumerate(notebook.cells) if cell.cell_type == "code" and (cell.outputs or cell.execution_count)]
    assert not dirty, f"{path.name}: clear the outputs of cells {dirty} before committing"


@pytest.mark.timeout(300)
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_notebook_runs_with_the_small_budget(
    path: Path, kernel_spec: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("JUPYTER_PATH", str(kernel_spec))
    notebook = nbformat.read(path, as_version=4)
    # A first cell that proves the kernel is this interpreter, with the package and the small budget.
    check = f"import os, sys, sb3_memory\nassert sys.executable == {sys.executable!r}, sys.executable\n"
    check += "assert os.environ['SB3_MEMORY_NOTEBOOK_BUDGET'] == 'small'"
    notebook.cells.insert(0, nbformat.v4.new_code_cell(check))
    client = nbclient.NotebookClient(
        notebook, kernel_name=KERNEL, timeout=CELL_TIMEOUT_S, resources={"metadata": {"path": str(tmp_path)}}
    )
    # A cell that raises makes execute() raise CellExecutionError, with the cell and its traceback.
    client.execute()
