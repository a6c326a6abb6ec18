"""The benchmark scripts: tables regenerate byte for byte, and the throughput script still runs."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from benchmark_scripts import load_benchmark

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "ppo_throughput"

#: What every record of the throughput runner holds besides the metrics of its measurement.
RECORD_FIELDS = {
    "table",
    "env_id",
    "algo",
    "rep",
    "seed",
    "timesteps",
    "config",
    "versions",
    "machine",
    "source",
    "torch_threads",
    "started_at",
}


regenerate = load_benchmark("regenerate")
ppo_throughput = load_benchmark("ppo_throughput")


def test_regenerate_is_byte_identical_and_matches_the_committed_tables(tmp_path: Path) -> None:
    raw = FIXTURE / "raw"
    first, second = tmp_path / "first", tmp_path / "second"
    regenerate.regenerate(raw, first)
    regenerate.regenerate(raw, second)
    for name in ("ppo_throughput.md", "ppo_throughput.csv"):
        produced = (first / name).read_bytes()
        assert produced == (second / name).read_bytes(), f"{name} differs between two regenerations"
        assert produced == (FIXTURE / "expected" / name).read_bytes(), (
            f"{name} differs from tests/fixtures/ppo_throughput/expected/{name}; if the table format changed on "
            "purpose, regenerate the expected files with benchmarks/regenerate.py --raw tests/fixtures/ppo_throughput/raw"
        )


def test_ratios_are_paired_within_a_repetition(tmp_path: Path) -> None:
    # Paired, the ratios are 800/100 = 8 and 100/50 = 2, mean 5; the ratio of the mean fps would be 6.
    fps = [{"MemoryPPO-LSTM": 800.0, "RecurrentPPO-LSTM": 100.0}, {"MemoryPPO-LSTM": 100.0, "RecurrentPPO-LSTM": 50.0}]
    common = {"env_id": "CartPole-v1", "timesteps": 8, "torch_threads": 1, "config": {}, "versions": {}, "machine": {}}
    records = [{**common, "algo": algo, "rep": rep, "fps": value} for rep, row in enumerate(fps) for algo, value in row.items()]
    folder = tmp_path / "raw" / "ppo_throughput"
    folder.mkdir(parents=True)
    (folder / "run.jsonl").write_text("".join(json.dumps(record) + "\n" for record in records))
    regenerate.regenerate(tmp_path / "raw", tmp_path / "out")
    rows = (tmp_path / "out" / "ppo_throughput.csv").read_text().splitlines()
    assert "ratio,CartPole-v1,MemoryPPO-LSTM / RecurrentPPO-LSTM,2,5,2,8,>= 8,no" in rows


def test_throughput_is_measured_on_whole_rollouts_only() -> None:
    """learn() trains whole rollouts: a budget that is not a multiple would make fps divide by fewer steps than were taken."""
    setting = ppo_throughput.Setting(n_steps=32)  # rollouts of 32 x 8 = 256 steps
    with pytest.raises(ValueError, match="multiple of the rollout size n_steps \\* n_envs = 256, got 300"):
        ppo_throughput.measure("MemoryPPO-GRU", "sb3_memory/CueRecall-v0", 300, 0, setting)
    metrics = ppo_throughput.measure("MemoryPPO-GRU", "sb3_memory/CueRecall-v0", 256, 0, setting)
    assert set(metrics) == {"seconds", "fps"} and metrics["seconds"] > 0


def test_the_ceiling_runs_the_minibatches_memory_ppo_trains() -> None:
    """The ceiling is MemoryPPO's training passes without the rest: as many minibatches as MemoryPPO's optimizer steps."""
    setting, budget = ppo_throughput.Setting(n_steps=32, n_epochs=3), 512  # two rollouts
    model = ppo_throughput._make_model("MemoryPPO-GRU", "sb3_memory/CueRecall-v0", setting, seed=0)
    optimizer_steps = 0
    step = model.policy.optimizer.step

    def counted_step(*args: Any, **kwargs: Any) -> Any:
        nonlocal optimizer_steps
        optimizer_steps += 1
        return step(*args, **kwargs)

    model.policy.optimizer.step = counted_step  # type: ignore[method-assign]
    model.learn(budget)
    ceiling = ppo_throughput.measure("ceiling-GRU", "sb3_memory/CueRecall-v0", budget, 0, setting)
    assert ceiling["minibatches"] == optimizer_steps == 2 * 3 * 2  # rollouts x epochs x minibatches of 128 in 256


def test_predict_is_measured_against_the_rollout_step_in_one_process() -> None:
    setting = ppo_throughput.Setting(n_steps=32)
    metrics = ppo_throughput.measure("predict-GTrXL", "CartPole-v1", 256, 0, setting)
    assert metrics["steps"] == 256 // 8  # every env's step of the budget, once by each call
    assert metrics["seconds_predict"] > 0 and metrics["seconds_rollout_policy"] > 0
    assert metrics["ratio"] == pytest.approx(metrics["seconds_predict"] / metrics["seconds_rollout_policy"])


def test_table_compares_predict_with_the_rollout_step(tmp_path: Path) -> None:
    # predict at 1.0 and 1.2 times the rollout step of one GTrXL (mean 1.1: met) and 2.0 for the LSTM (not met).
    common = {"env_id": "CartPole-v1", "timesteps": 256, "torch_threads": 1, "versions": {}, "machine": {}, "steps": 32}
    config = {"n_envs": 8, "hidden_size": 256, "gtrxl": {"d_model": 8}}
    ratios = [("predict-GTrXL", 1.0), ("predict-GTrXL", 1.2), ("predict-LSTM", 2.0)]
    records = [
        {
            **common,
            "algo": algo,
            "rep": rep,
            "config": config,
            "ratio": ratio,
            "seconds_predict": ratio,
            "seconds_rollout_policy": 1.0,
        }
        for rep, (algo, ratio) in enumerate(ratios)
    ]
    folder = tmp_path / "raw" / "ppo_throughput"
    folder.mkdir(parents=True)
    (folder / "run.jsonl").write_text("".join(json.dumps(record) + "\n" for record in records))
    regenerate.regenerate(tmp_path / "raw", tmp_path / "out", ["ppo_throughput"])
    md = (tmp_path / "out" / "ppo_throughput.md").read_text()
    assert "| `CartPole-v1` | LSTM | 1 | 2000.000 | 1000.000 | 2.000 | [2.000, 2.000] | <= 1.1 | no |" in md
    assert "| `CartPole-v1` | GTrXL | 2 | 1100.000 | 1000.000 | 1.100 | [1.000, 1.200] | <= 1.1 | yes |" in md
    csv = (tmp_path / "out" / "ppo_throughput.csv").read_text().splitlines()
    assert "predict_ratio,CartPole-v1,GTrXL,2,1.1,1,1.2,<= 1.1,yes" in csv


def test_run_appends_one_json_line_per_measurement(tmp_path: Path) -> None:
    lines: list[str] = []
    path = ppo_throughput.run(
        reps=2,
        timesteps=256,
        out=tmp_path,
        envs=["CartPole-v1"],
        algos=["ceiling-LSTM"],
        setting=ppo_throughput.Setting(n_steps=32, n_epochs=1),
        log=lines.append,
    )
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert [(r["algo"], r["rep"], r["seed"]) for r in records] == [("ceiling-LSTM", 0, 0), ("ceiling-LSTM", 1, 1)]
    assert all(set(r) == RECORD_FIELDS | {"seconds", "fps", "minibatches"} for r in records)
    assert records[0]["config"]["n_steps"] == 32 and records[0]["config"]["seq_len"] == 32
    assert records[0]["torch_threads"] == 1
    assert path.suffix == ".jsonl" and len(lines) == 3  # a line per measurement, then the summary


def test_readme_gets_the_regenerated_ratios(tmp_path: Path) -> None:
    out = tmp_path / "results"
    regenerate.regenerate(FIXTURE / "raw", out)
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- table:ppo_throughput -->\nstale\n<!-- /table:ppo_throughput -->\nend\n")
    assert regenerate.update_readme(readme, out)
    text = readme.read_text()
    assert "stale" not in text and "MemoryPPO-LSTM / RecurrentPPO-LSTM" in text and text.endswith("end\n")
    assert not regenerate.update_readme(readme, out)  # a second pass changes nothing


def test_tables_built_elsewhere_leave_the_readme_alone(tmp_path: Path) -> None:
    readme = regenerate.README.read_text()
    regenerate.main(["--raw", str(FIXTURE / "raw"), "--out", str(tmp_path), "--tables", "ppo_throughput"])
    assert (tmp_path / "ppo_throughput.md").is_file()
    assert regenerate.README.read_text() == readme  # the fixture's excerpt did not replace the real one


def test_every_plot_of_an_excerpt_is_linked_from_the_tables_folder(tmp_path: Path) -> None:
    """Not only ``NAME.png``: the cemrl excerpt's other plots broke when only that one was relinked."""
    out = tmp_path / "results"
    out.mkdir()
    (out / "ppo_throughput.md").write_text("# t\n\n<!-- readme excerpt -->\n![a](ppo_throughput.png) ![b](other_plot-2.png)\n")
    readme = tmp_path / "README.md"
    readme.write_text("<!-- table:ppo_throughput -->\n<!-- /table:ppo_throughput -->\n")
    regenerate.update_readme(readme, out)
    text = readme.read_text()
    assert "![a](results/ppo_throughput.png)" in text and "![b](results/other_plot-2.png)" in text


