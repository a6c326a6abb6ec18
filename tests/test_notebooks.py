"""The notebooks: committed executed at their normal budget, and run top to bottom at a small budget.

A reader on the web sees what a notebook computed, so each is committed with its outputs and figures
from the normal (``full``) budget, and those outputs must show what the notebook claims (the agent
learned). The tests also run every notebook in a fresh kernel of this interpreter (the venv's python,
through a kernel spec written for the test) with ``SB3_MEMORY_NOTEBOOK_BUDGET=small`` and a throwaway
working folder, and check what it prints: the budget it ran, the numbers it reports and the figures.

To re-execute the committed notebooks at their normal budget (a few minutes each on two cores)::

    python tests/test_notebooks.py notebooks/*.ipynb
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

REASON = "the notebook tests need nbclient, nbformat and ipykernel (pip install nbclient nbformat ipykernel)"
nbclient = pytest.importorskip("nbclient", reason=REASON)
nbformat = pytest.importorskip("nbformat", reason=REASON)
pytest.importorskip("ipykernel", reason=REASON)

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
KERNEL = "sb3-memory-test"
CELL_TIMEOUT_S = 120
NUMBER = r"(-?\d+(?:\.\d+)?)"


def write_kernel_spec(root: Path, budget: str | None) -> None:
    """A kernel spec under ``root`` that starts this very interpreter, with the notebook budget (None: unset)."""
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True, exist_ok=True)
    kernel: dict[str, Any] = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "sb3-memory tests",
        "language": "python",
    }
    if budget is not None:
        kernel["env"] = {"SB3_MEMORY_NOTEBOOK_BUDGET": budget}
    (spec / "kernel.json").write_text(json.dumps(kernel))


def printed(notebook: Any) -> str:
    """Everything the code cells printed, in order."""
    return "".join(
        output.get("text", "")
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "stream" and output.name == "stdout"
    )


def figures(notebook: Any) -> int:
    """The number of PNG figures among the outputs."""
    return sum(
        "image/png" in output.get("data", {})
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.outputs
        if output.output_type == "display_data"
    )


def numbers(pattern: str, text: str) -> list[tuple[str, ...]]:
    """Every match of ``pattern`` (one line each) in ``text``; at least one."""
    found = re.findall(pattern, text, flags=re.MULTILINE)
    assert found, f"no line matches {pattern!r} in:\n{text}"
    return [match if isinstance(match, tuple) else (match,) for match in found]


# --- what each notebook prints, at either budget ------------------------------------------------------


def check_quickstart(text: str, full: bool) -> None:
    steps, episodes = (40_000, 200) if full else (1_024, 20)
    assert f"budget {'full' if full else 'small'!r}: {steps} training steps per agent" in text
    trained = numbers(rf"^(\w+)\('(\w+)'\): (\d+) steps in {NUMBER} s", text)
    assert [(algo, policy, int(n)) for algo, policy, n, _ in trained] == [
        ("RecurrentPPO", "MlpLstmPolicy", steps),
        ("MemoryPPO", "MlpGruPolicy", steps),
        ("PPO", "MlpPolicy", steps),
    ]
    scores = {
        name.strip(): float(mean)
        for name, mean, n in numbers(rf"^(.+?) +mean return {NUMBER} \+/- [\d.]+ over (\d+) fresh", text)
    }
    assert list(scores) == ["RecurrentPPO MlpLstmPolicy", "MemoryPPO MlpGruPolicy", "PPO MlpPolicy (no memory)"]
    assert all(0.0 <= score <= 1.0 for score in scores.values()), scores
    assert f"over {episodes} fresh episodes" in text
    if full:  # what the notebook shows: the memory solves the task, feed-forward PPO stays at chance
        assert scores["MemoryPPO MlpGruPolicy"] >= 0.95 and scores["PPO MlpPolicy (no memory)"] <= 0.62, scores


def check_gtrxl_attention(text: str, full: bool) -> None:
    steps = 20_000 if full else 1_024
    ((mean_return,),) = numbers(rf"^after {steps} steps: mean return {NUMBER} \(optimum 1, chance 0.5\)$", text)
    assert 0.0 <= float(mean_return) <= 1.0
    rows = numbers(rf"^cue (\d), layer (\d): weight of the query step on the cue step: head 0: {NUMBER}, head 1: {NUMBER}$", text)
    assert [(int(cue), int(layer)) for cue, layer, *_ in rows] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    weights = [(float(a), float(b)) for *_, a, b in rows]
    assert all(0.0 <= w <= 1.0 for pair in weights for w in pair), weights
    if full:  # the agent is optimal, and some head of each layer reads the cue step at the query
        assert float(mean_return) >= 0.95 and all(max(pair) > 0.5 for pair in weights), (mean_return, weights)


def check_neural_map_context(text: str, full: bool) -> None:
    steps, episodes = (48_000, 200) if full else (2_048, 16)
    assert f"budget {'full' if full else 'small'!r}: {steps} training steps" in text
    assert len(numbers(rf"^{steps} steps in {NUMBER} s$", text)) == 1
    ((success,),) = numbers(rf"^success rate over {episodes} episodes: {NUMBER} \(optimum 1, no memory at most 0.5\)$", text)
    assert 0.0 <= float(success) <= 1.0
    assert text.count("indicator; weight of alpha_t on") == 2  # one episode per colour
    for on_others, never in numbers(rf"^  t = +\d+ at \(\d, \d\), \w+ +.*?   +{NUMBER}   +{NUMBER}$", text):
        # Weights of one attention over the other written cells and the never-written ones: a share of 1 at most.
        assert 0.0 <= float(on_others) <= 1.0 and -1e-3 <= float(never) <= 1.0
    if full:
        assert float(success) >= 0.9, success


def check_belief_propagation(text: str, full: bool) -> None:
    steps, episodes = (80_000, 300) if full else (1_024, 20)
    assert f"budget {'full' if full else 'small'!r}: {steps} training steps, {episodes} test episodes" in text
    assert len(numbers(rf"^{steps} steps in {NUMBER} s$", text)) == 1
    ((anl,),) = numbers(rf"^Active Neural Localization: accuracy {NUMBER} over {episodes} test episodes$", text)
    ((markov,),) = numbers(rf"^Markov Localization \(random actions\): accuracy {NUMBER} over {episodes} test episodes$", text)
    rows = numbers(
        rf"^t = +(\d+) after .{{10}} depth \d: poses above 0.001 before +(\d+), after +(\d+); belief at the true pose {NUMBER}$",
        text,
    )
    assert [int(t) for t, *_ in rows] == list(range(16))  # the 15 steps of a 7x7 episode and its start
    for _, before, after, truth in rows:
        # A correction never adds a candidate pose, and the true pose always sees what it observes.
        assert int(after) <= int(before) and 0.0 < float(truth) <= 1.0
    assert len(numbers(r"^final guess \(\d, \d, \d\), true pose \(\d, \d, \d\)$", text)) == 1
    ((left,),) = numbers(r"^poses left at the end: (\d+)", text)
    assert int(left) == int(rows[-1][2])
    if full:  # the trained localizer's actions localize better than random ones (thesis Table 3.9)
        assert float(anl) > float(markov) + 0.1, (anl, markov)


def check_cemrl_doors(text: str, full: bool) -> None:
    updates, episodes = (3000, 1024) if full else (20, 64)
    assert f"budget {'full' if full else 'small'!r}: {updates} updates of 16 meta-episodes, {episodes} test meta-episodes" in text
    assert len(numbers(rf"^{updates} updates in {NUMBER} s$", text)) == 1
    rows = numbers(
        rf"^(\w+): doors distinct in {NUMBER} of {episodes} meta-episodes \(independent uniform choices: 0.192, "
        rf"independent with these rollouts' own frequencies: {NUMBER}\), unique doors {NUMBER}, exploit success {NUMBER}$",
        text,
    )
    assert [name for name, *_ in rows] == ["untrained", "trained"]
    played = {name: [float(value) for value in values] for name, *values in rows}
    for distinct, independent, doors, success in played.values():
        assert 0.0 <= distinct <= 1.0 and 0.0 <= independent <= 1.0 and 0.0 <= doors <= 4.0 and 0.0 <= success <= 1.0
    for name in played:  # one line per explore rollout: the action it takes most
        opened = numbers(rf"^{name}: rollout (\d) (?:takes the NOOP|opens door (\d)) in {NUMBER} of them$", text)
        assert [int(k) for k, *_ in opened] == [0, 1, 2, 3]
    if full:  # the trained rollouts open 3 distinct doors (one NOOP: the Max-Until-Exploit optimum), the exploit reads them
        distinct, _, doors, success = played["trained"]
        assert distinct >= 0.9 and doors >= 2.7 and success >= played["untrained"][3] + 0.2, played


#: Per notebook: what it must print, and its figures (at either budget).
CHECKS: dict[str, tuple[Callable[[str, bool], None], int]] = {
    "quickstart": (check_quickstart, 2),
    "gtrxl_attention": (check_gtrxl_attention, 2),
    "neural_map_context": (check_neural_map_context, 2),
    "belief_propagation": (check_belief_propagation, 1),
    "cemrl_doors": (check_cemrl_doors, 2),
}


def test_every_notebook_is_checked() -> None:
    assert sorted(path.stem for path in NOTEBOOKS) == sorted(CHECKS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_notebook_is_committed_executed_at_the_normal_budget(path: Path) -> None:
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    counts = [cell.execution_count for cell in code]
    assert counts == list(range(1, len(code) + 1)), f"{path.name}: execute it top to bottom in one kernel ({counts})"
    errors = [i for i, cell in enumerate(code) if any(output.output_type == "error" for output in cell.outputs)]
    assert not errors, f"{path.name}: code cells {errors} raised"
    check, n_figures = CHECKS[path.stem]
    assert figures(notebook) == n_figures
    check(printed(notebook), True)


@pytest.fixture(scope="module")
def kernel_spec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A kernel spec with the small budget, found first through JUPYTER_PATH."""
    root = tmp_path_factory.mktemp("jupyter")
    write_kernel_spec(root, "small")
    return root


