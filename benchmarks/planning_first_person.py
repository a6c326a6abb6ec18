"""VIN against GPPN planning from first-person views on 15x15 NEWS mazes (thesis Table 3.8), at a CPU budget.

Table ``planning_first_person`` (raw results in ``results/raw/planning_first_person/``). Every cell
of the grid model x seed generates the maze dataset (as :mod:`planning`), renders the first-person
view of every free cell and heading with the suite's ray caster, and trains
:class:`~sb3_memory.planning.first_person.FirstPersonPlanner` (a CNN per view, the design predicted
with an auxiliary BCE, the planner on the predicted design) with
:func:`~sb3_memory.planning.first_person.train_first_person`; the weights of the best validation
%Opt are scored on the test mazes. Each record keeps the per-epoch train and validation %Acc, %Opt
and %Suc, so that the table gives them at the best epoch, as Table 3.8.

The thesis runs each model at K = 30 and its best F, 10k mazes, lr 5e-4, 100 epochs. Here every
setting mirrors one cell of ``planning_sweep`` (N = 500, 200 validation and test mazes, 10 epochs,
RMSprop lr 1e-3, the (K, F) that did best there for each model: VIN K = 5, F = 5; GPPN K = 5, F = 7),
so that the table can put the planner that reads the true 2D design beside the one that reads views.

Run (from the repository root)::

    python benchmarks/planning_first_person.py           # N = 500, 10 epochs, 2 seeds: 40 min of one shared core (measured)
    python benchmarks/planning_first_person.py --quick   # N = 32, 2 epochs, K = 3: a minute
    python benchmarks/planning_first_person.py --full    # Table 3.8's N = 10k, K = 30, lr 5e-4, 100 epochs, 3 kernels
    python benchmarks/regenerate.py --tables planning_first_person

A rerun skips the cells already recorded with the same config (see :mod:`harness`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common import RAW
from harness import Cell, grid, run_grid

TABLE = "planning_first_person"
#: Table name of a model -> the trainer's model name.
MODELS = {"VIN": "vin", "GPPN": "gppn"}


@dataclasses.dataclass(frozen=True)
class Config:
    """The settings every cell shares (the table header prints them); ``settings`` maps a model to its (K, F)."""

    size: int = 15
    kernel: str = "news"
    generator: str = "dfs"
    n_validation: int = 200
    n_test: int = 200
    data_seed: int = 0
    settings: tuple[tuple[str, int, int], ...] = (("VIN", 5, 5), ("GPPN", 5, 7))
    epochs: int = 10
    batch_size: int = 32
    lr: float = 1e-3
    clip_grad: float = 40.0
    n_rays: int = 16
    view_height: int = 12
    fov: float = 90.0
    view_features: int = 32
    aux_weight: float = 1.0
    train_eval_mazes: int = 200
    device: str = "cpu"


#: The budgets: training mazes N, seeds and the config changes of each.
QUICK: dict[str, Any] = {
    "n_train": 32,
    "seeds": [0],
    "config": dict(n_validation=16, n_test=16, epochs=2, train_eval_mazes=16, settings=(("VIN", 3, 3), ("GPPN", 3, 3))),
}
DEFAULT: dict[str, Any] = {"n_train": 500, "seeds": [0, 1], "config": {}}
FULL: dict[str, Any] = {
    "n_train": 10_000,
    "seeds": [0, 1, 2],
    "config": dict(n_validation=1000, n_test=1000, epochs=100, lr=5e-4, settings=(("VIN", 30, 11), ("GPPN", 30, 11))),
}


def train_cell(cell: Cell, config: dict[str, Any]) -> dict[str, Any]:
    """Generate the cell's dataset, train its first-person model, score the best weights (runs in a worker)."""
    import tempfile

    from sb3_memory.planning.data import generate_dataset
    from sb3_memory.planning.first_person import FirstPersonConfig, train_first_person

    settings = Config(**{**config, "settings": tuple(tuple(s) for s in config["settings"])})
    iterations, kernel_size = next((k, f) for name, k, f in settings.settings if name == cell.policy)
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
        result = train_first_person(
            FirstPersonConfig(
                data=str(data),
                out=str(Path(folder) / "run"),
                model=MODELS[cell.policy],
                iterations=iterations,
                kernel_size=kernel_size,
                epochs=settings.epochs,
                batch_size=settings.batch_size,
                lr=settings.lr,
                clip_grad=settings.clip_grad,
                train_eval_mazes=settings.train_eval_mazes,
                seed=cell.seed,
                device=settings.device,
                n_rays=settings.n_rays,
                view_height=settings.view_height,
                fov=settings.fov,
                view_features=settings.view_features,
                aux_weight=settings.aux_weight,
            )
        )
    history = result["history"]
    return {
        "iterations": iterations,
        "kernel_size": kernel_size,
        "test": result["test"],
        "best": result["best"],
        "history": history,
        "epoch_seconds": history[-1]["elapsed"] / len(history),
    }


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_true", help="N = 32, 2 epochs, K = F = 3, one seed (a minute)")
    budget.add_argument("--full", action="store_true", help="Table 3.8's N = 10k, K = 30, lr 5e-4, 100 epochs, 3 seeds")
    parser.add_argument("--n-train", type=int, default=None, help="training mazes N (default 500)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 0 1)")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--kernel", choices=("news", "moore", "diffdrive"), default=None, help="transition kernel")
    parser.add_argument("--epochs", type=int, default=None, help="epochs (default: the budget's)")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1: one core)")
    parser.add_argument("--out", type=Path, default=RAW / TABLE)
    args = parser.parse_args(argv)
    chosen: dict[str, Any] = QUICK if args.quick else FULL if args.full else DEFAULT
    changes = {**chosen["config"], **{k: v for k, v in vars(args).items() if k in ("kernel", "epochs") and v is not None}}
    # Through JSON, as the records hold it (tuples become lists), so that a rerun finds the cells done.
    config = json.loads(json.dumps(dataclasses.asdict(Config(**changes))))
    label = f"mazes{config['size']}-{config['kernel']}-{config['generator']}"
    n_train = args.n_train or chosen["n_train"]
    cells = [Cell(c.env_id, c.policy, c.seed, n_train) for c in grid([label], args.models, args.seeds or chosen["seeds"], 0)]
    cells.sort(key=lambda c: (c.seed, c.policy != "GPPN"))  # seed 0 of both models first
    run_grid(cells, train_cell, table=TABLE, kind="first_person", config=config, out=args.out, workers=args.workers)


if __name__ == "__main__":
    main()