def test_readme_excerpt_stops_at_its_end_marker(tmp_path: Path) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "ppo_throughput.md").write_text("# t\n\n<!-- readme excerpt -->\nratios\n<!-- /readme excerpt -->\nprofile\n")
    readme = tmp_path / "README.md"
    readme.write_text("<!-- table:ppo_throughput -->\n<!-- /table:ppo_throughput -->\n")
    regenerate.update_readme(readme, out)
    text = readme.read_text()
    assert "ratios" in text and "profile" not in text


result_tables = importlib.import_module("result_tables")
gtrxl_sample_efficiency = importlib.import_module("result_tables.gtrxl_sample_efficiency")
GTRXL_FIXTURE = Path(__file__).resolve().parent / "fixtures" / "gtrxl_sample_efficiency"


def test_bootstrap_intervals_are_deterministic_and_leave_the_global_random_state_alone() -> None:
    values = [1.0, 2.0, 3.0, 10.0]
    np.random.seed(123)
    expected_draw = np.random.random()
    np.random.seed(123)
    result_tables._stratified_bootstrap_of.cache_clear()
    first = result_tables.bootstrap_mean(values)
    assert np.random.random() == expected_draw  # the caller's global state is restored
    result_tables.bootstrap_mean([5.0, 7.0, 8.0])  # another interval in between changes nothing
    result_tables._stratified_bootstrap_of.cache_clear()
    assert result_tables.bootstrap_mean(values) == first
    # Pinned: rliable's resampling draws from NumPy's legacy RandomState, whose stream is frozen.
    assert first == pytest.approx((4.0, 1.5, 8.0))
    mean, low, high = result_tables.bootstrap_mean(np.linspace(0.0, 1.0, 9))
    assert mean == pytest.approx(0.5) and low < mean < high