def execute(notebook: Any, working_dir: Path, timeout: int) -> None:
    """Run every cell in a fresh kernel of :data:`KERNEL`; a cell that raises makes it raise ``CellExecutionError``."""
    client = nbclient.NotebookClient(
        notebook, kernel_name=KERNEL, timeout=timeout, record_timing=False, resources={"metadata": {"path": str(working_dir)}}
    )
    client.execute()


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
    for cell in notebook.cells:
        if cell.cell_type == "code":
            cell.outputs = []  # only what this run prints counts
    execute(notebook, tmp_path, CELL_TIMEOUT_S)
    check_output, n_figures = CHECKS[path.stem]
    assert figures(notebook) == n_figures
    check_output(printed(notebook), False)


def main(paths: list[str]) -> None:
    """Execute the notebooks at ``paths`` at their normal budget, in place, outputs and figures included."""
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        write_kernel_spec(Path(folder), None)
        os.environ["JUPYTER_PATH"] = folder
        os.environ.pop("SB3_MEMORY_NOTEBOOK_BUDGET", None)
        for name in paths:
            notebook = nbformat.read(name, as_version=4)
            kernelspec = notebook.metadata.get("kernelspec")
            execute(notebook, Path(folder), timeout=3600)
            notebook.metadata["kernelspec"] = kernelspec  # the reader's kernel, not the test's
            nbformat.write(notebook, name)
            print(f"executed {name}")


if __name__ == "__main__":
    main(sys.argv[1:])
