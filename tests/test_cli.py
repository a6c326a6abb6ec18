"""The ``sb3-memory`` command: train and evaluate end to end at tiny budgets, bench, and the errors people meet."""

from __future__ import annotations

import ast
import contextlib
import csv
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pixel_envs
import pytest
import torch as th
import yaml
from gymnasium import spaces

from sb3_memory import MemoryPPO, __version__
from sb3_memory.cli import (
    UsageError,
    bench_tables,
    build_parser,
    find_benchmarks,
    input_kind,
    main,
    resolve_policy,
    run_table,
    supports_full,
)
from sb3_memory.envs import ENV_IDS
from sb3_memory.hyperparams import memory_kind

REPO = Path(__file__).resolve().parent.parent
QUIET = ["--no-progress-bar", "--eval-episodes", "8"]
#: One rollout of 2 envs x 32 steps and one epoch: enough to run every part of train once.
TINY = {"n_envs": 2, "n_steps": 32, "batch_size": 32, "seq_len": 16, "n_epochs": 1}
#: An env for each kind of input a policy reads (tests/pixel_envs.py registers PixelCue-v0 on import).
ENV_OF_INPUT = {
    "vector": ["--env", "CartPole-v1"],
    "dict": ["--env", "sb3_memory/GoalSearch-v0", "--env-kwargs", "position_signals:True", "maze_sizes:[7]"],
    "image": ["--gym-packages", "pixel_envs", "--env", pixel_envs.ENV_ID],
}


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
    code, _, error = run(capsys, "evaluate", str(out / "missing.zip"))
    assert code == 2 and "missing.zip: model file not found" in error


