"""The localization table: AML (fast) and (slow) picked by the thesis's runtime rules, verdicts, byte-identical."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmark_scripts import load_benchmark  # tests/ holds the loader of the scripts

load_benchmark("regenerate")  # puts benchmarks/ on sys.path for result_tables
from result_tables.localization import build_localization  # noqa: E402

CONFIG = dict(
    sizes=[7], n_envs=4, markov_episodes=4, markov_seeds=[0], aml_episodes=4, aml_seeds=[0], aml_probe=2,
    aml_cap_seconds=100.0, anl_seeds=[0], anl_steps=[1000], anl_episodes=4, n_train_envs=2, n_steps=8,
    batch_size=16, n_epochs=1, learning_rate=1e-3, ent_coef=0.01, gamma=0.99, conv_channels=4, hidden_size=8,
    normalize_belief=True, device="cpu",
)  # fmt: skip
STAMP = dict(versions={"torch": "x"}, machine={"processor": "cpu", "cpu_count": 2}, source={}, workers=1, time="t")


def scores(correct: list[int], seconds_per_1000: float, **extra: Any) -> dict[str, Any]:
    return {"correct": correct, "seconds_per_1000": seconds_per_1000, "accuracy": sum(correct) / len(correct), **extra}


def record(kind: str, env_id: str, policy: str, metrics: dict[str, Any]) -> dict[str, Any]:
    cell = dict(env_id=env_id, policy=policy, seed=0, budget=4)
    return dict(table="localization", kind=kind, cell=cell, config=CONFIG, metrics=metrics, **STAMP)


def write_raw(folder: Path, anl_correct: list[int]) -> Path:
    raw = folder / "raw"
    (raw / "localization").mkdir(parents=True)
    anl = {"train_seconds": 50.0, "by_length": {"15": scores(anl_correct, 10.0), "30": scores(anl_correct, 20.0)}}
    records = [record("anl", "maze7", "ANL", anl)]
    for length, factor in (("15", 1), ("30", 2)):
        label = f"maze7-L{length}"
        records += [
            record("markov", label, "Markov", scores([0, 1, 0, 0], 5.0 * factor)),
            record("aml", label, "AML n_l=1 n_g=1 n_m=5", scores([1, 1, 0, 0], 15.0 * factor)),  # within 2x ANL
            record("aml", label, "AML n_l=5 n_g=5 n_m=5", scores([1, 1, 1, 0], 45.0 * factor)),  # slow only
            record("aml", label, "AML n_l=5 n_g=1 n_m=5", scores([1, 1, 1, 1], 80.0 * factor)),  # above the train time
            record("aml", label, "AML n_l=10 n_g=10 n_m=5", scores([1, 1], 500.0, over_cap=True)),
        ]
    (raw / "localization" / "run.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return raw


def test_fast_and_slow_follow_the_runtime_rules_and_verdicts_follow_the_numbers(tmp_path: Path) -> None:
    raw = write_raw(tmp_path, anl_correct=[1, 1, 1, 0])
    md, csv = build_localization(raw, tmp_path)
    text = md.read_text()
    assert "| 7x7 | 15 | AML (fast) | n_l=1 n_g=1 n_m=5 | 1 x 4 | 0.500" in text
    assert "| 7x7 | 15 | AML (slow) | n_l=5 n_g=5 n_m=5 | 1 x 4 | 0.750" in text
    # At 30 steps the n_l=5 n_g=5 run takes 90 s per 1000 episodes, above the 50 s of training.
    assert "| 7x7 | 30 | AML (slow) | n_l=1 n_g=1 n_m=5 | 1 x 4 | 0.500" in text
    assert "over cap (500 s)" in text
    assert "ANL accuracy above Markov in every column: 2 of 2, **met**" in text
    assert "ANL accuracy above AML (fast) in every column: 2 of 2, **met**" in text
    assert "below AML (fast)'s: 2 of 2, **met**" in text
    again = tmp_path / "again"
    again.mkdir()
    assert [p.read_bytes() for p in build_localization(raw, again)] == [md.read_bytes(), csv.read_bytes()]


def test_a_weak_localizer_is_reported_as_not_met(tmp_path: Path) -> None:
    text = build_localization(write_raw(tmp_path, anl_correct=[0, 0, 0, 1]), tmp_path)[0].read_text()
    assert "ANL accuracy above AML (fast) in every column: 0 of 2, **NOT MET**" in text


VIEWS_CONFIG = dict(size=15, landmarks=[10, 0], seeds=[0], train_steps=150, episodes=4, n_envs=4)


def views_record(landmarks: int, policy: str, seen: list[int], unseen: list[int], seconds: float) -> dict[str, Any]:
    cell = dict(env_id=f"maze15-landmarks{landmarks}", policy=policy, seed=0, budget=150)
    metrics: dict[str, Any] = {
        "train_seconds": 20.0,
        "by_colours": {"seen": scores(seen, seconds), "unseen": scores(unseen, seconds)},
    }
    if policy.startswith("ANL"):
        metrics["anl_train_seconds"] = 500.0
    return dict(table="localization", kind="views", cell=cell, config=VIEWS_CONFIG, metrics=metrics, **STAMP)


def test_views_rows_and_verdicts_compare_anl_with_every_baseline(tmp_path: Path) -> None:
    raw = write_raw(tmp_path, anl_correct=[1, 1, 1, 0])
    aml = "AML (views, CNN) n_l=5 n_g=1 n_m=10"
    records = []
    for landmarks in (10, 0):
        records += [
            views_record(landmarks, "Markov (views, CNN)", [1, 0, 0, 0], [1, 0, 0, 0], 50.0),
            views_record(landmarks, "Markov (views, pixels)", [0, 0, 0, 0], [0, 0, 0, 0], 200.0),
            views_record(landmarks, aml, [1, 1, 1, 1] if landmarks else [1, 1, 0, 0], [1, 1, 0, 0], 80.0),
            views_record(landmarks, "ANL (views, CNN)", [1, 1, 1, 0], [1, 1, 1, 0], 40.0),
        ]
    (raw / "localization" / "views.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    text = build_localization(raw, tmp_path)[0].read_text()
    assert "| 10 | AML | CNN | n_l=5 n_g=1 n_m=10 | 1 | 1.000 [1.000, 1.000] | 0.500 [0.000, 1.000] | 80 |" in text
    assert "| 0 | ANL | CNN |  | 1 | 0.750" in text
    assert "ANL training time (2D, mean over seeds): 500 s." in text
    # ANL beats Markov (CNN) in all 4 cells, AML in 3 of 4 (not at 10 landmarks, seen colours).
    assert "ANL (views) more accurate than Markov (thesis Table 3.10: in every setting): 4 of 4 cells, **met**" in text
    assert "more accurate than AML n_l=5 n_g=1 n_m=10 (thesis Table 3.10: in every setting): 3 of 4 cells, **NOT MET**" in text
    assert "faster in 4 of 4" in text
