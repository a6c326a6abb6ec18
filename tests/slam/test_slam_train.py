"""The staged trainer: a tiny run of both variants, resuming where it stopped, the .npz schema, clear errors."""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from sb3_memory.slam.data import StreamSpec, TrajectorySet, TrajectoryStream, make_batch, make_test_sets, world_config
from sb3_memory.slam.train import Run, TrainConfig, train

TINY: dict[str, Any] = dict(
    steps=32, cells=3, n_test=2, local_batches=2, local_trajectories=2, local_minibatch=32, global_batches=2
)
TINY |= dict(global_trajectories=2, hidden=16, feature_dim=16, conv_layers=2, deepvo_batches=1, deepvo_chunk=16, workers=0)


@pytest.mark.parametrize("variant", ["2d", "first_person"])
def test_a_tiny_staged_run_scores_every_model_on_every_split(tmp_path: Path, variant: str) -> None:
    result = train(TrainConfig(out=str(tmp_path), variant=variant, deepvo=variant == "first_person", **TINY), progress_bar=False)
    splits = {"2d": {"test"}, "first_person": {"seen", "unseen"}}[variant]
    assert set(result["test"]) == splits
    models = {"local", "global_M1", "global_M5"} | ({"deepvo"} if variant == "first_person" else set())
    for scores in result["test"].values():
        assert set(scores) == models | {"truth"}
        for model in models:
            assert np.isfinite(scores[model]["rmse"]) and len(scores[model]["by_step"]["translation"]) == 32 // 4
    assert json.loads((tmp_path / "metrics.json").read_text())["test"].keys() == splits


def test_a_stopped_stage_resumes_on_the_data_an_unstopped_one_saw(tmp_path: Path) -> None:
    whole = Run(TrainConfig(out=str(tmp_path / "whole"), **TINY), progress_bar=False)
    whole.train_local()
    part = Run(TrainConfig(out=str(tmp_path / "part"), **{**TINY, "local_batches": 1}), progress_bar=False)
    part.train_local()
    resumed = Run(TrainConfig(out=str(tmp_path / "part"), **TINY), progress_bar=False)
    resumed.train_local()
    for a, b in zip(whole.local.state_dict().values(), resumed.local.state_dict().values(), strict=True):
        assert torch.allclose(a, b, atol=1e-6)
    with pytest.raises(ValueError, match="other settings \\(cells\\)"):
        Run(TrainConfig(out=str(tmp_path / "part"), **{**TINY, "cells": 4}), progress_bar=False)


def test_test_sets_round_trip_the_npz_schema_and_keep_their_layouts_out_of_training(tmp_path: Path) -> None:
    world = world_config("first_person", steps=8, cells=3)
    sets = make_test_sets("first_person", world, 3, seen_mazes=4)
    sets["unseen"].save(tmp_path / "unseen.npz")
    loaded = TrajectorySet.load(tmp_path / "unseen.npz")
    assert loaded.world == world and loaded.observations.shape == (3, 8, 16, 48, 3)
    assert np.array_equal(loaded.poses, sets["unseen"].poses) and loaded.layout_keys.dtype == np.dtype("S16")
    # Seen trajectories use pool mazes, unseen ones never do, and neither do 2d training batches use 2d test layouts.
    spec = StreamSpec("first_person", world, 4, seed=0, seen_mazes=4)
    pool = set(make_batch(spec, 0)["layout_keys"].tolist())
    assert set(sets["seen"].layout_keys.tolist()) <= pool and not set(sets["unseen"].layout_keys.tolist()) & pool
    # The stream gives batch b whoever makes it: a worker process, or this one.
    with TrajectoryStream(spec, start=1, workers=1) as stream:
        assert np.array_equal(next(stream)["poses"], make_batch(spec, 1)["poses"])


def test_bad_settings_raise_value_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="multiple of 2\\*\\*halvings"):
        TrainConfig(out=str(tmp_path), steps=30)
    with pytest.raises(ValueError, match="variant"):
        TrainConfig(out=str(tmp_path), variant="doom")


def test_a_dead_data_worker_or_a_slow_batch_raises_instead_of_hanging() -> None:
    """A lost batch used to leave the trainer waiting forever (a ``multiprocessing.Pool`` never gives it back)."""
    spec = StreamSpec("2d", world_config("2d", steps=8, cells=3), 2, seed=0)
    with TrajectoryStream(spec, workers=1) as stream:
        next(stream)
        for worker in multiprocessing.active_children():
            worker.kill()
        with pytest.raises(RuntimeError, match=r"data worker 0 .* died"):
            for _ in range(4):  # the batches it made before it died (prefetch 2) come first
                next(stream)
    slow = StreamSpec("2d", world_config("2d", steps=4096, cells=9), 64, seed=0)
    with TrajectoryStream(slow, workers=1, timeout=0.5) as stream, pytest.raises(RuntimeError, match=r"took over 0\.5 s"):
        next(stream)
    assert not multiprocessing.active_children()  # closing killed the busy worker instead of waiting for its batch