@pytest.mark.parametrize("keep", ["first half", "all but the end"])
def test_evaluate_of_a_truncated_model_zip_says_so(
    keep: str, cue_run: tuple[Path, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = (cue_run[0] / "model.zip").read_bytes()
    truncated = tmp_path / "model.zip"  # as a copy that was cut off
    truncated.write_bytes(data[: len(data) // 2] if keep == "first half" else data[:-30])
    code, _, error = run(capsys, "evaluate", str(truncated), "--env", "sb3_memory/CueRecall-v0")
    assert code == 2 and f"cannot load {truncated}" in error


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
    code, _, error = run(capsys, "bench", "no_such_table")
    assert code == 2 and "ppo_throughput" in error and "--list" in error
    code, _, error = run(capsys, "bench")
    assert code == 2 and "bench --list" in error


def _benchmark_script(folder: Path, name: str, table: str, budgets: str) -> None:
    """A script of ``table`` that records the options it ran with; ``budgets`` its budget options."""
    lines = ["import argparse, pathlib, sys", f"TABLE = {table!r}", "parser = argparse.ArgumentParser()"]
    lines += [f"parser.add_argument('--{budget}', action='store_true')" for budget in budgets.split()]
    lines += ["parser.parse_known_args()", f"pathlib.Path({name!r} + '.ran').write_text(' '.join(sys.argv[1:]))"]
    (folder / f"{name}.py").write_text("\n".join(lines) + "\n")


def test_bench_full_runs_only_where_every_script_has_a_full_budget(tmp_path: Path) -> None:
    (tmp_path / "regenerate.py").write_text("")
    _benchmark_script(tmp_path, "learning", "learning", "quick full")
    _benchmark_script(tmp_path, "speed", "speed", "quick")
    _benchmark_script(tmp_path, "mixed_a", "mixed", "quick full")
    _benchmark_script(tmp_path, "mixed_b", "mixed", "quick")
    assert supports_full(tmp_path / "learning.py") and not supports_full(tmp_path / "speed.py")
    assert run_table(tmp_path, "learning", full=True, options=["--seeds", "0"]) == 0
    assert (tmp_path / "learning.ran").read_text() == "--full --seeds 0"
    with pytest.raises(UsageError, match=r"--full: speed\.py has no --full budget"):
        run_table(tmp_path, "speed", full=True)
    # Checked up front: no script of the table starts when one of them lacks --full.
    with pytest.raises(UsageError, match=r"mixed_b\.py has no --full budget"):
        run_table(tmp_path, "mixed", full=True)
    assert not (tmp_path / "speed.ran").exists() and not (tmp_path / "mixed_a.ran").exists()
    assert run_table(tmp_path, "speed", quick=True) == 0 and (tmp_path / "speed.ran").read_text() == "--quick"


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


@pytest.fixture(scope="module")
def tiny_hparams(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A hyperparameter file of the tiny budget; without policy_kwargs, so each memory kind's defaults apply."""
    path = tmp_path_factory.mktemp("hparams") / "tiny.yml"
    path.write_text(yaml.safe_dump({key: value for key, value in TINY.items() if key != "n_envs"}))
    return path


@pytest.mark.parametrize("policy", list(MemoryPPO.policy_aliases))
def test_every_policy_alias_trains_through_the_cli(
    policy: str, tiny_hparams: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    budget = ["--timesteps", "64", "--n-envs", "2", "--hparams", str(tiny_hparams), "--eval-episodes", "2", "--no-progress-bar"]
    code, printed, error = run(capsys, "train", *ENV_OF_INPUT[input_kind(policy)], "--policy", policy, *budget, "--out", str(out))
    assert code == 0, error
    assert f"MemoryPPO {policy}" in printed and "over 2 episodes" in printed
    model = MemoryPPO.load(out / "model.zip")
    assert type(model.policy) is MemoryPPO.policy_aliases[policy]
    # default.yml sets no policy_kwargs: the run has those of the policy's memory kind.
    policy_kwargs = yaml.safe_load((out / "config.yml").read_text())["hparams"]["policy_kwargs"]
    assert ("lstm_hidden_size" in policy_kwargs) == (memory_kind(policy) == "recurrent")
    assert ("memory_kwargs" in policy_kwargs) == (memory_kind(policy) != "recurrent")


def test_the_policy_variant_follows_the_class_not_the_name(monkeypatch: pytest.MonkeyPatch) -> None:
    box, dict_space = spaces.Box(0, 1, (3,)), spaces.Dict({"observation": spaces.Box(0, 1, (3,))})
    aliases = MemoryPPO.policy_aliases
    # Names that follow no Mlp/MultiInput pattern: the memory class and the extractor decide.
    mine = {
        "GruForVectors": aliases["MlpGruPolicy"],
        "GruForDicts": aliases["MultiInputGruPolicy"],
        "Lstm": aliases["MlpLstmPolicy"],
    }
    monkeypatch.setattr(MemoryPPO, "policy_aliases", mine)
    assert resolve_policy("GruForVectors", dict_space) == "GruForDicts" and resolve_policy("GruForDicts", box) == "GruForVectors"
    assert resolve_policy("GruForVectors", box) == "GruForVectors"
    assert resolve_policy("Lstm", dict_space) == "Lstm"  # no Dict variant of that memory here: MemoryPPO will say so


def test_a_cnn_policy_on_vector_or_small_images_says_what_to_use(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    never = ["--out", str(tmp_path / "never"), *QUIET]
    code, _, error = run(capsys, "train", "--env", "CartPole-v1", "--policy", "CnnGruPolicy", *never)
    assert code == 2 and "CnnGruPolicy embeds images" in error and "use MlpGruPolicy" in error
    # The suite's image-like observations are float pixels of a few cells, not NatureCNN's images.
    code, _, error = run(capsys, "train", "--env", "sb3_memory/MetaFetch-v0", "--policy", "CnnLstmPolicy", *never)
    assert code == 2 and "use MlpLstmPolicy" in error
    small = ["--env", f"pixel_envs:{pixel_envs.ENV_ID}", "--env-kwargs", "side:8"]
    code, _, error = run(capsys, "train", *small, "--policy", "CnnGTrXLPolicy", *never)
    assert code == 2 and "at least 36x36 pixels" in error and "use MlpGTrXLPolicy" in error
    assert not (tmp_path / "never").exists()


def test_envs_that_a_package_registers_on_import(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # As for a package not imported yet: its id is not registered.
    monkeypatch.delitem(gym.registry, pixel_envs.ENV_ID)
    monkeypatch.delitem(sys.modules, "pixel_envs")
    never = ["--out", str(tmp_path / "never"), *QUIET]
    code, _, error = run(capsys, "train", "--env", pixel_envs.ENV_ID, *never)
    assert code == 2 and f"unknown env id {pixel_envs.ENV_ID!r}" in error
    assert "--gym-packages PACKAGE" in error and "PACKAGE:EnvId" in error
    code, _, error = run(capsys, "train", "--gym-packages", "no_such_package", "--env", pixel_envs.ENV_ID, *never)
    assert code == 2 and "--gym-packages no_such_package: cannot import it" in error
    code, _, error = run(capsys, "train", "--env", f"no_such_package:{pixel_envs.ENV_ID}", *never)
    assert code == 2 and "No module named 'no_such_package'" in error and "--gym-packages" in error
    out = tmp_path / "pixels"
    argv = ["--gym-packages", "pixel_envs", "--env", pixel_envs.ENV_ID, "--policy", "MlpGruPolicy", "--timesteps", "64"]
    code, _, error = run(capsys, "train", *argv, "--n-envs", "2", "--out", str(out), *QUIET)
    assert code == 0, error
    # evaluate imports the run's --gym-packages itself (config.yml records them).
    monkeypatch.delitem(gym.registry, pixel_envs.ENV_ID)
    monkeypatch.delitem(sys.modules, "pixel_envs")
    code, printed, error = run(capsys, "evaluate", str(out / "model.zip"), "--episodes", "2")
    assert code == 0 and "over 2 episodes" in printed, error
    code, _, error = run(capsys, "evaluate", str(out / "model.zip"), "--test-split")
    assert code == 2 and "has no held-out test split" in error and "drop --test-split" in error
    result = subprocess.run([sys.executable, "-m", "sb3_memory", "train", "--help"], capture_output=True, text=True, check=False)
    assert "--gym-packages" in result.stdout and "PACKAGE:EnvId" in result.stdout and "--env-kwargs" in result.stdout


def test_success_is_the_is_success_of_the_last_step(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # PixelCue reports only info["is_success"] (SB3's key), and succeeds exactly when it pays 1.
    out = tmp_path / "pixels"
    argv = ["train", "--env", f"pixel_envs:{pixel_envs.ENV_ID}", "--policy", "MlpGruPolicy", "--timesteps", "64"]
    code, _, error = run(capsys, *argv, "--n-envs", "2", "--out", str(out), "--no-progress-bar", "--eval-episodes", "16")
    assert code == 0, error
    with (out / "learning_curve.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert rows and all(row["success"] == str(int(float(row["return"]))) for row in rows)
    score = json.loads((out / "scores.json").read_text())["MemoryPPO MlpGruPolicy"]
    assert score["episodes"] == 16 and score["success_rate"] == pytest.approx(score["mean_return"])


def test_env_kwargs_reach_the_env_and_the_run_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cue"
    argv = ["train", "--env", "sb3_memory/CueRecall-v0", "--env-kwargs", "n_cues:3", "delay:(2)", "--timesteps", "64"]
    code, _, error = run(capsys, *argv, "--n-envs", "2", "--out", str(out), *QUIET)
    assert code == 0, error
    # Merged over the file's env_kwargs; (2) is a Python literal.
    assert yaml.safe_load((out / "config.yml").read_text())["hparams"]["env_kwargs"] == {"n_cues": 3, "delay": 2}
    assert MemoryPPO.load(out / "model.zip").observation_space.shape == (4,)  # n_cues + 1
    parse = build_parser().parse_args
    values = ["a:[7, 9]", "b:True", "c:on", "d:3e-4", "e:(1, 2)", "f:{x: 1}", "g:maze", "h:"]
    parsed = dict(parse(["train", "--env", "X", "--env-kwargs", *values]).env_kwargs)
    assert parsed == {"a": [7, 9], "b": True, "c": True, "d": 3e-4, "e": [1, 2], "f": {"x": 1}, "g": "maze", "h": None}
    code, _, error = run(capsys, "train", "--env", "sb3_memory/CueRecall-v0", "--env-kwargs", "colour:red", *QUIET)
    assert code == 2 and "does not take the env options" in error and "colour" in error
    with pytest.raises(SystemExit):
        parse(["train", "--env", "X", "--env-kwargs", "delay"])
    assert "expected KEY:VALUE" in capsys.readouterr().err


def test_timesteps_take_integral_floats(capsys: pytest.CaptureFixture[str]) -> None:
    parse = build_parser().parse_args
    assert parse(["train", "--env", "X", "--timesteps", "1e3"]).timesteps == 1000
    assert parse(["train", "--env", "X", "--timesteps", "2000.0", "--checkpoint-freq", "5e2"]).checkpoint_freq == 500
    for bad in ("1.5", "0", "many"):
        with pytest.raises(SystemExit):
            parse(["train", "--env", "X", "--timesteps", bad])
        assert "--timesteps: must be a whole number >= 1" in capsys.readouterr().err


def test_device_is_checked_and_auto_by_default(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert build_parser().parse_args(["train", "--env", "X"]).device == "auto"  # as SB3
    never = ["--env", "CartPole-v1", "--out", str(tmp_path / "never"), *QUIET]
    code, _, error = run(capsys, "train", *never, "--device", "gpu")
    assert code == 2 and "--device 'gpu' unknown: use auto" in error
    if not th.cuda.is_available():
        code, _, error = run(capsys, "train", *never, "--device", "cuda")
        assert code == 2 and "no CUDA device is available here" in error and "--device cpu" in error
    code, _, error = run(capsys, "evaluate", str(tmp_path / "model.zip"), "--device", "tpu")
    assert code == 2 and "--device 'tpu' unknown" in error


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and f"sb3-memory {__version__}" in capsys.readouterr().out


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


def test_meta_trials_on_a_plain_gymnasium_env_hold_the_reset_seed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # No task family: each meta-episode's trials reset CartPole with one seed (SeedTasks), held-out seeds for --test-split.
    out = tmp_path / "cartpole_meta"
    argv = [
        "train",
        "--env",
        "CartPole-v1",
        "--meta-trials",
        "2",
        "--policy",
        "MlpGruPolicy",
        "--timesteps",
        "256",
        "--out",
        str(out),
    ]
    code, printed, _ = run(capsys, *argv, *QUIET)
    assert code == 0 and "Held-out tasks: sb3-memory evaluate" in printed
    assert yaml.safe_load((out / "config.yml").read_text())["hparams"]["policy"] == "MultiInputGruPolicy"
    code, printed, _ = run(capsys, "evaluate", str(out / "model.zip"), "--test-split", "--episodes", "4")
    assert code == 0 and "test split" in printed and "over 4 meta-episodes" in printed
    assert re.search(r"^\s+2\s+[-\d.]+\s+n/a$", printed, re.MULTILINE), "a row for the second trial"
