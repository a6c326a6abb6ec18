"""VIN against GPPN on 15x15 NEWS mazes by training-set size (thesis Table 3.4), at a CPU budget.

Table ``planning`` (raw results in ``results/raw/planning/``). Every cell of the grid
model x training-set size N x seed generates the maze dataset (:mod:`sb3_memory.planning.data`:
recursive-backtracker mazes with wall deletion; the validation and test mazes are the same for
every N, and a smaller training set is a prefix of a larger one), trains the planner with the
thesis's optimiser settings (:mod:`sb3_memory.planning.train`: RMSprop lr 1e-3, batches of 32
mazes, gradient clip 40), keeps the weights of the best validation %Opt and records their test
%Opt and %Suc, the validation curve and the time per epoch. A cell's ``budget`` is its N.

The thesis sweeps (K, F) and reports each model's best; here both models share one setting
(default K = 15, F = 5, where both do well in its Table 3.2) and the hidden sizes of §3.3.1
(VIN 600, GPPN 150).

Run (from the repository root)::

    python benchmarks/planning.py            # N = 2000, 15 epochs, 2 seeds: about an hour on 2 cores
    python benchmarks/planning.py --quick    # N = 128, 2 epochs, K = 5, F = 3: a minute or two
    python benchmarks/planning.py --full     # Table 3.4's N = 10k, 30 epochs, 3 seeds: about 10 hours on 2 cores
    python benchmarks/planning.py --kernels news moore diffdrive --sizes 500 --epochs 10   # every kernel at one budget
    python benchmarks/regenerate.py --tables planning

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, grid, run_grid

TABLE = "planning"
#: The transition kernels of :mod:`sb3_memory.planning.kernels` (``--kernels``).
KERNEL_NAMES = ("news", "moore", "diffdrive")
#: Table name of a model -> the trainer's model name.
MODELS = {"VIN": "vin", "GPPN": "gppn"}


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them)."""

    size: int = 15
    kernel: str = "news"
    generator: str = "dfs"
    n_validation: int = 500
    n_test: int = 500
    data_seed: int = 0
    iterations: int = 15
    kernel_size: int = 5
    epochs: int = 15
    batch_size: int = 32
    lr: float = 1e-3
    clip_grad: float = 40.0
    device: str = "cpu"


#: The budgets: training-set sizes, seeds and the config changes of each.
QUICK = {"sizes": [128], "seeds": [0], "config": dict(n_validation=32, n_test=32, iterations=5, kernel_size=3, epochs=2)}
DEFAULT = {"sizes": [2000], "seeds": [0, 1], "config": {}}
FULL = {"sizes": [10_000], "seeds": [0, 1, 2], "config": dict(n_validation=1000, n_test=1000, epochs=30)}


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Generate the cell's dataset, train its model, score the best weights (module level: runs in a worker)."""
    import tempfile

    from sb3_memory.planning.data import generate_dataset
    from sb3_memory.planning.train import TrainConfig, train

    settings = Config(**config)
    with tempfile.TemporaryDirectory() as folder:
        data = Path(folder) / "mazes.npz"
        dataset = generate_dataset(
            settings.size,
            settings.kernel,
            cell.budget,
            settings.n_validation,
            settings.n_test,
            settings.generator,
            settings.data_seed,
        )
        dataset.save(data)
        result = train(
            TrainConfig(
                data=str(data),
                out=str(Path(folder) / "run"),
                model=MODELS[cell.policy],
                iterations=settings.iterations,
                kernel_size=settings.kernel_size,
                epochs=settings.epochs,
                batch_size=settings.batch_size,
                lr=settings.lr,
                clip_grad=settings.clip_grad,
                train_eval_mazes=0,
                seed=cell.seed,
                device=settings.device,
            )
        )
    history = result["history"]
    return {
        "test": result["test"],
        "best_epoch": result["best"]["epoch"],
        "validation": [
            {k: record[k] for k in ("epoch", "train_loss", "validation_percent_optimal", "validation_percent_success")}
            for record in history
        ],
        "epoch_seconds": history[-1]["elapsed"] / len(history),
    }


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="N = 128, 2 epochs, K = 5, F = 3, one seed (a minute or two)")
    budget.add_argument(
        "--full", action="store_true", help="Table 3.4's N = 10k, 30 epochs, 1000 validation and test mazes, 3 seeds"
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=None, help="training-set sizes N (default 2000)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 0 1)")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument(
        "--kernels",
        nargs="+",
        default=["news"],
        choices=KERNEL_NAMES,
        help="transition kernels, one table section each (default news; Table 3.4 has all three)",
    )
    for name in ("epochs", "iterations", "kernel_size", "n_validation", "n_test"):
        parser.add_argument("--" + name.replace("_", "-"), type=int, default=None, help=f"{name} (default: the budget's)")
    parser.add_argument("--workers", type=int, default=2, help="parallel processes (default 2, one per core)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    chosen = QUICK if args.quick else FULL if args.full else DEFAULT
    changes = {**chosen["config"], **{k: v for k, v in vars(args).items() if k in Config.__annotations__ and v is not None}}
    for kernel in args.kernels:  # one config, so one table section, per kernel
        config = dataclasses.asdict(Config(**changes, kernel=kernel))
        label = f"mazes{config['size']}-{config['kernel']}-{config['generator']}"
        cells = grid([label], args.models, args.seeds or chosen["seeds"], 0)
        cells = [Cell(c.env_id, c.policy, c.seed, n) for n in args.sizes or chosen["sizes"] for c in cells]
        cells.sort(key=lambda c: (c.policy != "GPPN", -c.budget, c.seed))  # the slowest first: the workers end together
        run_grid(cells, train_cell, table=TABLE, kind="planning", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