def test_load_records_leaves_out_a_half_written_last_line_and_names_a_damaged_one(tmp_path: Path) -> None:
    (tmp_path / "a.jsonl").write_text('{"x": 1}\n\n{"x": 2}\n{"x": 3, "y', encoding="utf-8")  # a run in flight
    (tmp_path / "b.jsonl").write_text('{"x": 4}\n', encoding="utf-8")
    assert result_tables.load_records(tmp_path) == [("a", {"x": 1}), ("a", {"x": 2}), ("b", {"x": 4})]
    (tmp_path / "c.jsonl").write_text('{"x": 5}\n{"x": \n{"x": 6}\n', encoding="utf-8")
    with pytest.raises(ValueError, match=r"c\.jsonl: line 2 is not valid JSON"):
        result_tables.load_records(tmp_path)


def test_bootstrap_of_one_value_constant_values_and_the_iqm() -> None:
    assert result_tables.bootstrap_mean([3.5]) == (3.5, 3.5, 3.5)
    assert result_tables.bootstrap_iqm([3.5]) == (3.5, 3.5, 3.5)
    assert result_tables.bootstrap_mean([2.0, 2.0, 2.0]) == pytest.approx((2.0, 2.0, 2.0))
    assert result_tables.bootstrap_iqm([2.0, 2.0, 2.0, 2.0]) == pytest.approx((2.0, 2.0, 2.0))
    assert result_tables.bootstrap_mean([1.0, 3.0]) == pytest.approx((2.0, 1.0, 3.0))
    # The IQM drops the lowest and highest quarter: the outlier 100 does not move it.
    iqm, low, high = result_tables.bootstrap_iqm([1, 2, 3, 4, 5, 6, 7, 100])
    assert iqm == pytest.approx(4.5) and low <= iqm <= high
    with pytest.raises(ValueError, match="non-empty"):
        result_tables.bootstrap_mean([])


