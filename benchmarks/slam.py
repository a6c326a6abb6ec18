"""The Neural Graph Optimizer against local-only estimation and DeepVO (thesis Tables 4.1-4.2), at a CPU budget.

Table ``slam`` (raw results in ``results/raw/slam/``). Each cell of the grid variant x seed runs the
staged trainer of :mod:`sb3_memory.slam.train` in a work folder (resumable: a killed cell continues
from its checkpoints, and the harness skips recorded cells):

- ``2d`` (Table 4.1): the 2D world (Prim's mazes, 241 rays over 300°, tours of the four corners);
  the Local Pose Estimation model, then Neural Graph Optimizers with 1 and 5 Attend-Opt iterations on
  top of it (local fixed); test-set global RMSE of each.
- ``first_person`` (Table 4.2): the first-person ray-cast stand-in for Doom, with seen and unseen
  maze splits; the same three models plus the DeepVO-style baseline; % translation / rotation drift.

Before training, each cell measures the data generation rate (trajectory steps per second on one
core, in-process); the trainer records each stage's seconds per batch, and how long it waited for
its data worker.

Run (from the repository root)::

    python benchmarks/slam.py            # 3 seeds per variant, T = 512 (2d) / 256 (first person): about an hour
    python benchmarks/slam.py --quick    # tiny: a minute
    python benchmarks/slam.py --full     # T = 2048 / 1024 (the thesis's ~2000 / ~1000), 2000 batches a stage: days
    python benchmarks/regenerate.py --tables slam
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, run_grid

TABLE = "slam"
VARIANTS = ("2d", "first_person")
WORK = Path(tempfile.gettempdir()) / "sb3_memory_slam"


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them); ``fp_`` ones are the first-person variant's."""

    steps: int = 512
    fp_steps: int = 256
    cells: int = 5
    n_test: int = 32
    fp_n_test: int = 24
    seen_mazes: int = 64
    local_batches: int = 100
    local_trajectories: int = 4
    global_batches: int = 100
    global_trajectories: int = 8
    deepvo_batches: int = 50
    iterations: tuple[int, ...] = (1, 5)
    halvings: int = 2
    data_workers: int = 1
    data_seed: int = 0


QUICK: dict[str, Any] = {
    "seeds": [0],
    "config": dict(steps=64, fp_steps=64, n_test=4, fp_n_test=4, local_batches=2, global_batches=2, deepvo_batches=2),
}
DEFAULT: dict[str, Any] = {"seeds": [0, 1, 2], "config": {}}
#: The thesis's scale where it states one: ~2000 steps (2D) and ~1000 (Doom), ~250 / 125 meta-poses, 39 test
#: trajectories per split, thousands of updates; days on 2 cores.
FULL: dict[str, Any] = {
    "seeds": [0, 1, 2],
    "config": dict(
        steps=2048,
        fp_steps=1024,
        halvings=3,
        n_test=64,
        fp_n_test=39,
        local_batches=2000,
        global_batches=2000,
        deepvo_batches=2000,
    ),
}


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Train and score one variant x seed (module level: the harness may run it in a worker)."""
    from sb3_memory.slam.data import StreamSpec, generation_rate, world_config
    from sb3_memory.slam.train import TrainConfig, train

    settings = Config(**{**{k: v for k, v in config.items() if k != "work"}, "iterations": tuple(config["iterations"])})
    first_person = cell.env_id == "first_person"
    steps = settings.fp_steps if first_person else settings.steps
    settings_key = json.dumps({k: v for k, v in config.items() if k != "work"}, sort_keys=True)
    digest = hashlib.blake2b(settings_key.encode(), digest_size=6).hexdigest()  # a new config gets new checkpoints
    work = Path(config.get("work", WORK)) / f"{cell.env_id}_seed{cell.seed}_{digest}"
    world = world_config(cell.env_id, steps=steps, cells=settings.cells)
    rate = generation_rate(StreamSpec(cell.env_id, world, settings.global_trajectories, seed=10**6 + cell.seed), batches=1)
    started = time.perf_counter()
    result = train(
        TrainConfig(
            out=str(work),
            variant=cell.env_id,
            steps=steps,
            cells=settings.cells,
            n_test=settings.fp_n_test if first_person else settings.n_test,
            data_seed=settings.data_seed,
            seen_mazes=settings.seen_mazes,
            local_batches=settings.local_batches,
            local_trajectories=settings.local_trajectories,
            global_batches=settings.global_batches,
            global_trajectories=settings.global_trajectories,
            iterations=list(settings.iterations),
            halvings=settings.halvings,
            deepvo=first_person,
            deepvo_batches=settings.deepvo_batches,
            workers=settings.data_workers,
            seed=cell.seed,
        ),
        progress_bar=False,
    )
    batches = {"local": settings.local_batches, "deepvo": settings.deepvo_batches}
    seconds_per_batch = {
        stage: seconds / batches.get(stage, settings.global_batches) for stage, seconds in result["stage_seconds"].items()
    }
    return {
        "steps": steps,
        "generation_steps_per_second": rate,
        "stage_seconds_per_batch": seconds_per_batch,
        "train_seconds": time.perf_counter() - started,
        "test": result["test"],
    }


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="tiny budgets, one seed (a minute)")
    budget.add_argument("--full", action="store_true", help="the thesis's sequence lengths and thousands of updates (days)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 0 1 2)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    for name in ("steps", "fp_steps", "n_test", "fp_n_test", "local_batches", "global_batches", "deepvo_batches", "data_workers"):
        parser.add_argument("--" + name.replace("_", "-"), type=int, default=None, help=f"{name} (default: the budget's)")
    parser.add_argument("--work", type=Path, default=WORK, help="checkpoint folder of the cells in flight (resume from it)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    chosen = QUICK if args.quick else FULL if args.full else DEFAULT
    changes = {**chosen["config"], **{k: v for k, v in vars(args).items() if k in Config.__annotations__ and v is not None}}
    config = dataclasses.asdict(Config(**changes))
    config["iterations"] = list(config["iterations"])
    cells = [
        Cell(variant, "NGO", seed, config["global_batches"])
        for seed in args.seeds or chosen["seeds"]
        for variant in args.variants
    ]
    # The work folder is where checkpoints live, not a setting of the results: it stays out of the config.
    run_grid(cells, _Train(str(args.work)), table=TABLE, kind="slam", config=config, out=args.out, workers=1)


@dataclasses.dataclass(frozen=True)
class _Train:
    """:func:`train_cell` with the work folder bound (picklable, for the harness)."""

    work: str

    def __call__(self, cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
        return train_cell(cell, {**config, "work": self.work})


if __name__ == "__main__":
    main()
