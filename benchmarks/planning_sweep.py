"""VIN against GPPN over a (K, F) sweep on 15x15 NEWS mazes and on 15 vs 28 mazes (thesis Tables 3.1-3.3, 3.5-3.7, Fig. 3.2).

Table ``planning_sweep`` (raw results in ``results/raw/planning_sweep/``), two kinds of records:

- ``sweep``: every model x iteration count K x kernel size F x seed on 15x15 NEWS mazes, one
  training-set size N. Tables 3.2 (the K x F grid), 3.1 (best K per F), 3.3 (best F per K), 3.5
  (seed mean and std), 3.6 (epochs to a validation %Opt) and Fig. 3.2 (top-n average over the
  settings) are all read from these runs.
- ``size``: one (K, F) per maze size, K scaled with the size (Table 3.7, 15x15 against 28x28).

Each cell trains as :func:`planning.train_cell` does (the dataset generated per cell, the same
validation and test mazes for every cell of a size; RMSprop lr 1e-3, batches of 32, clip 40; the
best-on-validation weights scored on the test mazes). The harness's config holds the cell's K, F
and maze size (one :func:`harness.run_grid` call per setting) and the whole grid that was asked for,
so that the table can say how much of it is done; a run with another grid starts afresh.

Seed 0 of every setting runs before seed 1, so a run stopped half-way leaves a table over the
whole grid with fewer seeds rather than half the grid.

Run (from the repository root)::

    python benchmarks/planning_sweep.py            # K {5,10,15} x F {3,5,7}, N = 500, 10 epochs, 2 seeds, and 28x28
                                                   # at K = 28 (N = 300, 8 epochs, 1 seed): about 3 h of one core
    python benchmarks/planning_sweep.py --quick    # K {2,4} x F {3,5}, N = 32, 2 epochs: a minute or two
    python benchmarks/planning_sweep.py --full     # the thesis's K {5..30} x F {3..11}, N = 25k, 30 epochs, 3 seeds
                                                   # (weeks on 2 cores)
    python benchmarks/regenerate.py --tables planning_sweep
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, run_grid
from planning import MODELS, Config, train_cell

TABLE = "planning_sweep"
KINDS = ("sweep", "size")

#: The budgets. ``sweep``: the (K, F) grid on 15x15 mazes; ``size``: (maze size, K, F) settings.
#: ``config`` holds the changes to :class:`planning.Config` that every cell shares, ``n_train`` N.
QUICK: dict[str, Any] = {
    "sweep": {"iterations": [2, 4], "kernel_sizes": [3, 5], "seeds": [0], "n_train": 32},
    "sweep_config": dict(n_validation=16, n_test=16, epochs=2),
    "size": {"settings": [[15, 4, 3], [28, 8, 3]], "seeds": [0], "n_train": 16},
    "size_config": dict(n_validation=8, n_test=8, epochs=1),
}
DEFAULT: dict[str, Any] = {
    "sweep": {"iterations": [5, 10, 15], "kernel_sizes": [3, 5, 7], "seeds": [0, 1], "n_train": 500},
    "sweep_config": dict(n_validation=200, n_test=200, epochs=10),
    "size": {"settings": [[15, 15, 5], [28, 28, 5]], "seeds": [0], "n_train": 300},
    "size_config": dict(n_validation=100, n_test=100, epochs=8),
}
FULL: dict[str, Any] = {
    "sweep": {"iterations": [5, 10, 15, 20, 30], "kernel_sizes": [3, 5, 7, 9, 11], "seeds": [0, 1, 2], "n_train": 25_000},
    "sweep_config": dict(n_validation=5000, n_test=5000, epochs=30),
    "size": {"settings": [[15, 15, 5], [28, 14, 5], [28, 28, 5], [28, 56, 5]], "seeds": [0, 1, 2], "n_train": 25_000},
    "size_config": dict(n_validation=5000, n_test=5000, epochs=100),
}


def train_sweep_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """:func:`planning.train_cell` on the config without its ``grid`` entry (module level: runs in a worker)."""
    return train_cell(cell, {key: value for key, value in config.items() if key != "grid"})


def _label(size: int, kernel: str, generator: str) -> str:
    return f"mazes{size}-{kernel}-{generator}"


def plan(budget: dict[str, Any], models: Sequence[str], kinds: Sequence[str]) -> list[tuple[str, list[Cell], dict[str, Any]]]:
    """The grid as ``(kind, cells, config)`` groups in run order: seed by seed, the sweep's settings then the sizes.

    :param budget: :data:`DEFAULT`, :data:`QUICK` or :data:`FULL` (possibly changed by the command line).
    :param models: names of :data:`planning.MODELS`.
    :param kinds: ``sweep`` and/or ``size``.
    :return: one group per setting and seed; each group's config is a :func:`harness.run_grid` config.
    """
    sweep, size = budget["sweep"], budget["size"]
    sweep_grid = {"iterations": sweep["iterations"], "kernel_sizes": sweep["kernel_sizes"], "seeds": sweep["seeds"]}
    size_grid = {"settings": size["settings"], "seeds": size["seeds"]}
    groups = []
    for seed in sorted(set(sweep["seeds"]) | set(size["seeds"])):
        if "sweep" in kinds and seed in sweep["seeds"]:
            for k in sweep["iterations"]:
                for f in sweep["kernel_sizes"]:
                    settings = Config(size=15, iterations=k, kernel_size=f, **budget["sweep_config"])
                    config = {**dataclasses.asdict(settings), "grid": {**sweep_grid, "models": list(models)}}
                    cells = [Cell(_label(15, settings.kernel, settings.generator), m, seed, sweep["n_train"]) for m in models]
                    groups.append(("sweep", cells, config))
        if "size" in kinds and seed in size["seeds"]:
            for maze_size, k, f in size["settings"]:
                settings = Config(size=maze_size, iterations=k, kernel_size=f, **budget["size_config"])
                config = {**dataclasses.asdict(settings), "grid": {**size_grid, "models": list(models)}}
                cells = [Cell(_label(maze_size, settings.kernel, settings.generator), m, seed, size["n_train"]) for m in models]
                groups.append(("size", cells, config))
    return groups


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget_flags = parser.add_mutually_exclusive_group()
    budget_flags.add_argument("--quick", action="store_true", help="K {2,4} x F {3,5}, N = 32, 2 epochs, one seed (minutes)")
    budget_flags.add_argument(
        "--full", action="store_true", help="the thesis's K {5,10,15,20,30} x F {3,5,7,9,11}, N = 25k, 30 epochs, 3 seeds"
    )
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS, help="which records to run (default both)")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--iterations", type=int, nargs="+", help="the sweep's K values (default 5 10 15)")
    parser.add_argument("--kernel-sizes", type=int, nargs="+", help="the sweep's F values (default 3 5 7)")
    parser.add_argument("--seeds", type=int, nargs="+", help="the sweep's seeds (default 0 1)")
    parser.add_argument("--n-train", type=int, help="the sweep's training-set size N (default 500)")
    for name in ("epochs", "n_validation", "n_test"):
        parser.add_argument("--" + name.replace("_", "-"), type=int, help=f"the sweep's {name} (default: the budget's)")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1: the CPU is shared)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    chosen = QUICK if args.quick else FULL if args.full else DEFAULT
    budget = {key: dict(value) for key, value in chosen.items()}
    for name in ("iterations", "kernel_sizes", "seeds", "n_train"):
        if getattr(args, name) is not None:
            budget["sweep"][name] = getattr(args, name)
    for name in ("epochs", "n_validation", "n_test"):
        if getattr(args, name) is not None:
            budget["sweep_config"][name] = getattr(args, name)
    groups = plan(budget, args.models, args.kinds)
    print(f"{TABLE}: {sum(len(cells) for _, cells, _ in groups)} cells in {len(groups)} settings x seeds")
    for kind, cells, config in groups:
        run_grid(cells, train_sweep_cell, table=TABLE, kind=kind, config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
