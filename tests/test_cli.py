"""The ``sb3-memory`` command: train and evaluate end to end at tiny budgets, bench, and the errors people meet."""

from __future__ import annotations

import ast
import contextlib
import csv
import io
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sb3_memory import MemoryPPO
from sb3_memory.cli import UsageError, bench_tables, find_benchmarks, main, supports_full
from sb3_memory.envs import ENV_IDS

REPO = Path(__file__).resolve().parent.parent
QUIET = ["--no-progress-bar", "--eval-episodes", "8"]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def cue_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("cue") / "run"
    argv = ["train", "--env", "sb3_memory/CueRecall-v0", "--policy", "MlpGruPolicy", "--timesteps", "256", "--baseline"]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):  # capsys is per test; this run serves the whole module
        assert main([*argv, "--out", str(out), *QUIET]) == 0
    return out, printed.getvalue()


def test_train_writes_the_run_folder(cue_run: tuple[Path, str]) -> None:
    out, printed = cue_run
    for name in ("model.zip", "baseline_ppo.zip", "config.yml", "scores.json", "learning_curve.csv", "learning_curve.png"):
        assert (out / name).is_file(), name
    assert list((out / "checkpoints").glob("memory_ppo_*_steps.zip"))
    for algorithm in ("MemoryPPO", "PPO"):
        assert list((out / "tensorboard" / algorithm).glob("events.out.tfevents.*")), algorithm
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob(".*.tmp"))  # the atomic save left no temporary file
    with (out / "learning_curve.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert {row["algorithm"] for row in rows} == {"MemoryPPO MlpGruPolicy", "PPO MlpPolicy (no memory)"}
    assert all(row["success"] in ("0", "1") and int(row["timesteps"]) > 0 for row in rows)
    config = yaml.safe_load((out / "config.yml").read_text())
    assert config["env"] == "sb3_memory/CueRecall-v0" and config["hparams"]["n_timesteps"] == 256
    # Both scores, side by side.
    assert "MemoryPPO MlpGruPolicy" in printed and "PPO MlpPolicy (no memory)" in printed and "mean return" in printed
    assert MemoryPPO.load(out / "model.zip").num_timesteps >= 256


def test_evaluate_reads_the_run_config(cue_run: tuple[Path, str], capsys: pytest.CaptureFixture[str]) -> None:
    out, trained = cue_run
    code, printed, _ = run(capsys, "evaluate", str(out / "model.zip"), "--episodes", "8")
    # The same seeds as train's final score: the same numbers.
    score = next(line for line in trained.splitlines() if line.strip().startswith("MemoryPPO")).split("  [")[0].split("  ")[-1]
    assert code == 0 and score in printed and "over 8 episodes" in printed
    code, printed, _ = run(capsys, "evaluate", str(out / "baseline_ppo.zip"), "--episodes", "4")
    assert code == 0 and "over 4 episodes" in printed
    checkpoint = sorted((out / "checkpoints").glob("*.zip"))[0]  # its config.yml is one folder up
    code, printed, _ = run(capsys, "evaluate", str(checkpoint), "--episodes", "2")
    assert code == 0 and "sb3_memory/CueRecall-v0" in printed
    code, _, error = run(capsys, "evaluate", str(out / "model.zip"), "--test-split")
    assert code == 2 and "has no held-out test split" in error and "drop --test-split" in error
    code, _, error = run(capsys, "evaluate", str(out / "missing.zip"))
    assert code == 2 and "no model at" in error


def test_train_and_evaluate_meta_episodes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "monty"
    argv = ["train", "--env", "sb3_memory/MontyHall-v0", "--meta-trials", "2", "--timesteps", "256", "--out", str(out)]
    code, printed, _ = run(capsys, *argv, *QUIET)
    assert code == 0 and "success per trial" in printed and "MultiInputGruPolicy" in printed
    header = (out / "learning_curve.csv").read_text().splitlines()[0].split(",")
    assert header[-4:] == ["trial_1_return", "trial_1_success", "trial_2_return", "trial_2_success"]
    code, printed, _ = run(capsys, "evaluate", str(out / "model.zip"), "--test-split", "--episodes", "5")
    assert code == 0 and "test split" in printed and "over 5 meta-episodes" in printed
    assert printed.splitlines()[-1].split()[0] == "2"  # the per-trial table, one line per trial
    # A Box-observation policy name follows the meta-episode's Dict observation.
    code, printed, _ = run(capsys, *argv[:-1], str(tmp_path / "again"), "--policy", "MlpGruPolicy", *QUIET)
    assert code == 0 and "so MultiInputGruPolicy is used" in printed
    code, _, error = run(capsys, *argv, *QUIET)
    assert code == 2 and "already holds files" in error and "--overwrite" in error


def test_bench_list_names_every_table_of_regenerate(capsys: pytest.CaptureFixture[str]) -> None:
    tables = bench_tables(REPO / "benchmarks")
    assert tables["gtrxl"][0] == ["gtrxl_latency.py", "gtrxl_training.py"]
    assert tables["ppo_throughput"][0] == ["ppo_throughput.py"]
    code, printed, _ = run(capsys, "bench", "--list")
    assert code == 0 and all(name in printed and description in printed for name, (_, description) in tables.items())
    # Every table that regenerate.py builds has its scripts, so that `bench TABLE` can run them.
    tree = ast.parse((REPO / "benchmarks" / "regenerate.py").read_text())
    node = next(node for node in tree.body if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "TABLES")
    assert isinstance(node.value, ast.Dict)
    assert {key.value for key in node.value.keys if isinstance(key, ast.Constant)} == set(tables)


def test_bench_errors_and_the_benchmarks_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert find_benchmarks() == REPO / "benchmarks"
    (tmp_path / "sb3_memory").mkdir()
    with pytest.raises(UsageError, match="clone of the sb3-memory repository"):
        find_benchmarks(tmp_path / "sb3_memory")  # as in a wheel install: no benchmarks next to the package
    script = tmp_path / "table.py"
    script.write_text('parser.add_argument("--quick", action="store_true")\n')
    assert not supports_full(script)
    for quote in "\"'":
        script.write_text(f"parser.add_argument({quote}--full{quote}, action='store_true')\n")
        assert supports_full(script)
    code, _, error = run(capsys, "bench", "no_such_table")
    assert code == 2 and "ppo_throughput" in error and "--list" in error
    code, _, error = run(capsys, "bench")
    assert code == 2 and "bench --list" in error
    tables = bench_tables(REPO / "benchmarks")
    without_full = [name for name, (scripts, _) in tables.items() if not supports_full(REPO / "benchmarks" / scripts[0])]
    if without_full:
        code, _, error = run(capsys, "bench", without_full[0], "--full")
        assert code == 2 and "has no --full budget" in error


def test_regenerate_passes_its_options_through(tmp_path: Path) -> None:
    raw = REPO / "tests" / "fixtures" / "ppo_throughput" / "raw"
    argv = ["regenerate", "--raw", str(raw), "--out", str(tmp_path), "--tables", "ppo_throughput", "--readme", ""]
    assert main(argv) == 0
    assert (tmp_path / "ppo_throughput.md").is_file()


def test_errors_say_what_to_change(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    train = ["train", "--out", str(tmp_path / "never"), *QUIET]
    code, _, error = run(capsys, *train, "--env", "sb3_memory/NoSuchEnv-v0")
    assert code == 2 and all(env_id in error for env_id in ENV_IDS)
    code, _, error = run(capsys, *train, "--env", "CueRecall-v0")
    assert code == 2 and "Did you mean sb3_memory/CueRecall-v0" in error
    code, _, error = run(capsys, *train, "--env", "sb3_memory/CueRecall-v0", "--policy", "MlpFooPolicy")
    assert code == 2 and all(name in error for name in MemoryPPO.policy_aliases)
    code, _, error = run(capsys, *train, "--env", "sb3_memory/CueRecall-v0", "--meta-trials", "2")
    assert code == 2 and "sb3_memory/MontyHall-v0" in error and "drop --meta-trials" in error
    bad = tmp_path / "bad.yml"
    bad.write_text("n_step: 64\n")
    code, _, error = run(capsys, *train, "--env", "sb3_memory/CueRecall-v0", "--hparams", str(bad))
    assert code == 2 and "unknown key 'n_step'" in error and "n_steps" in error
    bad.write_text("- n_steps: 64\n")
    code, _, error = run(capsys, *train, "--env", "sb3_memory/CueRecall-v0", "--hparams", str(bad))
    assert code == 2 and "must hold a YAML mapping" in error
    bad.write_text("seq_len: 1000\n")
    code, _, error = run(capsys, *train, "--env", "sb3_memory/CueRecall-v0", "--hparams", str(bad))
    assert code == 2 and "MemoryPPO rejected the hyperparameters" in error and "seq_len" in error
    assert not (tmp_path / "never" / "model.zip").exists()


@pytest.mark.parametrize(
    ("module", "env_id", "extra"),
    [
        ("mujoco", "sb3_memory/MultiReacher-v0", "mujoco"),
        ("metaworld", "metaworld/reach-v3", "metaworld"),
        ("highway_env", "highway-fast-v0", "highway"),
    ],
)
def test_a_missing_extra_names_the_install_line(
    module: str, env_id: str, extra: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail, as when it is not installed
    code, _, error = run(capsys, "train", "--env", env_id, "--out", str(tmp_path / "never"), *QUIET)
    assert code == 2 and f'pip install "sb3-memory[{extra}]"' in error


def test_python_m_sb3_memory_help() -> None:
    result = subprocess.run([sys.executable, "-m", "sb3_memory", "--help"], capture_output=True, text=True, check=False)
    assert result.returncode == 0
    assert all(command in result.stdout for command in ("train", "evaluate", "bench", "regenerate"))
    assert "sb3-memory train --env sb3_memory/CueRecall-v0" in result.stdout