def test_gtrxl_sample_efficiency_regenerates_byte_identically_and_matches_the_committed_tables(tmp_path: Path) -> None:
    first, second = tmp_path / "first", tmp_path / "second"
    for out in (first, second):
        regenerate.regenerate(GTRXL_FIXTURE / "raw", out, ["gtrxl_sample_efficiency"])
    for name in ("gtrxl_sample_efficiency.md", "gtrxl_sample_efficiency.csv", "gtrxl_sample_efficiency.png"):
        produced = (first / name).read_bytes()
        assert produced == (second / name).read_bytes(), f"{name} differs between two regenerations"
        # A PNG's bytes depend on the matplotlib version: only the text files are committed.
        if not name.endswith(".png"):
            assert produced == (GTRXL_FIXTURE / "expected" / name).read_bytes(), (
                f"{name} differs from tests/fixtures/gtrxl_sample_efficiency/expected/{name}; if the table format changed "
                "on purpose, regenerate it with benchmarks/regenerate.py --raw tests/fixtures/gtrxl_sample_efficiency/raw "
                "--tables gtrxl_sample_efficiency --readme ''"
            )


def test_steps_to_threshold() -> None:
    steps = [2000, 4000, 6000, 8000]
    assert gtrxl_sample_efficiency.steps_to_threshold(steps, [None, 0.5, 0.95, 1.0]) == 6000  # at the threshold counts
    assert gtrxl_sample_efficiency.steps_to_threshold(steps, [None, 0.949, 0.9, 0.94]) is None  # never
    assert gtrxl_sample_efficiency.steps_to_threshold(steps, [None, 0.6, 0.7, 0.8], threshold=0.7) == 6000
    with pytest.raises(ValueError):
        gtrxl_sample_efficiency.steps_to_threshold(steps, [0.1])  # a curve's steps and rates pair up


def _imaze_verdict(
    tmp_path: Path, gtrxl_success: dict[int, list[float | None]] | None = None, env_kwargs: dict[str, Any] | None = None
) -> str:
    """The I-Maze target line of the table built from the fixture, with the GTrXL (GRU) I-Maze curves replaced
    (and ``env_kwargs`` in every config: the records of the decided grid)."""
    lines = (GTRXL_FIXTURE / "raw" / "gtrxl_sample_efficiency" / "fixture.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    for record in records:
        if env_kwargs is not None:
            record["config"]["env_kwargs"] = env_kwargs
        cell = record["cell"]
        if gtrxl_success and cell["env_id"] == "sb3_memory/IMaze-v0" and cell["policy"] == "GTrXL (GRU)":
            record["metrics"]["success"] = gtrxl_success[cell["seed"]]
    folder = tmp_path / "raw" / "gtrxl_sample_efficiency"
    folder.mkdir(parents=True)
    (folder / "run.jsonl").write_text("".join(json.dumps(record) + "\n" for record in records))
    regenerate.regenerate(tmp_path / "raw", tmp_path / "out", ["gtrxl_sample_efficiency"])
    md = (tmp_path / "out" / "gtrxl_sample_efficiency.md").read_text()
    (target,) = [line for line in md.splitlines() if line.startswith("Target:")]  # I-Maze only, not CueRecall
    return target


def test_gtrxl_target_says_whether_the_intervals_refute_it(tmp_path: Path) -> None:
    # GTrXL (GRU) reaches 95% only in the last window (20,000 steps) of both seeds: its interval lies above
    # half the LSTM's (16,000 and 18,000 steps).
    late = {seed: [None] * 9 + [0.96] for seed in (0, 1)}
    _imaze_verdict(tmp_path, late)
    md = (tmp_path / "out" / "gtrxl_sample_efficiency.md").read_text()
    (intervals,) = [line for line in md.splitlines() if line.startswith("Intervals:")]
    assert intervals.endswith(
        "[20,000, 20,000] (a seed that never reached it counts its budget) against 0.5 x the "
        "LSTM's [8,000, 9,000]: above, the target refuted with separated intervals."
    )


def test_gtrxl_target_is_met_in_under_half_the_lstm_steps(tmp_path: Path) -> None:
    # The fixture: GTrXL (GRU) reaches 95% at 6,000 and 8,000 steps, the LSTM at 16,000 and 18,000.
    assert _imaze_verdict(tmp_path).endswith("ratio 0.41, **met**.")


def test_the_decided_grid_is_judged_only_with_ten_seeds(tmp_path: Path) -> None:
    # The fixture's 2 seeds per memory give a verdict in a first-round section, none in the decided grid's.
    verdict = _imaze_verdict(tmp_path, env_kwargs={"timeout_terminates": True})
    assert verdict == "Target: not judged yet (2 seed(s) of some memory; the verdict needs 10)."


@pytest.mark.parametrize(
    ("gtrxl_success", "verdict"),
    [
        # 95% at 10,000 and 12,000 steps: 11,000 / 17,000 = 0.65 of the LSTM's steps.
        (
            {seed: [None] + [0.5] * (3 + seed) + [0.96] * (6 - seed) for seed in (0, 1)},
            "ratio 0.65, **NOT MET**.",
        ),
        # Seed 1 never reaches 95%: its budget counts, and the target is not met whatever the ratio.
        (
            {0: [None, 0.34375, 0.953125] + [1.0] * 7, 1: [None] + [0.9] * 9},
            "ratio 0.76, **NOT MET (GTrXL (GRU) did not reach 95% in every seed)**.",
        ),
    ],
)
def test_gtrxl_target_is_not_met_otherwise(tmp_path: Path, gtrxl_success: dict[int, list[float | None]], verdict: str) -> None:
    assert _imaze_verdict(tmp_path, gtrxl_success).endswith(verdict)


@pytest.mark.parametrize("script", ["gtrxl_sample_efficiency", "neural_map_goal_search", "neural_map_doom", "rl2_metaworld"])
def test_learning_scripts_have_a_full_budget(script: str, capsys: pytest.CaptureFixture[str]) -> None:
    """``sb3-memory bench TABLE --full`` passes ``--full`` on: every learning script takes it, and not with ``--quick``."""
    if script == "rl2_metaworld":
        pytest.importorskip("metaworld", reason="rl2_metaworld needs the metaworld extra")
    module = load_benchmark(script)
    with pytest.raises(SystemExit) as help_exit:
        module.main(["--help"])
    assert help_exit.value.code == 0 and "--full" in capsys.readouterr().out
    with pytest.raises(SystemExit) as both_exit:
        module.main(["--quick", "--full"])
    assert both_exit.value.code == 2 and "not allowed with argument" in capsys.readouterr().err


def test_readme_table_excerpts_hold_no_top_level_heading() -> None:
    # A "## " line inside an excerpt ends the README's own section on GitHub (the stray
    # "## 400000 env steps ..." and "## predict against a rollout step" headings did).
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    excerpts = re.findall(r"<!-- table:(\S+) -->\n(.*?)<!-- /table:\1 -->", readme, re.S)
    assert excerpts
    for table, body in excerpts:
        assert not re.search(r"^#{1,2} ", body, re.M), f"the {table} excerpt has a top-level heading"


def test_gtrxl_table_adds_rliable_aggregates_from_four_seeds(tmp_path: Path) -> None:
    """With 4 seeds per memory the I-Maze section shows the IQM and P(run above an LSTM run) per memory."""
    lines = (GTRXL_FIXTURE / "raw" / "gtrxl_sample_efficiency" / "fixture.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines if '"sb3_memory/IMaze-v0"' in line]
    final = {"LSTM": [0.0, 0.0, 1.0, 1.0], "GTrXL (GRU)": [1.0, 1.0, 1.0, 0.0]}  # seeds 0-3
    more = []
    for record in records:
        policy = record["cell"]["policy"]
        if policy not in final:
            continue
        for seed in range(4):
            copy = json.loads(json.dumps(record))
            copy["cell"]["seed"] = seed
            copy["metrics"]["success"] = [final[policy][seed]] * len(copy["metrics"]["success"])
            more.append(copy)
    folder = tmp_path / "raw" / "gtrxl_sample_efficiency"
    folder.mkdir(parents=True)
    # One record per (memory, seed): the fixture holds each seed once per memory, so keep the first copy.
    unique = {(r["cell"]["policy"], r["cell"]["seed"]): r for r in reversed(more)}
    (folder / "run.jsonl").write_text("".join(json.dumps(r) + "\n" for r in unique.values()))
    regenerate.regenerate(tmp_path / "raw", tmp_path / "out", ["gtrxl_sample_efficiency"])
    md = (tmp_path / "out" / "gtrxl_sample_efficiency.md").read_text()
    assert "| LSTM | 4 | 0.500 [" in md  # IQM of 0, 0, 1, 1: the middle two
    # GTrXL runs (1, 1, 1, 0) against LSTM runs (0, 0, 1, 1): wins 8, ties 4 of 16 -> (8 + 2) / 16 = 0.625.
    assert "| GTrXL (GRU) | 4 | 1.000 [" in md and "| 0.62 [" in md


def test_the_decided_imaze_grid_ends_at_the_horizon_and_keeps_apart_from_the_truncated_records(tmp_path: Path) -> None:
    """``--setting`` runs the thesis's I-Maze ending (``terminated`` at the horizon); the option is in the config,
    so a record of the truncating I-Maze under the same setting does not count as done."""
    module = load_benchmark("gtrxl_sample_efficiency")
    harness = load_benchmark("harness")
    config = dataclasses.asdict(module.Config(window=512))
    args = argparse.Namespace(setting="VecNormalize obs", seeds=[0], policies=["GRU"])
    cells = module.decided_grid(args, config)
    assert config["env_kwargs"] == {"timeout_terminates": True} and config["norm_obs"] is True
    cell = dataclasses.replace(cells[0], budget=2_048)
    config.update(n_envs=2, n_steps=64, batch_size=64, seq_len=16, n_epochs=1)
    metrics = module.train_cell(cell, config)
    assert metrics["env_kwargs"] == {"timeout_terminates": True}
    folder = tmp_path / module.TABLE
    harness.run_grid([cell], module.train_cell, table=module.TABLE, kind="learning", config=config, out=folder, workers=1)
    truncated = {k: v for k, v in config.items() if k != "env_kwargs"}
    assert harness.done_cells(folder, "learning", config) == {cell}
    assert harness.done_cells(folder, "learning", truncated) == set()


def test_distill_ablation_verdicts_follow_the_thesis_direction_of_each_ablation() -> None:
    distill_tables = importlib.import_module("result_tables.distill")
    values = {
        "ALD": {"steps_auc": (0.30, 0.25, 0.35)},
        "ALD (DpRL 4)": {"steps_auc": (0.50, 0.40, 0.60)},  # faster per step, as the thesis: held, separated
        "ALD (no value distill.)": {"steps_auc": (0.32, 0.20, 0.40)},  # above ALD: the thesis says below
    }
    dprl, no_value = distill_tables.ablation_verdicts(values)
    assert "Fig. 7.3" in dprl and "**held** (intervals separated)" in dprl
    assert "Fig. 7.7" in no_value and "**not held** (intervals overlap" in no_value
    values["ALD (DpRL 4)"]["steps_auc"] = (0.20, 0.15, 0.24)
    assert "**not held** (intervals separated)" in distill_tables.ablation_verdicts(values)[0]
    assert distill_tables.ablation_verdicts({"ALD (DpRL 4)": values["ALD (DpRL 4)"]}) == []  # no ALD: nothing to judge


def test_distill_runs_imaze_with_the_thesis_ending_and_keeps_other_envs_as_they_are() -> None:
    distill = load_benchmark("distill")
    settings = distill.Config()
    assert distill.env_kwargs("sb3_memory/IMaze-v0", settings) == {"timeout_terminates": True}
    assert distill.env_kwargs("sb3_memory/IMaze15-v0", settings) == {"timeout_terminates": True}
    assert distill.env_kwargs("sb3_memory/MetaFetch-v0", settings) == {}
    truncating = dataclasses.replace(settings, imaze_timeout_terminates=False)
    assert distill.env_kwargs("sb3_memory/IMaze-v0", truncating) == {}
    harness = load_benchmark("harness")
    tiny = dataclasses.asdict(
        dataclasses.replace(settings, n_envs=2, n_steps=32, batch_size=64, seq_len=16, n_epochs=1, window=64)
    )
    metrics = distill.train_cell(harness.Cell("sb3_memory/IMaze-v0", "LSTM", 0, 128), tiny)
    assert metrics["env_kwargs"] == {"timeout_terminates": True}
